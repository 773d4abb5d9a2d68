"""OpenFOAM's own verification: the icoFoam cavity against Ghia et al. (1982).

One case is one OpenFOAM reference (:mod:`harness.openfoam`): the lid-driven
cavity (or the cavity with a cylinder) at Reynolds number ``re`` on an
``n`` x ``n`` mesh (4 x n x n for the cylinder).  ``run`` reads the committed
reference ``reference/openfoam/<geometry>-re<re>-n<n>/`` when it exists --
so the suite runs on a machine without OpenFOAM -- else builds it with
OpenFOAM when OpenFOAM is installed, else fails with one line saying how to
get it.  The metrics (u_min and its location, max/RMS deviation from Ghia's
tables with flagged points skipped) are computed from the reference's
profiles by :func:`harness.openfoam.metrics.profile_metrics`.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

from .base import require

GEOMETRIES = ("cavity", "cylinder")


@dataclass(frozen=True)
class OpenFOAMCase:
    """One icoFoam result: geometry, Reynolds number, cells per side."""

    kind: ClassVar[str] = "openfoam"

    re: int
    n: int
    geometry: str = "cavity"

    def __post_init__(self):
        require(self.geometry in GEOMETRIES, "geometry", self.geometry,
                f"one of {GEOMETRIES}")
        require(self.re > 0, "re", self.re, "must be > 0")
        require(self.n >= 4, "n", self.n, "cells per side must be >= 4")
        require(self.geometry != "cavity" or self.n % 2 == 0, "n", self.n,
                "the cavity needs an even n (centre lines on cell faces)")

    def label(self) -> str:
        return f"{self.geometry}-re{self.re}-n{self.n}"

    def run(self) -> dict:
        return run(self)


def run(case: OpenFOAMCase) -> dict:
    from ..openfoam import env, store
    from ..openfoam.metrics import line, profile_metrics
    from ..openfoam.spec import CaseSpec

    spec = CaseSpec(case.geometry, case.re, case.n)
    if store.has_reference(spec.case_id):
        ref = store.load_reference(spec.case_id)
        source = "committed reference"
    elif env.available():
        ref = store.build_reference(spec)
        source = "built now with OpenFOAM"
    else:
        raise FileNotFoundError(
            f"no committed OpenFOAM reference {spec.case_id!r} in {store.reference_root()} "
            f"and {env.missing_reason()}; then run 'harness reference build --case "
            f"{spec.case_id}'")
    m = ref.metadata
    y, u, _ = line(ref.profiles, "x=0.5")
    x, _, v = line(ref.profiles, "y=0.5")
    out = {
        **profile_metrics(ref.profiles, case.re, case.geometry),
        "dx": 1.0 / case.n,
        "cells": spec.cells,
        "mesh": spec.mesh_label,
        "nu": m["nu"],
        "delta_t": m["delta_t"],
        "end_time": m["end_time"],
        "steady_met": bool(m["steady"]["met"]),
        "steady_criterion": m["steady"]["criterion"],
        "steady_last_change": m["steady"]["last_change"],
        "courant_max": m["courant_max"],
        "openfoam_version": m["openfoam"]["version"],
        "openfoam_wall_time_s": m["wall_time_s"],
        "openfoam_nprocs": m.get("nprocs", 1),
        "reference_id": spec.case_id,
        "reference_path": str(ref.path),
        "reference_date": m["date"],
        "input_sha256": m["input_sha256"],
        "source": source,
        "profile_y": [float(a) for a in y],
        "profile_u": [float(a) for a in u],
        "profile_x": [float(a) for a in x],
        "profile_v": [float(a) for a in v],
    }
    return out
