"""Input rules and output guarantees of issue 12 at the library level (docs/inputs.md).

Each test names the defect it would catch; the CLI-level fuzzing and the corpus of malformed
inputs are in test_fuzz_cli.py and test_malformed_corpus.py.
"""
import json
import math
import os
import subprocess
import sys
from pathlib import Path

import pytest

from kinetic_bvp import cli
from kinetic_bvp.io import config as cfg
from kinetic_bvp.io import files as kio
from kinetic_bvp.studies import sweep

CONFIGS = Path(__file__).resolve().parents[2] / "configs"
HEAP = CONFIGS / "heap_fig3.yaml"


# --------------------------------------------------------------------------- names
@pytest.mark.parametrize("name", ["fig1_25deg", "a", "A.b-c+d_9", "x" * 64, "1case"])
def test_valid_path_parts_pass(name):
    assert kio.check_path_part("name", name) == name


@pytest.mark.parametrize("name,why", [
    ("../X", "'..'"), ("/tmp/ABS", "'/'"), ("a/b", "'/'"), ("", "empty"), (None, "NoneType"),
    ("a\nb", "'\\n'"), ("x" * 65, "65 characters"), (".hidden", "start"), ("..", "'..'"), ("a..b", "'..'"),
    ("ä", "'ä'"), (3, "int"), ("a b", "' '"), ("-rf", "start"),
])
def test_invalid_path_parts_are_refused_with_the_reason(name, why):
    with pytest.raises(cfg.CaseError) as ei:
        kio.check_path_part("name", name)
    msg = str(ei.value)
    assert why in msg and "allowed 1-64 characters" in msg


def test_default_name_from_the_file_stem_is_sanitised(tmp_path):
    f = tmp_path / "my case (v2)..yaml"
    f.write_text(HEAP.read_text().replace("name: heap_fig3\n", ""))
    case = cfg.load_cases(f)[0]
    assert case["name"] == "my_case__v2_." and kio.path_part_problem(case["name"]) is None


def test_confined_refuses_paths_that_leave_the_root(tmp_path):
    assert kio.confined(tmp_path, "a", "b") == (tmp_path / "a" / "b").resolve()
    for parts in (("..", "x"), ("/etc",), ("a", "../../x")):
        with pytest.raises(kio.OutputError, match="outside the output folder"):
            kio.confined(tmp_path, *parts)


# --------------------------------------------------------------------------- YAML
def test_duplicate_keys_are_refused_with_both_lines():
    with pytest.raises(cfg.YAMLLimitError, match=r"duplicate key 'holdup' at line 3 \(first at line 1\)"):
        cfg.yaml_load("holdup: 3\nname: x\nholdup: 4\n")
    with pytest.raises(cfg.YAMLLimitError, match="duplicate key 'intervals'"):
        cfg.yaml_load("numerics:\n  intervals: 3\n  intervals: 4\n")
    assert cfg.yaml_load("a: &x {b: 1}\nc:\n  <<: *x\n  d: 2\n") == {"a": {"b": 1}, "c": {"b": 1, "d": 2}}


def _bomb(levels, width=9):
    lines = ['l0: &l0 ["lol"]']
    for k in range(1, levels + 1):
        lines.append(f"l{k}: &l{k} [" + ", ".join([f"*l{k - 1}"] * width) + "]")
    return "\n".join(lines) + "\n"


def test_alias_bomb_is_refused_before_it_expands():
    import time
    t0 = time.perf_counter()
    with pytest.raises(cfg.YAMLLimitError, match="expands to more than 100000 nodes"):
        cfg.yaml_load(_bomb(6))          # 9^6 = 531441 leaves, 1 KB of text
    assert time.perf_counter() - t0 < 5.0    # generous: it is counted on the node graph, not expanded
    with pytest.raises(cfg.YAMLLimitError, match="more than 100 aliases"):
        cfg.yaml_load("a: &a 1\nb: [" + ", ".join(["*a"] * 101) + "]\n")
    # within the limits, aliases work
    assert len(cfg.yaml_load(_bomb(2, 3))["l2"]) == 3


def test_deep_nesting_is_refused_not_a_recursion_error():
    with pytest.raises(cfg.YAMLLimitError, match="nesting deeper than 50"):
        cfg.yaml_load("a: " + "[" * 60 + "]" * 60 + "\n")


def test_files_that_are_not_text_are_refused(tmp_path):
    (tmp_path / "bin.yaml").write_bytes(b"\xff\xfe\x00\x01")
    (tmp_path / "latin.yaml").write_bytes("name: caf\xe9\n".encode("latin-1"))
    (tmp_path / "nul.yaml").write_bytes(b"a: 1\n\x00")
    (tmp_path / "big.yaml").write_bytes(b"# " + b"x" * 1_000_001)
    (tmp_path / "dir.yaml").mkdir()
    for name, what in (("bin.yaml", "not UTF-8"), ("latin.yaml", "not UTF-8"), ("nul.yaml", "NUL"),
                       ("big.yaml", "at most 1000000"), ("dir.yaml", "is a folder"), ("none.yaml", "does not exist")):
        with pytest.raises(cfg.CaseError, match=what) as ei:
            cfg.read_yaml_file(tmp_path / name)
        assert name in str(ei.value)


# --------------------------------------------------------------------------- values
def base(**kw):
    c = {"scene": "incline", "name": "t", "inclination_deg": 25, "holdup": 5}
    c.update(kw)
    return c


@pytest.mark.parametrize("value", [1, 0, 1.0, "yes", "true", None])
def test_booleans_must_be_booleans(value):
    with pytest.raises(cfg.CaseError, match="numerics.transformed = .* choose one of true, false"):
        cfg.resolve(base(numerics={"transformed": value}))
    assert cfg.resolve(base(numerics={"transformed": False}))[0]["numerics"]["transformed"] is False


@pytest.mark.parametrize("text,expected", [("pi", math.pi), ("pi/3", math.pi / 3), ("2*pi/5", 2 * math.pi / 5),
                                           ("0.5pi", math.pi / 2), (" 2 * pi / 4 ", math.pi / 2), ("1.25", 1.25)])
def test_bumpiness_expressions(text, expected):
    assert math.isclose(cfg.parse_angle("bumpiness", text), expected)


@pytest.mark.parametrize("text", ["pi/0", ".pi", "pi/", "2**pi", "pi pi", "1e999*pi", "", "nan", "pi/0.0"])
def test_bad_bumpiness_expressions_are_case_errors(text):
    with pytest.raises(cfg.CaseError, match="bumpiness"):
        cfg.parse_angle("bumpiness", text)


@pytest.mark.parametrize("value", [float("nan"), float("inf"), b"bytes", {1, 2}, 3, ["a"], {"a": 1}])
def test_free_text_must_be_a_string(value):
    with pytest.raises(cfg.CaseError, match="description = .* must be text"):
        cfg.resolve(base(description=value))


def test_cross_key_constraints_have_their_own_messages():
    with pytest.raises(cfg.CaseError, match="numerics.intervals = 1000 exceeds numerics.max_intervals = 4"):
        cfg.resolve(base(numerics={"intervals": 1000, "max_intervals": 4}))
    with pytest.raises(cfg.CaseError, match="model.nu_switch = 0.58 must be below model.nu_singular = 0.52"):
        cfg.resolve(base(model={"nu_switch": 0.58, "nu_singular": 0.52}))
    with pytest.raises(cfg.CaseError, match="model.branch_width = 0.05 is too wide"):
        cfg.resolve(base(model={"branch_width": 0.05}))


def test_figure_is_not_a_case_key():
    with pytest.raises(cfg.CaseError, match="unknown key 'figure'"):
        cfg.resolve(base(figure={"dpi": 100}))


def test_overrides_refuse_empty_keys_and_non_blocks():
    for item in ("=3", ".a=3", "numerics.=3", "a..b=1"):
        with pytest.raises(cfg.CaseError, match="empty"):
            cfg.apply_overrides({}, [item])
    with pytest.raises(cfg.CaseError, match="'numerics' is not a block"):
        cfg.apply_overrides({"numerics": 3}, ["numerics.intervals=4"])
    assert cfg.apply_overrides({"numerics": None}, ["numerics.intervals=4"]) == {"numerics": {"intervals": 4}}
    with pytest.raises(cfg.CaseError, match="not UTF-8"):
        cfg.apply_overrides({}, ["name=\udcff"])


def test_errors_name_the_file(tmp_path):
    f = tmp_path / "c.yaml"
    f.write_text("scene: incline\ninclination_deg: 25\nholdup: -1\n")
    with pytest.raises(cfg.CaseError, match=rf"^{f}: holdup = -1 is out of range"):
        cfg.load_cases(f)


# --------------------------------------------------------------------------- output
def test_strict_json_writes_null_for_non_finite(tmp_path):
    import numpy as np
    obj = {"a": float("nan"), "b": [float("inf"), 1.5, np.float64("-inf")], "c": np.array([1.0, np.nan]),
           "d": {1, 2}, "e": (np.int64(3),)}
    kio.atomic_write_json(tmp_path / "s.json", obj)
    text = (tmp_path / "s.json").read_text()

    def refuse(c):
        raise ValueError(c)
    assert json.loads(text, parse_constant=refuse) == {"a": None, "b": [None, 1.5, None], "c": [1.0, None],
                                                       "d": [1, 2], "e": [3]}


def test_temp_files_of_dead_processes_only_are_removed(tmp_path):
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True)
    dead_pid = int(dead.stdout)
    mine = tmp_path / f".summary.json.{os.getpid()}.abc.tmp"
    theirs = tmp_path / f".summary.json.{dead_pid}.abc.tmp"
    old_style = tmp_path / ".summary.json.abc.tmp"
    for p in (mine, theirs, old_style):
        p.write_text("x")
    assert kio.clean_stale_temp_files([tmp_path]) == 1
    assert mine.exists() and old_style.exists() and not theirs.exists()


def test_prepare_output_dir_refuses_files(tmp_path):
    (tmp_path / "f").write_text("x")
    with pytest.raises(kio.OutputError, match="is a file"):
        kio.prepare_output_dir(tmp_path / "f")
    with pytest.raises(kio.OutputError, match="lies below .* which is a file"):
        kio.prepare_output_dir(tmp_path / "f" / "sub")
    assert kio.prepare_output_dir(tmp_path / "new" / "deep").is_dir()


# --------------------------------------------------------------------------- sweeps
def test_sweep_case_cap_is_checked_before_expansion():
    spec = {"base": str(HEAP), "vary": {"width_over_d": {"start": 1, "stop": 100, "step": 1e-9}}}
    with pytest.raises(cfg.CaseError, match="more than the cap of 10000 cases"):
        sweep.expand(spec)
    spec = {"base": str(HEAP), "vary": {"width_over_d": list(range(1, 2001))}}   # x 8 inclinations
    with pytest.raises(cfg.CaseError, match="would create 16000 cases: at most 10000"):
        sweep.expand(spec)
    assert len(sweep.expand(spec, max_cases=None)) == 16000
    with pytest.raises(cfg.CaseError, match="vary.width_over_d.start = 'a' must be a finite number"):
        sweep.expand({"base": str(HEAP), "vary": {"width_over_d": {"start": "a", "stop": 2, "step": 1}}})


def test_second_sweep_on_a_folder_in_use_is_refused(tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    with sweep.FolderLock(out):
        with pytest.raises(cfg.CaseError, match="in use by another sweep"):
            with sweep.FolderLock(out):
                pass
    with sweep.FolderLock(out):          # released on exit
        pass


def test_workers_must_be_positive(tmp_path, capsys):
    with pytest.raises(SystemExit) as ei:
        cli.main(["sweep", str(HEAP), "-o", str(tmp_path / "o"), "--workers", "0"])
    assert ei.value.code == 2 and "--workers: 0 is not allowed" in capsys.readouterr().err
    with pytest.raises(cfg.CaseError, match="workers = 0"):
        sweep.run_sweep({"base": str(HEAP)}, tmp_path / "o", workers=0)


# --------------------------------------------------------------------------- CLI error path
def test_cli_internal_errors_are_one_line_and_debug_shows_the_traceback(tmp_path, capsys, monkeypatch):
    from kinetic_bvp.studies import runner

    def boom(*a, **k):
        raise ZeroDivisionError("planted")
    monkeypatch.setattr(runner, "run_file", boom)
    assert cli.main(["run", str(HEAP), "-o", str(tmp_path)]) == 1
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "internal error: ZeroDivisionError: planted" in err and "--debug" in err
    with pytest.raises(ZeroDivisionError):
        cli.main(["--debug", "run", str(HEAP), "-o", str(tmp_path)])
    assert "KINETIC_BVP_DEBUG" not in os.environ      # --debug does not outlive the call


def test_an_exception_inside_a_heap_case_is_a_failed_case(tmp_path, capsys, monkeypatch):
    from kinetic_bvp.scenes.heap import theory as heap

    def boom(*a, **k):
        raise KeyError("planted")
    monkeypatch.setattr(heap, "solve_heap", boom)
    assert cli.main(["run", str(HEAP), "-o", str(tmp_path), "--set", "inclination_deg=25"]) == 1
    s = json.loads((tmp_path / "heap_fig3" / "inclination_deg_25" / "summary.json").read_text())
    assert s["outcome"] == "solver_error" and "internal error: KeyError" in s["message"]


# --------------------------------------------------------------------------- hopeless cases
def test_cold_start_beyond_the_dense_core_bound_is_answered_quickly(monkeypatch):
    """89.9 deg: eq. (26) rules out a dense core, so only shooting is tried, within the short budget;
    the failure says what was expected.  (Planting `hopeless = None` makes the solve run the dense
    starts and take the full time limit, and the message test fails.)"""
    from kinetic_bvp import solve_case
    from kinetic_bvp.scenes.incline import solver as S
    monkeypatch.setattr(S, "HOPELESS_COLD_START_S", 2.0)
    sol = solve_case(CONFIGS / "fig1_25deg.yaml", inclination_deg=89.9, holdup=10)
    # the cold start's own search (shooting only) says what was expected; then the path from the
    # anchor ends at the fold of the dense branch (issue 15), which the outcome names
    assert sol.outcome == "beyond_fold"
    assert "no dense steady flow is expected" in sol.message and "dense-flow starts were therefore not tried" \
        in sol.message and "Beyond 34.8 deg" in sol.message
    assert "the branch ends at 28.2140" in sol.message
    assert "dense-core guess" not in sol.message
    assert sol.wall_time_s < 60.0      # not a timing test: the full limit would be 120 s


def test_homogeneous_bound_is_above_the_dense_core_bound():
    """The homogeneous balance (mu Gamma)^1/2/p is largest in the dilute limit for the paper's
    material: 34.8 deg, above the dense-core bound of eq. (26), 31.8 deg."""
    from kinetic_bvp.studies import envelope
    hb = envelope.homogeneous_max_inclination_deg(0.6, 0.5)
    db = envelope.dense_core_max_inclination_deg(0.6, 0.5)
    assert 34.0 < hb < 35.5 and db < hb


# --------------------------------------------------------------------------- gaps found by mutation testing
def test_sweep_runs_a_repeated_case_once():
    """Duplicate-case removal (docs/sweeps.md): two equal values give one case (a mutant that keeps
    duplicates survived the suite before this test)."""
    cases = sweep.expand({"base": str(HEAP), "vary": {"width_over_d": [50, 50]}})
    assert len(cases) == 8 and len({c.hash for c in cases}) == 8


def test_heap_chain_length_at_a_stress_ratio_is_eq24_at_the_G_of_eq25():
    """L/d at a given S/p (heap.chain_length_at_stress_ratio, the elimination behind (57)) equals
    eq. (24) evaluated at the G that eq. (25) gives for that S/p (rheology.G_core_from_stress_ratio):
    an independent route through the dense-core relations (a wrong exponent in L/d fails here,
    and at S/p = tan theta_max every exponent gives 1, so several ratios are used)."""
    from kinetic_bvp.scenes.heap import theory as heap
    from kinetic_bvp.physics import rheology as rh
    e = 0.6
    for c, sp in ((0.5, 0.3), (0.5, 0.4), (0.5, 0.5), (0.5, 0.62), (1.0, 0.45)):   # c cancels between (24) and (25)
        G = rh.G_core_from_stress_ratio(e, c, sp)
        assert math.isclose(float(heap.chain_length_at_stress_ratio(sp, e)), float(rh.chain_length_core(e, c, G)),
                            rel_tol=1e-10)


# --- io/sweep input messages ---
# Malformed sweep specs, each refused with a message naming the key, the value and what is allowed;
# ranges at their boundaries; the case cap at its boundary (mutants of sweep.py that survived the
# suite: docs/mutation.md, "sweep.py").  test_sweep_rules.py has the sweep runs.
INLINE = {"scene": "incline", "name": "s", "inclination_deg": 22, "holdup": 3}


@pytest.mark.parametrize("extra,message", [
    ({"vary": {"holdup": []}}, "vary.holdup is an empty list"),
    ({"vary": {"holdup": {"start": 2, "stop": 3, "num": 0}}}, "vary.holdup.num = 0 must be a positive integer"),
    ({"vary": {"holdup": {"start": 2, "stop": 3, "num": True}}}, "vary.holdup.num = True must be a positive integer"),
    ({"vary": {"holdup": {"start": 2, "stop": 3, "num": 2.5}}}, "vary.holdup.num = 2.5 must be a positive integer"),
    ({"vary": {"holdup": {"start": 2, "stop": 3, "num": "3"}}}, "vary.holdup.num = '3' must be a positive integer"),
    ({"vary": {"holdup": {"start": 1, "stop": 5, "step": 0}}}, "vary.holdup: step 0 does not lead from 1 to 5"),
    ({"vary": {"holdup": {"start": 5, "stop": 1, "step": 1}}}, "vary.holdup: step 1 does not lead from 5 to 1"),
    ({"vary": {"holdup": {"start": 1, "stop": 5, "step": -1}}}, "vary.holdup: step -1 does not lead from 1 to 5"),
    ({"mode": "Zip", "vary": {"holdup": [2]}}, "mode = 'Zip' is not allowed: choose 'grid' (cartesian) or 'zip'"),
    ({"mode": "cartesian", "vary": {"holdup": [2]}}, "mode = 'cartesian' is not allowed"),
    ({"mode": 3, "vary": {"holdup": [2]}}, "mode = 3 is not allowed"),
    ({"vary": {"": [2]}}, "vary key '' must be a case key (dotted keys reach into blocks)"),
    ({"vary": {1: [2]}}, "vary key 1 must be a case key"),
    ({"name": "../x", "base": str(CONFIGS / "fig1_22deg.yaml")}, "name = '../x' cannot name an output folder"),
    ({"base": None}, "base = None: give a case file path or an inline case mapping"),
    ({"base": [INLINE]}, "base = [{"),
    ({"vary": [1]}, "vary = [1] must be a mapping of case keys to lists or ranges"),
    ({"vary": {"holdup": {"start": 2, "stop": 3}}},
     "vary.holdup = {'start': 2, 'stop': 3}: a range is {start, stop, num} or {start, stop, step}"),
    ({"description": 3}, "description = 3 must be text"),
])
def test_malformed_sweep_entries_are_refused_with_their_message(extra, message):
    with pytest.raises(cfg.CaseError) as ei:
        sweep.expand(dict({"base": INLINE}, **extra))
    assert str(ei.value).startswith("sweep spec: " + message)


def test_a_sweep_without_a_base_is_refused():
    with pytest.raises(cfg.CaseError, match=r"^sweep spec: a sweep needs 'base': a case file path or an inline"):
        sweep.expand({"vary": {"holdup": [2]}})
    with pytest.raises(cfg.CaseError, match=r"a sweep spec is a mapping with 'base' and 'vary', not list$"):
        sweep.expand([{"base": INLINE}])
    assert len(sweep.expand({"base": INLINE, "description": "Fig. 1, 22 deg"})) == 1


def test_a_sweep_file_that_is_not_a_mapping_is_refused(tmp_path):
    f = tmp_path / "s.yaml"
    f.write_text("- base: configs/fig1_22deg.yaml\n- vary: {holdup: [2]}\n")
    with pytest.raises(cfg.CaseError, match=r"s\.yaml: a sweep file is a mapping with 'base' and 'vary'$"):
        sweep.expand(f)


def test_a_relative_base_is_found_beside_the_sweep_file(tmp_path, monkeypatch):
    (tmp_path / "specs").mkdir()
    (tmp_path / "specs" / "case.yaml").write_text(HEAP.read_text())
    (tmp_path / "specs" / "s.yaml").write_text("base: case.yaml\nvary:\n  width_over_d: [50]\n")
    (tmp_path / "elsewhere").mkdir()
    monkeypatch.chdir(tmp_path / "elsewhere")
    cases = sweep.expand(Path("..") / "specs" / "s.yaml")
    assert len(cases) == 8 and {c.case["width_over_d"] for c in cases} == {50}
    assert cases[0].case["name"] == "heap_fig3"


def test_an_inline_base_is_named_after_the_sweep(tmp_path):
    """An inline base without a name takes the sweep's: its `name`, else the file's stem
    (sanitised), else 'sweep'; a name of its own wins."""
    inline = {k: v for k, v in INLINE.items() if k != "name"}
    f = tmp_path / "my sweep (v2).yaml"
    f.write_text(f"base: {json.dumps(inline)}\nvary:\n  holdup: [2]\n")
    assert sweep.expand(f)[0].case["name"] == "my_sweep__v2_"
    assert sweep.expand({"base": inline, "name": "runs-7"})[0].case["name"] == "runs-7"
    assert sweep.expand({"base": inline})[0].case["name"] == "sweep"
    assert sweep.expand({"base": INLINE, "name": "runs-7"})[0].case["name"] == "s"


def test_one_value_ranges():
    for vary in ({"start": 2, "stop": 3, "num": 1}, {"start": 2, "stop": 2, "step": 0.5}):
        assert [c.case["holdup"] for c in sweep.expand({"base": INLINE, "vary": {"holdup": vary}})] == [2.0]


def test_a_descending_step_range():
    cases = sweep.expand({"base": INLINE, "vary": {"holdup": {"start": 5, "stop": 3, "step": -1}}})
    assert [c.case["holdup"] for c in cases] == [5.0, 4.0, 3.0]


def test_the_stop_of_a_step_range_is_included_within_a_millionth_of_the_step():
    """docs/sweeps.md: 'stop included (to 1e-6 step)'."""
    def holdups(stop):
        return [c.case["holdup"] for c in sweep.expand({"base": INLINE, "vary": {"holdup": {
            "start": 1, "stop": stop, "step": 1}}})]
    assert holdups(1.9999995) == [1.0, 2.0]
    assert holdups(1.99999895) == [1.0]


@pytest.mark.parametrize("mode,vary,more,refusal", [
    ("grid", {"holdup": {"start": 1, "stop": 5, "step": 1}}, {"holdup": {"start": 1, "stop": 6, "step": 1}},
     r"(would create 6 cases: at most 5|gives 6 values, more than the cap of 5 cases)"),
    ("grid", {"holdup": {"start": 1, "stop": 5, "num": 5}}, {"holdup": {"start": 1, "stop": 5, "num": 6}},
     r"vary\.holdup\.num = 6 exceeds the cap of 5 cases \(--max-cases raises it\)"),
    ("grid", {"holdup": [1, 2, 3, 4, 5]}, {"holdup": [1, 2, 3, 4, 5, 6]}, "the sweep would create 6 cases: at most 5"),
    ("zip", {"holdup": [1, 2, 3, 4, 5], "inclination_deg": [21, 22, 23, 24, 25]},
     {"holdup": [1, 2, 3, 4, 5, 6], "inclination_deg": [21, 22, 23, 24, 25, 26]}, "creates more than 5 cases"),
])
def test_a_sweep_of_exactly_max_cases_is_allowed_and_one_more_is_refused(mode, vary, more, refusal):
    assert len(sweep.expand({"base": INLINE, "mode": mode, "vary": vary}, max_cases=5)) == 5
    with pytest.raises(cfg.CaseError, match=refusal):
        sweep.expand({"base": INLINE, "mode": mode, "vary": more}, max_cases=5)


def test_a_range_beyond_the_cap_is_refused_with_its_count_before_it_is_built():
    with pytest.raises(cfg.CaseError, match=r"^sweep spec: vary\.holdup: step 1 from 1 to 7 gives 7 values, more than "
                                            r"the cap of 5 cases \(--max-cases raises it\)$"):
        sweep.expand({"base": INLINE, "vary": {"holdup": {"start": 1, "stop": 7, "step": 1}}}, max_cases=5)
    with pytest.raises(cfg.CaseError, match=r"^sweep spec: vary\.holdup\.num = 20000 exceeds the cap of 10000 cases"):
        sweep.expand({"base": INLINE, "vary": {"holdup": {"start": 1, "stop": 5, "num": 20000}}})


def test_a_step_range_with_float_noise_is_counted_as_its_values():
    """(1.6 - 1)/0.1 + 1 = 7.000000000000001: seven values, allowed under a cap of 7."""
    cases = sweep.expand({"base": INLINE, "vary": {"holdup": {"start": 1, "stop": 1.6, "step": 0.1}}}, max_cases=7)
    assert [c.case["holdup"] for c in cases] == [1.0, 1.1, 1.2, 1.3, 1.4, 1.5, 1.6]
