"""Reports of the ISPH verification flows: Taylor-Green, Poiseuille, Couette, hydrostatic.

Tables of each model's errors and wall time against resolution, convergence
orders, and figures (decay curves, profiles against the exact solution,
error against resolution).  Every number comes from the records.
"""
from __future__ import annotations

import textwrap
from pathlib import Path

import matplotlib
import matplotlib.ticker

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402

from .. import analysis as A  # noqa: E402
from .common import (  # noqa: E402
    clear_figures, ensemble_keys, figure_block, finest_each, fixed_per_n, fmt_param,
    orders_block, series_blocks, spread_table, table_html, varied_params, where_finest,
    write_page)
from .figures import model_style  # noqa: E402

#: per kind: (metric, label) pairs tabulated and plotted against n
METRICS = {
    "taylor_green": [("decay_rate_error", "decay-rate error |b_fit/b - 1|"),
                     ("l1_velocity_error", "L1 velocity error at t_end")],
    "poiseuille": [("err_rel_l2_t0p1", "rel. L2 error of u at t = 0.1"),
                   ("err_rel_l2_t0p2", "rel. L2 error of u at t = 0.2"),
                   ("err_rel_l2_steady", "rel. L2 error of u at t = 1 (steady)"),
                   ("u_centre_error_steady", "steady centre-line velocity error")],
    "hydrostatic": [("pressure_error_max", "max |p - p_exact| / (rho g H)"),
                    ("pressure_error_rms", "RMS |p - p_exact| / (rho g H)"),
                    ("spurious_velocity", "max |u| / sqrt(g H)")],
}
METRICS["couette"] = METRICS["poiseuille"]
TITLES = {"taylor_green": "Taylor-Green vortex",
          "poiseuille": "Poiseuille flow",
          "couette": "Couette start-up", "hydrostatic": "Hydrostatic tank"}
#: peer numbers to print beside ours (measured with PySPH, see the ISPH issue)
PEERS = {"taylor_green": "PySPH's ISPH scheme (shifting every step): 50^2 decay-rate "
                         "error 0.7 %, L1 3.0 %, 11 s; 100^2 0.2 %, 0.47 %, 148 s."}


#: per kind: signed diagnostics tabulated beside the metrics, not plotted or fitted
#: (a signed error changes sign along n; see harness.cases.taylor_green)
DIAGNOSTICS = {
    "taylor_green": [("decay_rate_error_signed", "decay-rate error b_fit/b - 1 (signed)"),
                     ("decay_rate_error_late",
                      "the same fitted over t >= t_end / 2 only (signed; records "
                      "before 2026-12-22: from their stored 200-point series)"),
                     ("decay_rate_error_time",
                      "of the signed error, the projection's first-order time error "
                      "(closed form: the impulse at r*, not the move's midpoint)"),
                     ("amplitude_error_final", "amplitude error at t_end (signed)"),
                     ("l1_residual_error_final", "L1 error beside the amplitude at t_end"),
                     ("viscous_term_error_final",
                      "viscous-term error on the final particles (signed)")],
}


EXTRA = [("solver_wall_s", "solver wall time (s)"), ("time_per_step_s", "time per step (s)"),
         ("time_cpu_per_step_s", "CPU per step (s)"),
         ("shift_number", "shift diffusion number A U dt / h"),
         ("shift_clipped_mean", "fraction of shifts at the clip")]


def _derived(df, kind):
    """Diagnostics that follow from a record's fields, filled in for records written
    before they were recorded: the signed decay-rate error, and its fit over the second
    half of the run from the record's (thinned) kinetic-energy series; and the
    part of the signed error that is the projection's first-order time error, from
    the record's step, Re, pressure_theta (1 before the field) and series times
    (harness.cases.taylor_green.decay_rate_time_error)."""
    if kind != "taylor_green" or "decay_rate" not in df:
        return df
    from ..cases.taylor_green import decay_rate_error, decay_rate_time_error

    df = df.copy()
    df["decay_rate_error_signed"] = df["decay_rate"] / df["decay_rate_exact"] - 1.0
    late = df.get("decay_rate_error_late", pd.Series(np.nan, index=df.index))
    todo = late.isna() & df.get("series_t", pd.Series(None, index=df.index)).notna()
    for i in df.index[todo]:
        late[i] = decay_rate_error(df.at[i, "series_t"], df.at[i, "series_ke"],
                                   df.at[i, "re"], 0.5 * df.at[i, "t_end"])
    df["decay_rate_error_late"] = late
    timed = pd.Series(np.nan, index=df.index)
    if "series_t" in df and "dt_used" in df:
        theta = df.get("pressure_theta", pd.Series(1.0, index=df.index)).fillna(1.0)
        for i in df.index[df["series_t"].notna() & df["dt_used"].notna()]:
            timed[i] = decay_rate_time_error(df.at[i, "series_t"], df.at[i, "dt_used"],
                                             df.at[i, "re"], theta[i])
    df["decay_rate_error_time"] = timed
    return df


def _columns(kind):
    """(column, label) of a kind's tables: its metrics, diagnostics, then EXTRA."""
    return METRICS[kind] + DIAGNOSTICS.get(kind, []) + EXTRA


def _study_table(df, kind, group_cols):
    """Parameters varied: one row per case, one column per metric."""
    several = df["model"].nunique() > 1
    index = [c for c in ["n"] + (["model"] if several else []) + group_cols if c in df]
    cols = [(m, name) for m, name in _columns(kind) if m in df and df[m].notna().any()]
    table = df.sort_values(index)
    labels = [table[c].map(fmt_param) for c in index]
    table = table.set_index(labels)[[m for m, _ in cols]]
    table.columns = [name for _, name in cols]
    who = "every case" if several else df["model"].iloc[0]
    notes = ["dt = 0: the step from the CFL and viscous limits."] if "dt" in index else []
    return [{"type": "table", "title": f"{who}: one row per case",
             "html": table_html(table), "notes": notes}]


def _tables(df, kind):
    blocks = []
    group_cols = varied_params(df)
    if ensemble_keys(df):
        # an ensemble study: a section per seed would hide the point, the spread
        spread = spread_table(df, METRICS[kind])
        return ([spread] if spread else []) + _study_table(df, kind, group_cols)
    if group_cols and df["model"].nunique() == 1:
        return _study_table(df, kind, group_cols)
    for label, g in series_blocks(df, group_cols):
        cols = {}
        for metric, name in _columns(kind):
            if metric in g and g[metric].notna().any():
                cols[name] = g.pivot_table(index="n", columns="model", values=metric,
                                           aggfunc="first")
        if not cols:
            continue
        table = pd.concat(cols, axis=1)
        blocks.append({"type": "table", "title": label or "all cases",
                       "html": table_html(table), "notes": []})
        orders = orders_block(g, METRICS[kind], f"Convergence orders ({label or 'all'})")
        if orders:
            blocks.append(orders)
        best = _best(g, METRICS[kind][0][0])
        if best:
            blocks.append({"type": "verdict", "text": best + (f" {label}." if label else "")})
    return blocks


def _best(g, metric):
    """The ranking at the finest n among those where the most models have a value
    (while a suite's finest cases run, a ranking there would leave models out), with
    the models tied within :data:`.ranking.TIE` of the best (:func:`.ranking.rank_at`,
    which the index's table uses too)."""
    from .ranking import TIE, rank_at, ranking_text

    if metric not in g or g.empty:
        return ""
    ranked = rank_at(g, metric)
    if ranked is None:
        return ""
    n, at, tied, missing = ranked
    where = ("At the finest resolution" if n == g["n"].max()
             else "At the finest resolution with every model's result")
    text = (f"{where} (n = {n}), by {metric}, best first: "
            + ranking_text(at, metric, missing) + ".")
    if len(tied) > 1:
        text += (f" {', '.join(tied)} are within {TIE:.0%} of the best, the spread of one "
                 "run over round-off-sized changes of the start: not ranked.")
    return text


#: line styles of the variant combinations (colour and marker are the model's);
#: past the eighth combination they repeat with a thicker line
LINE_STYLES = ["-", "--", ":", "-.", (0, (5, 1)), (0, (3, 1, 1, 1)), (0, (1, 3)),
               (0, (6, 2, 1, 2, 1, 2))]


def _key(values) -> tuple:
    """A hashable, comparable key of one combination of parameter values: numpy
    scalars as Python ones (pandas 2 groupby keys are numpy scalars), NaN == NaN."""
    return tuple(repr(v.item() if isinstance(v, np.generic) else v) for v in values)


def _variant_lines(df, variant):
    """The distinct combinations of the ``variant`` columns' values (one row of
    values each, sorted) and a function giving a combination's (ls, lw)."""
    first = {}
    for k in df[variant].itertuples(index=False) if variant else []:
        first.setdefault(_key(k), tuple(k))
    keys = sorted(first)

    def style(rest):
        return _nth_style(keys.index(_key(rest))) if rest else ("-", 1.5)
    return [first[k] for k in keys], style


def _nth_style(i):
    """(ls, lw) of the i-th variant line: LINE_STYLES, thicker on each repeat."""
    return LINE_STYLES[i % len(LINE_STYLES)], 1.5 + 1.2 * (i // len(LINE_STYLES))


def _legend(ax, models, lines):
    """One legend entry per model (colour, marker) and one per line style,
    ``lines`` = [(label, (ls, lw)), ...], instead of one per line."""
    from matplotlib.lines import Line2D

    handles = []
    for model in sorted(models):
        st = model_style(model)
        handles.append(Line2D([], [], color=st["color"], marker=st["marker"], ls="none",
                              label=model))
    for label, (ls, lw) in lines:
        handles.append(Line2D([], [], color="0.3", ls=ls, lw=lw, label=label))
    ax.legend(handles=handles, loc="center left", bbox_to_anchor=(1.02, 0.5),
              frameon=False, fontsize=8, handlelength=3)


def _variant_legend(df, variant, style):
    """The legend lines of the combinations of ``variant`` values in ``df``."""
    combos, _ = _variant_lines(df, variant)
    return [(", ".join(f"{c} = {fmt_param(v)}" for c, v in zip(variant, rest)), style(rest))
            for rest in combos]


#: solver options that get a row of panels each in the error-against-resolution
#: figure (the scheme compared), so the line styles are left to the flow's own
#: parameters (start, dt, ...)
FACETS = ("wall_pressure_sweeps", "wall_prediction", "wall_pressure", "wall_ghost", "divergence")


def _panel_title(name, where):
    """The metric's name over its facet values, wrapped to the panel's width (three
    facets on one line ran into the next panel's title)."""
    return name + ("\n" + textwrap.fill(where, 44) if where else "")


def _facet_rows(df, variant):
    """Split ``variant`` into the FACETS options that vary and the rest; the
    records of each combination of the facets, with its title ("" without)."""
    facets = [c for c in variant if c in FACETS]
    rest = [c for c in variant if c not in facets]
    if not facets:
        return facets, rest, [("", df)]
    rows = []
    for key, g in df.groupby(facets, dropna=False):
        key = key if isinstance(key, tuple) else (key,)
        rows.append((", ".join(f"{c} = {fmt_param(v)}" for c, v in zip(facets, key)), g))
    return facets, rest, rows


def _facet_figure(rows, metrics):
    """A row of panels per facet row, one column per metric, one y scale per column."""
    return plt.subplots(len(rows), len(metrics),
                        figsize=(4.2 * len(metrics) + 1.5, 3.8 * len(rows)),
                        squeeze=False, layout="constrained", sharey="col")


def _facet_text(facets) -> str:
    return (" One row of panels per value of " + ", ".join(facets) +
            " (same axes in every row)." if facets else "")


def _error_vs_n(df, kind, out_dir):
    if df["n"].nunique() < 2:
        return []  # a study at one resolution: its tables and dt figure say it
    metrics = METRICS[kind]
    facets, variant, rows = _facet_rows(df, [c for c in varied_params(df) if c != "seed"])
    fig, axes = _facet_figure(rows, metrics)
    ensembles = ensemble_keys(df) is not None
    # one line per model and series (common.series_blocks: a setting that changes with
    # n, such as a fixed step per n, is one line, not a point per value)
    blocks = [series_blocks(part, variant, fmt=fmt_param) for _, part in rows]
    labels = sorted({label for row_blocks in blocks for label, _ in row_blocks})

    def style(label):
        return _nth_style(labels.index(label)) if variant else ("-", 1.5)

    for row, (where, part), row_blocks in zip(axes, rows, blocks):
        for ax, (metric, name) in zip(row, metrics):
            for (label, g), (model, m) in ((b, mg) for b in row_blocks
                                           for mg in b[1].groupby("model")):
                st = model_style(model)
                by_n = m.groupby("n")[metric]
                med = by_n.median().clip(lower=1e-16)
                ls, lw = style(label)
                ax.loglog(med.index, med.to_numpy(), ls=ls, lw=lw, marker=st["marker"],
                          color=st["color"])
                if ensembles:
                    lo, hi = by_n.min().clip(lower=1e-16), by_n.max().clip(lower=1e-16)
                    ax.vlines(med.index, lo.to_numpy(), hi.to_numpy(), color=st["color"],
                              alpha=0.6)
            ax.set_xticks(sorted(df["n"].unique()))
            ax.xaxis.set_major_formatter(matplotlib.ticker.ScalarFormatter())
            ax.xaxis.set_minor_formatter(matplotlib.ticker.NullFormatter())
            ax.set_xlabel("n (particles per unit length)")
            ax.set_title(_panel_title(name, where), fontsize=9)
            ax.grid(True, which="both", alpha=0.3)
        _legend(row[-1], part["model"].unique(),
                [(label, style(label)) for label, _ in row_blocks] if variant else [])
    fig.suptitle(f"{TITLES[kind]}: errors against resolution")
    return [figure_block(fig, out_dir, "fig_errors", "Errors against resolution",
                         "Each error measure against the number of particles per unit "
                         "length, log-log; colour and marker: the model, line style: the "
                         "values of the varied parameters (legend). With seeds varied, the "
                         "line is the median over the seeds and the bar their range."
                         + _facet_text(facets))]


def _error_vs_dt(df, kind, out_dir):
    """With dt varied: each error against the step actually used, one line per
    (model, n, other parameters), so a time-step dependence is seen at once; a
    row of panels per value of the FACETS options."""
    variant = varied_params(df)
    if "dt" not in variant or "dt_used" not in df:
        return []
    metrics = METRICS[kind]
    facets, others, rows = _facet_rows(
        df, (["n"] if df["n"].nunique() > 1 else []) +
        [c for c in variant if c not in ("dt", "model", "n")])
    _, style = _variant_lines(df, others)
    fig, axes = _facet_figure(rows, metrics)
    for row, (where, part) in zip(axes, rows):
        drawn = []
        for ax, (metric, name) in zip(row, metrics):
            for (model, *rest), g in part.groupby(["model"] + others, dropna=False):
                g = g.sort_values("dt_used")
                if g[metric].notna().sum() < 2:
                    continue
                st = model_style(model)
                ls, lw = style(rest)
                ax.loglog(g["dt_used"], g[metric].clip(lower=1e-16), ls=ls, lw=lw,
                          marker=st["marker"], color=st["color"])
                drawn.append(g)
            ax.xaxis.set_minor_formatter(matplotlib.ticker.NullFormatter())
            ax.set_xlabel("time step used")
            ax.set_title(_panel_title(name, where), fontsize=9)
            ax.grid(True, which="both", alpha=0.3)
        if drawn:
            drawn = pd.concat(drawn)
            _legend(row[-1], drawn["model"].unique(), _variant_legend(drawn, others, style))
    fig.suptitle(f"{TITLES[kind]}: errors against the time step")
    return [figure_block(fig, out_dir, "fig_errors_dt", "Errors against the time step",
                         "Each error measure against the step used (a case with dt = 0 "
                         "at its CFL/viscous step), log-log; colour and marker: the model, "
                         "line style: the other varied parameters (legend). A converged "
                         "scheme flattens out as dt falls." + _facet_text(facets))]


def _curves(df, kind, out_dir):
    # a setting that changes only with n (a fixed step per n) is not a variant: with
    # it as a key every n would count as its own finest
    variants = [c for c in varied_params(df) if not fixed_per_n(df, c)]
    finest, ns = finest_each(df, ["model"] + variants)
    where = where_finest(ns)
    if kind == "taylor_green" and "series_t" in finest:
        fig, (ax, ax_r) = plt.subplots(1, 2, figsize=(12, 4), layout="constrained")
        shown, labelled = False, set()
        variant = [c for c in varied_params(finest) if c != "seed" and c in variants]
        # curves at several n (variants, or seeds, not all run at the finest n yet):
        # n gets a line style and a label too
        variant += ["n"] if finest["n"].nunique() > 1 else []
        _, style = _variant_lines(finest, variant)
        for _, r in finest.iterrows():
            st = model_style(r["model"])
            values = [r[c] for c in variant]
            ls, lw = style(values)
            label = ", ".join([r["model"]] + [f"{c} = {fmt_param(v)}"
                                             for c, v in zip(variant, values)])
            # an ensemble's seeds share one legend entry
            label, labelled = (None if label in labelled else label), labelled | {label}
            ax.semilogy(r["series_t"], r["series_ke"], color=st["color"], ls=ls, lw=lw,
                        label=label)
            ratio = 50.0 * np.log(np.asarray(r["series_ke"]) / np.asarray(r["series_ke_exact"]))
            ax_r.plot(r["series_t"], ratio, color=st["color"], ls=ls, lw=lw, label=label)
            if not shown:
                ax.semilogy(r["series_t"], r["series_ke_exact"], "k:", lw=2,
                            label="exact e^{2bt}")
                shown = True
        ax.set_xlabel("t")
        ax.set_ylabel("kinetic energy")
        if len(labelled) > 6:
            # many variants: below both panels, where it hides no curve
            fig.legend(*ax.get_legend_handles_labels(), loc="outside lower center",
                       ncols=3, frameon=False, fontsize=8)
        else:
            ax.legend(frameon=False, fontsize=8)
        ax_r.axhline(0.0, color="k", lw=0.8)
        ax_r.set_xlabel("t")
        ax_r.set_ylabel("ln(KE / KE_exact) / 2  (%)")
        return [figure_block(fig, out_dir, "fig_decay", "Kinetic-energy decay",
                             f"Left: kinetic energy against time, each model {where}, "
                             "against the exact decay e^{2bt}, b = -8 pi^2/Re. Right: "
                             "half the log of their ratio, in per cent: the vortex's "
                             "amplitude error where the energy beside the mode is small "
                             "(docs/verification-flows.md: from the lattice at h = 1.3 dx "
                             "it is not, briefly, at the break-up near t = 0.1-0.15). "
                             "The decay-rate metric is the least-squares slope of the "
                             "left-hand curve over the whole run, so it averages over "
                             "the phases this panel shows. Where the curves are at "
                             "several n, the coarser ones are of cases (seeds, variants) "
                             "not run at the finest n.")]
    if kind in ("poiseuille", "couette"):
        tags = [("t0p1", "t = 0.1"), ("t0p2", "t = 0.2"), ("t1", "t = 1")]
        fig, axes = plt.subplots(1, 4, figsize=(15, 3.8), sharey=True, layout="constrained")
        from ..cases.channel import couette, poiseuille
        exact = poiseuille if kind == "poiseuille" else couette
        yy = np.linspace(0, 1, 101)
        for ax, model in zip(axes, ["VISC-01", "VISC-02", "VISC-03", "VISC-04"]):
            r = finest[finest["model"] == model]
            if r.empty:
                ax.set_visible(False)
                continue
            r = r.iloc[0]
            for tag, lab in tags:
                st = model_style(model)
                ax.plot(r[f"profile_u_{tag}"], r[f"profile_y_{tag}"], ".", ms=3,
                        color=st["color"])
                t = float(lab.split("= ")[1])
                ax.plot(exact(yy, t), yy, "k-", lw=0.8)
            ax.set_title(f"{model}, n = {int(r['n'])}")
            ax.set_xlabel("u")
        axes[0].set_ylabel("y")
        return [figure_block(fig, out_dir, "fig_profiles", "Velocity profiles",
                             "Particle velocities u_x against y (dots) at t = 0.1, 0.2 and 1 "
                             f"with the series solution (lines), each model {where}. The series "
                             "is evaluated by harness.cases.channel for the plot only.")]
    if kind == "hydrostatic" and "profile_p" in finest:
        fig, ax = plt.subplots(figsize=(6, 4), layout="constrained")
        labelled = set()
        for i, r in enumerate(finest.itertuples()):
            st = model_style(r.model)
            ax.plot(r.profile_p, r.profile_y, ".", ms=3, color=st["color"],
                    label=None if r.model in labelled else r.model)
            labelled.add(r.model)
            if i == 0:
                ax.plot(r.profile_p_exact, r.profile_y, "k-", label="rho g (mean y - y)")
        ax.set_xlabel("p - mean(p)")
        ax.set_ylabel("y")
        ax.legend(frameon=False, fontsize=8)
        return [figure_block(fig, out_dir, "fig_pressure", "Pressure against depth",
                             "Fluid-particle pressure (mean removed) against height at t_end, "
                             f"every case {where} overlaid (one colour per model), with "
                             "the hydrostatic line.")]
    return []


def build(suite: dict, records: list[dict], gates: list[dict], out_dir) -> Path:
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    clear_figures(out_dir)
    kind = suite["kind"]
    df = _derived(A.records_frame(records), kind)
    blocks = []
    if kind in PEERS:
        blocks.append({"type": "text", "text": "Peer to beat: " + PEERS[kind]})
    if df.empty:
        blocks.append({"type": "missing", "text": "No successful records."})
        figs = []
    else:
        blocks += _tables(df, kind)
        figs = (_error_vs_dt(df, kind, out_dir) + _error_vs_n(df, kind, out_dir)
                + _curves(df, kind, out_dir))
    sections = [{"id": "results", "title": TITLES[kind], "blocks": blocks},
                {"id": "figures", "title": "Figures", "blocks": figs}]
    return write_page(out_dir, suite, records, gates, sections)
