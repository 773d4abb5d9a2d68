"""Command line: ``harness run | report | gate | list | compare | budget``.

User mistakes (a malformed suite, an unknown model, a missing file) print one
line ``harness: error: ...`` and exit with status 2, without a traceback.
Exit status 1 means the work ran but a case failed or a gate did not pass.
"""
from __future__ import annotations

import argparse
import math
import os
import sys
from pathlib import Path

from . import __version__
from .openfoam.cli import add_parser as _add_reference_parser, run as _run_reference

EXIT_FAIL = 1
EXIT_USAGE = 2


class UserError(Exception):
    """A mistake of the caller, reported in one line."""


def _add_store(p):
    p.add_argument("--store", default="results", metavar="DIR",
                   help="result store directory (default: results/)")


def _add_dask(p):
    p.add_argument("--dask", metavar="ADDRESS", default=None,
                   help="run the cases on Dask: LOCAL:N starts a LocalCluster of N worker "
                        "processes, tcp://host:8786 connects to a running scheduler "
                        "(needs pip install -e '.[dask]'); records are written as they "
                        "arrive, a rerun resumes")


def _add_reports(p):
    p.add_argument("--reports", default="reports", metavar="DIR",
                   help="where reports go: DIR/<suite>/index.html (default: reports/)")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="harness",
        description="Verification and benchmark harness for SPH viscosity-term formulations.")
    parser.add_argument("--version", action="version", version=f"harness {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    p = sub.add_parser("run", help="run a suite's cases (resumable) and write its report",
                       description="Run every case of SUITE not yet in the store, write one "
                                   "record per finished case, then the suite's HTML report.")
    p.add_argument("suite", help="suite file, e.g. suites/patch.toml")
    _add_store(p)
    _add_reports(p)
    p.add_argument("-j", "--jobs", type=int, default=1,
                   help="parallel worker processes (default 1; timings are only "
                        "comparable with -j 1)")
    _add_dask(p)
    p.add_argument("--force", action="store_true", help="rerun cases already finished")
    p.add_argument("--no-report", action="store_true", help="skip the report")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")

    p = sub.add_parser("report", help="rebuild a suite's report, or the index of all, from "
                                      "the store alone",
                       description="With SUITE: rebuild reports/<suite>/index.html from stored "
                                   "records. Without SUITE (or with --all): rebuild the page "
                                   "of every suite in the store and reports/index.html over "
                                   "them (gates of every suite, figures, provenance).")
    p.add_argument("suite", nargs="?")
    p.add_argument("--all", action="store_true",
                   help="every suite in the store and reports/index.html (the default "
                        "without SUITE)")
    p.add_argument("--suites", default="suites", metavar="DIR",
                   help="where to find the suite file of each store folder, by its name "
                        "(default: suites/)")
    _add_store(p)
    _add_reports(p)

    p = sub.add_parser("gate", help="check a suite's gates; non-zero exit on failure",
                       description="Evaluate the gates of SUITE on its records and print a "
                                   "pass/fail table. Missing cases are run first unless "
                                   "--no-run.")
    p.add_argument("suite")
    _add_store(p)
    p.add_argument("--no-run", action="store_true",
                   help="only evaluate what is in the store")
    p.add_argument("-j", "--jobs", type=int, default=1)
    _add_dask(p)

    p = sub.add_parser("compare", help="two result stores side by side: changed errors "
                                       "and times",
                       description="Match the records of STORE_A and STORE_B by case_id "
                                   "(every suite present in both, or --suite) and list the "
                                   "cases whose error metrics (err_*) or times (time_*, "
                                   "wall_time_s) changed by more than the relative "
                                   "threshold. Always exits 0 when both stores can be read.")
    p.add_argument("store_a", metavar="STORE_A", help="result store, e.g. results/")
    p.add_argument("store_b", metavar="STORE_B", help="the other result store")
    p.add_argument("--suite", metavar="NAME", default=None,
                   help="compare only this suite (a folder of both stores)")
    p.add_argument("--threshold", type=float, default=0.1,
                   help="relative change |B - A| / |A| to list (default 0.1 = 10%%)")

    p = sub.add_parser("list", help="list models, kernels, case kinds and suites",
                       description="Without SUITE: the registered models, kernels, case "
                                   "kinds and the suite files under suites/. With SUITE: "
                                   "its cases and whether each is in the store.")
    p.add_argument("suite", nargs="?")
    _add_store(p)

    p = sub.add_parser("budget", help="Taylor-Green: the vortex amplitude's decay error "
                                      "split by sub-step of the projection step",
                       description="Run one Taylor-Green case (its fields as in a suite "
                                   "file) and print, every EVERY time units, the share of the "
                                   "viscous prediction, the projection (pressure impulse and "
                                   "advection) and the shifting in the error of the vortex "
                                   "amplitude's decay rate, and their sum "
                                   "(harness/isph/budget.py); last, the part of the "
                                   "projection's share that is the time step's "
                                   "first-order error (closed form, "
                                   "cases/taylor_green.py:projection_time_share). "
                                   "Nothing is stored.")
    p.add_argument("fields", nargs="+", metavar="FIELD=VALUE",
                   help="case fields, e.g. model=VISC-04 n=100 amplitude=0.5 "
                        "pressure_theta=0.6 (values as in TOML; bare words are strings)")
    p.add_argument("--every", type=float, default=0.25, metavar="T",
                   help="time between printed rows (default 0.25)")
    _add_reference_parser(sub)
    return parser


def _load(path):
    from .suite import SuiteError, load_suite

    try:
        return load_suite(path)
    except SuiteError as exc:
        raise UserError(str(exc)) from None


def _report(suite, store, reports_dir):
    from .gates import evaluate_suite
    from .replicates import find_replicates
    from .report import USES_REPLICATES, build_report
    from .runner import suite_meta, suite_records

    records = suite_records(suite, store)
    if not records:
        raise UserError(f"{suite.path}: no records in {store.root / suite.name}; "
                        f"run 'harness run {suite.path}' first")
    gates = evaluate_suite(suite, records)
    out = Path(reports_dir) / suite.name
    meta = suite_meta(suite)
    if suite.kind in USES_REPLICATES:
        meta["replicates"] = find_replicates(store, suite.name, suite.kind, records)
    return build_report(meta, records, gates, out)


def _run(suite, store, **kwargs):
    """run_suite with executor errors (bad --dask address, dask missing) as UserError."""
    from .runner import ExecutorError, run_suite

    try:
        return run_suite(suite, store, **kwargs)
    except ExecutorError as exc:
        raise UserError(str(exc)) from None


def _check_dask(args):
    from .runner import ExecutorError, parse_dask_address

    if args.dask is None:
        return
    if args.jobs > 1:
        raise UserError(f"--dask {args.dask} with --jobs {args.jobs}: use one or the other")
    try:
        parse_dask_address(args.dask)
    except ExecutorError as exc:
        raise UserError(str(exc)) from None


def _print_gates(results) -> bool:
    width = max([len(r["name"]) for r in results] + [4])
    for r in results:
        mark = "PASS" if r["passed"] else "FAIL"
        print(f"{mark}  {r['name']:<{width}}  {r['detail']}")
    return all(r["passed"] for r in results)


def cmd_run(args) -> int:
    from .runner import Store

    if args.jobs < 1:
        raise UserError(f"--jobs = {args.jobs}: must be >= 1")
    _check_dask(args)
    suite = _load(args.suite)
    store = Store(args.store)
    try:
        summary = _run(suite, store, jobs=args.jobs, force=args.force,
                       progress=not args.no_progress, dask=args.dask)
    except KeyboardInterrupt:
        done = len(store.records(suite.name, ids=suite.ids()))
        print(f"harness: interrupted; {done} finished records kept in "
              f"{store.suite_dir(suite.name)}; rerun to resume", file=sys.stderr)
        return 130
    print(f"{suite.name}: {summary.total} cases, {summary.skipped} already done, "
          f"{summary.ok} run, {len(summary.failed)} failed")
    for cid, err in summary.failed:
        print(f"  failed {cid}: {err}")
    if not args.no_report:
        html = _report(suite, store, args.reports)
        print(f"report: {html}")
    return EXIT_FAIL if summary.failed else 0


def cmd_report(args) -> int:
    from .runner import Store

    if args.suite and args.all:
        raise UserError(f"report {args.suite} --all: give SUITE or --all, not both")
    if not args.suite:
        return _report_all(args)
    suite = _load(args.suite)
    html = _report(suite, Store(args.store), args.reports)
    print(f"report: {html}")
    return 0


def _report_all(args) -> int:
    from .report.index import build_index

    if not Path(args.store).is_dir():
        raise UserError(f"--store {args.store}: no such result store directory; run "
                        "'harness run SUITE' first")
    result = build_index(args.store, args.reports, args.suites)
    for e in result.suites:
        where = e.page and str(Path(args.reports) / e.page)
        print(f"{e.result:8s} {e.name}: {e.n_records} records"
              + (f", page {where}" if where else "")
              + (f" ({e.problem})" if e.problem else ""))
    print(f"index: {result.path}")
    return EXIT_FAIL if result.problems else 0


def cmd_gate(args) -> int:
    from .gates import evaluate_suite
    from .runner import Store, suite_records

    if args.jobs < 1:
        raise UserError(f"--jobs = {args.jobs}: must be >= 1")
    _check_dask(args)
    suite = _load(args.suite)
    if not suite.gates:
        raise UserError(f"{suite.path}: the suite defines no gates")
    store = Store(args.store)
    if not args.no_run:
        _run(suite, store, jobs=args.jobs, progress=False, dask=args.dask)
    records = suite_records(suite, store)
    results = evaluate_suite(suite, records)
    ok = _print_gates(results)
    print(f"{sum(r['passed'] for r in results)}/{len(results)} gates passed")
    return 0 if ok else EXIT_FAIL


def cmd_list(args) -> int:
    if args.suite:
        from .cases import case_id
        from .cases.base import record_status
        from .runner import Store

        suite = _load(args.suite)
        store = Store(args.store)
        checkpoints = store.checkpoint_dir(suite.name)
        for case in suite.cases:
            cid = case_id(case)
            rec = store.read(suite.name, cid)
            # "stale": from before a scheme change; harness run reruns it
            state = (record_status(type(case), rec) or "?") if rec else "missing"
            print(f"{state:8s} {cid}" + ("" if rec else _progress(checkpoints / f"{cid}.npz",
                                                                    case)))
        return 0
    from .cases import KINDS
    from .kernels import KERNELS
    from .operators import ALL_MODELS, get_model

    print("models:")
    for name in ALL_MODELS:
        m = get_model(name)
        tag = "" if m.public else "  [variant, tests only]"
        print(f"  {name:16s} {m.equation}: {m.summary}{tag}")
    print("kernels: " + ", ".join(KERNELS))
    print("case kinds: " + ", ".join(KINDS))
    suites = sorted(Path("suites").glob("*.toml"))
    if suites:
        print("suites: " + ", ".join(str(s) for s in suites))
    return 0


def _progress(checkpoint: Path, case) -> str:
    """How far an unfinished long case got: its checkpoint's step and time, and, when
    the checkpoint carries CPU time, the CPU time it has left at its pace so far."""
    if not checkpoint.is_file():
        return ""
    import numpy as np

    try:
        with np.load(checkpoint) as z:
            step, t = int(z["step"]), float(z["t"])
            cpu = (float(z["cpu_s"]), int(z["timers_from_step"])) if "cpu_s" in z.files else None
    except Exception as exc:  # a checkpoint that cannot be read is reported, not fatal
        return f"  (checkpoint {checkpoint} unreadable: {exc})"
    t_end = getattr(case, "t_end", None)
    left = ""
    if t_end and cpu is not None and step > cpu[1] and t > 0:
        per_step = cpu[0] / (step - cpu[1])
        steps_left = max(round((t_end - t) / (t / step)), 0)
        left = (f"; {per_step:.2g} s of CPU per step, about "
                f"{steps_left * per_step / 3600:.1f} h of CPU left")
    return (f"  (checkpoint at step {step}, t = {t:g}" + (f" of {t_end:g}" if t_end else "")
            + left + ")")


def cmd_compare(args) -> int:
    from .compare import CompareError, compare_stores, format_comparison

    try:
        result = compare_stores(args.store_a, args.store_b, suite=args.suite,
                                threshold=args.threshold)
    except CompareError as exc:
        raise UserError(str(exc)) from None
    print(format_comparison(result))
    return 0


def _field_value(text):
    import tomllib

    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text


def cmd_budget(args) -> int:
    from .cases.taylor_green import TaylorGreenCase, amplitude_budget
    from .isph.budget import BudgetUndefined
    from .isph.solver import SolverDiverged
    from .suite import SuiteError, _expand_cases

    fields = {}
    for item in args.fields:
        name, sep, value = item.partition("=")
        name = name.strip()
        if not sep or not name:
            raise UserError(f"{item!r}: give each case field as FIELD=VALUE")
        if name in fields:
            raise UserError(f"{name} given twice")
        fields[name] = _field_value(value.strip())
    if any(isinstance(v, list) for v in fields.values()):
        raise UserError("one case at a time: give each field one value, not a list")
    # the same checks as a suite file's [[cases]] table (types, names, ranges)
    try:
        (case,) = _expand_cases("harness budget", TaylorGreenCase, {}, [fields])
    except SuiteError as exc:
        where = "harness budget: cases[0]"
        raise UserError(str(exc).replace(f"{where}.", "harness budget: ")
                        .replace(f"{where}: ", "harness budget: ")) from None
    if not (math.isfinite(args.every) and args.every > 0):
        raise UserError(f"--every {args.every}: must be a positive finite time")
    try:
        dt = case.config().time_step()      # the solver's step (Solver.dt)
    except ValueError as exc:     # a bad configuration
        raise UserError(f"{case.label()}: {exc}") from None
    header = (f"{case.label()} (dt = {dt:.6g}): shares of the vortex amplitude's "
              f"decay-rate error, % "
              f"(> 0: decays too fast)\n"
              f"{'t':>7}  {'viscous':>8}  {'projection':>10}  {'shifting':>8}  {'sum':>8}"
              f"  {'projection, the time step':>25}")
    try:
        for k, (t, sh) in enumerate(amplitude_budget(case, args.every)):
            if k == 0:
                print(header)
            print(f"{t:7.3f}  {100 * sh['viscous']:+8.3f}  {100 * sh['projection']:+10.3f}"
                  f"  {100 * sh['shifting']:+8.3f}  {100 * sh['total']:+8.3f}"
                  f"  {100 * sh['projection_time']:+25.3f}", flush=True)
    except (SolverDiverged, BudgetUndefined) as exc:     # the run's outcome
        print(f"harness: {case.label()}: {exc}", file=sys.stderr)
        return EXIT_FAIL
    except ValueError as exc:     # t_end below half a step, a bad configuration
        raise UserError(f"{case.label()}: {exc}") from None
    return 0


COMMANDS = {"run": cmd_run, "report": cmd_report, "gate": cmd_gate, "list": cmd_list,
            "compare": cmd_compare, "budget": cmd_budget,
            "reference": _run_reference}


def main(argv=None) -> int:
    parser = build_parser()
    args, extra = parser.parse_known_args(argv)
    if extra and args.command == "budget":
        # argparse ends a "+" positional at the first option, so FIELD=VALUE words
        # after --every come back unparsed: they are fields too
        fields = [e for e in extra if "=" in e and not e.startswith("-")]
        args.fields += fields
        extra = [e for e in extra if e not in fields]
    if extra:
        parser.error(f"unrecognized arguments: {' '.join(extra)}")
    try:
        return COMMANDS[args.command](args)
    except UserError as exc:
        print(f"harness: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except BrokenPipeError:
        # the reader went away (harness list | head): stop quietly, as Unix tools do;
        # stdout is pointed at devnull so the interpreter's final flush cannot fail again
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 1


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
