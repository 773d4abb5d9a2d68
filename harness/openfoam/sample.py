"""Sampling an OpenFOAM result: centre lines and |U| on a regular grid.

Two methods, both tested against each other:

* **Cell-centre binning** (cavity): the cell centres ``C`` (written by
  ``postProcess -func writeCellCentres``) are binned to column/row indices by
  rounding x n - 1/2 (never by sorting floats: ``C`` may be written to only a
  few digits).  With n even the centre line x = 0.5 is a column of cell faces;
  u(0.5, y) is the mean of the two columns beside it (linear interpolation),
  at y = (j + 1/2)/n, plus the wall values u(0.5, 0) = 0 and u(0.5, 1) = U0.
* **A ``sets`` function object** run by ``postProcess -func <name>`` with a
  dictionary written to ``system/<name>``: ``uniform`` lines between explicit
  end points (the cylinder's centre lines are two segments each, since a line
  stops at the body) and a ``cloud`` of grid points; cellPoint interpolation.
  Points outside the mesh (inside the cylinder) are dropped by OpenFOAM and
  come back as NaN.  The returned coordinates are OpenFOAM's own, so a test
  can check that the line sampled is the line asked for.  (Not
  ``postProcess -func 'singleGraph(start=..., end=...)'``: v1912 ignores those
  arguments and samples the template's default line.)
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from .spec import CYLINDER_D, THICKNESS, U0, CaseSpec

GRID_POINTS = 101        # |U| grid: 101 x 101 points at i/100
EDGE_NUDGE = 1e-6        # grid points on the walls are moved this far inside
LINE_POINTS = 101        # points per sampled segment
Z_MID = 0.5 * THICKNESS


# ---------------------------------------------------------------- fields
def read_vector(case_dir, time: str, name: str = "U") -> np.ndarray:
    """Internal field of a vector field at ``time`` as an (ncells, 3) array."""
    from foamlib import FoamFieldFile

    data = FoamFieldFile(Path(case_dir) / time / name).internal_field
    return np.atleast_2d(np.asarray(data, dtype=float))


def bin_cells(C: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Column and row index of every cell of a uniform n x n mesh of the unit square."""
    i = np.rint(C[:, 0] * n - 0.5).astype(int)
    j = np.rint(C[:, 1] * n - 0.5).astype(int)
    if i.min() < 0 or j.min() < 0 or i.max() >= n or j.max() >= n:
        raise ValueError("cell centres outside the unit square")
    flat = j * n + i
    if len(np.unique(flat)) != n * n or len(flat) != n * n:
        raise ValueError(f"cell centres do not form a uniform {n} x {n} lattice")
    return i, j


def cavity_grid(C: np.ndarray, U: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Ux, Uy as (n, n) arrays indexed [row j (y), column i (x)]."""
    i, j = bin_cells(C, n)
    ux = np.full((n, n), np.nan)
    uy = np.full((n, n), np.nan)
    ux[j, i] = U[:, 0]
    uy[j, i] = U[:, 1]
    return ux, uy


def cavity_centre_lines(C: np.ndarray, U: np.ndarray, n: int) -> pd.DataFrame:
    """Tidy profiles: line ('x=0.5' | 'y=0.5'), x, y, u, v, source."""
    if n % 2:
        raise ValueError("cell-centre sampling of the centre lines needs an even n")
    ux, uy = cavity_grid(C, U, n)
    h = n // 2
    centres = (np.arange(n) + 0.5) / n
    # x = 0.5: mean of columns h-1 and h; walls y = 0 (no slip) and y = 1 (lid)
    u_col = 0.5 * (ux[:, h - 1] + ux[:, h])
    v_col = 0.5 * (uy[:, h - 1] + uy[:, h])
    vert = pd.DataFrame({
        "line": "x=0.5", "x": 0.5,
        "y": np.r_[0.0, centres, 1.0],
        "u": np.r_[0.0, u_col, U0], "v": np.r_[0.0, v_col, 0.0],
        "source": ["wall"] + ["cells"] * n + ["wall"],
    })
    u_row = 0.5 * (ux[h - 1, :] + ux[h, :])
    v_row = 0.5 * (uy[h - 1, :] + uy[h, :])
    horiz = pd.DataFrame({
        "line": "y=0.5", "x": np.r_[0.0, centres, 1.0], "y": 0.5,
        "u": np.r_[0.0, u_row, 0.0], "v": np.r_[0.0, v_row, 0.0],
        "source": ["wall"] + ["cells"] * n + ["wall"],
    })
    return pd.concat([vert, horiz], ignore_index=True)


# ---------------------------------------------------------------- sets function object
def _vec(p) -> str:
    return "(" + " ".join(f"{float(c):.12g}" for c in p) + ")"


def write_sets_dict(case_dir, name: str, lines: dict | None = None,
                    clouds: dict | None = None, fields=("U",)) -> Path:
    """Write ``system/<name>``: a ``sets`` function object.

    ``lines``: set name -> (start, end, n_points) with 3D points;
    ``clouds``: set name -> (k, 3) array of points.
    """
    entries = []
    for sname, (start, end, npts) in (lines or {}).items():
        entries.append(f"        {sname} {{ type uniform; axis xyz; start {_vec(start)}; "
                       f"end {_vec(end)}; nPoints {int(npts)}; }}")
    for sname, pts in (clouds or {}).items():
        body = "\n".join("            " + _vec(p) for p in np.asarray(pts))
        entries.append(f"        {sname}\n        {{\n            type cloud;\n"
                       f"            axis xyz;\n            points\n            (\n{body}\n"
                       "            );\n        }")
    text = (
        "FoamFile { version 2.0; format ascii; class dictionary; "
        f"object {name}; }}\n\n// written by harness/openfoam/sample.py\n"
        f"{name}\n{{\n    type            sets;\n    libs            (\"libsampling.so\");\n"
        "    writeControl    writeTime;\n    interpolationScheme cellPoint;\n"
        "    setFormat       raw;\n"
        f"    fields          ({' '.join(fields)});\n    sets\n    (\n"
        + "\n".join(entries) + "\n    );\n}\n"
    )
    path = Path(case_dir) / "system" / name
    path.write_text(text)
    return path


def read_set(case_dir, name: str, time: str, set_name: str, field: str = "U") -> pd.DataFrame:
    """The raw output of one set: x, y, z, and the field's components."""
    path = Path(case_dir) / "postProcessing" / name / time / f"{set_name}_{field}.xy"
    if not path.is_file():
        # OpenFOAM drops the file when no point of the set was found
        return pd.DataFrame(columns=["x", "y", "z", "u", "v", "w"])
    data = np.loadtxt(path, ndmin=2)
    return pd.DataFrame(data[:, :6], columns=["x", "y", "z", "u", "v", "w"])


def sample_sets(case_dir, time: str, lines=None, clouds=None, name: str = "harnessSample",
                runner=None) -> dict[str, pd.DataFrame]:
    """Write and run a sets function object at ``time``; return set name -> DataFrame.

    ``runner(cmd, log_name)`` runs an OpenFOAM command in ``case_dir``
    (default: :func:`harness.openfoam.run.run_tool`).
    """
    from . import run as R

    write_sets_dict(case_dir, name, lines, clouds)
    cmd = ["postProcess", "-func", name, "-time", time]
    if runner is None:
        R.run_tool(cmd, case_dir, f"log.{name}")
    else:
        runner(cmd, f"log.{name}")
    names = list(lines or {}) + list(clouds or {})
    return {s: read_set(case_dir, name, time, s) for s in names}


def sample_line(case_dir, time: str, start, end, n_points: int = LINE_POINTS,
                runner=None) -> pd.DataFrame:
    """Velocity on the straight segment start -> end (2D points; z is the mid-plane)."""
    s3 = [start[0], start[1], Z_MID]
    e3 = [end[0], end[1], Z_MID]
    out = sample_sets(case_dir, time, lines={"line": (s3, e3, n_points)},
                      name="harnessLine", runner=runner)
    return out["line"]


# ---------------------------------------------------------------- regular grid
def grid_points(k: int = GRID_POINTS) -> tuple[np.ndarray, np.ndarray]:
    """Grid coordinates i/(k-1), with the wall points nudged inside by EDGE_NUDGE."""
    x = np.linspace(0.0, 1.0, k)
    xs = np.clip(x, EDGE_NUDGE, 1 - EDGE_NUDGE)
    return x, xs


def grid_cloud(k: int = GRID_POINTS) -> np.ndarray:
    _, xs = grid_points(k)
    X, Y = np.meshgrid(xs, xs)          # [j (y), i (x)]
    return np.column_stack([X.ravel(), Y.ravel(), np.full(X.size, Z_MID)])


def cloud_to_grid(df: pd.DataFrame, k: int = GRID_POINTS) -> dict:
    """Map sampled cloud points back to grid indices; missing points are NaN."""
    u = np.full((k, k), np.nan)
    v = np.full((k, k), np.nan)
    if len(df):
        i = np.rint(df["x"].to_numpy() * (k - 1)).astype(int)
        j = np.rint(df["y"].to_numpy() * (k - 1)).astype(int)
        u[j, i] = df["u"].to_numpy()
        v[j, i] = df["v"].to_numpy()
    return {"u": u, "v": v, "umag": np.hypot(u, v)}


# ---------------------------------------------------------------- per geometry
def centre_line_segments(spec: CaseSpec) -> dict:
    """Line sets for the centre lines; the cylinder's are cut at the body."""
    e = EDGE_NUDGE
    z = Z_MID
    if spec.geometry == "cavity":
        return {"xmid": ([0.5, e, z], [0.5, 1 - e, z], 2 * LINE_POINTS - 1),
                "ymid": ([e, 0.5, z], [1 - e, 0.5, z], 2 * LINE_POINTS - 1)}
    r = CYLINDER_D / 2
    lo, hi = 0.5 - r - e, 0.5 + r + e
    return {"xmid_below": ([0.5, e, z], [0.5, lo, z], LINE_POINTS),
            "xmid_above": ([0.5, hi, z], [0.5, 1 - e, z], LINE_POINTS),
            "ymid_left": ([e, 0.5, z], [lo, 0.5, z], LINE_POINTS),
            "ymid_right": ([hi, 0.5, z], [1 - e, 0.5, z], LINE_POINTS)}


def sets_to_profiles(sets: dict[str, pd.DataFrame]) -> pd.DataFrame:
    """The line sets as tidy profiles (line, x, y, u, v, source='cellPoint')."""
    parts = []
    for sname, df in sets.items():
        if not sname.startswith(("xmid", "ymid")) or df.empty:
            continue
        line = "x=0.5" if sname.startswith("xmid") else "y=0.5"
        parts.append(pd.DataFrame({"line": line, "x": df["x"], "y": df["y"],
                                   "u": df["u"], "v": df["v"], "source": "cellPoint"}))
    out = pd.concat(parts, ignore_index=True)
    key = np.where(out["line"] == "x=0.5", out["y"], out["x"])
    return out.assign(_k=key).sort_values(["line", "_k"]).drop(columns="_k").reset_index(drop=True)


def sample_case(case_dir, time: str, spec: CaseSpec, runner=None) -> dict:
    """Profiles (DataFrame) and the |U| grid (dict of arrays) of a finished run."""
    lines = centre_line_segments(spec)
    sets = sample_sets(case_dir, time, lines=lines, clouds={"grid": grid_cloud()},
                       runner=runner)
    grid = cloud_to_grid(sets["grid"])
    x, _ = grid_points()
    grid.update(x=x, y=x.copy())
    if spec.geometry == "cavity":
        C = read_vector(case_dir, time, "C")
        U = read_vector(case_dir, time, "U")
        profiles = cavity_centre_lines(C, U, spec.n)
        method = ("centre lines: cell-centre binning, mean of the two columns/rows beside "
                  "the line, wall values added; grid: sets cloud, cellPoint")
    else:
        profiles = sets_to_profiles(sets)
        method = (f"centre lines: sets function object, uniform segments of {LINE_POINTS} "
                  "points each side of the cylinder, cellPoint; grid: sets cloud, cellPoint")
    return {"profiles": profiles, "grid": grid, "sets": sets, "method": method}
