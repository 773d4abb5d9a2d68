"""``harness reference build | check | list``: the committed OpenFOAM references.

Registered in :mod:`harness.cli` by :func:`add_parser` and :func:`run`.  The
module imports nothing heavy at import time (no foamlib, no numpy).
"""
from __future__ import annotations

import sys

EXIT_FAIL = 1


def add_parser(subparsers) -> None:
    p = subparsers.add_parser(
        "reference", help="build, check or list the OpenFOAM reference results",
        description="The OpenFOAM (icoFoam) references under reference/openfoam/<case-id>/: "
                    "centre-line profiles (CSV), |U| on a 101 x 101 grid (npz) and "
                    "metadata.json with provenance. Case ids: cavity-re<Re>-n<n> (n x n "
                    "cells) and cylinder-re<Re>-n<n> (4 x n x n cells). build and check "
                    "need OpenFOAM (apt-get install -y openfoam); list does not.")
    sub = p.add_subparsers(dest="ref_command", required=True, metavar="ACTION")

    b = sub.add_parser("build", help="run icoFoam and write references",
                       description="Run blockMesh, checkMesh and icoFoam (to the steady-state "
                                   "criterion), sample the result and write "
                                   "reference/openfoam/<case-id>/. Without --case: every "
                                   "case the suites use. A failed case is reported with the "
                                   "tail of its log and the others go on.")
    b.add_argument("--case", action="append", metavar="ID", default=None,
                   help="case id, e.g. cavity-re100-n32 (repeatable)")
    b.add_argument("--np", type=int, default=1, metavar="N",
                   help="processes: decomposePar + mpirun -np N + reconstructPar (default 1)")
    b.add_argument("--missing", action="store_true",
                   help="only the cases that have no reference yet")
    b.add_argument("--end-time", type=float, default=None, metavar="T",
                   help="run to this time instead of the steady-state criterion (the id "
                        "then ends in -t<T>)")
    _common(b)

    c = sub.add_parser("check", help="rebuild the cheap references and compare",
                       description="Rebuild the cheap references (cavity Re <= 400 up to "
                                   "64 x 64 cells, or those given by --case) in the work "
                                   "directory and compare them with the committed ones: "
                                   "max |difference| of u and v on the profiles and the grid "
                                   "must be <= --tol (default 1e-5 U0; a rebuild with the "
                                   "same inputs and OpenFOAM version reproduces the data).")
    c.add_argument("--case", action="append", metavar="ID", default=None)
    c.add_argument("--np", type=int, default=1, metavar="N")
    c.add_argument("--tol", type=float, default=None, help="tolerance in units of U0")
    _common(c)

    ls = sub.add_parser("list", help="show the references and their provenance",
                        description="One line per reference: mesh, Re, end time and whether "
                                    "it was steady, u_min, OpenFOAM version, wall time, date; "
                                    "then the suite cases that have no reference.")
    ls.add_argument("--root", default=None, metavar="DIR",
                    help="reference directory (default reference/openfoam)")


def _common(p) -> None:
    p.add_argument("--root", default=None, metavar="DIR",
                   help="reference directory (default reference/openfoam)")
    p.add_argument("--work", default=None, metavar="DIR",
                   help="where the OpenFOAM cases are run (default /tmp/harness-openfoam or "
                        "$HARNESS_OPENFOAM_WORK); never inside the repository")
    p.add_argument("--timeout", type=float, default=None, metavar="S",
                   help="give up on a case after S seconds (default 6 h)")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress lines")


def _user_error(msg):
    from ..cli import UserError

    return UserError(msg)


def _specs(ids, default):
    from .spec import SpecError, parse_case_id

    if not ids:
        return list(default)
    known = {s.case_id: s for s in default}
    out = []
    for text in ids:
        try:
            spec = parse_case_id(text)
        except SpecError as exc:
            raise _user_error(str(exc)) from None
        # a suite case keeps its own settings (e.g. a smaller Courant number)
        out.append(known.get(spec.case_id, spec))
    return out


def _require_openfoam():
    from . import env

    reason = env.missing_reason()
    if reason:
        raise _user_error(reason)


def _check_np(args):
    if args.np < 1:
        raise _user_error(f"--np = {args.np}: must be >= 1")


def cmd_build(args) -> int:
    from dataclasses import replace

    from . import store
    from .run import OpenFOAMRunError
    from .spec import SUITE_CASES, SpecError

    _check_np(args)
    specs = _specs(args.case, SUITE_CASES)
    if args.end_time is not None:
        try:
            specs = [replace(s, end_time=args.end_time) for s in specs]
        except SpecError as exc:
            raise _user_error(str(exc)) from None
    _require_openfoam()
    if args.missing:
        specs = [s for s in specs if not store.has_reference(s.case_id, args.root)]
    progress = None if args.quiet else (lambda m: print("  " + m, flush=True))
    failed = 0
    for spec in specs:
        print(f"building {spec.case_id} ({spec.mesh_label} cells, Re = {spec.re}, "
              f"np = {args.np}) in {store.work_root() if not args.work else args.work}",
              flush=True)
        try:
            ref = store.build_reference(spec, nprocs=args.np, out_root=args.root,
                                        work=args.work, timeout=args.timeout,
                                        progress=progress)
        except store.BuildLocked as exc:
            failed += 1
            print(f"SKIPPED {spec.case_id}: {exc}", flush=True)
            continue
        except OpenFOAMRunError as exc:
            failed += 1
            path = store.record_failure(spec, exc, args.work)
            print(f"FAILED {spec.case_id}: {exc}\n(recorded in {path})", flush=True)
            continue
        m = ref.metadata
        s = m["steady"]
        print(f"wrote {ref.path}: end time {m['end_time']:g} s ({s['stopped_by']}), "
              f"u_min = {m['summary']['u_min']:.5f}, {m['wall_time_s']:.1f} s", flush=True)
    print(f"{len(specs) - failed} built, {failed} failed")
    return EXIT_FAIL if failed else 0


def cmd_check(args) -> int:
    from pathlib import Path

    from . import store
    from .run import OpenFOAMRunError
    from .spec import CHEAP_CASES

    _check_np(args)
    specs = _specs(args.case, CHEAP_CASES)
    _require_openfoam()
    tol = store.CHECK_TOL if args.tol is None else args.tol
    work = Path(args.work) if args.work else store.work_root()
    bad = 0
    for spec in specs:
        if not store.has_reference(spec.case_id, args.root):
            print(f"MISSING {spec.case_id}: no committed reference "
                  f"(build it: harness reference build --case {spec.case_id})")
            bad += 1
            continue
        committed = store.load_reference(spec.case_id, args.root)
        try:
            # runs and fresh references under <work>/check/, apart from the builds
            fresh = store.build_reference(spec, nprocs=args.np, out_root=work / "check" / "refs",
                                          work=work / "check" / "runs", timeout=args.timeout)
        except (OpenFOAMRunError, store.BuildLocked) as exc:
            print(f"FAILED {spec.case_id}: {exc}")
            bad += 1
            continue
        d = store.compare(fresh, committed)
        ok = d["max"] <= tol
        bad += not ok
        note = "" if d["same_inputs"] else " (input dictionaries differ from the committed ones)"
        print(f"{'PASS' if ok else 'FAIL'}  {spec.case_id}: max |diff| profiles "
              f"{d['profiles']:.2e}, grid {d['grid']:.2e} (tol {tol:.1e} U0){note}")
    print(f"{len(specs) - bad}/{len(specs)} references reproduced")
    return EXIT_FAIL if bad else 0


def cmd_list(args) -> int:
    from . import store
    from .spec import SUITE_CASES

    metas = store.list_references(args.root)
    root = args.root or store.reference_root()
    if not metas:
        print(f"no OpenFOAM references in {root}")
    else:
        print(f"OpenFOAM references in {root}:")
        head = (f"{'case':24s} {'mesh':>9s} {'Re':>5s} {'t_end':>6s} {'steady':>6s} "
                f"{'u_min':>9s} {'openfoam':>9s} {'np':>3s} {'wall_s':>8s}  date / commit")
        print(head)
        for m in metas:
            if "error" in m:
                print(f"{m['case_id']:24s} {m['error']}")
                continue
            summ = m.get("summary", {})
            print(f"{m['case_id']:24s} {m['mesh']['label']:>9s} {m['re']:>5d} "
                  f"{m['end_time']:>6g} {('yes' if m['steady']['met'] else 'no'):>6s} "
                  f"{summ.get('u_min', float('nan')):>9.5f} "
                  f"{m['openfoam']['version'].split()[0]:>9s} {m.get('nprocs', 1):>3d} "
                  f"{m['wall_time_s']:>8.1f}  {m['date']} / {m.get('harness_commit', '?')[:12]}")
    have = {m.get("case_id") for m in metas}
    missing = [s.case_id for s in SUITE_CASES if s.case_id not in have]
    if missing:
        print("suite cases without a reference: " + ", ".join(missing))
    return 0


def run(args) -> int:
    """Entry point of ``harness reference ...``; returns the exit status."""
    commands = {"build": cmd_build, "check": cmd_check, "list": cmd_list}
    try:
        return commands[args.ref_command](args)
    except KeyboardInterrupt:
        print("harness: interrupted", file=sys.stderr)
        return 130
