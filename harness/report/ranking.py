"""Which model is best where: one ranking per block of a suite, from its records.

A block is the cases that differ only in the model and the resolution: the other
case fields that vary in the suite (:func:`.common.varied_params`) are fixed, or
set once per resolution (:func:`.common.fixed_per_n`, a setting of the series, or
one-resolution variants joined along n by :func:`.common.series_blocks`).
In each block the models are ranked by the kind's primary error at the finest
resolution where the most models have a value (:func:`rank_at`), beside the best
model's convergence order and (the patch test) its cost.  Models within ``TIE``
of the best are reported as tied, each with its order.  With seeds in a block (an
ensemble study) each model's value is the median over its seeds.  The suite pages'
verdicts on the flows (:func:`.flows._best`) rank with the same function.

The primary error is the first metric of each kind's own report (the same lists,
imported, not copied): the patch test's Eq. 21 error, Taylor-Green's decay-rate
error, the channels' relative L2 error at t = 0.1 (the start-up; their steady
error is in each page's tables), the tank's pressure error, and the cavity's
Err(u_min) against Ghia (against OpenFOAM with the cylinder, which Ghia did not
compute).  Like every report, this reads records and recomputes nothing.
"""
from __future__ import annotations

import pandas as pd

from ..analysis import fit_order
from ..replicates import SIGNED, case_error, replicate_runs, tie_width
from .common import (fixed_per_n, fmt_param, rank_n, series_blocks, values_along_n,
                     varied_params)

#: relative difference within which two models count as tied: v <= best (1 + TIE),
#: the gates' ``tie`` rule.  15 %: the spread of one run's error over round-off-sized
#: changes of the start (Taylor-Green 6-11 % at 100^2, taylor_green_spread; the
#: cavity's Err 14-15 % at dx = 0.025, cavity_spread).  The cavity page's verdict
#: takes 15.3 % of the other model's value instead (report.cavity.ERR_SPREAD).
TIE = 0.15

#: the cost compared, per kind: only the patch test's operator time, a median over
#: the case's repeated evaluations.  The flows' times per step come from runs hours
#: apart on a shared machine (at 150^2 on the lattice the Taylor-Green records have
#: VISC-01 3.2x slower per step than VISC-04, whose pair loop costs 1.2-1.3x
#: VISC-01's in the benchmarks), so they do not rank the models' cost;
#: tests/benchmarks and asv do
COST = {"patch": ("time_operator_s", "time per evaluation")}


def primary_metric(kind: str, records) -> tuple[str, str] | None:
    """(metric, label) a block of ``kind`` is ranked by, or None for a kind without one:
    the first metric the kind's own report tabulates (the same lists, imported), and
    for the cavity Err(u_min) against Ghia, or against OpenFOAM when the block's
    records have the cylinder (Ghia did not compute it)."""
    if kind == "patch":
        from ..analysis import METRICS

        return "err_eq21", METRICS["err_eq21"]
    if kind in ("taylor_green", "poiseuille", "couette", "hydrostatic"):
        from .flows import METRICS

        return METRICS[kind][0]
    if kind == "cavity":
        from .cavity import GHIA_METRICS, OF_METRICS

        cylinder = any(bool(r.get("cylinder")) for r in records)
        return OF_METRICS[0] if cylinder else GHIA_METRICS[0]
    return None


def rank_at(g: pd.DataFrame, metric: str, width: float | None = None):
    """The ranking of the models of ``g`` (columns model, n, ``metric``) at the finest
    n where the most models have a value (:func:`.common.rank_n`): (n, the rows there
    best first, the models tied with the best, the models with a value elsewhere but
    none there).  None when no model has a value.  ``width``: an absolute difference
    within which models tie instead of ``TIE`` (the range of a case's reruns,
    :func:`harness.replicates.tie_width`)."""
    g = g.dropna(subset=[metric])
    if g.empty:
        return None
    n, _ = rank_n(g, metric)
    at = g[g["n"] == n].sort_values(metric, kind="stable")
    best = float(at[metric].iloc[0])
    if width is None:
        tied = [m for m, v in zip(at["model"], at[metric]) if v <= best + TIE * abs(best)]
    else:
        tol = max(width, TIE * abs(best))
        tied = [m for m, v in zip(at["model"], at[metric]) if v - best < tol or v == best]
    missing = sorted(set(g["model"]) - set(at["model"]))
    return int(n), at, tied, missing


def ranking_text(at: pd.DataFrame, metric: str, missing=()) -> str:
    """'VISC-03 1.00e-03 < VISC-04 5.00e-03', and the models without a value there."""
    text = " < ".join(f"{m} {v:.2e}" for m, v in zip(at["model"], at[metric]))
    return text + (f"; no result at this n: {', '.join(missing)}" if missing else "")


def _blocks(df: pd.DataFrame):
    """(label, rows, series) per block: the combinations of the varied case fields
    other than the seed and those with one value at each n, joined along n where
    one-resolution combinations differ in one field (:func:`.common.series_blocks`,
    as on the suite pages: taylor_green_h2's fixed step per n).  Fields with one
    value at each n suite-wide are settings of the resolution series (the
    cylinder's sweep at dx = 0.005 only, taylor_green_shift_law's A per n), as the
    cavity report treats them; ``series`` names those that change within the
    block.  Decided from the records, so a variant whose counterpart at the same n
    has not run yet counts as a setting until it has."""
    varied = [c for c in varied_params(df) if c != "seed"]
    along = [c for c in varied if fixed_per_n(df, c)]
    keys = [c for c in varied if c not in along]
    for label, g in series_blocks(df, keys, fmt=fmt_param):
        series = [c for c in along if g[c].map(repr).nunique() > 1]
        yield label, g, series


def _switches(g, series) -> list[str]:
    """The series settings that hold one value over several resolutions and another
    elsewhere (the cylinder's sweep, 0 at n = 40-100, 1 at n = 200): a change of
    method within the series, which an order fit must not cross.  A setting with
    its own value at every n (a step or a shifting coefficient scaled with n) is
    the series' refinement itself, and the fit runs along it, as on the suite
    pages (:func:`.common.orders_block`)."""
    return [c for c in series if any(len(ns) > 1 for _, ns in values_along_n(g, c))]


def _series_text(g, columns) -> str:
    """'wall_pressure_sweeps = 0 at n = 40-100, 1 at n = 200'."""
    return "; ".join(f"{c} = " + ", ".join(
        f"{fmt_param(v)} at n = {min(ns)}" + (f"-{max(ns)}" if len(ns) > 1 else "")
        for v, ns in values_along_n(g, c)) for c in columns)


def rank_blocks(records, kind: str | None = None, replicates=None) -> pd.DataFrame:
    """One row per block with at least two models ranked (blocks of one model are
    left out): the block, the resolution ranked at (:func:`rank_at`), the metric, the
    best model(s), every model's value there best first (and the models without
    one), each best model's order in dx, fitted over its own resolutions that share
    the ranked n's settings where a series setting switches along n (named in the
    block; :func:`_switches`), along the whole series otherwise, and (patch test
    only, see ``COST``) its cost relative to the cheapest model's at that n.  With seeds, each model's median
    over them.  Failed records are left out; empty when nothing can be ranked.
    ``replicates``: reruns of the records' cases from other suites
    (:func:`harness.replicates.find_replicates`); where a ranked case of a block without
    seeds has them, models tie within the range of its runs (as on the cavity pages)."""
    ok = [r for r in records if r.get("status") == "ok"]
    columns = ["block", "n", "metric", "best", "ranking", "order in dx (best)",
               "cost (best / cheapest)"]
    if not ok:
        return pd.DataFrame(columns=columns)
    kind = kind or ok[0].get("kind")
    df = pd.DataFrame(ok)
    if "model" not in df or "n" not in df:
        return pd.DataFrame(columns=columns)
    cost = COST.get(kind)
    rows = []
    for block, g, series in _blocks(df):
        metric = primary_metric(kind, g.to_dict("records"))
        if metric is None or metric[0] not in g:
            continue
        metric, label = metric
        g = g.dropna(subset=[metric])
        if g["model"].nunique() < 2:
            continue
        # an ensemble: each model's median over its seeds at each n
        agg = {metric: "median"} | ({cost[0]: "median"} if cost and cost[0] in g else {})
        agg |= {c: "first" for c in series}
        per = g.groupby(["model", "n"], as_index=False).agg(agg)
        width = None
        single = per
        if replicates and "case_id" in g and ("seed" not in g or g["seed"].nunique() <= 1):
            # reruns of the ranked cases in other suites: each model's error from all
            # its case's runs, tied within the widest range of one case's runs (the
            # cavity page's rule, harness.report.cavity._ties)
            signed = SIGNED.get(metric, (metric, None))[0]
            runs = replicate_runs(ok, replicates, kind, signed)
            n_at, _ = rank_n(per, metric)
            here = g[g["n"] == n_at]
            found = tie_width(here["case_id"], runs)
            if found:
                width = found[0]
                per = per.copy()
                for r in here.itertuples():
                    pooled = case_error(runs, r, metric)
                    if pooled:
                        row = (per["model"] == r.model) & (per["n"] == n_at)
                        per.loc[row, metric] = pooled[0]
        n, at, tied, missing = rank_at(per, metric, width)
        if at["model"].nunique() < 2:
            continue
        same = single  # orders from the single runs, not mixed with the pooled value
        for c in _switches(per, series):
            same = same[same[c].map(repr) == at[c].map(repr).iloc[0]]
        orders = []
        for m in tied:
            s = same[same["model"] == m].sort_values("n")
            orders.append(f"{m} {fit_order(s['n'], s[metric]):.2f} "
                          f"(n {int(s['n'].min())}-{int(s['n'].max())})"
                          if s["n"].nunique() >= 2 else f"{m} –")
        ratio = "–"
        if cost and cost[0] in at and at[cost[0]].notna().all() and at[cost[0]].min() > 0:
            best_cost = float(at.loc[at["model"] == tied[0], cost[0]].iloc[0])
            ratio = f"{best_cost / float(at[cost[0]].min()):.2f} ({cost[1]})"
        name = block or "all cases"
        if width is not None:
            name += (f" (at n = {n}: each model's error from all its case's runs, with its "
                     f"reruns in other suites; tied within {width:.3g}, the widest range of "
                     "one case's runs, or within the usual tie; orders from single runs)")
        if series:
            name += f" (along the series: {_series_text(g, series)})"
        rows.append({"block": name, "n": n, "metric": label,
                     "best": (" ≈ ".join(tied) + (" (tied)" if len(tied) > 1 else "")),
                     "ranking": ranking_text(at, metric, missing),
                     "order in dx (best)": "; ".join(orders),
                     "cost (best / cheapest)": ratio})
    return pd.DataFrame(rows, columns=columns)


__all__ = ["TIE", "primary_metric", "rank_at", "rank_blocks", "ranking_text"]
