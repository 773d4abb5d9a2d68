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
