"""Error norms, convergence-order fits and comparison tables (no file I/O).

Every relative error says what it is normalised by:
* ``err_eq21``: Eq. 21 exactly as printed, mean |(num - exact)/num| --
  normalised by the *numerical* value;
* ``err_mean_rel``: mean |(num - exact)/exact| -- by the analytic value;
* ``err_rel_l2``: ||num - exact||_2 / ||exact||_2;
* ``err_rel_linf``: max |num - exact| / max |exact|.
"""
from __future__ import annotations

import numpy as np
import pandas as pd

METRICS = {
    "err_eq21": "Eq. 21 (mean |num-exact|/|num|)",
    "err_mean_rel": "mean |num-exact|/|exact|",
    "err_rel_l2": "relative L2",
    "err_rel_linf": "relative L-infinity",
}


def error_norms(numeric, exact) -> dict:
    """The four error measures above for arrays of numerical and exact values."""
    numeric = np.asarray(numeric, dtype=float)
    exact = np.asarray(exact, dtype=float)
    diff = numeric - exact
    with np.errstate(divide="ignore", invalid="ignore"):
        eq21 = np.mean(np.abs(diff / numeric))
        mean_rel = np.mean(np.abs(diff / exact))
    return {
        "err_eq21": float(eq21),
        "err_mean_rel": float(mean_rel),
        "err_rel_l2": float(np.linalg.norm(diff) / np.linalg.norm(exact)),
        "err_rel_linf": float(np.abs(diff).max() / np.abs(exact).max()),
    }


def fit_order(x, err) -> float:
    """Least-squares slope of log(err) against log(x), sign flipped.

    With x = N (particle number) this is the paper's k (Figures 3, 5, 6); with
    x = 1/dx it is the order in the particle spacing.  NaN with < 2 points.
    """
    x = np.asarray(x, dtype=float)
    err = np.asarray(err, dtype=float)
    ok = (x > 0) & (err > 0) & np.isfinite(err)
    if ok.sum() < 2:
        return float("nan")
    slope = np.polyfit(np.log(x[ok]), np.log(err[ok]), 1)[0]
    return float(-slope)


def records_frame(records) -> pd.DataFrame:
    """Tidy DataFrame of successful records (one row per case)."""
    df = pd.DataFrame.from_records(list(records))
    if df.empty:
        return df
    if "status" in df:
        df = df[df["status"] == "ok"].copy()
    if "n" in df and "dim" in df:
        df["N"] = df["n"].astype(float) ** df["dim"]
    return df


def select(df: pd.DataFrame, where: dict | None) -> pd.DataFrame:
    """Rows matching every key of ``where`` (a value or a list of values)."""
    if not where:
        return df
    mask = np.ones(len(df), dtype=bool)
    for key, want in where.items():
        if key not in df:
            return df.iloc[0:0]
        want = want if isinstance(want, (list, tuple)) else [want]
        mask &= df[key].isin(want).to_numpy()
    return df[mask]


def orders(df: pd.DataFrame, metric: str, by=("model", "layout")) -> pd.DataFrame:
    """Convergence orders per group: k in N and the order in dx."""
    rows = []
    for key, g in df.groupby(list(by), sort=True):
        g = g.sort_values("n")
        key = key if isinstance(key, tuple) else (key,)
        rows.append({**dict(zip(by, key)),
                     "k_N": fit_order(g["N"], g[metric]),
                     "order_dx": fit_order(1.0 / g["dx"], g[metric]),
                     "n_min": int(g["n"].min()), "n_max": int(g["n"].max()),
                     "points": len(g)})
    return pd.DataFrame(rows)


def side_by_side(ours: pd.DataFrame, paper: pd.DataFrame, metric: str) -> pd.DataFrame:
    """Wide table n x model with our value, the paper's and ours/paper.

    ``ours`` holds one row per (n, model); ``paper`` is the tidy form of a
    paper table (columns n, model, value, note).
    """
    mine = ours.pivot_table(index="n", columns="model", values=metric, aggfunc="first")
    theirs = paper.pivot_table(index="n", columns="model", values="value", aggfunc="first")
    out = {}
    for model in sorted(set(mine.columns) | set(theirs.columns)):
        a = mine[model] if model in mine else pd.Series(dtype=float)
        b = theirs[model] if model in theirs else pd.Series(dtype=float)
        out[(model, "ours")] = a
        out[(model, "paper")] = b
        out[(model, "ours/paper")] = a / b
    table = pd.DataFrame(out)
    table.columns = pd.MultiIndex.from_tuples(table.columns)
    return table.sort_index()


def ranking(df: pd.DataFrame, metric: str) -> list[str]:
    """Models ordered by their geometric-mean metric (best first)."""
    g = df.groupby("model")[metric].apply(lambda s: float(np.exp(np.log(s).mean())))
    return list(g.sort_values().index)
