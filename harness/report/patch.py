"""The report of a patch-test suite (Section 4 of Zheng, Ma & Shao 2018).

Every number comes from the case records or from the paper's tables
(:func:`harness.reference.paper_table`); the only derived quantities are
ratios, geometric means, rankings and the least-squares slopes of
:mod:`harness.analysis`.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from .. import analysis as A
from ..reference import paper_table
from . import figures as F
from .common import clear_figures, figure_block, geo_mean, table_html, write_page

PAPER_MODELS = ("VISC-01", "VISC-02", "VISC-03", "VISC-04")
TIE = 0.01  # models whose geometric means agree within 1 % are called tied

# What the paper's text says about each table (Sections 4.1-4.3).
CLAIMS = {
    1: dict(best={"VISC-03", "VISC-04"}, worst={"VISC-01"},
            text="VISC-03 and VISC-04 most accurate (equal), VISC-01 least accurate, "
                 "VISC-02 in between"),
    2: dict(best={"VISC-03"}, worst={"VISC-01", "VISC-04"},
            text="VISC-03 most accurate, VISC-01 and VISC-04 least accurate, VISC-02 in between"),
    3: dict(best={"VISC-02"}, worst={"VISC-03"},
            text="VISC-02 cheapest, VISC-03 dearest, VISC-01 a little dearer than VISC-02 "
                 "and much cheaper than VISC-04"),
}
ORDER_CLAIMS = {
    "uniform": "VISC-01 and VISC-02 around first order, VISC-03 and VISC-04 second order "
               "(the paper's k, i.e. in N)",
    "disordered": "VISC-03 near first order, the other three models below it",
}
LAYOUT_TITLE = {"uniform": "uniform particles", "disordered": "disordered particles"}
PANEL_TITLE = {"uniform": "Uniform particles", "disordered": "Disordered particles (amplitude 1)"}
LAYOUT_ORDER = {"uniform": 0, "disordered": 1}
OTHER_NORMS = ("err_mean_rel", "err_rel_l2", "err_rel_linf")


# ---------------------------------------------------------------- selections
def _mode(series: pd.Series):
    m = series.dropna().mode()
    return m.iloc[0] if len(m) else None


def _models(models) -> list[str]:
    return F._models(models)


def main_selection(df: pd.DataFrame) -> tuple[pd.DataFrame, dict]:
    """The records of the paper's setting, one per (model, layout, n).

    Cubic kernel, padded boundary, 2D, h/dx = the most common value among the
    records, uniform layout or disordered with amplitude 1 (and the most common
    seed and eta factor, should several be present).
    """
    if df.empty or "h_factor" not in df:
        return df.iloc[0:0], {}
    h = float(_mode(df["h_factor"]))
    base = A.select(df, dict(kernel="cubic", boundary="padded", dim=2))
    base = base[np.isclose(base["h_factor"].astype(float), h)]
    amp1 = np.isclose(base["amplitude"].astype(float), 1.0)
    base = base[(base["layout"] == "uniform") | ((base["layout"] == "disordered") & amp1)]
    info = {"h_factor": h}
    for col in ("eta_factor", "seed"):
        if col in base and base[col].nunique() > 1:
            keep = _mode(base[col])
            base = base[base[col] == keep]
            info[col] = keep
    base = base.drop_duplicates(subset=["model", "layout", "n"], keep="last")
    return base, info


def _common_n(df: pd.DataFrame, models) -> list[int]:
    sets = [set(df.loc[df["model"] == m, "n"]) for m in models]
    return sorted(set.intersection(*sets)) if sets else []


def _paper_long(number: int) -> pd.DataFrame:
    p = paper_table(number).copy()
    p["N"] = p["n"].astype(float) ** 2
    return p


# ---------------------------------------------------------------- verdicts
def _fmt_rank(gm: dict, order: list[str]) -> str:
    return " < ".join(f"{m} ({gm[m]:.2e})" for m in order)


def _tied_with(gm: dict, order: list[str], end: int) -> list[str]:
    ref = gm[order[end]]
    return [m for m in order if abs(gm[m] / ref - 1.0) <= TIE]


def ranking_sentences(ours: pd.DataFrame, paper: pd.DataFrame, metric: str, number: int,
                      what: str) -> list[str]:
    """Which model ranks first/last in ours and in the paper's table, and the paper's claim."""
    models = [m for m in _models(ours["model"]) if m in PAPER_MODELS]
    ns = _common_n(ours, models)
    if len(models) < 2 or not ns:
        return [f"Too few of the paper's models/resolutions to rank {what}."]
    d = ours[ours["model"].isin(models) & ours["n"].isin(ns)]
    order = A.ranking(d, metric)
    gm = {m: geo_mean(d.loc[d["model"] == m, metric]) for m in order}
    out = [f"Ours, geometric mean of {what} over n = {', '.join(map(str, ns))} "
           f"(the resolutions present for every model), best first: {_fmt_rank(gm, order)}."]
    p = paper[paper["model"].isin(models) & paper["n"].isin(ns)].rename(columns={"value": metric})
    if len(p):
        porder = A.ranking(p, metric)
        pgm = {m: geo_mean(p.loc[p["model"] == m, metric]) for m in porder}
        out.append(f"Paper, Table {number} as printed, same resolutions: "
                   f"{_fmt_rank(pgm, porder)}.")
    claim = CLAIMS[number]
    good, bad = ("cheapest", "dearest") if number == 3 else ("best", "worst")
    best, worst = _tied_with(gm, order, 0), _tied_with(gm, order, -1)
    best_ok = order[0] in claim["best"]
    worst_ok = order[-1] in claim["worst"]
    tie_txt = lambda s: " and ".join(s) + (" (tied within 1 %)" if len(s) > 1 else "")  # noqa: E731
    out.append(
        f"The paper's text says: {claim['text']}. Our {good} is {tie_txt(best)}, which "
        f"{'agrees' if best_ok else 'does not agree'} with the paper's {good} "
        f"({' = '.join(sorted(claim['best']))}); our {bad} is {tie_txt(worst)}, which "
        f"{'agrees' if worst_ok else 'does not agree'} with the paper's {bad} "
        f"({' / '.join(sorted(claim['worst']))}).")
    if len(claim["best"]) == 2 and claim["best"] <= set(gm):
        a, b = sorted(claim["best"])
        out.append(f"The paper has {a} and {b} equal; our geometric-mean ratio "
                   f"{b}/{a} is {gm[b] / gm[a]:.4f}.")
    return out


def ratio_sentence(ours: pd.DataFrame, paper: pd.DataFrame, metric: str, what: str) -> str:
    """Geometric-mean ratio ours/paper over the cells both have (annotated cells excluded)."""
    m = ours[["model", "n", metric]].merge(paper[["model", "n", "value", "note"]],
                                           on=["model", "n"])
    noted = m[m["note"].astype(str) != ""]
    m = m[m["note"].astype(str) == ""]
    if m.empty:
        return f"No (model, n) cell is present in both our records and the paper's table for {what}."
    m = m.assign(ratio=m[metric] / m["value"])
    per = {k: geo_mean(g["ratio"]) for k, g in m.groupby("model")}
    txt = (f"Distance from the paper ({what}): over {len(m)} common cells the geometric-mean "
           f"ratio ours/paper is {geo_mean(m['ratio']):.2e} (from {m['ratio'].min():.2e} to "
           f"{m['ratio'].max():.2e}); per model: "
           + ", ".join(f"{k} {v:.2e}" for k, v in sorted(per.items())) + ".")
    if len(noted):
        txt += (" Excluded as annotated in the reference data: "
                + ", ".join(f"{r.model} n={r.n}" for r in noted.itertuples()) + ".")
    return txt


# ---------------------------------------------------------------- tables
def _side_table(ours: pd.DataFrame, paper: pd.DataFrame, metric: str) -> pd.DataFrame:
    t = A.side_by_side(ours[["n", "model", metric]], paper, metric)
    t.index.name = "n"
    t.columns.names = ["model", ""]
    return t


def _note_lines(paper: pd.DataFrame, number: int) -> list[str]:
    return [f"Paper Table {number}, {r.model} at n = {r.n}: {r.note}"
            for r in paper[paper["note"].astype(str) != ""].itertuples()]


def error_table_blocks(ours: pd.DataFrame, number: int, layout: str, used: set) -> list[dict]:
    paper = _paper_long(number)
    title = (f"Table {number} — Eq. 21 mean error, {LAYOUT_TITLE[layout]}: ours beside "
             f"Zheng et al. (2018) Table {number}")
    if ours.empty:
        return [{"type": "heading", "text": title},
                {"type": "missing", "text": f"No ok records of the main selection with layout "
                                            f"{layout!r}: Table {number} cannot be compared."}]
    used.update(ours["case_id"])
    extra = sorted(set(ours["n"]) - set(paper["n"]))
    notes = _note_lines(paper, number)
    notes.append("Eq. 21 as printed: mean |num − exact| / |num|, normalised by the numerical "
                 "value. 'ours/paper' > 1 means our error is larger.")
    if extra:
        notes.append(f"{'Resolutions' if len(extra) > 1 else 'Resolution'} n = "
                     f"{', '.join(map(str, extra))}: ours only (the paper stops at n = "
                     f"{max(paper['n'])}), so the paper columns are empty.")
    blocks = [{"type": "heading", "text": title},
              {"type": "table", "title": "", "html": table_html(_side_table(ours, paper, "err_eq21")),
               "notes": notes}]
    for s in ranking_sentences(ours, paper, "err_eq21", number, "the Eq. 21 error"):
        blocks.append({"type": "verdict", "text": s})
    blocks.append({"type": "verdict",
                   "text": ratio_sentence(ours, paper, "err_eq21", f"Table {number}")})
    return blocks


def time_table_blocks(ours: pd.DataFrame, suite: dict, used: set) -> list[dict]:
    paper = _paper_long(3)
    title = ("Table 3 — CPU time of one operator evaluation, disordered particles: ours beside "
             "Zheng et al. (2018) Table 3 (s)")
    if ours.empty:
        return [{"type": "heading", "text": title},
                {"type": "missing", "text": "No ok disordered records of the main selection: "
                                            "Table 3 cannot be compared."}]
    used.update(ours["case_id"])
    t = _side_table(ours, paper, "time_operator_s")
    nb = ours.groupby("n")["time_neighbours_s"].median()
    t[("neighbour search", "ours (median over models)")] = nb.reindex(t.index)
    threads = sorted(set(int(x) for x in ours["threads"].dropna())) if "threads" in ours else []
    reps = sorted(set(int(x) for x in ours["repeats"].dropna())) if "repeats" in ours else []
    host = (suite.get("provenance") or {}).get("host", "this machine")
    notes = [
        "Ours: median CPU time of one evaluation of the viscosity operator (neighbour lists "
        f"given) over {', '.join(map(str, reps)) or '?'} repeats, with "
        f"{', '.join(map(str, threads)) or '?'} numba thread(s) on {host}; the neighbour search "
        "is timed separately (last column).",
        "The paper's timings come from their code on their 2018 machine and may include work "
        "we do not time: the ratio ours/paper is context, not a like-for-like comparison.",
    ]
    blocks = [{"type": "heading", "text": title},
              {"type": "table", "title": "", "html": table_html(t), "notes": notes}]
    for s in ranking_sentences(ours, paper, "time_operator_s", 3, "the operator CPU time"):
        blocks.append({"type": "verdict", "text": s})
    slopes = []
    for m in _models(ours["model"]):
        g = ours[ours["model"] == m]
        s_ours = -A.fit_order(g["N"], g["time_operator_s"])
        p = paper[paper["model"] == m]
        s_p = -A.fit_order(p["N"], p["value"]) if len(p) else float("nan")
        slopes.append(f"{m} {s_ours:.2f} (paper {s_p:.2f})" if len(p) else f"{m} {s_ours:.2f}")
    blocks.append({"type": "verdict", "text":
                   "Growth of the CPU time with N (least-squares slope s of log t vs log N; the "
                   "paper reports first order, s ≈ 1): " + ", ".join(slopes) + "."})
    blocks.append({"type": "verdict",
                   "text": ratio_sentence(ours, paper, "time_operator_s", "Table 3, CPU time")})
    return blocks


def orders_blocks(main: pd.DataFrame) -> list[dict]:
    title = "Convergence orders of the Eq. 21 error: ours beside the paper's"
    blocks = [{"type": "heading", "text": title}]
    if main.empty:
        return blocks + [{"type": "missing", "text": "No ok records of the main selection."}]
    o = A.orders(main, "err_eq21")
    if o.empty:
        return blocks + [{"type": "missing", "text": "No groups to fit."}]
    paper = {"uniform": _paper_long(1), "disordered": _paper_long(2)}
    rows, notes = [], []
    for r in o.itertuples():
        p = paper.get(r.layout)
        p = p[p["model"] == r.model] if p is not None else pd.DataFrame()
        ns = sorted(set(main.loc[(main["model"] == r.model) & (main["layout"] == r.layout), "n"]))
        pc = p[p["n"].isin(ns)] if len(p) else p
        if len(pc) < 2:
            pc = p
        k_p = A.fit_order(pc["N"], pc["value"]) if len(pc) else float("nan")
        rows.append({"model": r.model, "layout": r.layout, "k_N ours": r.k_N,
                     "order_dx ours": r.order_dx, "ours n": f"{r.n_min}–{r.n_max} ({r.points})",
                     "k_N paper": k_p,
                     "paper n": (f"{pc['n'].min()}–{pc['n'].max()} ({len(pc)})"
                                 if len(pc) else "–"),
                     "k_N ours − paper": r.k_N - k_p})
        if len(pc) and (pc["note"].astype(str) != "").any():
            clean = pc[pc["note"].astype(str) == ""]
            notes.append(f"{r.model}, {r.layout}: the paper's k includes the annotated cell(s) "
                         + ", ".join(f"n = {n}" for n in pc.loc[pc['note'].astype(str) != '', 'n'])
                         + f"; without them k_N paper = {A.fit_order(clean['N'], clean['value']):.2f}.")
    t = pd.DataFrame(rows)
    t = t.assign(_o=t["layout"].map(LAYOUT_ORDER).fillna(9)).sort_values(["_o", "model"])
    t = t.drop(columns="_o").set_index(["layout", "model"])
    notes.insert(0, "k_N = −slope of log(err) vs log(N), N = n² (the paper's k in Figures 3 "
                    "and 5); order_dx = −slope vs log(1/dx) (= 2 k_N in 2D). The paper's k is "
                    "fitted here, by the same least squares, to its Table 1/2 values at the "
                    "resolutions we have (all of them if we share fewer than two).")
    notes.append("Orders are shown with two decimals, not in scientific notation.")
    blocks.append({"type": "table", "title": "",
                   "html": table_html(t, sci=[], fixed=["k_N ours", "order_dx ours", "k_N paper",
                                                          "k_N ours − paper"]),
                   "notes": notes})
    for layout, g in t.groupby(level="layout", sort=False):
        parts = [f"{m} {row['k_N ours']:.2f} (paper {row['k_N paper']:.2f})"
                 for (_, m), row in g.iterrows()]
        claim = ORDER_CLAIMS.get(layout, "")
        blocks.append({"type": "verdict", "text":
                       f"{LAYOUT_TITLE.get(layout, layout).capitalize()}: k_N ours (paper) — "
                       + ", ".join(parts) + "."
                       + (f" The paper's text: {claim}." if claim else "")})
    return blocks


def norms_blocks(main: pd.DataFrame) -> list[dict]:
    blocks = [{"type": "heading", "text": "Other error norms of the main selection"}]
    if main.empty:
        return blocks + [{"type": "missing", "text": "No ok records of the main selection."}]
    for layout in ("uniform", "disordered"):
        d = main[main["layout"] == layout]
        if d.empty:
            blocks.append({"type": "missing", "text": f"No {layout} records."})
            continue
        wide = d.pivot_table(index="n", columns="model", values=list(OTHER_NORMS),
                             aggfunc="first")
        wide = wide.reindex(columns=pd.MultiIndex.from_product(
            [list(OTHER_NORMS), _models(d["model"])]))
        wide.columns = pd.MultiIndex.from_tuples([(A.METRICS[a], b) for a, b in wide.columns],
                                                 names=["norm", "model"])
        blocks.append({"type": "table", "title": f"{LAYOUT_TITLE[layout].capitalize()}"
                       + (" (amplitude 1)" if layout == "disordered" else ""),
                       "html": table_html(wide), "notes": []})
        models = _models(d["model"])
        ns = _common_n(d, models)
        dd = d[d["n"].isin(ns)]
        ref = A.ranking(dd, "err_eq21") if len(models) > 1 and ns else []
        parts = []
        for metric in OTHER_NORMS:
            r = A.ranking(dd, metric) if ref else []
            same = "same as Eq. 21" if r == ref else "differs from Eq. 21"
            parts.append(f"{A.METRICS[metric]}: {' < '.join(r)} ({same})")
        if ref:
            blocks.append({"type": "verdict", "text":
                           f"{LAYOUT_TITLE[layout].capitalize()}, ranking by geometric mean "
                           f"over n = {', '.join(map(str, ns))}, best first — Eq. 21: "
                           f"{' < '.join(ref)}; " + "; ".join(parts) + "."})
    blocks.append({"type": "text", "text":
                   "mean rel. = mean |num − exact| / |exact| (normalised by the analytic value, "
                   "unlike Eq. 21); rel. L2 = ||num − exact||₂ / ||exact||₂; rel. Linf = "
                   "max |num − exact| / max |exact|, all over the particles inside the unit box."})
    return blocks


# ---------------------------------------------------------------- figures
def _profile_fig(main, layout, fig_no, out_dir, used):
    title = f"Figure {fig_no} analogue — profiles along x ≈ 0.5, {LAYOUT_TITLE[layout]}"
    d = main[main["layout"] == layout]
    if d.empty or "profile_y" not in d:
        return [{"type": "missing", "text": f"{title}: no ok {layout} records of the main "
                                            "selection, figure skipped."}]
    n = 20 if (d["n"] == 20).any() else int(d["n"].min())
    d = d[d["n"] == n]
    panels = []
    for m in _models(d["model"]):
        r = d[d["model"] == m].iloc[-1]
        if isinstance(r["profile_y"], (list, tuple, np.ndarray)) and len(r["profile_y"]):
            panels.append(dict(model=m, y=r["profile_y"], numeric=r["profile_numeric"],
                               exact=r["profile_exact"]))
            used.add(r["case_id"])
    if not panels:
        return [{"type": "missing", "text": f"{title}: the records carry no profile, skipped."}]
    fig = F.profiles(panels, f"{LAYOUT_TITLE[layout].capitalize()}, n = {n} (dx = {1 / n:g})")
    where = ("the particles of the lattice column nearest x = 0.5" if layout == "uniform" else
             "the particles of the lattice column nearest x = 0.5 (displaced by the disorder, "
             "amplitude 1)")
    cap = (f"Numerical Laplacian of f = x⁴ + y⁴ (markers) against the exact 12(x² + y²) (line) "
           f"on {where}, as a function of y, one column per model; bottom row: numeric − exact. "
           f"n = {n}" + (" as in the paper (dx = 0.05)." if n == 20 else
                         " (the paper uses n = 20; no n = 20 record is present).")
           + f" Mirrors Figure {fig_no} of Zheng et al. (2018).")
    return [figure_block(fig, out_dir, f"fig{fig_no}_profiles_{layout}", title, cap)]


def _convergence_fig(main, layout, number, fig_no, out_dir):
    title = f"Figure {fig_no} analogue — convergence of the Eq. 21 error, {LAYOUT_TITLE[layout]}"
    d = main[main["layout"] == layout]
    if d.empty or d["n"].nunique() < 2:
        return [{"type": "missing", "text": f"{title}: fewer than two resolutions among the "
                                            f"ok {layout} records, figure skipped."}]
    ours = d[["model", "N"]].assign(value=d["err_eq21"])
    paper = _paper_long(number)[["model", "N", "value"]]
    fig = F.convergence(ours, paper, "Eq. 21 error", LAYOUT_TITLE[layout].capitalize())
    cap = (f"Eq. 21 mean error against the total particle number N = n² (log–log); filled markers "
           f"and solid lines: ours; open markers and dashed lines: the paper's Table {number}. "
           f"The legend gives k = −slope of the least-squares line of log(err) vs log(N), "
           f"for the paper over all its plotted values (the orders table fits it at our "
           f"resolutions only)."
           + (" The paper's VISC-02 value at n = 100 is plotted as printed (annotated misprint)."
              if number == 1 else "")
           + f" Mirrors Figure {fig_no} of Zheng et al. (2018).")
    return [figure_block(fig, out_dir, f"fig{fig_no}_convergence_{layout}", title, cap)]


def _time_fig(main, out_dir):
    title = "Figure 6 analogue — operator CPU time against N, disordered particles"
    d = main[main["layout"] == "disordered"]
    if d.empty or d["n"].nunique() < 2:
        return [{"type": "missing", "text": f"{title}: fewer than two resolutions among the "
                                            "ok disordered records, figure skipped."}]
    ours = d[["model", "N"]].assign(value=d["time_operator_s"])
    paper = _paper_long(3)[["model", "N", "value"]]
    fig = F.convergence(ours, paper, "CPU time (s)", "Disordered particles", quantity="time")
    cap = ("CPU time of one operator evaluation against N (log–log). Ours (filled, solid): median "
           "over repeats, neighbour search excluded; the paper's Table 3 (open, dashed) comes from "
           "their code and machine, so only the slopes are comparable. The legend gives "
           "s = slope of log(t) vs log(N) (s = 1: cost proportional to N). "
           "Mirrors Figure 6 of Zheng et al. (2018).")
    return [figure_block(fig, out_dir, "fig6_cpu_time", title, cap)]


def standard_layouts(df: pd.DataFrame) -> tuple[pd.DataFrame, str]:
    """Records with the paper's disorder (Halton) and the most common seed.

    Everything but the generator/seed study uses these, so each (model, layout,
    n, ...) has one record.
    """
    if df.empty:
        return df, ""
    note = ""
    if "generator" in df:
        df = df[df["generator"] == "halton"]
    if "seed" in df and df["seed"].nunique() > 1:
        seed = _mode(df["seed"])
        df = df[df["seed"] == seed]
        note = (f" Disordered layouts: scrambled Halton sequence, seed {seed} (the other seeds "
                "and the random generator appear only in the generator/seed study).")
    return df, note


def _generator_fig(df, h, out_dir, used):
    title = "Quasi-random (Halton) against random disorder, several seeds"
    d = A.select(df, dict(kernel="cubic", boundary="padded", dim=2, layout="disordered"))
    if len(d):
        d = d[np.isclose(d["h_factor"].astype(float), h) & np.isclose(d["amplitude"], 1.0)]
    if d.empty or "generator" not in d or d["generator"].nunique() < 2:
        return [{"type": "missing", "text": f"{title}: needs disordered records of both "
                                            "generators; figure skipped."}]
    used.update(d["case_id"])
    plot = d[["model", "N"]].assign(value=d["err_rel_l2"], panel=d["generator"],
                                    seed=d["seed"].astype(int))
    plot = plot.sort_values(["seed", "N"])
    fig = F.variants_vs_n(plot, "seed", "relative L2 error",
                          f"Disorder generator and seed (amplitude 1, h/dx = {h:g})",
                          {"halton": "scrambled Halton (quasi-random, the paper's)",
                           "random": "independent uniform random"})
    cap = ("Relative L2 error against N with amplitude-1 disorder drawn from the scrambled "
           "Halton sequence taken in lattice order (left) and from independent uniform random "
           "numbers (right), one line style per seed. The Halton layout is low-discrepancy, "
           "hence structured: its character changes with the lattice width, which is why the "
           "errors jump between resolutions; the spread over seeds shows how much of any one "
           "number is the particular layout. Not in the paper.")
    return [figure_block(fig, out_dir, "fig_generator", title, cap)]


def _variant_base(df, h, **fixed):
    """Cubic/padded/2D/h records (minus the keys overridden), uniform or amplitude 1."""
    where = dict(kernel="cubic", boundary="padded", dim=2)
    where.update(fixed)
    where = {k: v for k, v in where.items() if v is not None}
    d = A.select(df, where)
    if h is not None and len(d):
        d = d[np.isclose(d["h_factor"].astype(float), h)]
    amp1 = np.isclose(d["amplitude"].astype(float), 1.0)
    return d[(d["layout"] == "uniform") | ((d["layout"] == "disordered") & amp1)]


def _amplitude_fig(df, h, out_dir, used):
    title = "Error against the disorder amplitude"
    d = A.select(df, dict(kernel="cubic", boundary="padded", dim=2, layout="disordered"))
    if len(d):
        d = d[np.isclose(d["h_factor"].astype(float), h) & (d["amplitude"].astype(float) > 0)]
    keep = [n for n, g in d.groupby("n") if g["amplitude"].nunique() >= 2] if len(d) else []
    d = d[d["n"].isin(keep)] if keep else d.iloc[0:0]
    if d.empty:
        return [{"type": "missing", "text": f"{title}: no resolution has disordered records at "
                                            "two or more amplitudes; figure skipped."}]
    d = d.drop_duplicates(subset=["model", "n", "amplitude"], keep="last")
    used.update(d["case_id"])
    ours = d[["model", "n", "amplitude"]].assign(value=d["err_eq21"])
    fig = F.amplitude_sweep(ours, paper_table(2), "Eq. 21 error",
                            "Eq. 21 error vs disorder amplitude (cubic, padded)")
    cap = ("Eq. 21 mean error against the amplitude a of the disorder r + a (Rn − ½) dx "
           "(log–log), one panel per resolution n; dashed horizontal lines: the paper's Table 2 "
           "value (amplitude 1) for the model of the same colour at that n. Not in the paper "
           "(it uses a = 1 only); it extends Figures 4–5 of Zheng et al. (2018).")
    return [figure_block(fig, out_dir, "fig_amplitude_sweep", title, cap)]


def _boundary_fig(df, h, out_dir, used):
    title = "Padded against truncated boundary"
    d = _variant_base(df, h, boundary=None)
    tr = d[d["boundary"] == "truncated"] if len(d) else d
    if tr.empty:
        return [{"type": "missing", "text": f"{title}: no records with boundary = 'truncated'; "
                                            "figure skipped."}]
    keys = set(zip(tr["model"], tr["layout"], tr["n"]))
    d = d[[k in keys for k in zip(d["model"], d["layout"], d["n"])]]
    d = d.drop_duplicates(subset=["model", "layout", "n", "boundary"], keep="last")
    used.update(d["case_id"])
    plot = d[["model", "N", "boundary"]].assign(value=d["err_rel_l2"], panel=d["layout"])
    plot["boundary"] = pd.Categorical(plot["boundary"], ["padded", "truncated"])
    plot = plot.sort_values("boundary")
    plot["boundary"] = plot["boundary"].astype(str)
    fig = F.variants_vs_n(plot, "boundary", "relative L2 error",
                          "Padded vs truncated boundary (cubic)", PANEL_TITLE)
    cap = ("Relative L2 error against N for the padded box (solid, filled: every measured particle "
           "has full kernel support) and the truncated box (dashed, open: the n² particles only, "
           "all measured, so the kernel deficiency at the walls enters the error); disordered "
           "panel at amplitude 1. Not in the paper: it shows why the paper's small errors need "
           "full support (cf. Figures 3 and 5 of Zheng et al. 2018).")
    return [figure_block(fig, out_dir, "fig_boundary", title, cap)]


def _h_fig(df, out_dir, used):
    title = "Error against the smoothing length h/dx"
    d = _variant_base(df, None)
    if d.empty or d["h_factor"].nunique() < 2:
        return [{"type": "missing", "text": f"{title}: the records have a single h/dx; "
                                            "figure skipped."}]
    d = d.drop_duplicates(subset=["model", "layout", "n", "h_factor"], keep="last")
    counts = d.groupby(["model", "layout", "n"])["h_factor"].transform("nunique")
    d = d[counts >= 2]
    if d.empty:
        return [{"type": "missing", "text": f"{title}: no (model, layout, n) has two h/dx "
                                            "values; figure skipped."}]
    used.update(d["case_id"])
    plot = d[["model", "n", "h_factor"]].assign(value=d["err_rel_l2"], panel=d["layout"])
    fig = F.h_factor_sweep(plot, "relative L2 error", "Relative L2 error vs h/dx (cubic, padded)",
                           PANEL_TITLE)
    cap = ("Relative L2 error against h/dx, one line per model (colour) and resolution n (line "
           "style), padded box, disordered panel at amplitude 1. The paper does not state h/dx; "
           "this shows how much its choice matters for Tables 1–2 of Zheng et al. (2018).")
    return [figure_block(fig, out_dir, "fig_h_factor", title, cap)]


def _kernel_fig(df, h, out_dir, used):
    title = "Error against N for other kernels"
    d = _variant_base(df, h, kernel=None)
    if d.empty or not (d["kernel"] != "cubic").any():
        return [{"type": "missing", "text": f"{title}: no records with a kernel other than "
                                            "cubic; figure skipped."}]
    other = d[d["kernel"] != "cubic"]
    keys = set(zip(other["model"], other["layout"]))
    d = d[[k in keys for k in zip(d["model"], d["layout"])]]
    d = d.drop_duplicates(subset=["model", "layout", "n", "kernel"], keep="last")
    used.update(d["case_id"])
    kernels = ["cubic"] + sorted(set(d["kernel"]) - {"cubic"})
    plot = d[["model", "N", "kernel"]].assign(value=d["err_rel_l2"], panel=d["layout"])
    plot["rank"] = plot["kernel"].map({k: i for i, k in enumerate(kernels)})
    plot = plot.sort_values("rank").drop(columns="rank")
    fig = F.variants_vs_n(plot, "kernel", "relative L2 error",
                          f"Relative L2 error vs N by kernel (padded, h/dx = {h:g})", PANEL_TITLE)
    cap = (f"Relative L2 error against N for the cubic spline (solid, the paper's kernel) and "
           f"{', '.join(kernels[1:])} (other line styles), same h/dx = {h:g}, padded box, "
           "disordered panel at amplitude 1. Not in the paper; it extends Figures 3 and 5 of "
           "Zheng et al. (2018).")
    return [figure_block(fig, out_dir, "fig_kernels", title, cap)]


# ---------------------------------------------------------------- discussion
def _val(df, metric, **where):
    rows = A.select(df, where)
    return float(rows[metric].iloc[0]) if len(rows) else float("nan")


def _h_sweep_sentence(df: pd.DataFrame) -> str:
    sweep = A.select(df, {"layout": "uniform", "kernel": "cubic", "boundary": "padded",
                          "dim": 2, "n": 100, "model": "VISC-01"})
    if sweep["h_factor"].nunique() < 2:
        return " The paper does not state its h/dx."
    best = sweep.sort_values("err_eq21").iloc[0]
    return (f" Over h/dx = {', '.join(f'{v:g}' for v in sorted(sweep['h_factor'].unique()))} "
            f"the smallest VISC-01 Eq. 21 error at n = 100 is {best['err_eq21']:.2e} "
            f"(h/dx = {best['h_factor']:g}), against the paper's 1.40e-06; the paper does not "
            "state its h/dx.")


def discussion_blocks(df: pd.DataFrame, main: pd.DataFrame, h) -> list[dict]:
    """Why our numbers differ from the paper's, each claim with the records' numbers."""
    blocks = [{"type": "heading", "text": "Why our numbers differ from the paper's"}]
    if main.empty:
        return blocks + [{"type": "missing", "text": "No records of the main selection."}]
    uni = main[main["layout"] == "uniform"]
    dis = main[main["layout"] == "disordered"]
    nmax = int(uni["n"].max()) if len(uni) else None
    e1 = [_val(uni, "err_rel_l2", model="VISC-01", n=n) for n in (20, nmax)]
    blocks.append({"type": "text", "text":
        "1. VISC-01 and VISC-02 on a uniform lattice do not converge at fixed h/dx. "
        "A Taylor expansion gives, on a symmetric lattice, VISC-01 = -tr(M)/d · ∇²f exactly for "
        "a quadratic field, with M = Σ_j w_ij x xᵀ the kernel's second moment "
        "(test_visc01_on_lattice_is_the_lattice_moment_times_lap). Its lattice sum differs from "
        "the integral by a constant that depends on h/dx only, so the error plateaus: relative "
        f"L2 error of VISC-01 {e1[0]:.2e} at n = 20 and {e1[1]:.2e} at n = {nmax} (h = {h:g} dx). "
        "The h/dx figure below shows that plateau falling as h/dx grows."
        + _h_sweep_sentence(df)})
    k03 = A.fit_order(uni[uni["model"] == "VISC-03"]["N"], uni[uni["model"] == "VISC-03"]["err_eq21"]) \
        if len(uni) else float("nan")
    blocks.append({"type": "text", "text":
        "2. VISC-03 and VISC-04 are exact for quadratic fields on a lattice (tested to "
        "round-off), so for f = x⁴ + y⁴ the error is the O(h²) term of the fourth "
        f"derivatives: k = 1 in N. We measure k = {k03:.2f} (Eq. 21's division by ∇²f, which "
        "vanishes at the corner, lowers it slightly). The paper's Table 1 gives k ≈ 2.1, i.e. "
        "fourth order in dx, which none of the four formulas can reach by the Taylor "
        "argument; we cannot reproduce that rate with the formulas as printed or corrected."})
    if len(dis):
        amp = A.select(df, {"layout": "disordered", "kernel": "cubic", "boundary": "padded",
                            "dim": 2, "h_factor": h, "n": 100, "model": "VISC-01"})
        smallest = amp.sort_values("amplitude").iloc[0] if len(amp) else None
        d1 = [_val(dis, "err_rel_l2", model="VISC-01", n=n) for n in (20, 100)]
        d3 = [_val(dis, "err_rel_l2", model="VISC-03", n=n) for n in (20, 100)]
        txt = ("3. With disorder of amplitude 1 dx, VISC-01's first-order Taylor term "
               "-2 ∇f · Σ_j w_ij x survives; disorder makes Σ_j w_ij x ~ 1/h, so its relative "
               f"error grows as dx falls (relative L2 {d1[0]:.2e} at n = 20, {d1[1]:.2e} at "
               "n = 100). VISC-03 cancels that term but keeps an O(1) error from the "
               "anisotropy of M and the O(h) error of the corrected gradient, so it does not "
               f"converge at fixed h/dx either ({d3[0]:.2e} and {d3[1]:.2e}); only its ranking "
               "(best by far) agrees with the paper.")
        if smallest is not None:
            txt += (f" Even at the smallest amplitude swept, {smallest['amplitude']:g} dx, "
                    f"VISC-01's Eq. 21 error at n = 100 is {smallest['err_eq21']:.2e}, against "
                    "the paper's 4.72e-04 at amplitude 1: no disorder amplitude reconciles the "
                    "two.")
        blocks.append({"type": "text", "text": txt})
    blocks.append({"type": "text", "text":
        "4. Eq. 21 divides by the numerical Laplacian. Where that is close to zero (near the "
        "corner (0, 0), or wherever a disordered sum happens to cancel), single particles "
        "dominate the mean; that is why our disordered Eq. 21 curves jump between resolutions "
        "while the relative L2 errors in the table of other norms vary smoothly."})
    blocks.append({"type": "text", "text":
        "5. Our operator times are three orders of magnitude below the paper's Table 3: "
        "compiled, parallel pair loops on precomputed neighbour lists against a 2018 code of "
        "unknown form; the Table 3 verdict above compares the rankings by cost."})
    return blocks


# ---------------------------------------------------------------- page
def build(suite: dict, records: list[dict], gates: list[dict], out_dir) -> Path:
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    clear_figures(out_dir)
    df = A.records_frame(records)
    if len(df) and "kind" in df:
        df = df[df["kind"] == "patch"]
    if len(df) and "case_id" in df:
        df = df.drop_duplicates(subset="case_id", keep="last")
    full = df
    df, layout_note = standard_layouts(df)
    main, info = main_selection(df)
    used: set = set()

    mc = []
    if main.empty:
        mc.append({"type": "missing", "text": "No ok record matches the paper's setting "
                                              "(cubic kernel, padded box, 2D); nothing to compare."})
    else:
        sel = (f"Main selection: cubic spline kernel, padded box, 2D, h/dx = {info['h_factor']:g} "
               f"(the most common value among the records), uniform particles or disordered "
               f"particles with amplitude 1 — {len(main)} of {len(df)} ok records.")
        for k in ("eta_factor", "seed"):
            if k in info:
                sel += f" Several values of {k} are present; only {k} = {info[k]} is used."
        mc.append({"type": "text", "text": sel + layout_note})
    uni = main[main["layout"] == "uniform"] if len(main) else main
    dis = main[main["layout"] == "disordered"] if len(main) else main
    mc += error_table_blocks(uni, 1, "uniform", used)
    mc += error_table_blocks(dis, 2, "disordered", used)
    mc += time_table_blocks(dis, suite, used)
    mc += orders_blocks(main)
    mc += norms_blocks(main)
    h = info.get("h_factor")
    mc += discussion_blocks(df, main, h)

    figs = []
    figs += _profile_fig(main, "uniform", 2, out_dir, used) if len(main) else []
    figs += _convergence_fig(main, "uniform", 1, 3, out_dir) if len(main) else []
    figs += _profile_fig(main, "disordered", 4, out_dir, used) if len(main) else []
    figs += _convergence_fig(main, "disordered", 2, 5, out_dir) if len(main) else []
    figs += _time_fig(main, out_dir) if len(main) else []
    if len(df) and h is not None:
        figs += _amplitude_fig(df, h, out_dir, used)
        figs += _boundary_fig(df, h, out_dir, used)
        figs += _h_fig(df, out_dir, used)
        figs += _kernel_fig(df, h, out_dir, used)
        figs += _generator_fig(full, h, out_dir, used)
    if not figs:
        figs.append({"type": "missing", "text": "No ok records: no figure."})
    unused = (full[~full["case_id"].isin(used)] if len(full) and "case_id" in full
              else full.iloc[0:0])
    if len(unused):
        groups = unused.groupby(["kernel", "boundary", "dim", "layout"]).size()
        figs.append({"type": "text", "text":
                     f"{len(unused)} ok record(s) appear in no table or figure of this page: "
                     + "; ".join(f"{n} with kernel={k}, boundary={b}, dim={d:g}, layout={lay}"
                                 for (k, b, d, lay), n in groups.items()) + "."})

    sections = [
        {"id": "main", "title": "Main comparison with Zheng et al. (2018), Section 4",
         "blocks": mc},
        {"id": "figures", "title": "Figures", "blocks": figs},
    ]
    return write_page(out_dir, suite, records, gates, sections)
