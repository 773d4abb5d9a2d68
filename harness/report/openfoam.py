"""The report of an ``openfoam`` suite: OpenFOAM's icoFoam cavity against Ghia et al.

Sections: the mesh-convergence table (u_min and its location, the error of
the paper's Figure 10, max/RMS deviation at Ghia's points), the error against
the mesh size (Figure 10's OpenFOAM curve), the centre-line profiles against
Ghia's tables (Figure 9), |U| on the committed grids (Figures 8 and 12), the
cavity with a cylinder (Figure 13's OpenFOAM lines) and the provenance of each
reference.  Every number comes from the records; the |U| images come from the
committed reference grids (``reference_path`` of a record); the Ghia points
from :func:`harness.reference.ghia_profile`.
"""
from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402

from ..analysis import fit_order  # noqa: E402
from .common import clear_figures, figure_block, table_html, write_page  # noqa: E402

RE_COLOURS = {100: "#1f77b4", 400: "#ff7f0e", 1000: "#d62728"}
MESH_STYLES = ["-", "--", "-.", ":"]


def _ok(records) -> pd.DataFrame:
    df = pd.DataFrame([r for r in records if r.get("status") == "ok"])
    if df.empty:
        return df
    if "geometry" not in df:
        df["geometry"] = "cavity"
    return df.sort_values(["geometry", "re", "n"]).reset_index(drop=True)


def _colour(re_) -> str:
    return RE_COLOURS.get(int(re_), "#555555")


# ---------------------------------------------------------------- tables
def convergence_table(cav: pd.DataFrame) -> pd.DataFrame:
    cols = {"re": "Re", "mesh": "mesh", "u_min": "u_min", "y_umin": "y(u_min)",
            "u_min_ghia": "Ghia u_min", "u_min_err": "|u_min - Ghia|",
            "u_ghia_max_dev": "max |u-u_G|", "u_ghia_rms_dev": "RMS |u-u_G|",
            "v_ghia_max_dev": "max |v-v_G|", "v_ghia_rms_dev": "RMS |v-v_G|",
            "end_time": "t_end", "steady_met": "steady", "openfoam_wall_time_s": "wall s"}
    have = [c for c in cols if c in cav]
    t = cav[have].copy()
    for c in ("u_min", "u_min_ghia"):
        if c in t:
            t[c] = t[c].map(lambda v: f"{v:.5f}")
    for c in ("y_umin",):
        if c in t:
            t[c] = t[c].map(lambda v: f"{v:.4f}")
    for c in ("u_min_err", "u_ghia_max_dev", "u_ghia_rms_dev", "v_ghia_max_dev",
              "v_ghia_rms_dev"):
        if c in t:
            t[c] = t[c].map(lambda v: f"{v:.2e}")
    if "end_time" in t:
        t["end_time"] = t["end_time"].map(lambda v: f"{v:g}")
    if "openfoam_wall_time_s" in t:
        t["openfoam_wall_time_s"] = t["openfoam_wall_time_s"].map(lambda v: f"{v:.0f}")
    if "steady_met" in t:
        t["steady_met"] = t["steady_met"].map({True: "yes", False: "no"})
    return t.rename(columns=cols)


def orders_table(cav: pd.DataFrame) -> pd.DataFrame:
    rows = []
    for re_, g in cav.groupby("re"):
        row = {"Re": int(re_), "meshes": ", ".join(str(int(n)) for n in g["n"])}
        for m, label in (("u_min_err", "order |u_min - Ghia|"),
                         ("u_ghia_rms_dev", "order RMS |u-u_G|")):
            if m in g:
                row[label] = f"{fit_order(1.0 / g['dx'], g[m]):.2f}"
        rows.append(row)
    return pd.DataFrame(rows)


def provenance_table(df: pd.DataFrame) -> pd.DataFrame:
    cols = {"reference_id": "reference", "mesh": "mesh", "delta_t": "dt", "end_time": "t_end",
            "steady_criterion": "steady-state criterion", "steady_met": "met",
            "steady_last_change": "last max|dU|", "courant_max": "Co max",
            "openfoam_version": "OpenFOAM", "openfoam_nprocs": "np",
            "openfoam_wall_time_s": "wall s", "reference_date": "built", "source": "source"}
    t = df[[c for c in cols if c in df]].copy()
    fmt = {"delta_t": "{:.4g}", "end_time": "{:g}", "steady_last_change": "{:.2e}",
           "courant_max": "{:.3f}", "openfoam_wall_time_s": "{:.1f}"}
    for c, f in fmt.items():
        if c in t:
            t[c] = t[c].map(f.format)
    if "steady_met" in t:
        t["steady_met"] = t["steady_met"].map({True: "yes", False: "no"})
    return t.rename(columns=cols)


# ---------------------------------------------------------------- figures
def fig_error_vs_mesh(cav: pd.DataFrame):
    """Figure 10's OpenFOAM curve: |u_min - u_min,Ghia| and RMS deviation against n."""
    fig, axes = plt.subplots(1, 2, figsize=(9.0, 3.6))
    for ax, metric, title in ((axes[0], "u_min_err", "|u_min - u_min,Ghia| (Figure 10's Err)"),
                              (axes[1], "u_ghia_rms_dev", "RMS |u - u_Ghia| at Ghia's points")):
        for re_, g in cav.groupby("re"):
            if metric not in g:
                continue
            k = fit_order(1.0 / g["dx"], g[metric])
            ax.loglog(g["n"], g[metric], "o-", color=_colour(re_),
                      label=f"Re = {int(re_)} (slope in 1/dx: {k:.2f})")
        ax.set_xlabel("cells per side n")
        ax.set_title(title)
        ax.set_xticks(sorted(cav["n"].unique()))
        ax.set_xticklabels([str(int(n)) for n in sorted(cav["n"].unique())])
        ax.minorticks_off()
        ax.legend(loc="lower left")
    fig.tight_layout()
    return fig


def fig_profiles(cav: pd.DataFrame, re_: int):
    """Figure 9: u(0.5, y) and v(x, 0.5) on every mesh, with Ghia's points."""
    from ..reference import ghia_profile

    g = cav[cav["re"] == re_].sort_values("n")
    fig, axes = plt.subplots(1, 2, figsize=(9.0, 3.8))
    for k, (_, r) in enumerate(g.iloc[::-1].iterrows()):
        st = MESH_STYLES[k % len(MESH_STYLES)]
        axes[0].plot(r["profile_u"], r["profile_y"], st, lw=1.1, label=f"OpenFOAM {r['mesh']}")
        axes[1].plot(r["profile_x"], r["profile_v"], st, lw=1.1, label=f"OpenFOAM {r['mesh']}")
    try:
        gu, gv = ghia_profile("u", int(re_)), ghia_profile("v", int(re_))
        axes[0].plot(gu["value"], gu["coord"], "ks", ms=4, mfc="none", label="Ghia et al. (1982)")
        axes[1].plot(gv["coord"], gv["value"], "ks", ms=4, mfc="none", label="Ghia et al. (1982)")
    except ValueError:
        pass
    axes[0].set_xlabel("u(0.5, y)")
    axes[0].set_ylabel("y")
    axes[1].set_xlabel("x")
    axes[1].set_ylabel("v(x, 0.5)")
    axes[0].set_title(f"u on x = 0.5, Re = {re_}")
    axes[1].set_title(f"v on y = 0.5, Re = {re_}")
    axes[0].legend(loc="lower right")
    fig.tight_layout()
    return fig


def fig_magnitude(grids: list[tuple[str, dict]]):
    """Figures 8 and 12: |U| on the committed 101 x 101 grids."""
    fig, axes = plt.subplots(1, len(grids), figsize=(4.8 * len(grids), 4.0), squeeze=False)
    for ax, (title, g) in zip(axes[0], grids):
        im = ax.contourf(g["x"], g["y"], np.ma.masked_invalid(g["umag"]),
                         levels=np.linspace(0, 1, 21), cmap="jet")
        ax.set_aspect("equal")
        ax.set_title(title, fontsize=9.5)
        ax.set_xlabel("x")
        ax.set_ylabel("y")
        fig.colorbar(im, ax=ax, shrink=0.85, label="|U| / U0")
    fig.tight_layout()
    return fig


def _break_gaps(coord, values, gap: float = 0.05):
    """Insert NaN where the coordinate jumps (the body), so the line is not drawn across."""
    c = np.asarray(coord, float)
    f = np.asarray(values, float)
    cut = np.flatnonzero(np.diff(c) > gap) + 1
    return np.insert(c, cut, np.nan), np.insert(f, cut, np.nan)


def fig_cylinder_profiles(cyl: pd.DataFrame):
    """Figure 13's OpenFOAM lines: the cavity with a cylinder, both meshes."""
    fig, axes = plt.subplots(1, 2, figsize=(9.0, 3.8))
    for k, (_, r) in enumerate(cyl.sort_values("n", ascending=False).iterrows()):
        st = MESH_STYLES[k % len(MESH_STYLES)]
        y, u = _break_gaps(r["profile_y"], r["profile_u"])
        x, v = _break_gaps(r["profile_x"], r["profile_v"])
        axes[0].plot(u, y, st, lw=1.1, label=f"OpenFOAM {r['mesh']}")
        axes[1].plot(x, v, st, lw=1.1, label=f"OpenFOAM {r['mesh']}")
    for ax in axes:
        ax.axhspan(0.25, 0.75, color="0.9", zorder=0) if ax is axes[0] else \
            ax.axvspan(0.25, 0.75, color="0.9", zorder=0)
    axes[0].set_xlabel("u(0.5, y)")
    axes[0].set_ylabel("y")
    axes[1].set_xlabel("x")
    axes[1].set_ylabel("v(x, 0.5)")
    axes[0].set_title("u on x = 0.5 (grey: the cylinder)")
    axes[1].set_title("v on y = 0.5 (grey: the cylinder)")
    axes[0].legend(loc="lower right")
    fig.tight_layout()
    return fig


def _grid(record) -> dict | None:
    p = Path(str(record.get("reference_path", ""))) / "umag_grid.npz"
    if not p.is_file():
        return None
    with np.load(p) as z:
        return {k: z[k] for k in z.files}


# ---------------------------------------------------------------- page
def build(suite: dict, records: list[dict], gates: list[dict], out_dir) -> Path:
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    clear_figures(out_dir)
    df = _ok(records)
    sections = []
    if df.empty:
        sections.append({"id": "none", "title": "OpenFOAM results", "blocks": [
            {"type": "missing", "text": "No successful records."}]})
        return write_page(out_dir, suite, records, gates, sections)
    cav = df[df["geometry"] == "cavity"]
    cyl = df[df["geometry"] == "cylinder"]
    fig_no = 1

    if not cav.empty:
        blocks = [{"type": "text", "text": (
            "icoFoam (PISO, Euler in time, Gauss linear, GAMG for p) on n x n uniform cells of "
            "the unit cavity, lid U0 = 1, nu = U0 L / Re, run to the steady-state criterion "
            "recorded per case. u_min is the vertex of the parabola through the smallest "
            "sample of u(0.5, y) and its neighbours; Ghia's u_min is the smallest tabulated "
            "value. Deviations are absolute (units of U0) at Ghia's 17 points per line, our "
            "profile interpolated by a cubic spline; points flagged as misprints are "
            "skipped.")}]
        skipped = sorted({(int(r["re"]), c) for _, r in cav.iterrows()
                          for c in (r.get("v_ghia_skipped") or []) + (r.get("u_ghia_skipped") or [])})
        notes = [f"Skipped flagged Ghia point(s): " + ", ".join(
            f"Re = {re_} at {c:g}" for re_, c in skipped)] if skipped else []
        blocks.append({"type": "table", "title": "Mesh convergence against Ghia et al. (1982)",
                       "html": table_html(convergence_table(cav), index=False),
                       "notes": notes})
        blocks.append({"type": "table", "title": "Observed orders (least squares in 1/dx)",
                       "html": table_html(orders_table(cav), index=False),
                       "notes": ["The deviation from Ghia saturates once the mesh error falls "
                                 "below the error of Ghia's own 129 x 129 (257 x 257 at high Re) "
                                 "solution and table rounding, so these slopes flatten on the "
                                 "finest meshes."]})
        blocks.append(figure_block(fig_error_vs_mesh(cav), out_dir, f"fig{fig_no}_error_vs_mesh",
                                   f"Figure {fig_no}. Error against the mesh",
                                   "OpenFOAM's curve of the paper's Figure 10 (Err = "
                                   "|u_min - u_min,Ghia|) for each Re, and the RMS deviation."))
        fig_no += 1
        for re_ in sorted(cav["re"].unique()):
            blocks.append(figure_block(fig_profiles(cav, int(re_)), out_dir,
                                       f"fig{fig_no}_profiles_re{int(re_)}",
                                       f"Figure {fig_no}. Centre lines, Re = {int(re_)}",
                                       "As the paper's Figure 9: u on x = 0.5 and v on "
                                       "y = 0.5, every mesh, with Ghia's tables."))
            fig_no += 1
        sections.append({"id": "cavity", "title": "Lid-driven cavity: mesh convergence",
                         "blocks": blocks})

    grids = []
    for sub, what in ((cav[cav["re"] == cav["re"].max()] if not cav.empty else cav, "cavity"),
                      (cyl, "cavity with cylinder")):
        if sub.empty:
            continue
        r = sub.sort_values("n").iloc[-1]
        g = _grid(r)
        if g is not None:
            grids.append((f"{what}, Re {int(r['re'])}, {r['mesh']}", g))
    if grids:
        sections.append({"id": "magnitude", "title": "Velocity magnitude", "blocks": [
            figure_block(fig_magnitude(grids), out_dir, f"fig{fig_no}_magnitude",
                         f"Figure {fig_no}. |U| on the finest meshes",
                         "As the paper's Figures 8a and 12a: |U| sampled (cellPoint) on a "
                         "101 x 101 grid from the committed references; white inside the "
                         "cylinder.")]})
        fig_no += 1

    if not cyl.empty:
        t = cyl[[c for c in ("re", "mesh", "u_min", "y_umin", "v_max", "x_vmax", "v_min",
                             "x_vmin", "end_time", "steady_met") if c in cyl]].copy()
        if "steady_met" in t:
            t["steady_met"] = t["steady_met"].map({True: "yes", False: "no"})
        sections.append({"id": "cylinder", "title": "Cavity with a cylinder", "blocks": [
            {"type": "text", "text": (
                "d = 0.5 at the centre, 4-block O-grid (n tangential x n radial cells per "
                "block, radial grading 0.5 toward the body), noSlip on the cylinder, Gauss "
                "linear corrected Laplacian, one non-orthogonal corrector. Profiles sampled by "
                "a sets function object on the segments either side of the body.")},
            {"type": "table", "title": "Extrema of the centre lines",
             "html": table_html(t, index=False, digits=4,
                                fixed=[c for c in t.columns
                                       if c not in ("re", "mesh", "steady_met")
                                       and pd.api.types.is_float_dtype(t[c])]),
             "notes": []},
            figure_block(fig_cylinder_profiles(cyl), out_dir, f"fig{fig_no}_cylinder_profiles",
                         f"Figure {fig_no}. Centre lines with the cylinder",
                         "OpenFOAM's lines of the paper's Figure 13 on both meshes."),
        ]})
        fig_no += 1

    sections.append({"id": "references", "title": "Provenance of the OpenFOAM references",
                     "blocks": [{"type": "table", "title": "",
                                 "html": table_html(provenance_table(df), index=False),
                                 "notes": ["Full provenance (commands, solver settings, input "
                                           "hash, history of the run) in each reference's "
                                           "metadata.json."]}]})
    return write_page(out_dir, suite, records, gates, sections)
