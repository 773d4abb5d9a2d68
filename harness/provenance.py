"""Where a result came from: commit, versions, machine, date."""
from __future__ import annotations

import datetime as _dt
import os
import platform
import subprocess
from functools import lru_cache
from pathlib import Path


def _git_commit() -> str:
    """HEAD of the harness checkout, with "+dirty" for uncommitted changes to
    tracked files; "unknown" outside a git checkout."""
    root = Path(__file__).resolve().parent.parent
    try:
        commit = subprocess.run(["git", "rev-parse", "HEAD"], cwd=root, capture_output=True,
                                text=True, timeout=10).stdout.strip() or "unknown"
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"],
                               cwd=root, capture_output=True, text=True, timeout=10).stdout.strip()
        if dirty and commit != "unknown":
            commit += "+dirty"
    except (OSError, subprocess.SubprocessError):
        commit = "unknown"
    return commit


#: the commit of the code this process imported, taken at import: a long sweep's
#: records name the code that ran them, not a commit made while they ran (a worker
#: process imports the harness when it starts).  A case resumed from a checkpoint
#: ran its earlier legs with whatever code wrote the checkpoint.
CODE_COMMIT = _git_commit()


def _cpu_target() -> str:
    """The CPU numba compiles for (llvmlite's host CPU name, e.g. "skylake-avx512")."""
    try:
        import llvmlite.binding as llvm

        return str(llvm.get_host_cpu_name())
    except Exception:   # noqa: BLE001 - provenance must never stop a run
        return "unknown"


def _blas_kernels() -> str:
    """The BLAS libraries NumPy and SciPy loaded, with the kernel set each chose
    ("openblas 0.3.30 SkylakeX; ..."), from threadpoolctl.

    OpenBLAS picks its kernels by CPU at load time, and they round differently: the
    PPE's CG (dot products, norms, axpy) then differs at round-off, and a chaotic
    flow amplifies that.  Measured: the Re = 1000 cavity, VISC-01, dx = 0.025, walls
    solved in the PPE, to t = 40, same commit and library versions on one machine
    gives u_min -0.34632950226520676 with the SkylakeX kernels and
    -0.34769061318257666 with OPENBLAS_CORETYPE=Haswell, which is bit for bit the
    2026-12-17 record made on another machine.  So a record names its kernels, and
    one made elsewhere reproduces with OPENBLAS_CORETYPE set to them."""
    try:
        from threadpoolctl import threadpool_info

        seen = []
        for lib in threadpool_info():
            if lib.get("user_api") != "blas":
                continue
            name = " ".join(str(lib[k]) for k in ("internal_api", "version", "architecture")
                            if lib.get(k))
            if name not in seen:
                seen.append(name)
        return "; ".join(seen) or "none found"
    except Exception:   # noqa: BLE001 - provenance must never stop a run
        return "unknown"


@lru_cache(maxsize=1)
def _versions() -> tuple:
    import numba
    import numpy
    import pyamg
    import scipy
    import scipy.sparse.linalg  # noqa: F401 - loads SciPy's BLAS, so it is listed

    from . import __version__

    return (("harness", __version__), ("git_commit", None),
            ("python", platform.python_version()), ("numpy", numpy.__version__),
            ("numba", numba.__version__), ("scipy", scipy.__version__),
            ("pyamg", pyamg.__version__),
            ("host", platform.node()), ("machine", platform.machine()),
            ("cpu_target", _cpu_target()), ("blas", _blas_kernels()),
            ("cpu_count", os.cpu_count()))


def _now() -> str:
    return _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")


def provenance() -> dict:
    """A new dict per call: versions (fixed per process), the code's commit
    (:data:`CODE_COMMIT`) and the date of this call."""
    out = dict(_versions())
    out["git_commit"] = CODE_COMMIT
    out["date"] = _now()
    return out
