"""Running blockMesh, checkMesh, icoFoam (serial or ``mpirun -np N``) by subprocess.

Every command writes ``log.<name>`` in the case directory and is recorded
(command line, wall time).  A run fails -- :class:`OpenFOAMRunError`, whose
message ends with the tail of the log -- on a non-zero exit, a time-out,
checkMesh not reporting ``Mesh OK.``, NaN in the log or the field, or a
Courant number above ``COURANT_LIMIT`` (the run is stopped as soon as the log
shows it).

:func:`solve` runs a case to the steady-state criterion of
:mod:`harness.openfoam.spec` in segments of ``check_interval`` s: after each
segment the field is compared with the one of the previous segment.
"""
from __future__ import annotations

import math
import os
import re
import shutil
import subprocess
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from . import env as E
from .spec import T_MIN, U0, CaseSpec

COURANT_LIMIT = 5.0
TAIL_LINES = 25
DEFAULT_TIMEOUT = 6 * 3600.0
_COURANT = re.compile(rb"Courant Number mean: (\S+) max: (\S+)")
_NAN = re.compile(rb"\b-?nan\b", re.IGNORECASE)
_BUILD = re.compile(r"Build\s*:\s*OPENFOAM=(\d+)(?:\s+patch=(\d+))?")


class OpenFOAMRunError(RuntimeError):
    """A failed or diverged OpenFOAM command; ``str()`` ends with the log's tail."""

    def __init__(self, what: str, log: Path | None = None, tail: str = ""):
        self.what, self.log, self.tail = what, log, tail
        msg = what if log is None else f"{what} (log: {log})"
        if tail:
            msg += "\n--- last lines of the log ---\n" + tail
        super().__init__(msg)


def log_tail(path, lines: int = TAIL_LINES) -> str:
    try:
        with open(path, "rb") as fh:
            fh.seek(0, os.SEEK_END)
            size = fh.tell()
            fh.seek(max(0, size - 200 * lines))
            data = fh.read().decode(errors="replace")
    except OSError:
        return ""
    return "\n".join(data.splitlines()[-lines:])


@dataclass
class CommandRecord:
    cmd: list
    log: str
    wall_s: float
    returncode: int
    courant_max: float = float("nan")


def run_tool(cmd, case_dir, log_name: str, *, nprocs: int = 1, timeout: float | None = None,
             monitor: bool = False, records: list | None = None,
             courant_limit: float = COURANT_LIMIT) -> CommandRecord:
    """Run one OpenFOAM command in ``case_dir`` with its output in ``log_name``.

    ``monitor``: watch the log while it runs and stop on NaN or a Courant
    number above ``courant_limit``.  Raises OpenFOAMRunError on failure.
    """
    case_dir = Path(case_dir)
    cmd = [str(c) for c in cmd]
    if nprocs > 1:
        cmd = ["mpirun", "--oversubscribe", "-np", str(nprocs), *cmd, "-parallel"]
    log = case_dir / log_name
    t0 = time.perf_counter()
    co_max = float("nan")
    reason = None
    with open(log, "wb") as out:
        try:
            proc = subprocess.Popen(cmd, cwd=case_dir, stdout=out, stderr=subprocess.STDOUT,
                                    env=E.foam_env(nprocs), start_new_session=True)
        except FileNotFoundError:
            raise OpenFOAMRunError(f"{cmd[0]}: command not found; "
                                   "install OpenFOAM with 'apt-get install -y openfoam'") from None
        offset, pending = 0, b""
        try:
            while True:
                try:
                    proc.wait(timeout=1.0)
                    break
                except subprocess.TimeoutExpired:
                    pass
                if timeout is not None and time.perf_counter() - t0 > timeout:
                    reason = f"time-out after {timeout:.0f} s"
                elif monitor:
                    offset, pending, co_max, bad = _scan(log, offset, pending, co_max,
                                                         courant_limit)
                    reason = bad
                if reason:
                    _kill(proc)
                    break
        except BaseException:  # interrupted: do not leave the solver running
            _kill(proc)
            raise
    wall = time.perf_counter() - t0
    if monitor:
        _, _, co_max, bad = _scan(log, offset, pending, co_max, courant_limit)
        reason = reason or bad
    rec = CommandRecord(cmd, log.name, wall, proc.returncode, co_max)
    if records is not None:
        records.append(rec)
    if reason is None and proc.returncode != 0:
        reason = f"exit status {proc.returncode}"
    if reason:
        raise OpenFOAMRunError(f"{' '.join(cmd)}: {reason}", log, log_tail(log))
    return rec


def _scan(log, offset, pending, co_max, limit):
    """Read the new part of the log; track the Courant maximum; detect blow-up."""
    try:
        with open(log, "rb") as fh:
            fh.seek(offset)
            chunk = fh.read()
    except OSError:
        return offset, pending, co_max, None
    offset += len(chunk)
    data = pending + chunk
    cut = data.rfind(b"\n") + 1
    complete, pending = data[:cut], data[cut:]
    bad = None
    for m in _COURANT.finditer(complete):
        try:
            c = float(m.group(2))
        except ValueError:
            c = float("nan")
        if not math.isfinite(c):
            bad = "diverged: the Courant number is not finite"
            break
        co_max = c if not (co_max >= c) else co_max
        if c > limit:
            bad = f"diverged: Courant number {c:.3g} > {limit:g}"
            break
    if bad is None and _NAN.search(complete):
        bad = "diverged: NaN in the log"
    return offset, pending, co_max, bad


def _kill(proc) -> None:
    import signal

    try:
        os.killpg(proc.pid, signal.SIGTERM)
        proc.wait(timeout=10)
    except (ProcessLookupError, subprocess.TimeoutExpired, PermissionError):
        try:
            os.killpg(proc.pid, signal.SIGKILL)
        except (ProcessLookupError, PermissionError):
            pass
        proc.wait()


def openfoam_build(case_dir) -> str:
    """'v1912 (patch 200626)' from the header of log.blockMesh."""
    try:
        text = (Path(case_dir) / "log.blockMesh").read_text(errors="replace")[:4000]
    except OSError:
        return "unknown"
    m = _BUILD.search(text)
    if not m:
        return "unknown"
    return f"v{m.group(1)}" + (f" (patch {m.group(2)})" if m.group(2) else "")


def time_dirs(case_dir) -> list[tuple[float, str]]:
    """Numeric time directories of a case, sorted: (value, name)."""
    out = []
    for p in Path(case_dir).iterdir():
        if p.is_dir():
            try:
                out.append((float(p.name), p.name))
            except ValueError:
                pass
    return sorted(out)


def _prune(case_dir, keep: set[str]) -> None:
    """Delete time directories (not 0) except ``keep``, also in processor*/."""
    roots = [Path(case_dir)] + sorted(Path(case_dir).glob("processor*"))
    for root in roots:
        for value, name in time_dirs(root):
            if value > 0 and name not in keep:
                shutil.rmtree(root / name, ignore_errors=True)


@dataclass
class SolveResult:
    spec: CaseSpec
    case_dir: Path
    final_time: str
    commands: list = field(default_factory=list)
    history: list = field(default_factory=list)
    steady: dict = field(default_factory=dict)
    wall_s: float = 0.0
    nprocs: int = 1
    openfoam: str = "unknown"
    checkmesh: dict = field(default_factory=dict)


def _checkmesh_summary(log) -> dict:
    text = Path(log).read_text(errors="replace")
    out = {"ok": "Mesh OK." in text}
    for key, pat in {"cells": r"cells:\s+(\d+)",
                     "max_non_orthogonality": r"Mesh non-orthogonality Max: (\S+)",
                     "max_skewness": r"Max skewness = (\S+)",
                     "max_aspect_ratio": r"Max aspect ratio = (\S+)"}.items():
        m = re.search(pat, text)
        if m:
            out[key] = float(m.group(1)) if key != "cells" else int(m.group(1))
    return out


def solve(spec: CaseSpec, case_dir, *, nprocs: int = 1, timeout: float = DEFAULT_TIMEOUT,
          progress=None) -> SolveResult:
    """Write, mesh, check and run ``spec`` in ``case_dir`` (replaced); return a SolveResult.

    ``progress(message)`` is called after each segment.  Raises
    OpenFOAMMissing without OpenFOAM and OpenFOAMRunError on a failed run.
    """
    from .case import set_end_time, write_case
    from .sample import read_vector

    E.require()
    if nprocs < 1:
        raise ValueError(f"nprocs = {nprocs}: must be >= 1")
    case_dir = Path(case_dir)
    t_start = time.perf_counter()

    def remaining():
        return max(1.0, timeout - (time.perf_counter() - t_start))

    write_case(spec, case_dir, nprocs=nprocs)
    res = SolveResult(spec, case_dir, "0", nprocs=nprocs)
    cmds = res.commands
    run_tool(["blockMesh"], case_dir, "log.blockMesh", timeout=remaining(), records=cmds)
    res.openfoam = openfoam_build(case_dir)
    run_tool(["checkMesh"], case_dir, "log.checkMesh", timeout=remaining(), records=cmds)
    res.checkmesh = _checkmesh_summary(case_dir / "log.checkMesh")
    if not res.checkmesh["ok"]:
        raise OpenFOAMRunError("checkMesh did not report 'Mesh OK.'", case_dir / "log.checkMesh",
                               log_tail(case_dir / "log.checkMesh"))
    if nprocs > 1:
        run_tool(["decomposePar", "-force"], case_dir, "log.decomposePar",
                 timeout=remaining(), records=cmds)

    interval = spec.end_time if spec.end_time is not None else spec.check_interval
    t_end, prev, k = 0.0, None, 0
    steady = {"criterion": (f"max_cells |U(t) - U(t - {spec.check_interval:g} s)| <= "
                            f"{spec.steady_tol:g} U0, t >= {T_MIN:g} s"
                            if spec.end_time is None else
                            f"fixed end time {spec.end_time:g} s (no steady-state criterion)"),
              "met": False}
    while True:
        t_end = round(t_end + interval, 10)
        set_end_time(case_dir, t_end)
        rec = run_tool(["icoFoam"], case_dir, f"log.icoFoam.{k:03d}", nprocs=nprocs,
                       timeout=remaining(), monitor=True, records=cmds)
        if nprocs > 1:
            run_tool(["reconstructPar", "-latestTime"], case_dir, f"log.reconstructPar.{k:03d}",
                     timeout=remaining(), records=cmds)
        times = time_dirs(case_dir)
        if not times or abs(times[-1][0] - t_end) > 1e-6 * max(1.0, t_end):
            raise OpenFOAMRunError(f"icoFoam did not write time {t_end:g}",
                                   case_dir / rec.log, log_tail(case_dir / rec.log))
        tname = times[-1][1]
        U = read_vector(case_dir, tname, "U")
        if not np.isfinite(U).all():
            raise OpenFOAMRunError(f"diverged: non-finite velocity at t = {tname}",
                                   case_dir / rec.log, log_tail(case_dir / rec.log))
        change = float(np.abs(U - prev).max() / U0) if prev is not None else float("nan")
        res.history.append({"t": t_end, "max_change": change, "courant_max": rec.courant_max,
                            "ux_min": float(U[:, 0].min()), "wall_s": rec.wall_s})
        if progress:
            progress(f"{spec.case_id}: t = {t_end:g}, max|dU| = {change:.2e}, "
                     f"Co max = {rec.courant_max:.3g}, {rec.wall_s:.1f} s")
        keep = {tname} | ({res.final_time} if res.final_time != "0" else set())
        res.final_time = tname
        _prune(case_dir, keep)
        prev = U
        k += 1
        if spec.end_time is not None:
            break
        if t_end >= T_MIN - 1e-9 and change <= spec.steady_tol:
            steady["met"] = True
            break
        if t_end >= spec.t_max - 1e-9:
            break
    steady.update(end_time=t_end, last_change=res.history[-1]["max_change"],
                  stopped_by=("steady-state criterion" if steady["met"] else
                              "fixed end time" if spec.end_time is not None else
                              f"t_max = {spec.t_max:g} s reached before the criterion"))
    res.steady = steady
    run_tool(["postProcess", "-func", "writeCellCentres", "-time", res.final_time], case_dir,
             "log.writeCellCentres", timeout=remaining(), records=cmds)
    res.wall_s = time.perf_counter() - t_start
    return res
