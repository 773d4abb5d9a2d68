"""Numbers of a sampled OpenFOAM result: extrema of the centre lines, deviation from Ghia.

* ``u_min``, ``y_umin``: minimum of u(0.5, y), refined by the parabola
  through the smallest sample and its two neighbours (the vertex; the sample
  itself when the parabola is degenerate).  Likewise ``v_max``/``x_vmax`` and
  ``v_min``/``x_vmin`` of v(x, 0.5).
* ``u_min_ghia``: the smallest value of Ghia et al.'s Table I at this Re
  (-0.38289 at Re = 1000); ``u_min_err = |u_min - u_min_ghia|`` -- the
  error of the paper's Figure 10 (``Err = |ux_min,n - ux_min,e|``).
* ``u_ghia_max_dev`` / ``u_ghia_rms_dev``: max and RMS of |u - u_Ghia| at
  Ghia's points on x = 0.5 (Table I, 17 points with the walls), our profile
  interpolated by a cubic spline through its samples; the same for v on
  y = 0.5 (Table II).  Points flagged as suspicious in
  :data:`harness.reference.GHIA_FLAGGED` are skipped; ``u_ghia_skipped`` /
  ``v_ghia_skipped`` list them.  Absolute deviations, in units of U0 = 1.
"""
from __future__ import annotations

import numpy as np
import pandas as pd


def _vertex(c: np.ndarray, f: np.ndarray, k: int) -> tuple[float, float]:
    """Extremum near sample k: vertex of the parabola through k-1, k, k+1."""
    if 0 < k < len(c) - 1:
        x0, x1, x2 = c[k - 1:k + 2]
        y0, y1, y2 = f[k - 1:k + 2]
        denom = (x0 - x1) * (x0 - x2) * (x1 - x2)
        if denom != 0:
            a = (x2 * (y1 - y0) + x1 * (y0 - y2) + x0 * (y2 - y1)) / denom
            b = (x2**2 * (y0 - y1) + x1**2 * (y2 - y0) + x0**2 * (y1 - y2)) / denom
            if a != 0:
                xv = -b / (2 * a)
                if x0 <= xv <= x2:
                    cc = y0 - a * x0**2 - b * x0
                    return float(a * xv**2 + b * xv + cc), float(xv)
    return float(f[k]), float(c[k])


def line(profiles: pd.DataFrame, name: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(coordinate, u, v) along 'x=0.5' (coordinate y) or 'y=0.5' (coordinate x), sorted."""
    df = profiles[profiles["line"] == name]
    coord = df["y" if name == "x=0.5" else "x"].to_numpy(dtype=float)
    order = np.argsort(coord, kind="stable")
    return coord[order], df["u"].to_numpy(float)[order], df["v"].to_numpy(float)[order]


def extremum(coord, values, kind: str) -> tuple[float, float]:
    values = np.asarray(values, float)
    ok = np.isfinite(values)
    c, f = np.asarray(coord, float)[ok], values[ok]
    k = int(np.argmin(f) if kind == "min" else np.argmax(f))
    return _vertex(c, f, k)


def ghia_deviation(coord, values, component: str, re: int) -> dict:
    """max/RMS |ours - Ghia| at Ghia's points, flagged points skipped."""
    from scipy.interpolate import CubicSpline

    from ..reference import GHIA_RE, ghia, ghia_profile

    if re not in GHIA_RE:
        return {}
    table = ghia_profile(component, re)
    flagged = ghia(component)
    flagged = flagged[(flagged["Re"] == re) & flagged["flagged"]]["coord"].tolist()
    c = np.asarray(coord, float)
    f = np.asarray(values, float)
    ok = np.isfinite(f)
    c, f = c[ok], f[ok]
    c, idx = np.unique(c, return_index=True)
    spline = CubicSpline(c, f[idx])
    ours = spline(table["coord"].to_numpy())
    dev = np.abs(ours - table["value"].to_numpy())
    p = component
    return {f"{p}_ghia_max_dev": float(dev.max()),
            f"{p}_ghia_rms_dev": float(np.sqrt(np.mean(dev**2))),
            f"{p}_ghia_points": int(len(dev)),
            f"{p}_ghia_worst_at": float(table["coord"].to_numpy()[int(np.argmax(dev))]),
            f"{p}_ghia_skipped": [float(x) for x in flagged]}


def profile_metrics(profiles: pd.DataFrame, re: int, geometry: str = "cavity") -> dict:
    """The metrics above for one result (Ghia ones only for the cavity)."""
    from ..reference import GHIA_RE, ghia_profile

    y, u, _ = line(profiles, "x=0.5")
    x, _, v = line(profiles, "y=0.5")
    out = {}
    out["u_min"], out["y_umin"] = extremum(y, u, "min")
    out["v_max"], out["x_vmax"] = extremum(x, v, "max")
    out["v_min"], out["x_vmin"] = extremum(x, v, "min")
    if geometry == "cavity" and re in GHIA_RE:
        g = ghia_profile("u", re)
        k = int(np.argmin(g["value"].to_numpy()))
        out["u_min_ghia"] = float(g["value"].iloc[k])
        out["y_umin_ghia"] = float(g["coord"].iloc[k])
        out["u_min_err"] = abs(out["u_min"] - out["u_min_ghia"])
        out.update(ghia_deviation(y, u, "u", re))
        out.update(ghia_deviation(x, v, "v", re))
    return out


def committed_specs(geometry: str, re: int, root=None) -> list:
    """The suite cases of this geometry and Re that have a committed reference,
    coarse to fine."""
    from .spec import SUITE_CASES
    from .store import has_reference

    return sorted((s for s in SUITE_CASES if s.geometry == geometry and s.re == re
                   and has_reference(s.case_id, root)), key=lambda s: s.cells)


def finest_reference(geometry: str, re: int, root=None):
    """The committed reference of this geometry and Re with the most cells, or None."""
    from .store import load_reference

    specs = committed_specs(geometry, re, root)
    return load_reference(specs[-1].case_id, root) if specs else None


def _wall_distance(x, y, geometry):
    """Distance from (x, y) to the nearest wall of the unit square or the cylinder
    (negative inside the cylinder)."""
    from .spec import CYLINDER_CENTRE, CYLINDER_RADIUS

    x, y = np.asarray(x, float), np.asarray(y, float)
    d = np.minimum.reduce([x, 1 - x, y, 1 - y])
    if geometry == "cylinder":
        d = np.minimum(d, np.hypot(x - CYLINDER_CENTRE[0], y - CYLINDER_CENTRE[1])
                       - CYLINDER_RADIUS)
    return d


def openfoam_deviation(ref, line_y, line_u, line_x, line_v, grid, speed,
                       wall_gap=0.0) -> dict:
    """How far a sampled SPH result is from an OpenFOAM reference (Figs 8-10, 12-14).

    ``line_u`` is u(0.5, line_y), ``line_v`` is v(line_x, 0.5), ``speed`` |u|
    on the ``grid`` x ``grid`` points (indexed [y, x]); NaN where not sampled.
    Only points further than ``wall_gap`` from every wall and the body are
    compared (the caller passes the kernel support: closer, a fluid-only
    Shepard interpolation is one-sided and biased toward the interior, which is
    a property of the sampling, not of the viscosity model).  The reference's
    lines (200 points a side) are interpolated linearly; its 101 x 101 grid is
    read at our points directly when they coincide, else interpolated linearly.

    * ``of_u_rms`` / ``of_u_max``, ``of_v_rms`` / ``of_v_max``: RMS and max of
      |ours - OpenFOAM| along the two centre lines (units of U0);
    * ``of_speed_rms`` / ``of_speed_max``: the same for |u| on the grid;
    * ``of_u_min`` and ``err_u_min_of = |u_min - of_u_min|``: the minimum of
      u(0.5, y) (parabola vertex, as for the reference; points inside the body
      left out) -- Figure 14's Err;
    * ``openfoam_ref``, ``of_wall_gap``: the reference used and the gap.
    """
    from scipy.interpolate import RegularGridInterpolator

    geometry = ref.spec.geometry
    out = {"openfoam_ref": ref.case_id, "of_wall_gap": float(wall_gap)}
    for comp, name, coord, ours in (("u", "x=0.5", line_y, line_u),
                                    ("v", "y=0.5", line_x, line_v)):
        c_ref, u_ref, v_ref = line(ref.profiles, name)
        f_ref = u_ref if comp == "u" else v_ref
        ok_ref = np.isfinite(f_ref)
        c = np.asarray(coord, float)
        f = np.asarray(ours, float)
        px, py = (np.full_like(c, 0.5), c) if comp == "u" else (c, np.full_like(c, 0.5))
        use = np.isfinite(f) & (_wall_distance(px, py, geometry) > wall_gap)
        # the reference's samples are two segments when the line crosses the body;
        # every point kept here is outside the body, so no interpolation spans it
        dev = np.abs(f[use] - np.interp(c[use], c_ref[ok_ref], f_ref[ok_ref]))
        out[f"of_{comp}_rms"] = float(np.sqrt(np.mean(dev**2))) if dev.size else float("nan")
        out[f"of_{comp}_max"] = float(dev.max()) if dev.size else float("nan")
        out[f"of_{comp}_points"] = int(dev.size)
    g = np.asarray(grid, float)
    gx, gy = np.meshgrid(g, g, indexing="xy")
    rx, ry = np.asarray(ref.grid["x"], float), np.asarray(ref.grid["y"], float)
    umag = ref.grid["umag"].astype(float)
    step = (len(rx) - 1) // max(len(g) - 1, 1)
    if step >= 1 and len(rx) == step * (len(g) - 1) + 1 and np.allclose(rx[::step], g) \
            and np.allclose(ry[::step], g):
        ref_speed = umag[::step, ::step]
    else:
        interp = RegularGridInterpolator((ry, rx), umag, bounds_error=False)
        ref_speed = interp(np.stack([gy.ravel(), gx.ravel()], 1)).reshape(gx.shape)
    s = np.asarray(speed, float)
    both = np.isfinite(s) & np.isfinite(ref_speed) & (_wall_distance(gx, gy, geometry)
                                                       > wall_gap)
    dev = np.abs(s[both] - ref_speed[both])
    out["of_speed_rms"] = float(np.sqrt(np.mean(dev**2))) if dev.size else float("nan")
    out["of_speed_max"] = float(dev.max()) if dev.size else float("nan")
    out["of_speed_points"] = int(dev.size)
    y_ref, u_ref, _ = line(ref.profiles, "x=0.5")
    out["of_u_min"] = extremum(y_ref, u_ref, "min")[0]
    y = np.asarray(line_y, float)
    u = np.asarray(line_u, float)
    keep = np.isfinite(u) & (_wall_distance(np.full_like(y, 0.5), y, geometry) > 0)
    out["err_u_min_of"] = abs(extremum(y[keep], u[keep], "min")[0] - out["of_u_min"])
    return out
