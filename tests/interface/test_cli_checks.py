"""cli.py: the documented exit statuses, options and defaults of every subcommand, in-process.

Written against the survivors of scripts/mutation_test.py (docs/mutation.md).  Expected values come
from cli.py's module docstring (exit status 0 / 1 / 2 / 130, one line on stderr, no traceback unless
--debug), the --help texts (defaults: --workers 1, --max-cases 10000, --at both, --dense-limit 6000)
and docs/heap.md ("kinetic-bvp figures ... calls figure3 and rheology_figure" with the material and
walls of heap_fig3.yaml).  The commands' workers (run_file, run_sweep, run_jacobian, run_fit_file and
the solves of ``figures``) are replaced by stand-ins that record their arguments, so no case is
solved here; tests/interface/test_commands.py and tests/interface/test_outcomes.py run the real ones.
"""
from __future__ import annotations

import csv
import os
import signal
from pathlib import Path
from types import SimpleNamespace

import pytest
import yaml

from kinetic_bvp import cli as cli_mod
from kinetic_bvp.io import config as cfg
from kinetic_bvp.io import files as kio

ROOT = Path(__file__).resolve().parents[2]
CONFIGS = ROOT / "configs"
F22 = CONFIGS / "fig1_22deg.yaml"


@pytest.fixture
def recorded(monkeypatch):
    """Stand-ins for the commands' workers; each records (args, kwargs) and does what ``what`` says."""
    from kinetic_bvp.studies import fit, jacobian, runner, sweep
    calls = {}
    what = {}

    def stand_in(name, result):
        def f(*a, **k):
            calls.setdefault(name, []).append((a, k))
            act = what.get(name, result)
            if isinstance(act, BaseException):
                raise act
            return act() if callable(act) else act
        return f
    monkeypatch.setattr(runner, "run_file", stand_in("run", 0))
    monkeypatch.setattr(sweep, "run_sweep", stand_in("sweep", lambda: SimpleNamespace(
        cases=[1, 2, 3], computed=2, skipped=1, failed=0, wall_time_s=1.25)))
    monkeypatch.setattr(jacobian, "run_jacobian", stand_in("jacobian", {"ok": True}))
    monkeypatch.setattr(fit, "run_fit_file", stand_in("fit", 0))
    return SimpleNamespace(calls=calls, what=what)


# ---------------------------------------------------------------------------
# usage
# ---------------------------------------------------------------------------
def test_help_names_the_subcommands_and_the_exit_statuses(capsys):
    with pytest.raises(SystemExit) as ei:
        cli_mod.main(["--help"])
    out = capsys.readouterr().out
    assert ei.value.code == 0
    for word in ("run", "figures", "sweep", "jacobian", "fit", "--debug", "130: interrupted"):
        assert word in out


@pytest.mark.parametrize("argv", [["run", str(F22)], ["figures"], ["sweep", "x.yaml"], ["jacobian", str(F22)],
                                  ["fit", "x.yaml"]])
def test_every_subcommand_needs_an_output_folder(capsys, argv):
    with pytest.raises(SystemExit) as ei:
        cli_mod.main(argv)
    err = capsys.readouterr().err
    assert ei.value.code == 2
    assert err.startswith("usage: kinetic-bvp ")           # the usage line, then one error line
    assert err.splitlines()[-1] == (f"error: kinetic-bvp {argv[0]}: the following arguments are required: "
                                    "-o/--output")


def test_no_subcommand_is_a_usage_error(capsys):
    with pytest.raises(SystemExit) as ei:
        cli_mod.main([])
    assert ei.value.code == 2 and "error: kinetic-bvp: the following arguments are required: command" in \
        capsys.readouterr().err


@pytest.mark.parametrize("value, ok", [("1", True), ("7", True), ("0", False), ("-3", False), ("abc", False),
                                       ("2.5", False)])
def test_workers_and_max_cases_take_whole_numbers_from_1(cli, recorded, tmp_path, value, ok):
    for opt in ("--workers", "--max-cases"):
        if ok:
            rc, o, err = cli("sweep", "s.yaml", "-o", tmp_path, opt, value)
            assert rc == 0, err
            key = "workers" if opt == "--workers" else "max_cases"
            assert recorded.calls["sweep"][-1][1][key] == int(value)
        else:
            with pytest.raises(SystemExit) as ei:
                cli("sweep", "s.yaml", "-o", tmp_path, opt, value)
            assert ei.value.code == 2
    if not ok:
        assert "sweep" not in recorded.calls


def test_positive_int_messages():
    import argparse
    with pytest.raises(argparse.ArgumentTypeError, match=r"^'abc' is not a whole number \(allowed: 1 or more\)$"):
        cli_mod._positive_int("abc")
    with pytest.raises(argparse.ArgumentTypeError, match="^0 is not allowed: give 1 or more$"):
        cli_mod._positive_int("0")
    assert cli_mod._positive_int("1") == 1


# ---------------------------------------------------------------------------
# run: exit status and how every way of ending is reported
# ---------------------------------------------------------------------------
def test_run_passes_the_case_output_and_overrides_in_order(cli, recorded, tmp_path):
    rc, o, err = cli("run", F22, "-o", tmp_path, "--set", "holdup=3", "--set", "numerics.intervals=60")
    assert (rc, err) == (0, "")
    (a, k), = recorded.calls["run"]
    assert a == (str(F22), str(tmp_path), ["holdup=3", "numerics.intervals=60"])


def test_run_with_failed_cases_exits_1_and_says_where_to_look(cli, recorded, tmp_path):
    recorded.what["run"] = 2
    rc, o, err = cli("run", F22, "-o", tmp_path)
    assert rc == 1 and err == f"2 case(s) failed; see the summary.json files in {tmp_path}\n"


@pytest.mark.parametrize("exc, rc_expected, line", [
    (cfg.CaseError("holdup = 0 is out of range;\n allowed: > 0"), 2, "error: holdup = 0 is out of range; allowed: > 0"),
    (kio.OutputError("-o x: not a folder"), 2, "error: -o x: not a folder"),
    (OSError(28, "No space left on device"), 1,
     "error: [Errno 28] No space left on device (rerun with --debug for the traceback)"),
    (RuntimeError("planted\n  twice"), 1,
     "error: internal error: RuntimeError: planted twice (rerun with --debug for the traceback)"),
    (RuntimeError(), 1, "error: internal error: RuntimeError: RuntimeError (rerun with --debug for the traceback)"),
    (KeyboardInterrupt(), 130, "interrupted"),
])
def test_each_way_a_command_ends_has_its_exit_status_and_one_line(cli, recorded, tmp_path, exc, rc_expected, line):
    recorded.what["run"] = exc
    rc, o, err = cli("run", F22, "-o", tmp_path)
    assert rc == rc_expected and err == line + "\n" and "Traceback" not in err


@pytest.mark.parametrize("exc", [cfg.CaseError("bad key"), kio.OutputError("bad folder"), OSError("disk"),
                                 RuntimeError("bug")])
def test_debug_shows_the_exception_itself(cli, recorded, tmp_path, exc):
    recorded.what["run"] = exc
    with pytest.raises(type(exc)):
        cli("--debug", "run", F22, "-o", tmp_path)


@pytest.mark.parametrize("before", [None, "0", "1"])
def test_debug_is_seen_by_the_command_and_restored_after(recorded, tmp_path, monkeypatch, capsys, before):
    if before is None:
        monkeypatch.delenv("KINETIC_BVP_DEBUG", raising=False)
    else:
        monkeypatch.setenv("KINETIC_BVP_DEBUG", before)
    seen = []
    recorded.what["run"] = lambda: seen.append(os.environ.get("KINETIC_BVP_DEBUG")) or 0
    assert cli_mod.main(["--debug", "run", str(F22), "-o", str(tmp_path)]) == 0
    assert cli_mod.main(["run", str(F22), "-o", str(tmp_path)]) == 0
    assert seen == ["1", before]                # sweep workers inherit it; gone again after the call
    assert os.environ.get("KINETIC_BVP_DEBUG") == before


# ---------------------------------------------------------------------------
# sweep
# ---------------------------------------------------------------------------
def test_sweep_defaults_options_summary_line_and_exit_status(cli, recorded, tmp_path):
    rc, o, err = cli("sweep", "s.yaml", "-o", tmp_path)
    assert rc == 0 and err == ""
    (a, k), = recorded.calls["sweep"]
    assert a == ("s.yaml", str(tmp_path))
    # --help: --workers default 1, --max-cases default 10000; no retry, no plots, local processes
    assert k == dict(workers=1, retry_failed=False, plot=False, executor=None, max_cases=10000)
    assert o == (f"sweep: 3 case(s): 2 computed, 1 skipped (earlier run), 0 not converged; 1.2 s; table "
                 f"{tmp_path / 'results.csv'}\n")
    rc, o, err = cli("sweep", "s.yaml", "-o", tmp_path, "--workers", "3", "--max-cases", "5", "--retry-failed",
                     "--plots")
    assert rc == 0
    assert recorded.calls["sweep"][-1][1] == dict(workers=3, retry_failed=True, plot=True, executor=None, max_cases=5)
    recorded.what["sweep"] = lambda: SimpleNamespace(cases=[1], computed=1, skipped=0, failed=1, wall_time_s=0.5)
    rc, o, err = cli("sweep", "s.yaml", "-o", tmp_path)
    assert rc == 1 and "1 not converged" in o


def test_sweep_stops_on_sigterm_like_ctrl_c(cli, recorded, tmp_path):
    def run(*a, **k):
        handler = signal.getsignal(signal.SIGTERM)      # SIGTERM stops the workers like Ctrl-C
        assert callable(handler)
        handler(signal.SIGTERM, None)
        raise AssertionError("SIGTERM did not stop the sweep")
    recorded.what["sweep"] = run
    rc, o, err = cli("sweep", "s.yaml", "-o", tmp_path)
    assert rc == 130 and err == "interrupted: finished cases are kept; run the same command again to resume\n"
    assert o == ""


def test_sweep_on_dask_without_distributed_is_a_usage_error(cli, recorded, tmp_path, monkeypatch):
    import sys
    monkeypatch.setitem(sys.modules, "distributed", None)         # not installed
    rc, o, err = cli("sweep", "s.yaml", "-o", tmp_path, "--dask", "tcp://localhost:8786")
    assert rc == 2 and err == "error: --dask needs the 'distributed' package (pip install distributed)\n"
    assert "sweep" not in recorded.calls


# ---------------------------------------------------------------------------
# jacobian and fit
# ---------------------------------------------------------------------------
@pytest.mark.parametrize("rep, rc_expected", [({"ok": True}, 0), ({"ok": False}, 1), ({}, 0)])
def test_jacobian_exit_status_and_defaults(cli, recorded, tmp_path, rep, rc_expected):
    recorded.what["jacobian"] = rep
    rc, o, err = cli("jacobian", F22, "-o", tmp_path, "--set", "holdup=3")
    assert rc == rc_expected
    (a, k), = recorded.calls["jacobian"]
    assert a == (str(F22), str(tmp_path))
    assert k == dict(overrides=["holdup=3"], at="both", dense_limit=6000)       # --help defaults


def test_jacobian_options(cli, recorded, tmp_path, capsys):
    rc, o, err = cli("jacobian", F22, "-o", tmp_path, "--at", "guess", "--dense-limit", "100")
    assert rc == 0 and recorded.calls["jacobian"][-1][1] == dict(overrides=[], at="guess", dense_limit=100)
    with pytest.raises(SystemExit) as ei:
        cli("jacobian", F22, "-o", tmp_path, "--at", "nowhere")
    assert ei.value.code == 2


@pytest.mark.parametrize("status", [0, 1])
def test_fit_returns_the_fit_s_status(cli, recorded, tmp_path, status):
    recorded.what["fit"] = status
    rc, o, err = cli("fit", "f.yaml", "-o", tmp_path, "--set", "fit.max_iter=3")
    assert rc == status
    assert recorded.calls["fit"] == [(("f.yaml", str(tmp_path), ["fit.max_iter=3"]), {})]


# ---------------------------------------------------------------------------
# figures, with the solves and the drawing replaced
# ---------------------------------------------------------------------------
@pytest.fixture
def figures_stubs(monkeypatch):
    from kinetic_bvp.scenes.incline import figures
    from kinetic_bvp.scenes.heap import figures as heap_figures
    from kinetic_bvp.studies import runner
    log = SimpleNamespace(solved=[], written=[], fig1=None, fig2=None, fig3=None, rheology=None, csv=[],
                          fail=set())

    def solve(cases, cache=None, progress=None):
        assert isinstance(cache, dict)
        out = []
        for c in cases:
            ok = (c["inclination_deg"], c["holdup"]) not in log.fail
            s = SimpleNamespace(converged=ok, holdup=c["holdup"], H=c["holdup"] / 0.55 if ok else float("nan"),
                                U=0.1 * c["holdup"] if ok else float("nan"), outcome="converged" if ok else "no_start",
                                wall_time_s=0.5, message="" if ok else "planted")
            log.solved.append((c["inclination_deg"], c["holdup"]))
            progress(c, s)
            out.append(s)
        return out

    def write(case, sol, outdir, plot=True, **kw):
        log.written.append((case["name"], case["id"], Path(outdir), plot))

    def fig(name, result):
        def f(*a, **k):
            setattr(log, name, (a, k))
            return result(*a)
        return f
    monkeypatch.setattr(runner, "solve_incline_cases", solve)
    monkeypatch.setattr(runner, "write_incline_result", write)
    monkeypatch.setattr(figures, "figure1", fig("fig1", lambda by, path: path))
    monkeypatch.setattr(figures, "figure2", fig("fig2", lambda by, path: path))
    monkeypatch.setattr(heap_figures, "figure3", fig("fig3", lambda out: SimpleNamespace(
        path=str(Path(out) / "fig3_heap_flow_rate.png"), rows=[{"a": 1.0}])))
    monkeypatch.setattr(heap_figures, "rheology_figure", fig("rheology", lambda out: SimpleNamespace(
        path=str(Path(out) / "rheology_mu_I.png"), rows=[{"b": 2.0}])))
    monkeypatch.setattr(heap_figures, "write_rows_csv", lambda rows, path: log.csv.append((rows, Path(path).name)))
    return log


def _configs(folder: Path, heap: dict | None = None):
    folder.mkdir()
    for name, h in (("fig1_25deg", [8, 4]), ("fig1_22deg", [3])):
        d = yaml.safe_load((CONFIGS / f"{name}.yaml").read_text())
        d["holdup"] = h
        (folder / f"{name}.yaml").write_text(yaml.safe_dump(d))
    if heap is not None:
        hp = yaml.safe_load((CONFIGS / "heap_fig3.yaml").read_text())
        hp.update(heap, inclination_deg=25)          # a heap file of one case is enough
        (folder / "heap_fig3.yaml").write_text(yaml.safe_dump(hp))
    return folder


def test_figures_table_files_and_the_heap_material_of_the_folder(cli, figures_stubs, tmp_path):
    log = figures_stubs
    cdir = _configs(tmp_path / "c", heap={"sidewall_friction": 0.3, "yield_ratio": 0.38, "restitution": 0.7,
                                          "chain_constant": 0.4})
    out = tmp_path / "out"
    rc, o, err = cli("figures", "-o", out, "--configs", cdir)
    assert rc == 0, err
    # every case of every fig1_*.yaml, written below out/cases
    assert sorted(log.solved) == [(22.0, 3.0), (25.0, 4.0), (25.0, 8.0)]
    assert sorted((n, i) for n, i, _, _ in log.written) == [("fig1_22deg", "holdup_3"), ("fig1_25deg", "holdup_4"),
                                                            ("fig1_25deg", "holdup_8")]
    assert {d for _, _, d, _ in log.written} == {out.resolve() / "cases"}
    with open(out / "fig1_table.csv", newline="") as fh:
        rows = list(csv.reader(fh))
    assert rows[0] == ["inclination_deg", "holdup", "H_over_d", "U_over_sqrt_gd", "outcome", "wall_time_s"]
    # by inclination, then by hold-up
    assert [(float(r[0]), float(r[1]), r[4]) for r in rows[1:]] == [(22.0, 3.0, "converged"), (25.0, 4.0, "converged"),
                                                                   (25.0, 8.0, "converged")]
    assert float(rows[2][2]) == pytest.approx(4 / 0.55) and float(rows[2][3]) == pytest.approx(0.4)
    # Fig. 1 and 2 get the solutions by inclination
    by, path = log.fig1[0]
    assert sorted(by) == [22.0, 25.0] and [s.holdup for s in by[25.0]] == [8.0, 4.0] and Path(path).name == \
        "fig1_U_vs_H.png"
    assert Path(log.fig2[0][1]).name == "fig2_nu_profiles.png" and log.fig2[0][0] is by
    # Fig. 3 and the rheology figure get the folder's heap material and walls (docs/heap.md)
    assert log.fig3[1] == {"mu_w": 0.3, "alpha": 0.38, "restitution": 0.7, "chain_constant": 0.4}
    assert log.rheology[1] == {"restitution": 0.7, "chain_constant": 0.4, "alpha": 0.38}
    assert log.csv == [([{"a": 1.0}], "fig3_table.csv"), ([{"b": 2.0}], "rheology_table.csv")]
    for name in ("fig1_U_vs_H.png", "fig2_nu_profiles.png", "fig3_heap_flow_rate.png", "rheology_mu_I.png"):
        assert f"wrote {out.resolve() / name}" in o or f"wrote {out / name}" in o, name
    assert o.rstrip().splitlines()[-1].endswith("s; 0 incline case(s) not converged (not plotted)")
    assert "  fig1_25deg/holdup_8: converged H/d = " in o


def test_figures_without_a_heap_file_uses_the_paper_s_material_and_exits_1_on_a_failed_case(cli, figures_stubs,
                                                                                             tmp_path):
    log = figures_stubs
    log.fail = {(25.0, 4.0)}
    rc, o, err = cli("figures", "-o", tmp_path / "out", "--configs", _configs(tmp_path / "c"))
    assert rc == 1
    assert log.fig3[1] == {} and log.rheology[1] == {}
    assert " s; 1 incline case(s) not converged (not plotted)" in o and "  fig1_25deg/holdup_4: no_start: planted" in o


def test_figures_refuses_a_fig1_file_of_another_scene(cli, figures_stubs, tmp_path):
    cdir = tmp_path / "c"
    cdir.mkdir()
    (cdir / "fig1_heap.yaml").write_text((CONFIGS / "heap_fig3.yaml").read_text())
    rc, o, err = cli("figures", "-o", tmp_path / "out", "--configs", cdir)
    assert rc == 2 and "scene = 'heap': the Fig. 1 case files (fig1_*.yaml) are incline cases" in err
    assert figures_stubs.solved == [] and not (tmp_path / "out").exists()


def test_figures_default_configs_folder_is_the_shipped_one():
    assert cli_mod.CONFIG_DIR == CONFIGS and (cli_mod.CONFIG_DIR / "fig1_22deg.yaml").is_file()


def test_sweep_restores_the_callers_sigterm_handler(tmp_path, monkeypatch):
    import signal
    from kinetic_bvp import cli
    from kinetic_bvp.studies import sweep
    mine = lambda signum, frame: None  # noqa: E731
    old = signal.signal(signal.SIGTERM, mine)
    try:
        monkeypatch.setattr(sweep, "run_sweep", lambda *a, **k: (_ for _ in ()).throw(KeyboardInterrupt()))
        assert cli.main(["sweep", str(tmp_path / "s.yaml"), "-o", str(tmp_path / "o")]) == 130
        assert signal.getsignal(signal.SIGTERM) is mine
    finally:
        signal.signal(signal.SIGTERM, old)
