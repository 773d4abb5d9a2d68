"""Report of the cavity suites (Section 5 of Zheng, Ma & Shao 2018).

One section per flow in the records (lid-driven cavity or cavity with a
cylinder, at each Re): each model's errors against resolution, OpenFOAM's own
numbers at its meshes, and the analogues of the paper's figures --

* Figure 7 / 11b: particle vector plots (coarsest and finest resolution);
* Figure 8 / 12: velocity-amplitude maps of every model beside OpenFOAM's;
* Figure 9 / 13: u(0.5, y) and v(x, 0.5) against Ghia and OpenFOAM, with
  enlarged panels where the profiles bend most;
* Figure 10 / 14: Err = |ux_min,n - ux_min,ref| against particle number,
  with OpenFOAM's own error at its meshes on the same axes;

and a verdict, from the numbers, set beside the paper's conclusion (VISC-04
best in both flows).  The SPH numbers come from the records; the OpenFOAM
profiles and maps from the committed references (reference/openfoam/).
"""
from __future__ import annotations

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
from matplotlib.ticker import FuncFormatter  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402


from .. import analysis as A  # noqa: E402
from .. import replicates as R  # noqa: E402
from .common import (  # noqa: E402
    clear_figures, ensemble_keys, figure_block, finest_each, fixed_per_n, fmt_param,
    orders_block, rank_n, slug, spread_table, table_html, values_along_n, varied_params,
    where_finest, write_page)
from .figures import _models, model_style  # noqa: E402

GHIA_METRICS = [("err_u_min", "Err = |u_min - u_min,Ghia|"),
                ("err_u_min_ghia_points", "Err over Ghia's points"),
                ("ghia_u_rms", "RMS dev. from Ghia, u(0.5, y)"),
                ("ghia_v_rms", "RMS dev. from Ghia, v(x, 0.5)")]
OF_METRICS = [("err_u_min_of", "Err = |u_min - u_min,OpenFOAM|"),
              ("of_u_rms", "RMS dev. from OpenFOAM, u(0.5, y)"),
              ("of_v_rms", "RMS dev. from OpenFOAM, v(x, 0.5)"),
              ("of_speed_rms", "RMS dev. from OpenFOAM, |u| on the grid")]
COST = [("solver_wall_s", "wall time (s)"), ("time_per_step_s", "time per step (s)"),
        ("time_cpu_per_step_s", "CPU per step (s)"),
        ("steady_time", "steady at t"), ("wall_reflections", "wall reflections"),
        ("shift_clipped_mean", "fraction of shifts at the clip")]
PAPER = {
    False: ("The paper (Section 5.1, Figures 9-10): the four models are similar on the "
            "centre lines, VISC-04 agrees best with Ghia where the profiles bend most, "
            "and VISC-04 has the smallest Err(u_min) at every resolution; every model's "
            "Err falls with particle number (dx = 0.005 in Figure 9). Figures 9 and 10 are "
            "plots without tabulated values, so its conclusions, not its numbers, are set "
            "beside ours. It uses dt = 0.001; we use the CFL step (suite cavity_dt shows "
            "what that changes)."),
    True: ("The paper (Section 5.2, Figures 13-14): the models are similar except in the "
           "enlarged portions, where VISC-04 is closest to OpenFOAM; VISC-04 has the "
           "smallest Err(u_min) against OpenFOAM, and every model's Err falls with "
           "particle number. Figures 13 and 14 are plots without tabulated values."),
}
PEER_RE100 = ("Peer to beat at Re = 100 (PySPH's cavity example, transport-velocity WCSPH, "
              "t = 10, measured on this machine): 50^2 |u_min - (-0.21090)| = 0.009, RMS "
              "0.0137, 164 s; 100^2 0.0013, 0.0064, 1207 s.")


# ---------------------------------------------------------------- OpenFOAM side
def _openfoam_refs(cylinder: bool, re: int) -> list:
    """Committed OpenFOAM references of this flow, coarse to fine."""
    from ..openfoam.metrics import committed_specs
    from ..openfoam.store import load_reference

    return [load_reference(s.case_id)
            for s in committed_specs("cylinder" if cylinder else "cavity", re)]


def _openfoam_errors(refs, cylinder: bool) -> pd.DataFrame:
    """OpenFOAM's own Err(u_min) at each mesh: against Ghia (cavity) or, for the
    cylinder (no Ghia data), against the finest committed mesh."""
    rows = []
    for ref in refs:
        s = ref.metadata["summary"]
        row = {"reference": ref.case_id, "cells": ref.spec.cells, "u_min": s["u_min"],
               "t_end": ref.metadata["end_time"], "wall (s)": ref.metadata.get("wall_time_s")}
        if cylinder:
            row["Err vs finest mesh"] = (abs(s["u_min"] - refs[-1].metadata["summary"]["u_min"])
                                         if ref is not refs[-1] else np.nan)
        else:
            row["Err vs Ghia"] = s.get("u_min_err", np.nan)
            row["RMS dev. from Ghia, u"] = s.get("u_ghia_rms_dev", np.nan)
        rows.append(row)
    return pd.DataFrame(rows)


# ---------------------------------------------------------------- tables
def _metric_table(g, metrics):
    cols = {}
    for metric, name in metrics + COST:
        if metric in g and g[metric].notna().any():
            cols[name] = g.pivot_table(index="n", columns="model", values=metric,
                                       aggfunc="first")
    if not cols:
        return None
    table = pd.concat(cols, axis=1)
    nf = g.groupby("n")["n_fluid"].first()
    table.insert(0, ("N fluid", ""), nf.reindex(table.index).astype("Int64"))
    return table


def _ranking(g, metric, n):
    finest = g[g["n"] == n].dropna(subset=[metric]).sort_values(metric)
    return list(finest.itertuples())


#: how far Err(u_min) moves when the start moves by 1e-6 dx: (max - min) / median over
#: four seeds, 13.7 % (VISC-01) and 15.3 % (VISC-04), cavity Re = 1000, dx = 0.025, t = 40
#: (suite cavity_spread, 2026-12-14): the larger of the two.  Two models whose Err
#: differ by less than this are not ranked.
ERR_SPREAD = 0.153


def _names(models):
    return ", ".join(models[:-1]) + (" and " if len(models) > 1 else "") + models[-1]


SIGNED = R.SIGNED


def _fallback_ties(rank, key):
    first = getattr(rank[0], key)
    tied = [rank[0].model] + [r.model for r in rank[1:]
                              if getattr(r, key) - first < ERR_SPREAD * getattr(r, key)]
    why = "" if len(tied) < 2 else (
        f"The Err of {_names(tied)} lie within {ERR_SPREAD:.0%} of the smallest here, "
        "less than the spread of Err over round-off-sized changes of the start (suite "
        "cavity_spread, measured at dx = 0.025 in the cavity only), so one run of each "
        "does not rank them.")
    return rank[0].model, tied, why, False


def _ties(rank, key, runs):
    """(best model, the models not ranked against it, the sentences that say so or "",
    whether reruns were used).

    ``runs(metric)``: {case_id: [(suite, value), ...]} over each case's runs, its own
    first (:func:`harness.replicates.replicate_runs`).  Where a ranked case has reruns
    in other suites, each model's Err is taken from the median of its runs (of u_min,
    for the :data:`SIGNED` metrics) and two models are tied when their Err differ by
    less than the widest range of one case's runs at this resolution, or by less than
    :data:`ERR_SPREAD` of the larger, whichever is wider.  Elsewhere (and where a model
    has several rows here, an ensemble of seeds) one run each and :data:`ERR_SPREAD`."""
    models = [r.model for r in rank]
    if runs is None or len(set(models)) < len(models):
        return _fallback_ties(rank, key)
    signed, ref_key = SIGNED.get(key, (key, None))
    by_case = runs(signed)
    width = R.tie_width([getattr(r, "case_id", None) for r in rank], by_case)
    if width is None:
        return _fallback_ties(rank, key)
    w, cid, k = width
    wide = next(r.model for r in rank if getattr(r, "case_id", None) == cid)
    vals = [v for _, v in by_case[cid]]
    med = []
    for r in rank:
        pooled = R.case_error(by_case, r, key)
        med.append((*(pooled or (float(getattr(r, key)), 1)), r.model))
    med = [(x, m, j) for x, j, m in sorted(med)]
    first = med[0][0]
    tied = [med[0][1]] + [m for x, m, _ in med[1:]
                          if x - first < max(w, ERR_SPREAD * x)]
    quantity = f"of {signed}" if ref_key else "of Err"
    listing = ", ".join(f"{m} {x:.4f} ({j} run{'s' if j > 1 else ''})" for x, m, j in med)
    why = (f"With the reruns of these cases in other suites (the table below), Err of the "
           f"median {signed if ref_key else 'Err'} over each case's runs: {listing}. The "
           f"widest range {quantity} over one case's runs here is {w:.4f} ({wide}: {k} runs, "
           f"{min(vals):.4f} to {max(vals):.4f}); ")
    if len(tied) > 1:
        why += (f"{_names(tied)} differ by less than that (or than {ERR_SPREAD:.0%} of the "
                "larger), so these runs do not rank them.")
    else:
        why += (f"the others lie further than that above {med[0][1]}, a rough measure with "
                f"{k} runs of one case, not a significance test.")
    return med[0][1], tied, why, True


def _verdict(g, cylinder, metrics, re=1000.0, runs=None) -> list[dict]:
    blocks = []
    key, label = metrics[0]
    if key not in g:
        return blocks
    if g[key].isna().all():
        return blocks
    n_max, complete = rank_n(g, key)
    rank = _ranking(g, key, n_max)
    if not rank:
        return blocks
    order = " < ".join(f"{r.model} ({getattr(r, key):.4f})" for r in rank)
    where = ("the finest resolution with every model's result" if complete
             else "the finest resolution with the most models' results")
    best, tied, why, reruns = _ties(rank, key, runs)
    # with reruns the single-run order below is not the verdict's: say whose runs it is
    one_run = ", this suite's one run of each case" if reruns else ""
    text = f"At {where} (n = {n_max}, dx = {1 / n_max:g}), by {label}{one_run}: {order}."
    rms, rms_label = next(m for m in metrics if "rms" in m[0])
    if rms in g:
        r2 = _ranking(g, rms, n_max)
        if r2:
            text += (f" By {rms_label}: " + " < ".join(
                f"{r.model} ({getattr(r, rms):.4f})" for r in r2) + ".")
    dec = []
    for model, m in g.groupby("model"):
        m = m.sort_values("n").dropna(subset=[key])
        if len(m) >= 2:
            dec.append(f"{model} {'falls' if np.all(np.diff(m[key]) < 0) else 'does not fall'}")
    if dec:
        text += " Err with resolution: " + ", ".join(dec) + "."
    finer = g[(g["n"] > n_max) & g[key].notna()]
    for n, m in finer.groupby("n"):
        done = m.sort_values(key)
        missing = sorted(set(g["model"]) - set(done["model"]))
        text += (f" At the finer n = {int(n)} (dx = {1 / n:g}) only "
                 + ", ".join(f"{r.model} ({getattr(r, key):.4f})" for r in done.itertuples())
                 + " have finished" + (f"; {', '.join(missing)} not yet, so the models are "
                                       "not ranked there" if missing else "") + ".")
    blocks.append({"type": "verdict", "text": text})
    scale = ("" if n_max >= 200 else
             f" The paper's finest case is dx = 0.005 (n = 200); the finest here is "
             f"dx = {1 / n_max:g}, so this verdict is at a coarser resolution than the "
             "paper's.")
    if len({r.model for r in rank}) < 2:
        # a suite of one model (a rerun suite part-way): nothing to rank against
        lead = (f"Only {best} has a result at this resolution in this suite, so no "
                "models are ranked here" + (" (the paper's conclusion is VISC-04)"
                                            if re == 1000 else "") + "."
                + (" Its case's runs in other suites are listed below." if reruns else ""))
    elif len(tied) > 1:
        lead = (f"Here the smallest Err(u_min) is {best}'s"
                + (" (from the median of its case's runs)" if reruns else "") + f". {why}")
        if re == 1000:
            lead += (" By this measure the paper's conclusion (VISC-04) is "
                     + ("among the tied, neither confirmed nor contradicted."
                        if "VISC-04" in tied else "not reproduced (VISC-04 is ranked below)."))
    else:
        agree = "agrees with" if best == "VISC-04" else "differs from"
        paper = f"this {agree} the paper's conclusion (VISC-04)"
        if why:
            lead = f"Here the best model by Err(u_min) is {best}. {why}"
            if re == 1000:
                lead += f" So {paper}."
        else:
            lead = f"Here the best model by Err(u_min) is {best}"
            lead += f": {paper}." if re == 1000 else "."
    if re != 1000:
        blocks.append({"type": "verdict", "text": lead + " The paper studies Re = 1000 only."})
        return blocks
    blocks.append({"type": "text", "text": PAPER[cylinder]})
    blocks.append({"type": "verdict", "text": lead + scale})
    return blocks


# ---------------------------------------------------------------- figures
def _body(ax, cylinder):
    if cylinder:
        from ..openfoam.spec import CYLINDER_CENTRE, CYLINDER_RADIUS
        ax.add_patch(plt.Circle(CYLINDER_CENTRE, CYLINDER_RADIUS, color="0.75", zorder=3))
    ax.set_xlim(0, 1)
    ax.set_ylim(0, 1)
    ax.set_aspect("equal")


def _fig_vectors(g, cylinder, out_dir, tag):
    if "particles" not in g:
        return []
    model = "VISC-04" if "VISC-04" in set(g["model"]) else sorted(g["model"])[0]
    m = g[(g["model"] == model) & g["particles"].notna()].sort_values("n")
    if m.empty:
        return []
    rows = [m.iloc[0]] if len(m) == 1 else [m.iloc[0], m.iloc[-1]]
    fig, axes = plt.subplots(1, len(rows), figsize=(5.2 * len(rows), 5), squeeze=False,
                             layout="constrained")
    for ax, r in zip(axes[0], rows):
        p = r["particles"]
        ax.plot(p["x"], p["y"], ".", color="red", ms=1.5)
        ax.quiver(p["x"], p["y"], p["u"], p["v"], color="black", scale=12, width=0.0025)
        _body(ax, cylinder)
        ax.set_title(f"{model}, N = {int(r['n_fluid'])} (dx = {1 / r['n']:g}), "
                     f"t = {r['t_final']:.0f}", fontsize=9)
    fig_no = "11b" if cylinder else "7"
    which = "coarsest and finest resolution" if len(rows) > 1 else "the one resolution run"
    return [figure_block(fig, out_dir, f"fig_vectors_{tag}", f"Particle vector plots "
                         f"(Figure {fig_no})",
                         f"Fluid particles (red) and their velocities (black) at the end of the "
                         f"run, {model}, {which}; a record stores at most 1600 particles, "
                         "evenly thinned.")]


def _finest_rows(g):
    """Each model's result at its own finest resolution (:func:`finest_each`), the
    resolutions, and a label suffix for a model: ", n = 100" when the models' finest
    resolutions differ (a campaign whose finest cases are still running), else ""."""
    finest, ns = finest_each(g, ["model"])

    def suffix(model):
        n = int(finest.loc[finest["model"] == model, "n"].iloc[0])
        return f", n = {n}" if len(ns) > 1 else ""
    return finest, ns, suffix


def _reach_the_body(s):
    """A speed grid whose NaN points next to a valid one (4-neighbours) hold the mean
    of those neighbours: for drawing only.  contourf leaves every grid cell with a
    NaN corner blank, so the samples inside the cylinder (NaN, not fluid) would
    leave a blank, polygonal ring between the colours and the body; the grey disc
    drawn over it covers the filled points themselves."""
    s = np.array(s, dtype=float)
    bad = ~np.isfinite(s)
    if not bad.any():
        return s
    padded = np.pad(s, 1, constant_values=np.nan)
    shifted = np.stack([padded[:-2, 1:-1], padded[2:, 1:-1],
                        padded[1:-1, :-2], padded[1:-1, 2:]])
    valid = np.isfinite(shifted)
    count = valid.sum(axis=0)
    mean = np.where(valid, shifted, 0.0).sum(axis=0) / np.maximum(count, 1)
    fill = bad & (count > 0)
    s[fill] = mean[fill]
    return s


def _fig_maps(g, refs, cylinder, out_dir, tag):
    finest, _, _ = _finest_rows(g)
    finest = finest[finest["speed_grid"].map(lambda v: isinstance(v, list))] \
        if "speed_grid" in finest else finest.iloc[:0]
    ns = sorted({int(n) for n in finest["n"]})
    models = _models(finest["model"])
    panels = [(f"OpenFOAM {refs[-1].metadata['mesh']['label']}", refs[-1].grid["x"],
               refs[-1].grid["y"], refs[-1].grid["umag"])] if refs else []
    for model in models:
        r = finest[finest["model"] == model].iloc[0]
        if not isinstance(r.get("speed_grid"), list):
            continue
        s = np.array(r["speed_grid"], dtype=float)
        gr = np.array(r["grid"], dtype=float)
        panels.append((f"{model}, n = {int(r['n'])}", gr, gr, s))
    if not panels:
        return []
    fig, axes = plt.subplots(1, len(panels), figsize=(3.3 * len(panels) + 1, 3.5),
                             squeeze=False, layout="constrained")
    levels = np.linspace(0, 1, 21)
    for ax, (title, x, y, s) in zip(axes[0], panels):
        if cylinder:
            s = _reach_the_body(s)
        cs = ax.contourf(x, y, np.clip(np.ma.masked_invalid(s), 0, 1), levels=levels,
                         cmap="jet")
        _body(ax, cylinder)
        ax.set_title(title, fontsize=9)
    fig.colorbar(cs, ax=axes[0].tolist(), shrink=0.85, label="|u| / U0")
    fig_no = "12" if cylinder else "8"
    return [figure_block(fig, out_dir, f"fig_maps_{tag}", f"Velocity amplitude (Figure {fig_no})",
                         "|u| of the finest OpenFOAM reference and of every model "
                         + where_finest(ns) + ", same colour scale (SPH: Shepard "
                         "interpolation on a 51 x 51 grid"
                         + ("; in every panel the grid points just inside the "
                            "cylinder take the mean of their fluid neighbours, so "
                            "that the colours reach the body, which is drawn over "
                            "them" if cylinder else "")
                         + ").")]


def _zoom_window(coord, values, kind):
    v = np.asarray(values, dtype=float)
    c = np.asarray(coord, dtype=float)
    ok = np.isfinite(v)
    k = np.argmin(v[ok]) if kind == "min" else np.argmax(v[ok])
    c0, v0 = c[ok][k], v[ok][k]
    return (c0 - 0.12, c0 + 0.12), (v0 - 0.06, v0 + 0.12)


def _break_gaps(coord, values, gap=0.05):
    """Insert NaN where samples are further apart than ``gap`` (the line crosses the
    body there), so that the plot does not join the two sides."""
    c = np.asarray(coord, dtype=float)
    v = np.asarray(values, dtype=float)
    cut = np.flatnonzero(np.diff(c) > gap) + 1
    return np.insert(c, cut, np.nan), np.insert(v, cut, np.nan)


def _fig_reruns(g, groups, refs, cylinder, re, out_dir, tag):
    """u(0.5, y) around its minimum for every run of each case of ``g`` that has reruns
    in other suites (``groups``: :func:`harness.replicates.replicate_groups`), beside
    Ghia's points and the finest OpenFOAM reference: whether runs differ by noise or as
    a whole profile."""
    from ..openfoam.metrics import line
    from ..reference import GHIA_RE, ghia_profile

    cases = [r for r in g.sort_values(["n", "model"]).itertuples()
             if len(groups.get(getattr(r, "case_id", None), [])) >= 2][:6]
    if not cases:
        return []
    fig, axes = plt.subplots(1, len(cases), figsize=(3.6 * len(cases) + 1, 4.6),
                             layout="constrained", squeeze=False)
    ghia = ghia_profile("u", re) if (re in GHIA_RE and not cylinder) else None
    of = None
    if refs:
        yu, uu, _ = line(refs[-1].profiles, "x=0.5")
        ok = np.isfinite(uu)
        of = (yu[ok], uu[ok], refs[-1].metadata["mesh"]["label"])
    for ax, case in zip(axes[0], cases):
        runs = [q for q in groups[case.case_id]
                if q.get("line_u") is not None and q.get("u_min") is not None]
        colours = plt.cm.viridis(np.linspace(0, 0.85, len(runs)))
        for c, rec in zip(colours, runs):
            ax.plot(np.array(rec["line_u"], dtype=float), rec["line_y"], color=c, lw=1.3,
                    label=f"{rec.get('suite', '')}: u_min {rec['u_min']:.4f}")
        if of:
            ax.plot(of[1], of[0], "k--", lw=1.0, label=f"OpenFOAM {of[2]}")
        if ghia is not None:
            ax.plot(ghia["value"], ghia["coord"], "ks", mfc="white", ms=5,
                    label="Ghia et al. 1982")
        umins = [rec["u_min"] for rec in runs]
        ys = [rec.get("u_min_y", 0.17) for rec in runs]
        ax.set_xlim(min(umins) - 0.03, max(umins) + 0.12)
        ax.set_ylim(float(np.mean(ys)) - 0.15, float(np.mean(ys)) + 0.15)
        ax.set_title(f"{case.model}, dx = {1 / case.n:g}: {len(runs)} runs", fontsize=9)
        ax.set_xlabel("u(0.5, y)")
        ax.set_ylabel("y")
        ax.legend(fontsize=7, loc="lower right")
    return [figure_block(fig, out_dir, f"fig_reruns_{tag}",
                         "Reruns of the same case: u(0.5, y) around its minimum",
                         "Every run of each case that was rerun under another suite's name "
                         "(the first: this suite's record), enlarged around the minimum of u "
                         "along x = 0.5. Smooth curves shifted as a whole mean the runs "
                         "reached different flows, not that the probe is noisy.")]


def _fig_lines(g, refs, cylinder, re, out_dir, tag):
    from ..openfoam.metrics import line
    from ..reference import GHIA_RE, ghia_profile

    finest, ns, suffix = _finest_rows(g)
    fig, axes = plt.subplots(2, 2, figsize=(11, 9), layout="constrained")
    ghia = (ghia_profile("u", re), ghia_profile("v", re)) if (re in GHIA_RE
                                                              and not cylinder) else None
    of = None
    if refs:
        yu, uu, _ = line(refs[-1].profiles, "x=0.5")
        xv, _, vv = line(refs[-1].profiles, "y=0.5")
        ok_u, ok_v = np.isfinite(uu), np.isfinite(vv)
        yu, uu = _break_gaps(yu[ok_u], uu[ok_u])
        xv, vv = _break_gaps(xv[ok_v], vv[ok_v])
        of = (yu, uu, xv, vv, refs[-1].metadata["mesh"]["label"])
    for row in (0, 1):
        au, av = axes[row]
        for model in _models(finest["model"]):
            r = finest[finest["model"] == model].iloc[0]
            st = model_style(model)
            au.plot(np.array(r["line_u"], dtype=float), r["line_y"], color=st["color"],
                    label=model + suffix(model))
            av.plot(r["line_x"], np.array(r["line_v"], dtype=float), color=st["color"],
                    label=model + suffix(model))
        if of:
            au.plot(of[1], of[0], "k--", lw=1.2, label=f"OpenFOAM {of[4]}")
            av.plot(of[2], of[3], "k--", lw=1.2, label=f"OpenFOAM {of[4]}")
        if ghia is not None:
            au.plot(ghia[0]["value"], ghia[0]["coord"], "ks", mfc="white", ms=5,
                    label="Ghia et al. 1982")
            av.plot(ghia[1]["coord"], ghia[1]["value"], "ks", mfc="white", ms=5,
                    label="Ghia et al. 1982")
        au.set_xlabel("u(0.5, y)")
        au.set_ylabel("y")
        av.set_xlabel("x")
        av.set_ylabel("v(x, 0.5)")
    if of:  # the enlarged panels: around OpenFOAM's extremum
        (ylo, yhi), (ulo, uhi) = _zoom_window(of[0], of[1], "min")
        axes[1][0].set_ylim(ylo, yhi)
        axes[1][0].set_xlim(ulo, uhi)
        (xlo, xhi), (vlo, vhi) = _zoom_window(of[2], of[3], "min")
        axes[1][1].set_xlim(xlo, xhi)
        axes[1][1].set_ylim(vlo, vhi)
        axes[1][0].set_title("enlarged: around the minimum of u", fontsize=9)
        axes[1][1].set_title("enlarged: around the minimum of v", fontsize=9)
    axes[0][1].legend(frameon=False, fontsize=8)
    fig_no = "13" if cylinder else "9"
    return [figure_block(fig, out_dir, f"fig_lines_{tag}", f"Centre-line velocities "
                         f"(Figure {fig_no})",
                         "u along x = 0.5 and v along y = 0.5, every model "
                         + where_finest(ns) + ", with the finest OpenFOAM reference"
                         + (" and Ghia et al.'s points (flagged misprints left out)"
                            if ghia is not None else "")
                         + ("; bottom: enlarged where the profiles bend most." if of else
                            "; no OpenFOAM reference, so no enlarged panels."))]


def _two_and_five(x, _pos) -> str:
    """A log axis's minor-tick label at 2 and 5 times a power of ten, else none."""
    if x <= 0:
        return ""
    exp = int(np.floor(np.log10(x) + 1e-9))
    lead = x / 10.0**exp
    return f"{lead:.0f}e{exp}" if round(lead) in (2, 5) and abs(lead - round(lead)) < 1e-6 else ""


def _fig_err(g, refs, cylinder, out_dir, tag):
    key = "err_u_min_of" if cylinder else "err_u_min"
    if key not in g or g[key].isna().all():
        return []
    fig, (ax, ax_u) = plt.subplots(1, 2, figsize=(12, 4.5), layout="constrained")
    for model in _models(g["model"]):
        m = g[g["model"] == model].sort_values("n").dropna(subset=[key])
        st = model_style(model)
        ax.loglog(m["n_fluid"], m[key], "-", marker=st["marker"], color=st["color"],
                  label=model)
        ax_u.semilogx(m["n_fluid"], m["u_min"], "-", marker=st["marker"], color=st["color"],
                      label=model)
    of = _openfoam_errors(refs, cylinder)
    col = "Err vs finest mesh" if cylinder else "Err vs Ghia"
    if not of.empty and of[col].notna().any():
        o = of.dropna(subset=[col])
        ax.loglog(o["cells"], o[col], "k--", marker="D", label="OpenFOAM (cells)")
    if not of.empty:
        ax_u.semilogx(of["cells"], of["u_min"], "k--", marker="D", label="OpenFOAM (cells)")
        extrapolated = _richardson(of["u_min"].to_numpy())
        if extrapolated is not None:
            ax_u.axhline(extrapolated, color="k", ls=":", lw=1,
                         label=f"OpenFOAM, Richardson ({extrapolated:.4f})")
    if not cylinder and "ghia_u_min" in g and g["ghia_u_min"].notna().any():
        ax_u.axhline(float(g["ghia_u_min"].dropna().iloc[0]), color="0.4", lw=1,
                     label="Ghia et al. (1982)")
    ax.set_xlabel("N (fluid particles; OpenFOAM: cells)")
    ax.set_ylabel("Err = |u_min,n - u_min,ref|")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(frameon=False, fontsize=8)
    ax_u.set_xlabel("N (fluid particles; OpenFOAM: cells)")
    ax_u.set_ylabel("u_min on x = 0.5 (signed)")
    ax_u.grid(True, which="both", alpha=0.3)
    for a in (ax, ax_u):
        # matplotlib labels every minor tick of a short log axis, and they collide
        a.xaxis.set_minor_formatter(FuncFormatter(_two_and_five))
    ax_u.legend(frameon=False, fontsize=8)
    fig_no = "14" if cylinder else "10"
    ref_text = ("the finest committed OpenFOAM mesh (OpenFOAM's own points: its coarser "
                "meshes against its finest)" if cylinder else
                "Ghia et al. (1982), u_min of Table I")
    return [figure_block(fig, out_dir, f"fig_err_{tag}", f"Err(u_min) against particle number "
                         f"(Figure {fig_no})",
                         f"Left: Err = |ux_min,n - ux_min,ref| on x = 0.5 against {ref_text}, "
                         "every model, log-log. Right: u_min itself, signed, so a model that "
                         "passes the reference (Err dipping to zero, then rising) is seen as "
                         "such; dotted, OpenFOAM's Richardson extrapolation from its three "
                         "finest meshes, where they converge monotonically.")]


def _richardson(values) -> float | None:
    """The Richardson extrapolation of the last three values of a sequence on meshes
    refined by 2, or None unless they converge monotonically (same-sign differences
    that shrink)."""
    if len(values) < 3:
        return None
    u1, u2, u3 = (float(v) for v in values[-3:])
    d1, d2 = u2 - u1, u3 - u2
    if d1 == 0 or d2 == 0 or np.sign(d1) != np.sign(d2) or abs(d2) >= abs(d1):
        return None
    order = np.log(d1 / d2) / np.log(2.0)
    return u3 + d2 / (2.0 ** order - 1.0)


def _fig_history(g, out_dir, tag):
    finest, ns, suffix = _finest_rows(g)
    if "series_t" not in finest:
        return []
    fig, ax = plt.subplots(figsize=(6.5, 4), layout="constrained")
    for model in _models(finest["model"]):
        r = finest[finest["model"] == model].iloc[0]
        st = model_style(model)
        ax.plot(r["series_t"], r["series_ke"], color=st["color"], label=model + suffix(model))
        if r.get("steady_time") is not None and np.isfinite(r.get("steady_time") or np.nan):
            ax.axvline(r["steady_time"], color=st["color"], ls=":", lw=1)
    ax.set_xlabel("t")
    ax.set_ylabel("kinetic energy")
    ax.legend(frameon=False, fontsize=8)
    crit = finest["steady_criterion"].iloc[0] if "steady_criterion" in finest else ""
    return [figure_block(fig, out_dir, f"fig_history_{tag}", "Kinetic energy against time",
                         f"Every model {where_finest(ns)}; dotted: the time the steady criterion "
                         f"({crit}) was first met, where it was.")]


# ---------------------------------------------------------------- page
def _hugging_note(ns) -> str:
    """The lattice does not conform to the circle: how many fluid particles start
    within 1e-3 of it at each n (they are the ones the safeguard keeps mirroring)."""
    from ..cases.cavity import CYLINDER, cavity_layout

    counts = []
    for n in ns:
        pos, _, wall = cavity_layout(int(n), cylinder=True)
        gap = np.hypot(pos[~wall, 0] - CYLINDER[0], pos[~wall, 1] - CYLINDER[1]) - CYLINDER[2]
        counts.append(f"{int((gap < 1e-3).sum())} at n = {int(n)}")
    return (" With the cylinder the lattice does not conform to the circle; fluid particles "
            "that start within 1e-3 of it (" + ", ".join(counts) + ") are mirrored back by "
            "fractions of that gap on most steps, which is where large counts come from.")


def _failed_text(failed) -> str:
    """One sentence naming the cases of this flow that did not finish, and why."""
    if not failed:
        return ""
    parts = [f"{r.get('model')} at n = {r.get('n')} ({r.get('error', 'no reason recorded')})"
             for r in sorted(failed, key=lambda r: (str(r.get("model")), r.get("n") or 0))]
    return ("Did not finish, so absent from the tables, figures and ranking: "
            + "; ".join(parts) + ".")


def _spread_section(df):
    """Min / median / max over the seeds of each ensemble, and the spread (None
    when no ensemble has two seeds)."""
    # the headline numbers only, four columns per metric; a flow without Ghia (the
    # cylinder) has no Ghia columns, and spread_table skips what a group lacks
    metrics = [("u_min", "u_min"), GHIA_METRICS[0], OF_METRICS[0], GHIA_METRICS[2],
               OF_METRICS[1], OF_METRICS[3]]
    block = spread_table(df, metrics)
    if block is None:
        return None
    block["notes"].append(
        "Each ensemble: the same case started from fluid positions moved by a "
        "round-off-sized amplitude (times dx) with different Halton seeds. A "
        "difference between two runs (two models, two time steps) smaller than this "
        "spread is not resolved by one run of each.")
    return {"id": "spread", "title": "Reproducibility: spread over seeds", "blocks": [block]}


def _defined_cases(suite, df):
    """The suite file's cases as a frame (every case, run or not), so that what is
    a variant does not depend on which cases have finished; the records' frame
    when the file cannot be read."""
    from ..cases.base import case_fields
    from ..suite import SuiteError, load_suite

    path = suite.get("path") if isinstance(suite, dict) else None
    if not path:
        return df
    try:
        cases = load_suite(path).cases
    except (OSError, SuiteError):
        return df
    return pd.DataFrame([case_fields(c) for c in cases]) if cases else df


def _series_note(g, columns) -> str:
    """'wall_pressure_sweeps = 0 at n = 40, 50, ...; 1 at n = 200' for each column."""
    parts = [f"{c} = " + "; ".join(f"{fmt_param(v)} at n = {', '.join(map(str, ns))}"
                                   for v, ns in values_along_n(g, c))
             for c in columns]
    return ("Settings that change along the resolution series (one value per n, so not "
            "a variant to compare at one n): " + ". ".join(parts) + ".")


def _wall_time_note(g) -> str:
    """How the table's wall times were taken, from the records' ``threads`` (the numba
    threads of each case's process; the runner gives a local worker the cores divided
    by the workers, so fewer threads than cores means cases ran side by side)."""
    threads = (sorted({int(t) for t in g["threads"].dropna()}) if "threads" in g
               else [])
    if not threads:
        return ("Wall times are of one process each (the records do not say on how many "
                "threads).")
    each = " or ".join(str(t) for t in threads)
    return (f"Wall times are of one process each, on {each} numba thread(s) per case "
            "(the records' threads); a case with fewer threads than the machine's cores "
            "shared the machine with other cases, so wall times are comparable within a "
            "suite only roughly.")


def _timing_notes(g) -> list[str]:
    """Why a case's timings are blank (a record's ``timing_note``)."""
    if "timing_note" not in g:
        return []
    return [f"No timings for {r.model} at n = {int(r.n)}: {r.timing_note}."
            for r in g.dropna(subset=["timing_note"]).itertuples()]


def _reruns_block(g, metrics, runs, groups=None):
    """A table of the section's cases that have reruns in other suites of the store
    (harness.replicates): each metric's value in each run, and its spread."""
    if runs is None or "case_id" not in g:
        return []
    rows = []
    commits = {cid: ", ".join(str((q.get("provenance") or {}).get("git_commit") or "?")[:7]
                              for q in runs_) for cid, runs_ in (groups or {}).items()}
    for key, label in [("u_min", "u_min")] + metrics[:1] + [m for m in metrics if "rms" in m[0]]:
        by_case = runs(key)
        for r in g.sort_values(["n", "model"]).itertuples():
            vals = by_case.get(r.case_id, [])
            if len(vals) < 2:
                continue
            v = [x for _, x in vals]
            rows.append({"metric": label, "model": r.model, "dx": f"{1 / r.n:g}",
                         "runs (suite: value)": ", ".join(f"{su}: {x:.4g}" for su, x in vals),
                         "commits": commits.get(r.case_id, ""),
                         "min": f"{min(v):.4g}", "median": f"{np.median(v):.4g}",
                         "max": f"{max(v):.4g}",
                         "(max - min) / median": f"{R.spread(v):.0%}"
                         if R.spread(v) is not None else "–"})
    if not rows:
        return []
    return [{"type": "table", "title": "Reruns of these cases in other suites",
             "html": table_html(pd.DataFrame(rows), index=False), "notes": [
                 "The same case (every field equal except the seed and a start moved by at "
                 f"most {R.ROUNDOFF_AMPLITUDE:g} dx) found in other folders of the store, "
                 "e.g. rerun with newer code or from a perturbed lattice; the first value "
                 "is this suite's record, the commits are the runs' in the same order. "
                 "The spread says how far one run's number can be trusted. At the "
                 "resolution the verdict ranks, it takes each model's Err from the median "
                 "u_min of its runs and ties models within the widest (absolute) range of "
                 "u_min over one case's runs there."]}]


def _flow_section(g, cylinder, re, out_dir, failed=(), extra=None, series_settings=(),
                  runs=None, groups=None):
    name = ("Cavity with a cylinder" if cylinder else "Lid-driven cavity") + f", Re = {re:g}"
    for k, v in (extra or {}).items():
        name += f", {k} = {fmt_param(v)}" + (" (CFL step)" if k == "dt" and v == 0 else "")
    tag = slug(name)
    refs = _openfoam_refs(cylinder, int(round(re)))
    metrics = OF_METRICS if cylinder else GHIA_METRICS + OF_METRICS
    blocks = []
    if int(round(re)) == 100 and not cylinder:
        blocks.append({"type": "text", "text": PEER_RE100})
    table = _metric_table(g, metrics)
    moving = [c for c in series_settings if g[c].map(repr).nunique() > 1]
    if table is not None:
        ref_note = (f"OpenFOAM metrics against {g['openfoam_ref'].dropna().iloc[0]}."
                    if "openfoam_ref" in g and g["openfoam_ref"].notna().any()
                    else "No OpenFOAM reference for this flow is committed.")
        blocks.append({"type": "table", "title": f"{name}: each model against resolution",
                       "html": table_html(table), "notes": [
                           "Err and RMS deviations in units of U0; Ghia's wall points and "
                           "flagged misprints are left out. " + ref_note,
                           "Wall reflections: fluid particles mirrored back across a wall "
                           "line by the kinematic safeguard (see harness.cases.cavity)."
                           + (_hugging_note(sorted(g["n"].unique())) if cylinder else ""),
                           _wall_time_note(g)] + ([_series_note(g, moving)] if moving else [])
                          + _timing_notes(g)})
    orders = orders_block(g, metrics, "Convergence orders")
    if orders:
        blocks.append(orders)
    of = _openfoam_errors(refs, cylinder)
    if not of.empty:
        blocks.append({"type": "table", "title": "OpenFOAM (icoFoam) at its meshes",
                       "html": table_html(of, index=False), "notes": [
                           "From the committed references' metadata; steady-state runs."]})
    if "steady_time" in g:
        met = g["steady_time"].notna()
        crit = g["steady_criterion"].dropna().iloc[0] if "steady_criterion" in g else ""
        blocks.append({"type": "text", "text": (
            f"Steady-state criterion ({crit}): met in {int(met.sum())} of {len(g)} cases "
            f"by t_end = {g['t_end'].max():g}" + (
                "; the records are the state at t_end, as in the paper (t = 40)."
                if not met.all() else ".") )})
    blocks += _verdict(g, cylinder, metrics, re, runs)
    blocks += _reruns_block(g, metrics, runs, groups)
    if failed:
        blocks.append({"type": "verdict", "text": _failed_text(failed)})
    figs = (_fig_vectors(g, cylinder, out_dir, tag) + _fig_maps(g, refs, cylinder, out_dir, tag)
            + _fig_lines(g, refs, cylinder, int(round(re)), out_dir, tag)
            + _fig_err(g, refs, cylinder, out_dir, tag) + _fig_history(g, out_dir, tag)
            + (_fig_reruns(g, groups, refs, cylinder, int(round(re)), out_dir, tag)
               if groups else []))
    return {"id": tag, "title": name, "blocks": blocks + figs}


def build(suite: dict, records: list[dict], gates: list[dict], out_dir):
    from pathlib import Path

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    clear_figures(out_dir)
    df = A.records_frame(records)
    replicates = suite.get("replicates") or []

    def runs(metric):
        return R.replicate_runs(records, replicates, "cavity", metric)

    groups = R.replicate_groups(records, replicates, "cavity") if replicates else {}

    sections = []
    if df.empty:
        sections.append({"id": "results", "title": "Results", "blocks": [
            {"type": "missing", "text": "No successful records."}]})
    else:
        if "cylinder" not in df:
            df["cylinder"] = False
        # parameters other than model and n that vary get a section each, unless they
        # never vary at one n: then they are settings of the resolution series (the
        # cylinder's wall-pressure sweep at dx = 0.005 only), noted, not split on
        variants = [c for c in varied_params(df) if c not in ("re", "cylinder")]
        defined = _defined_cases(suite, df)
        per_n = [c for c in variants if c != "seed" and c in defined
                 and fixed_per_n(defined, c)]
        variants = [c for c in variants if c not in per_n]
        if "seed" in variants:
            # an ensemble over seeds: its spread is the result; the figures show one
            # seed of each ensemble (the smallest), not a section per seed
            spread = _spread_section(df)
            if spread:
                sections.append(spread)
            keys = ensemble_keys(df)
            df = df[df["seed"] == df.groupby(keys, dropna=False)["seed"].transform("min")]
            variants.remove("seed")
        for key, g in df.groupby(["cylinder", "re"] + variants, dropna=False):
            cyl, re, *vals = key
            extra = dict(zip(variants, vals))
            failed = [r for r in records if r.get("status") != "ok"
                      and bool(r.get("cylinder", False)) == bool(cyl) and r.get("re") == re
                      and all(r.get(k) == v for k, v in extra.items())]
            sections.append(_flow_section(g, bool(cyl), float(re), out_dir, failed, extra,
                                          series_settings=per_n, runs=runs,
                                          groups=groups))
    return write_page(out_dir, suite, records, gates, sections)
