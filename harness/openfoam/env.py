"""Finding OpenFOAM (Debian's ``openfoam`` package, v1912) and its environment.

OpenFOAM is found at ``HARNESS_OPENFOAM_DIR`` (default ``/usr/share/openfoam``,
where Debian installs it): it is *available* when ``<dir>/etc/bashrc`` exists
and ``icoFoam`` and ``blockMesh`` are on the PATH.  Its tools need
``WM_PROJECT_DIR`` (measured: setting it alone suffices for blockMesh, checkMesh,
icoFoam, postProcess, decomposePar and reconstructPar; sourcing the bashrc of the
Debian package prints errors about missing helper scripts).  As root, OpenMPI
needs ``OMPI_ALLOW_RUN_AS_ROOT=1`` and ``OMPI_ALLOW_RUN_AS_ROOT_CONFIRM=1``.

Nothing here imports foamlib.
"""
from __future__ import annotations

import functools
import os
import re
import shutil
import subprocess
from pathlib import Path

DEFAULT_DIR = "/usr/share/openfoam"
INSTALL_HINT = ("OpenFOAM is not installed (looked for {bashrc}); install it with "
                "'apt-get install -y openfoam' (Debian/Ubuntu, v1912) or set "
                "HARNESS_OPENFOAM_DIR")
TOOLS = ("blockMesh", "icoFoam")


class OpenFOAMMissing(RuntimeError):
    """OpenFOAM is needed but not installed; the message says how to install it."""


def openfoam_dir() -> Path:
    return Path(os.environ.get("HARNESS_OPENFOAM_DIR") or DEFAULT_DIR)


def missing_reason() -> str | None:
    """None when OpenFOAM is usable, else one line saying how to install it."""
    d = openfoam_dir()
    bashrc = d / "etc" / "bashrc"
    if not bashrc.is_file():
        return INSTALL_HINT.format(bashrc=bashrc)
    absent = [t for t in TOOLS if shutil.which(t, path=foam_env()["PATH"]) is None]
    if absent:
        return (f"OpenFOAM's {', '.join(absent)} not on the PATH although {bashrc} exists; "
                "install it with 'apt-get install -y openfoam'")
    return None


def available() -> bool:
    return missing_reason() is None


def require() -> None:
    """Raise :class:`OpenFOAMMissing` (one line) unless OpenFOAM is usable."""
    reason = missing_reason()
    if reason:
        raise OpenFOAMMissing(reason)


def foam_env(np: int = 1) -> dict:
    """The environment for OpenFOAM's tools."""
    env = dict(os.environ)
    d = openfoam_dir()
    env.setdefault("WM_PROJECT_DIR", str(d))
    env.setdefault("WM_PROJECT", "OpenFOAM")
    env["PATH"] = env.get("PATH", "/usr/bin:/bin")
    for extra in (d / "bin", Path("/usr/lib/openfoam/openfoam1912/bin")):
        if extra.is_dir() and str(extra) not in env["PATH"].split(os.pathsep):
            env["PATH"] += os.pathsep + str(extra)
    # one OpenFOAM process per core we ask for; no hidden OpenMP/BLAS threads
    env.setdefault("OMP_NUM_THREADS", "1")
    if hasattr(os, "geteuid") and os.geteuid() == 0:
        env["OMPI_ALLOW_RUN_AS_ROOT"] = "1"
        env["OMPI_ALLOW_RUN_AS_ROOT_CONFIRM"] = "1"
    return env


@functools.lru_cache(maxsize=1)
def version() -> str:
    """OpenFOAM's version string (e.g. 'v1912'), from the header of ``icoFoam -help``."""
    try:
        out = subprocess.run(["icoFoam", "-help"], capture_output=True, text=True,
                             timeout=60, env=foam_env()).stdout
    except (OSError, subprocess.SubprocessError):
        return "unknown"
    m = re.search(r"Using:\s*OpenFOAM-(\S+)", out) or re.search(r"OpenFOAM-(v?\d+\S*)", out)
    return m.group(1) if m else "unknown"


def debian_package_version() -> str:
    """The installed Debian package version of ``openfoam``, if dpkg knows it."""
    try:
        out = subprocess.run(["dpkg-query", "-W", "-f=${Version}", "openfoam"],
                             capture_output=True, text=True, timeout=30)
    except (OSError, subprocess.SubprocessError):
        return "unknown"
    return out.stdout.strip() or "unknown"
