"""Writing an OpenFOAM case directory from the templates in ``templates/``.

The template case (``templates/cavity`` or ``templates/cylinder``) is cloned
with foamlib to an explicit destination (without one foamlib wants
``$FOAM_RUN``), then its dictionaries are edited with foamlib: the geometry of
``system/blockMeshDict``, nu, the lid velocity, the time step and the end of
the run.  :func:`input_hash` is the SHA-256 of every input dictionary as
written, recorded in the reference's metadata.
"""
from __future__ import annotations

import hashlib
import math
import shutil
from pathlib import Path

from .spec import CYLINDER_D, CYLINDER_GRADING, THICKNESS, U0, CaseSpec

TEMPLATES = Path(__file__).resolve().parent / "templates"
# what determines the solution (system/decomposeParDict does not: nprocs is recorded apart)
INPUT_FILES = ("system/controlDict", "system/fvSchemes", "system/fvSolution",
               "system/blockMeshDict", "constant/transportProperties", "0/U", "0/p")


def cavity_geometry(n: int) -> dict:
    """blockMeshDict entries of the unit square, n x n cells (tutorial layout, scale 1)."""
    t = THICKNESS
    return {
        "scale": 1,
        "vertices": [[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0],
                     [0, 0, t], [1, 0, t], [1, 1, t], [0, 1, t]],
        "blocks": ["hex", [0, 1, 2, 3, 4, 5, 6, 7], [n, n, 1], "simpleGrading", [1, 1, 1]],
        "edges": [],
        "boundary": [
            ("movingWall", {"type": "wall", "faces": [[3, 7, 6, 2]]}),
            ("fixedWalls", {"type": "wall", "faces": [[0, 4, 7, 3], [2, 6, 5, 1],
                                                      [1, 5, 4, 0]]}),
            ("frontAndBack", {"type": "empty", "faces": [[0, 3, 2, 1], [4, 5, 6, 7]]}),
        ],
    }


def cylinder_geometry(n: int, grading: float = CYLINDER_GRADING) -> dict:
    """blockMeshDict entries of the cavity with a cylinder (d = 0.5 at the centre).

    A 4-block O-grid: each block joins one cavity wall to a quarter of the
    circle; the inner vertices sit at 45 deg on the circle,
    (0.5 +- 0.25/sqrt 2, 0.5 +- 0.25/sqrt 2), joined by arc edges.  Each block
    has n tangential x n radial cells, graded radially so that the cell at the
    body is ``grading`` times the one at the wall.
    """
    t = THICKNESS
    c, r = 0.5, CYLINDER_D / 2
    a = r / math.sqrt(2.0)
    base = [[0, 0], [1, 0], [1, 1], [0, 1],
            [c - a, c - a], [c + a, c - a], [c + a, c + a], [c - a, c + a]]
    vertices = [[x, y, 0] for x, y in base] + [[x, y, t] for x, y in base]
    quads = [(0, 1, 5, 4), (1, 2, 6, 5), (2, 3, 7, 6), (3, 0, 4, 7)]  # wall -> body
    blocks = []
    for q in quads:
        blocks += ["hex", [*q, *(v + 8 for v in q)], [n, n, 1],
                   "simpleGrading", [1, grading, 1]]
    mids = {(4, 5): (c, c - r), (5, 6): (c + r, c), (6, 7): (c, c + r), (7, 4): (c - r, c)}
    edges = []
    for (i, j), (x, y) in mids.items():
        edges += ["arc", i, j, [x, y, 0]]
        edges += ["arc", i + 8, j + 8, [x, y, t]]
    return {
        "scale": 1,
        "vertices": vertices,
        "blocks": blocks,
        "edges": edges,
        "boundary": [
            ("movingWall", {"type": "wall", "faces": [[3, 11, 10, 2]]}),
            ("fixedWalls", {"type": "wall", "faces": [[0, 8, 11, 3], [2, 10, 9, 1],
                                                      [1, 9, 8, 0]]}),
            ("cylinder", {"type": "wall", "faces": [[4, 12, 13, 5], [5, 13, 14, 6],
                                                    [6, 14, 15, 7], [7, 15, 12, 4]]}),
            ("frontAndBack", {"type": "empty", "faces": [
                [0, 4, 5, 1], [1, 5, 6, 2], [2, 6, 7, 3], [3, 7, 4, 0],
                [8, 9, 13, 12], [9, 10, 14, 13], [10, 11, 15, 14], [11, 8, 12, 15]]}),
        ],
    }


def geometry(spec: CaseSpec) -> dict:
    return cavity_geometry(spec.n) if spec.geometry == "cavity" else cylinder_geometry(spec.n)


def write_case(spec: CaseSpec, dest, nprocs: int = 1):
    """Clone the template for ``spec`` to ``dest`` (replaced if present); return a FoamCase."""
    from foamlib import FoamCase

    dest = Path(dest)
    if dest.exists():
        shutil.rmtree(dest)
    dest.parent.mkdir(parents=True, exist_ok=True)
    case = FoamCase(TEMPLATES / spec.geometry).clone(dest)
    bmd = case.block_mesh_dict
    for key, value in geometry(spec).items():
        bmd[key] = value
    tp = case.transport_properties
    tp["nu"] = tp.Dimensioned(spec.nu, tp.DimensionSet(length=2, time=-1))
    cd = case.control_dict
    cd["deltaT"] = spec.delta_t
    first = spec.end_time if spec.end_time is not None else spec.check_interval
    cd["endTime"] = first
    cd["writeInterval"] = first
    case.file("0/U")["boundaryField"]["movingWall"]["value"] = [U0, 0, 0]
    dpd = case.decompose_par_dict
    dpd["numberOfSubdomains"] = max(1, int(nprocs))
    dpd["simpleCoeffs"]["n"] = [max(1, int(nprocs)), 1, 1]
    return case


def set_end_time(case_dir, end_time: float) -> None:
    from foamlib import FoamFile

    FoamFile(Path(case_dir) / "system" / "controlDict")["endTime"] = end_time


def input_hash(case_dir) -> str:
    """SHA-256 over the input dictionaries (name and text), the endTime line excluded.

    The end time changes from segment to segment; it is recorded separately,
    as is the number of processes.
    """
    h = hashlib.sha256()
    for rel in INPUT_FILES:
        p = Path(case_dir) / rel
        if not p.is_file():
            continue
        lines = [ln for ln in p.read_text().splitlines()
                 if not ln.lstrip().startswith("endTime")]
        h.update(rel.encode() + b"\0" + "\n".join(lines).encode() + b"\0")
    return h.hexdigest()


def read_inputs(case_dir) -> dict:
    """The solver settings as plain dicts (for the metadata)."""
    from foamlib import FoamFile

    out = {}
    for rel in ("system/fvSchemes", "system/fvSolution"):
        out[rel] = _plain(FoamFile(Path(case_dir) / rel).as_dict())
    out["system/fvSchemes"].pop("FoamFile", None)
    out["system/fvSolution"].pop("FoamFile", None)
    return out


def _plain(value):
    """foamlib values -> JSON-able values."""
    if isinstance(value, dict) or hasattr(value, "items"):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if hasattr(value, "tolist"):
        return value.tolist()
    if isinstance(value, (str, int, float, bool)) or value is None:
        return value
    return str(value)
