"""Command line: ``kinetic-bvp run|figures|sweep|jacobian|fit``.

Exit status, the same for every subcommand:

* 0: every case solved and its outputs written;
* 1: a case was solved and failed (its summary.json says why), or an internal error;
* 2: bad input or usage: one line on stderr, ``error: ...``, naming the file, the key,
  the value and what is allowed;
* 130: interrupted (finished cases are kept).

No traceback is shown unless ``--debug`` is given (``kinetic-bvp --debug run ...``).
"""
from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

from .io import config as cfg
from .io import files as kio

CONFIG_DIR = Path(__file__).resolve().parent.parent / "configs"


def _cmd_run(args) -> int:
    from .studies.runner import run_file
    failures = run_file(args.case, args.output, args.set, plots=args.plots, sensitivities=args.sensitivities)
    if failures:
        print(f"{failures} case(s) failed; see the summary.json files in {args.output}", file=sys.stderr)
    return 1 if failures else 0


def _cmd_figures(args) -> int:
    from .scenes.incline import figures
    from .io import files as io
    from .studies.runner import solve_incline_cases, write_incline_result
    cdir = Path(args.configs)
    if not cdir.is_dir():
        raise cfg.CaseError(f"--configs {args.configs}: not a folder (it holds the fig1_*.yaml cases)")
    files = sorted(cdir.glob("fig1_*.yaml"))
    if not files:
        raise cfg.CaseError(f"--configs {args.configs}: no fig1_*.yaml case files in this folder")
    all_cases = [cfg.load_cases(f, args.set) for f in files]      # every input checked before any solve
    for f, cases in zip(files, all_cases):
        if cases[0]["scene"] != "incline":
            raise cfg.CaseError(f"{f}: scene = {cases[0]['scene']!r}: the Fig. 1 case files (fig1_*.yaml) are "
                                "incline cases")
    heap_file = cdir / "heap_fig3.yaml"
    hc = cfg.load_cases(heap_file)[0] if heap_file.exists() else None
    out = kio.prepare_output_dir(args.output)
    t0 = time.perf_counter()
    by_angle, failed = {}, 0
    cache = {}
    for cases in all_cases:

        def progress(case, sol):
            print(f"  {case['name']}/{case['id']}: {sol.outcome}"
                  + (f" H/d = {sol.H:.5g} U = {sol.U:.5g} ({sol.wall_time_s:.2f} s)" if sol.converged
                     else f": {sol.message}"), flush=True)
        sols = solve_incline_cases(cases, cache=cache, progress=progress)
        for c, s in zip(cases, sols):
            write_incline_result(c, s, out / "cases", plot=False)
        failed += sum(not s.converged for s in sols)
        by_angle.setdefault(cases[0]["inclination_deg"], []).extend(sols)
    rows = []
    for angle, sols in sorted(by_angle.items()):
        for s in sorted(sols, key=lambda s: s.holdup):
            rows.append([angle, s.holdup, s.H, s.U, s.outcome, s.wall_time_s])
    io.write_csv(out / "fig1_table.csv", ["inclination_deg", "holdup", "H_over_d", "U_over_sqrt_gd",
                                          "outcome", "wall_time_s"], rows)
    print("wrote", figures.figure1(by_angle, out / "fig1_U_vs_H.png"))
    print("wrote", figures.figure2(by_angle, out / "fig2_nu_profiles.png"))
    from .scenes.heap import figures as heap_figures
    kw = {}
    if hc is not None:             # the material and walls of the shipped heap scene
        kw = {"mu_w": hc["sidewall_friction"], "alpha": hc["yield_ratio"],
              "restitution": hc["restitution"], "chain_constant": hc["chain_constant"]}
    r3 = heap_figures.figure3(out, **kw)
    heap_figures.write_rows_csv(r3.rows, out / "fig3_table.csv")
    print("wrote", r3.path)
    rkw = {k: kw[k] for k in ("restitution", "chain_constant", "alpha") if k in kw}   # the same material
    rr = heap_figures.rheology_figure(out, **rkw)
    heap_figures.write_rows_csv(rr.rows, out / "rheology_table.csv")
    print("wrote", rr.path)
    print(f"figures done in {time.perf_counter() - t0:.1f} s; {failed} incline case(s) not converged "
          "(not plotted)")
    return 1 if failed else 0


def _cmd_sweep(args) -> int:
    import signal
    from .studies.sweep import run_sweep

    def on_term(signum, frame):          # SIGTERM: stop workers like Ctrl-C
        raise KeyboardInterrupt
    executor = None
    if args.dask:
        try:
            from distributed import Client
        except ImportError:
            print("error: --dask needs the 'distributed' package (pip install distributed)", file=sys.stderr)
            return 2
        executor = Client(args.dask).get_executor()
    previous = signal.signal(signal.SIGTERM, on_term)
    try:
        res = run_sweep(args.sweep, args.output, workers=args.workers, retry_failed=args.retry_failed,
                        plot=args.plots, executor=executor, max_cases=args.max_cases)
    except KeyboardInterrupt:
        print("interrupted: finished cases are kept; run the same command again to resume", file=sys.stderr)
        return 130
    finally:
        signal.signal(signal.SIGTERM, previous)      # an in-process caller keeps its own handler
    print(f"sweep: {len(res.cases)} case(s): {res.computed} computed, {res.skipped} skipped (earlier run), "
          f"{res.failed} not converged; {res.wall_time_s:.1f} s; table {Path(args.output) / 'results.csv'}")
    return 1 if res.failed else 0


def _cmd_jacobian(args) -> int:
    from .studies.jacobian import run_jacobian
    rep = run_jacobian(args.case, args.output, overrides=args.set, at=args.at, dense_limit=args.dense_limit)
    return 0 if rep.get("ok", True) else 1


def _cmd_fit(args) -> int:
    from .studies.fit import run_fit_file
    return run_fit_file(args.spec, args.output, args.set)


def _positive_int(text: str) -> int:
    """argparse type: a whole number of at least 1."""
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a whole number (allowed: 1 or more)") from None
    if v < 1:
        raise argparse.ArgumentTypeError(f"{v} is not allowed: give 1 or more")
    return v


def _one_line(err: BaseException) -> str:
    return " ".join(str(err).split()) or type(err).__name__


class _Parser(argparse.ArgumentParser):
    """argparse with errors in this tool's one-line form (exit 2)."""

    def error(self, message):
        self.print_usage(sys.stderr)
        self.exit(2, f"error: {self.prog}: {message}\n")


def main(argv=None) -> int:
    p = _Parser(prog="kinetic-bvp", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--debug", action="store_true", help="show the traceback of an internal error")
    sub = p.add_subparsers(dest="command", required=True, parser_class=_Parser)
    r = sub.add_parser("run", help="solve every case of a YAML case file")
    r.add_argument("case", help="case file (YAML)")
    r.add_argument("-o", "--output", required=True, help="output folder")
    r.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override a case key (dotted keys reach into blocks: numerics.intervals=200)")
    r.add_argument("--plots", action="store_true", help="also write profiles.png for every converged case "
                                                         "(one overview.png per case file is always written)")
    r.add_argument("--sensitivities", action="store_true",
                   help="dH, dU, dq with respect to the parameters in each summary.json (IFT derivatives)")
    r.set_defaults(func=_cmd_run)
    f = sub.add_parser("figures", help="reproduce the paper's Fig. 1, 2, 3 and the rheology figure")
    f.add_argument("-o", "--output", required=True, help="output folder")
    f.add_argument("--configs", default=str(CONFIG_DIR), help="folder with the fig1_*.yaml cases")
    f.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override a key of every Fig. 1 case")
    f.set_defaults(func=_cmd_figures)
    w = sub.add_parser("sweep", help="run a parameter sweep (YAML sweep spec), resumable, in parallel")
    w.add_argument("sweep", help="sweep spec (YAML): base, vary, mode (see docs/sweeps.md)")
    w.add_argument("-o", "--output", required=True, help="output folder (cases/<hash>/, results.csv)")
    w.add_argument("--workers", type=_positive_int, default=1, help="worker processes (default 1)")
    w.add_argument("--max-cases", type=_positive_int, default=10000,
                   help="refuse a sweep that would create more cases than this (default 10000)")
    w.add_argument("--retry-failed", action="store_true", help="re-run cases that failed in an earlier run")
    w.add_argument("--plots", action="store_true", help="write profiles.png for every converged case")
    w.add_argument("--dask", metavar="ADDRESS", help="run the tasks on a Dask cluster (scheduler address, "
                                                     "e.g. tcp://host:8786) instead of local processes")
    w.set_defaults(func=_cmd_sweep)
    j = sub.add_parser("jacobian", help="structure, rank, conditioning and AD/FD check of the collocation "
                                        "Jacobian of the first case of a case file")
    j.add_argument("case", help="case file (YAML)")
    j.add_argument("-o", "--output", required=True, help="output folder (jacobian.json, PNGs)")
    j.add_argument("--at", choices=("both", "solution", "guess"), default="both",
                   help="where to evaluate the Jacobian (default both)")
    j.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="override a case key")
    j.add_argument("--dense-limit", type=_positive_int, default=6000,
                   help="numpy.linalg.cond on the dense matrix up to this size, else a sparse 1-norm "
                        "estimate (default 6000; the dense SVD of n = 4800 takes ~1 min)")
    j.set_defaults(func=_cmd_jacobian)
    ft = sub.add_parser("fit", help="fit material parameters to measured flows, the BVPs of all points as the "
                                     "constraints of one NLP (docs/fit.md)")
    ft.add_argument("spec", help="fit file (YAML): base, free, data, compare, fit")
    ft.add_argument("-o", "--output", required=True, help="output folder (fit.json, points.csv, fit.png)")
    ft.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="override a key of the fit file (dotted keys: free.chain_constant.bounds=[0.1,1])")
    ft.set_defaults(func=_cmd_fit)
    args = p.parse_args(argv)
    before = os.environ.get("KINETIC_BVP_DEBUG")
    if args.debug:
        os.environ["KINETIC_BVP_DEBUG"] = "1"       # seen by sweep workers too; restored on return
    try:
        return _dispatch(args)
    finally:
        if before is None:
            os.environ.pop("KINETIC_BVP_DEBUG", None)
        else:
            os.environ["KINETIC_BVP_DEBUG"] = before


def _dispatch(args) -> int:
    """Run the subcommand; map every way it can end to the documented exit status."""
    try:
        return args.func(args)
    except (cfg.CaseError, kio.OutputError) as err:
        if args.debug:
            raise
        print(f"error: {_one_line(err)}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    except OSError as err:          # the disk, not the input: e.g. full, or a file vanished
        if args.debug:
            raise
        print(f"error: {_one_line(err)} (rerun with --debug for the traceback)", file=sys.stderr)
        return 1
    except Exception as err:  # noqa: BLE001 - a bug: one line, the traceback only with --debug
        if args.debug:
            raise
        print(f"error: internal error: {type(err).__name__}: {_one_line(err)} (rerun with --debug for the "
              "traceback)", file=sys.stderr)
        return 1


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
