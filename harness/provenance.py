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
    """The CPU numba compiles for (llvmlite's host CPU name, e.g. "skylake-avx512").

    Each session runs on a new virtual machine; a record that does not reproduce
    bit for bit elsewhere should say what it ran on, beside the library versions."""
    try:
        import llvmlite.binding as llvm

        return str(llvm.get_host_cpu_name())
    except Exception:   # noqa: BLE001 - provenance must never stop a run
        return "unknown"


@lru_cache(maxsize=1)
def _versions() -> tuple:
    import numba
    import numpy
    import pyamg
    import scipy

    from . import __version__

    return (("harness", __version__), ("git_commit", None),
            ("python", platform.python_version()), ("numpy", numpy.__version__),
            ("numba", numba.__version__), ("scipy", scipy.__version__),
            ("pyamg", pyamg.__version__),
            ("host", platform.node()), ("machine", platform.machine()),
            ("cpu_target", _cpu_target()), ("cpu_count", os.cpu_count()))


def _now() -> str:
    return _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")


def provenance() -> dict:
    """A new dict per call: versions (fixed per process), the code's commit
    (:data:`CODE_COMMIT`) and the date of this call."""
    out = dict(_versions())
    out["git_commit"] = CODE_COMMIT
    out["date"] = _now()
    return out
