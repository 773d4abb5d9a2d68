"""Which model is best where: one ranking per block of a suite, from its records.

For every block of cases that differ only in the model and the resolution (the
other case fields fixed, or set per resolution, :func:`.common.fixed_per_n`;
:func:`.common.varied_params` finds the fields that vary), the models
are ranked by the kind's primary error at the finest resolution where the most
models have a value (:func:`.common.rank_n`), beside the best model's convergence
order over the block's resolutions and (the patch test) its cost.  Models within
``TIE`` of the best are reported as tied, each with its order: one run per case
cannot rank them.  With seeds in a
block (an ensemble study) each model's value is the median over its seeds.

The primary errors come from the metric lists of each kind's own report (the
same lists, imported, not copied): the patch test's Eq. 21 error, Taylor-Green's
decay-rate error, the channels' steady relative L2 error, the tank's pressure
error, and the cavity's Err(u_min) against Ghia (against OpenFOAM with the
cylinder, which Ghia did not compute).  Like every report, this reads records
and recomputes nothing.
"""
from __future__ import annotations

import pandas as pd

from ..analysis import fit_order
from .common import fixed_per_n, fmt_param, rank_n, varied_params

#: relative difference within which two models count as tied: the spread of one
#: run's error over round-off-sized changes of the start (Taylor-Green 6-11 % at
#: 100^2, taylor_green_spread; the cavity's Err 14-15 % at dx = 0.025,
#: cavity_spread).  The gates' ``tie`` and the cavity verdict use the same 15 %.
TIE = 0.15

#: the cost compared, per kind: only the patch test's operator time, a median over
#: repeated evaluations taken one model after another.  The flows' times per step
#: come from runs hours apart on a shared machine (at 150^2 on the lattice the
#: Taylor-Green records have VISC-01 3.2x slower per step than VISC-04, whose pair
#: loop costs 1.2-1.3x VISC-01's in the benchmarks), so they do not rank the models'
#: cost; tests/benchmarks and asv do
COST = {"patch": ("time_operator_s", "time per evaluation")}


def primary_metric(kind: str, records) -> tuple[str, str] | None:
    """(metric, label) a block of ``kind`` is ranked by, or None for a kind without one."""
    if kind == "patch":
        from ..analysis import METRICS

        return "err_eq21", METRICS["err_eq21"]
    if kind in ("taylor_green", "poiseuille", "couette", "hydrostatic"):
        from .flows import METRICS

        return {"poiseuille": METRICS["poiseuille"][2],
                "couette": METRICS["couette"][2]}.get(kind, METRICS[kind][0])
    if kind == "cavity":
        from .cavity import GHIA_METRICS, OF_METRICS

        cylinder = any(bool(r.get("cylinder")) for r in records)
        return OF_METRICS[0] if cylinder else GHIA_METRICS[0]
    return None


def _blocks(df: pd.DataFrame):
    """(label, rows) per combination of the varied case fields other than the seed
    and those with one value at each n (settings of the resolution series, as the
    cavity report treats them: the cylinder's sweep at dx = 0.005)."""
    keys = [c for c in varied_params(df) if c != "seed" and not fixed_per_n(df, c)]
    if not keys:
        yield "", df
        return
    tag = df[keys].apply(lambda row: repr(tuple(row)), axis=1)
    for _, g in df.groupby(tag, sort=True):
        yield ", ".join(f"{c} = {fmt_param(g[c].iloc[0])}" for c in keys), g


def rank_blocks(records, kind: str | None = None) -> pd.DataFrame:
    """One row per block with at least two models ranked: the block, the resolution
    ranked at, the best model(s), every model's value best first, the best model's
    order in dx over the block's resolutions and (patch test only, see ``COST``) its
    cost relative to the cheapest model's there.  Empty when there is nothing to rank."""
    ok = [r for r in records if r.get("status") == "ok"]
    columns = ["block", "n", "metric", "best", "ranking", "order in dx (best)",
               "cost (best / cheapest)"]
    if not ok:
        return pd.DataFrame(columns=columns)
    kind = kind or ok[0].get("kind")
    metric = primary_metric(kind, ok)
    if metric is None:
        return pd.DataFrame(columns=columns)
    metric, label = metric
    cost = COST.get(kind)
    df = pd.DataFrame(ok)
    if metric not in df or "model" not in df or "n" not in df:
        return pd.DataFrame(columns=columns)
    rows = []
    for block, g in _blocks(df):
        g = g.dropna(subset=[metric])
        if g["model"].nunique() < 2:
            continue
        # an ensemble: each model's median over its seeds at each n
        agg = {metric: "median"} | ({cost[0]: "median"} if cost and cost[0] in g else {})
        per = g.groupby(["model", "n"], as_index=False).agg(agg)
        n, _ = rank_n(per, metric)
        at = per[per["n"] == n].sort_values(metric, kind="stable")
        if at["model"].nunique() < 2:
            continue
        best_value = float(at[metric].iloc[0])
        tied = [m for m, v in zip(at["model"], at[metric]) if v <= best_value * (1 + TIE)]
        ranking = " < ".join(f"{m} {v:.2e}" for m, v in zip(at["model"], at[metric]))
        orders = []
        for m in tied:
            s = per[per["model"] == m].sort_values("n")
            orders.append(f"{m} {fit_order(s['n'], s[metric]):.2f} "
                          f"(n {int(s['n'].min())}-{int(s['n'].max())})"
                          if s["n"].nunique() >= 2 else f"{m} –")
        ratio = "–"
        if cost and cost[0] in at and at[cost[0]].notna().all() and at[cost[0]].min() > 0:
            best_cost = float(at.loc[at["model"] == tied[0], cost[0]].iloc[0])
            ratio = f"{best_cost / float(at[cost[0]].min()):.2f} ({cost[1]})"
        rows.append({"block": block or "all cases", "n": int(n), "metric": label,
                     "best": (" ≈ ".join(tied) + (" (tied)" if len(tied) > 1 else "")),
                     "ranking": ranking, "order in dx (best)": "; ".join(orders),
                     "cost (best / cheapest)": ratio})
    return pd.DataFrame(rows, columns=columns)


__all__ = ["TIE", "primary_metric", "rank_blocks"]
