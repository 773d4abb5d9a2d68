"""The committed OpenFOAM references: ``reference/openfoam/<case-id>/``.

Each reference directory holds

* ``profiles.csv``: the centre lines, tidy: line ('x=0.5' | 'y=0.5'), x, y,
  u, v, source ('cells' = cell-centre binning, 'wall' = boundary value,
  'cellPoint' = sets function object);
* ``umag_grid.npz``: x, y (101 points each) and u, v, umag (101 x 101,
  float32, indexed [y, x]; NaN outside the fluid, i.e. inside the cylinder);
* ``metadata.json``: provenance -- OpenFOAM version, mesh, dt, end time, nu,
  Re, solver settings, the steady-state criterion and whether it was met,
  wall times, every command run (with its log name), the SHA-256 of the input
  dictionaries, date, host, harness commit -- and the summary metrics;
* ``log.blockMesh``, ``log.checkMesh`` and ``log.icoFoam.tail`` (the last
  lines of the last icoFoam segment).

The OpenFOAM case itself is built outside the repository (default
``/tmp/harness-openfoam/<case-id>``, or ``HARNESS_OPENFOAM_WORK``) and never
committed.
"""
from __future__ import annotations

import contextlib
import datetime as _dt
import json
import os
import platform
import shutil
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from .spec import CaseSpec, parse_case_id

FORMAT = 1
CHECK_TOL = 1e-5   # max |difference| of u, v (units of U0) for `harness reference check`
FILES = ("profiles.csv", "umag_grid.npz", "metadata.json")


def reference_root() -> Path:
    from ..reference import REFERENCE_DIR

    return Path(REFERENCE_DIR) / "openfoam"


def work_root() -> Path:
    return Path(os.environ.get("HARNESS_OPENFOAM_WORK") or "/tmp/harness-openfoam")


@dataclass
class Reference:
    case_id: str
    path: Path
    metadata: dict
    profiles: pd.DataFrame
    grid: dict

    @property
    def spec(self) -> CaseSpec:
        return parse_case_id(self.case_id)


def reference_path(case_id: str, root=None) -> Path:
    return Path(root or reference_root()) / case_id


def has_reference(case_id: str, root=None) -> bool:
    p = reference_path(case_id, root)
    return all((p / f).is_file() for f in FILES)


def load_reference(case_id: str, root=None) -> Reference:
    """Load a committed reference; FileNotFoundError (one line) when absent."""
    p = reference_path(case_id, root)
    if not has_reference(case_id, root):
        raise FileNotFoundError(f"no OpenFOAM reference {case_id!r} in {p.parent}")
    meta = json.loads((p / "metadata.json").read_text())
    profiles = pd.read_csv(p / "profiles.csv")
    with np.load(p / "umag_grid.npz") as z:
        grid = {k: z[k] for k in z.files}
    return Reference(case_id, p, meta, profiles, grid)


def list_references(root=None) -> list[dict]:
    """Metadata of every reference under ``root`` (sorted by geometry, Re, n)."""
    root = Path(root or reference_root())
    out = []
    if not root.is_dir():
        return out
    def key(d):
        try:
            s = parse_case_id(d.name)
            return (s.geometry, s.re, s.n, d.name)
        except ValueError:
            return ("~", 0, 0, d.name)

    for d in sorted(root.iterdir(), key=key):
        if d.is_dir() and (d / "metadata.json").is_file():
            try:
                out.append(json.loads((d / "metadata.json").read_text()))
            except json.JSONDecodeError:
                out.append({"case_id": d.name, "error": "unreadable metadata.json"})
    return out


def _git_commit() -> str:
    try:
        from ..provenance import provenance

        return provenance().get("git_commit", "unknown")
    except Exception:  # provenance needs numba etc.; never fail a build for it
        return "unknown"


def build_reference(spec: CaseSpec, *, nprocs: int = 1, out_root=None, work=None,
                    timeout: float | None = None, progress=None) -> Reference:
    """Run ``spec`` with OpenFOAM, sample it and write its reference directory."""
    from . import env as E
    from . import run as R
    from .case import input_hash, read_inputs
    from .metrics import profile_metrics
    from .sample import sample_case

    E.require()
    case_dir = Path(work or work_root()) / spec.case_id
    kw = {} if timeout is None else {"timeout": timeout}
    with _lock(case_dir):
        return _build(spec, case_dir, nprocs, out_root, progress, kw)


class BuildLocked(RuntimeError):
    """Another process is building the same case in the same work directory."""


@contextlib.contextmanager
def _lock(case_dir: Path):
    """``<case_dir>.lock`` holding our pid; a stale lock (dead pid) is taken over."""
    lock = case_dir.with_name(case_dir.name + ".lock")
    lock.parent.mkdir(parents=True, exist_ok=True)
    for _ in range(2):
        try:
            fd = os.open(lock, os.O_CREAT | os.O_EXCL | os.O_WRONLY)
            break
        except FileExistsError:
            try:
                pid = int(lock.read_text().strip() or 0)
                os.kill(pid, 0)
            except (ValueError, ProcessLookupError, FileNotFoundError):
                lock.unlink(missing_ok=True)   # stale
                continue
            except PermissionError:
                pass
            raise BuildLocked(f"{case_dir} is being built by process {pid} "
                              f"(lock {lock})") from None
    else:  # pragma: no cover
        raise BuildLocked(f"cannot take the lock {lock}")
    try:
        os.write(fd, str(os.getpid()).encode())
        os.close(fd)
        yield
    finally:
        lock.unlink(missing_ok=True)


def _build(spec, case_dir, nprocs, out_root, progress, kw) -> Reference:
    from . import env as E
    from . import run as R
    from .case import input_hash, read_inputs
    from .metrics import profile_metrics
    from .sample import sample_case

    res = R.solve(spec, case_dir, nprocs=nprocs, progress=progress, **kw)
    sampled = sample_case(case_dir, res.final_time, spec,
                          runner=lambda cmd, log: R.run_tool(cmd, case_dir, log,
                                                             records=res.commands))
    profiles = sampled["profiles"]
    summary = profile_metrics(profiles, spec.re, spec.geometry)
    try:
        import foamlib

        foamlib_version = foamlib.__version__
    except Exception:  # pragma: no cover
        foamlib_version = "unknown"
    ico = [c for c in res.commands if "icoFoam" in c.cmd]
    meta = {
        "format": FORMAT,
        "case_id": spec.case_id,
        "geometry": spec.geometry,
        "re": spec.re,
        "n": spec.n,
        "U0": 1.0,
        "L": 1.0,
        "nu": spec.nu,
        "mesh": {"label": spec.mesh_label, "cells": spec.cells,
                 "type": ("uniform n x n, one block" if spec.geometry == "cavity" else
                          "4-block O-grid, n tangential x n radial per block, radial "
                          "grading 0.5 toward the cylinder, arc edges"),
                 "checkMesh": res.checkmesh},
        "delta_t": spec.delta_t,
        "schedule": spec.schedule(),
        "end_time": res.steady["end_time"],
        "steady": res.steady,
        "history": res.history,
        "courant_max": max((h["courant_max"] for h in res.history), default=float("nan")),
        "solver": {"application": "icoFoam", **read_inputs(case_dir)},
        "openfoam": {"version": res.openfoam, "debian_package": E.debian_package_version(),
                     "dir": str(E.openfoam_dir())},
        "foamlib": foamlib_version,
        "nprocs": nprocs,
        "wall_time_s": res.wall_s,
        "wall_time_icoFoam_s": sum(c.wall_s for c in ico),
        "commands": [{"cmd": " ".join(c.cmd), "log": c.log, "wall_s": round(c.wall_s, 3)}
                     for c in res.commands],
        "input_sha256": input_hash(case_dir),
        "sampling": sampled["method"],
        "summary": summary,
        "date": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
        "host": platform.node(),
        "harness_commit": _git_commit(),
        "work_dir": str(case_dir),
    }
    root = Path(out_root or reference_root())
    root.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(dir=root, prefix=f".tmp-{spec.case_id}-"))
    tmp.chmod(0o755)
    try:
        profiles.to_csv(tmp / "profiles.csv", index=False, float_format="%.9g")
        g = sampled["grid"]
        np.savez_compressed(tmp / "umag_grid.npz", x=g["x"], y=g["y"],
                            u=g["u"].astype(np.float32), v=g["v"].astype(np.float32),
                            umag=g["umag"].astype(np.float32))
        for log in ("log.blockMesh", "log.checkMesh"):
            shutil.copy(case_dir / log, tmp / log)
        if ico:
            (tmp / "log.icoFoam.tail").write_text(R.log_tail(case_dir / ico[-1].log, 60) + "\n")
        (tmp / "metadata.json").write_text(json.dumps(meta, indent=1, allow_nan=True) + "\n")
        dest = root / spec.case_id
        if dest.exists():
            old = root / f".old-{spec.case_id}"
            shutil.rmtree(old, ignore_errors=True)
            os.replace(dest, old)
            os.replace(tmp, dest)
            shutil.rmtree(old, ignore_errors=True)
        else:
            os.replace(tmp, dest)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return load_reference(spec.case_id, root)


def record_failure(spec: CaseSpec, error: Exception, work=None) -> Path:
    """Write ``<work>/<case-id>/FAILED.json`` (error and log tail); return its path."""
    d = Path(work or work_root()) / spec.case_id
    d.mkdir(parents=True, exist_ok=True)
    info = {"case_id": spec.case_id, "status": "failed",
            "error": getattr(error, "what", str(error)),
            "log": str(getattr(error, "log", "") or ""),
            "log_tail": getattr(error, "tail", ""),
            "date": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")}
    p = d / "FAILED.json"
    p.write_text(json.dumps(info, indent=1) + "\n")
    return p


def compare(a: Reference, b: Reference) -> dict:
    """max |a - b| of the profiles (same sample points) and of the grid (u, v)."""
    out = {"same_inputs": a.metadata.get("input_sha256") == b.metadata.get("input_sha256")}
    pa, pb = a.profiles, b.profiles
    if len(pa) != len(pb) or not np.allclose(pa[["x", "y"]], pb[["x", "y"]], atol=1e-9):
        out["profiles"] = float("inf")
    else:
        out["profiles"] = float(np.nanmax(np.abs(pa[["u", "v"]].to_numpy()
                                                 - pb[["u", "v"]].to_numpy())))
    ga, gb = a.grid, b.grid
    diffs = [np.abs(ga[k].astype(float) - gb[k].astype(float)) for k in ("u", "v")]
    nan_same = all(np.array_equal(np.isnan(ga[k]), np.isnan(gb[k])) for k in ("u", "v"))
    out["grid"] = float(max(np.nanmax(d) for d in diffs)) if nan_same else float("inf")
    out["max"] = max(out["profiles"], out["grid"])
    return out
