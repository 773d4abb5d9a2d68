"""Gates: pass/fail checks of result records against stated thresholds.

Each gate type takes a ``metric`` (a record column) and a ``where`` filter
(key -> value or list of values).  Types:

* ``order_min``: within each ``by`` group, the convergence order
  (k in N = n^dim, or the order in 1/dx with ``vs = "dx"``) >= ``min``.
* ``less_than``: rows selected by ``a`` have metric < ``factor`` x the row
  of ``b`` with the same ``match`` keys (default: n), for every pair.
* ``max_value``: every selected row has metric <= ``max``.
* ``best_max``: the smallest metric among the selected rows (the best model,
  say) is <= ``max``; the detail names that row's model.
* ``rel_diff_max``: |a - b| / |b| <= ``max`` for every matched pair.
* ``decreasing``: within each ``by`` group the metric strictly decreases
  with n.
* ``best_decreasing``: the best model, the one with the smallest
  ``rank_metric`` (default: ``metric``) among the rows of ``rank_where``, has
  ``metric`` strictly decreasing with n within each ``by`` group (default: one
  group).  The ranking is fixed by ``rank_where`` alone, so the gate cannot pick
  whichever model happens to converge.  With ``tie`` (relative), every model
  whose rank value is within ``tie`` of the best counts as best, and each of
  them must pass: a ranking inside the run-to-run spread is not a ranking.

Every type also takes ``median_over`` (a list of case fields, e.g. ``["seed"]``):
the gate then sees one row per ensemble, the records that differ only in those
fields, holding the median of its metrics.  For a flow whose result moves with
round-off-sized changes of the start (Taylor-Green on the lattice,
suites/taylor_green_spread.toml), one run is one draw; the median of several is
what a threshold can be compared with.

A gate with no matching records fails (a gate that cannot see anything
must not pass), and so does one where a matching record lacks the metric.
Given the suite's cases (``expected``, see :func:`expected_frame`), a gate
also fails when a case it covers has no successful record: not yet run
(incomplete, for every type) or failed (for every type but the two best-model
ones, where a failed model is simply not a candidate; the best model's own
series must still be complete).  A convergence series with a hole must not
pass on the points that are left.
"""
from __future__ import annotations

import numpy as np
import pandas as pd

from .analysis import fit_order, select


class GateError(ValueError):
    """A malformed gate specification."""


GATE_TYPES = {
    "order_min": ({"metric": str, "min": float}, {"where": dict, "by": list, "vs": str}),
    "less_than": ({"metric": str, "a": dict, "b": dict},
                  {"where": dict, "match": list, "factor": float}),
    "max_value": ({"metric": str, "max": float}, {"where": dict}),
    "best_max": ({"metric": str, "max": float}, {"where": dict}),
    "rel_diff_max": ({"metric": str, "a": dict, "b": dict, "max": float},
                     {"where": dict, "match": list}),
    "decreasing": ({"metric": str}, {"where": dict, "by": list}),
    "best_decreasing": ({"metric": str, "rank_where": dict},
                        {"where": dict, "by": list, "rank_metric": str, "tie": float}),
}


#: optional keys of every gate type
COMMON_OPTIONAL = {"median_over": list}


def check_gate_spec(gtype: str, params: dict) -> None:
    required, optional = GATE_TYPES[gtype]
    optional = {**optional, **COMMON_OPTIONAL}
    for key, typ in required.items():
        if key not in params:
            raise GateError(f"missing key {key!r} for type {gtype!r}")
    allowed = {**required, **optional}
    for key, value in params.items():
        if key not in allowed:
            raise GateError(f"unknown key {key!r} for type {gtype!r} "
                            f"(allowed: {', '.join(allowed)})")
        typ = allowed[key]
        ok = (isinstance(value, (int, float)) and not isinstance(value, bool)
              if typ is float else isinstance(value, typ))
        if not ok:
            raise GateError(f"{key} = {value!r}: expected {typ.__name__}")
    if params.get("vs", "N") not in ("N", "dx"):
        raise GateError(f"vs = {params['vs']!r}: expected 'N' or 'dx'")
    if gtype == "best_decreasing" and "model" in params.get("where", {}):
        raise GateError("where.model: best_decreasing chooses the model itself "
                        "(restrict the candidates with rank_where)")
    if params.get("tie", 0.0) < 0:
        raise GateError(f"tie = {params['tie']!r}: expected >= 0")
    if "median_over" in params:
        over = params["median_over"]
        if not over or not all(isinstance(f, str) for f in over):
            raise GateError(f"median_over = {over!r}: expected a list of case fields")
        for f in over:
            if f in ("n", "model"):
                raise GateError(f"median_over: {f!r} is what a gate compares across; "
                                "a median over it is not an ensemble")


def _medians(df, over):
    """One row per ensemble (the records equal in every case field but ``over``):
    the case fields of its first record, every other numeric column's median, and
    ``ensemble_size``."""
    from .cases import field_names

    fields = {f for kind in df["kind"].dropna().unique()
              for f in field_names(kind)} if "kind" in df else set()
    keys = [c for c in df.columns if (c in fields or c == "kind") and c not in over]
    unknown = [f for f in over if f not in df]
    if unknown or df.empty:
        return df.iloc[0:0] if unknown else df
    ensemble = df[keys].astype(str).agg("|".join, axis=1)
    numeric = [c for c in df.columns if c not in keys and c not in over
               and pd.api.types.is_numeric_dtype(df[c])]
    first = df.groupby(ensemble, sort=False)[keys].first()
    med = df.groupby(ensemble, sort=False)[numeric].median()
    out = first.join(med)
    out["ensemble_size"] = df.groupby(ensemble, sort=False).size()
    return out.reset_index(drop=True)


def _groups(df, by):
    if not by:
        yield "all", df
        return
    for key, g in df.groupby(list(by), sort=True):
        key = key if isinstance(key, tuple) else (key,)
        yield ", ".join(f"{b}={k}" for b, k in zip(by, key)), g


def _pairs(df, gate):
    match = gate.params.get("match", ["n"])
    a = select(df, gate.params["a"])
    b = select(df, gate.params["b"])
    m = gate.params["metric"]
    merged = pd.merge(a[match + [m]], b[match + [m]], on=match, suffixes=("_a", "_b"))
    return merged, m, match


def _decreasing(df, metric, by):
    """(every group strictly decreasing in n, 'label: a, b, c; ...' in order of n)."""
    parts, ok = [], True
    for label, g in _groups(df, by):
        g = g.sort_values("n")
        vals = g[metric].to_numpy()
        series = ", ".join(f"{v:.3g}" for v in vals)
        if g["n"].duplicated().any():
            # two rows at one n (variants the filter did not separate): no series
            ok = False
            series += " (several rows at one n: the gate's where/by do not give one series)"
        else:
            ok &= bool(len(vals) >= 2 and np.all(np.diff(vals) < 0))
        parts.append(series if label == "all" else f"{label}: {series}")
    return ok, "; ".join(parts)


def _fmt_where(where):
    return ", ".join(f"{k} = {v}" for k, v in where.items())


def _best_decreasing(df_all, gate, result, expected):
    p = gate.params
    metric, rank = p["metric"], p.get("rank_metric", p["metric"])
    ranked = select(df_all, p["rank_where"])
    if ranked.empty or rank not in ranked:
        return {**result, "passed": False, "detail": "no records to rank the models by"}
    if ranked[rank].isna().any():
        return {**result, "passed": False,
                "detail": f"{int(ranked[rank].isna().sum())} of the records to rank by "
                          f"have no {rank}"}
    hole = _coverage(expected, p["rank_where"], allow_failed=True)
    if hole:
        return {**result, "passed": False, "detail": f"cannot rank yet: {hole}"}
    by_model = ranked.groupby("model")[rank].min().sort_values()
    best_value = float(by_model.iloc[0])
    tie = p.get("tie", 0.0)
    best = [m for m, v in by_model.items() if v <= best_value * (1.0 + tie)]
    head = (f"best model by {rank} at {_fmt_where(p['rank_where'])}: {best[0]}"
            if len(best) == 1 else
            f"{', '.join(best)} within {tie:.0%} of the best {rank} at "
            f"{_fmt_where(p['rank_where'])} (not ranked), each checked")
    parts, ok = [], True
    for model in best:
        where = {**(p.get("where") or {}), "model": model}
        df = select(df_all, where)
        if df.empty or metric not in df or df[metric].isna().any():
            ok = False
            parts.append(f"{model}: no {metric} values")
            continue
        hole = _coverage(expected, where, allow_failed=False)
        good, detail = _decreasing(df, metric, p.get("by", []))
        ok &= good and not hole
        parts.append(f"{model}: {detail}" + (f" ({hole})" if hole else ""))
    return {**result, "passed": ok, "detail": f"{head}; {metric} " + "; ".join(parts)}


def expected_frame(suite, records) -> pd.DataFrame:
    """One row per case of the suite (its fields) with ``state``: "ok",
    "failed" or "missing" from ``records`` (matched by case id)."""
    from .cases.base import case_fields, case_id

    state = {r.get("case_id"): r.get("status", "ok") for r in records}
    rows = []
    for case in suite.cases:
        cid = case_id(case)
        rows.append({**case_fields(case), "case_id": cid,
                     "state": state.get(cid, "missing")})
    return pd.DataFrame(rows)


def _coverage(expected, where, allow_failed) -> str:
    """'' if every suite case under ``where`` has a successful record, else why not."""
    if expected is None or expected.empty:
        return ""
    exp = select(expected, where)
    if exp.empty:
        return ""
    missing = exp[exp["state"] == "missing"]
    failed = exp[(exp["state"] != "ok") & (exp["state"] != "missing")]
    notes = []
    if len(missing):
        notes.append(f"incomplete: no record yet for {len(missing)} of the {len(exp)} cases "
                     f"it covers ({_ids(missing)})")
    if len(failed) and not allow_failed:
        notes.append(f"failed: {len(failed)} of the {len(exp)} cases it covers ({_ids(failed)})")
    return "; ".join(notes)


def _ids(frame, most=3):
    ids = list(frame["case_id"])
    return ", ".join(ids[:most]) + (f" and {len(ids) - most} more" if len(ids) > most else "")


def evaluate(gate, df: pd.DataFrame, expected: pd.DataFrame | None = None) -> dict:
    """Evaluate one gate on a records DataFrame -> dict(name, passed, detail, ...).

    ``expected``: the suite's cases (:func:`expected_frame`); without it the
    gate sees only the records it is given."""
    result = {"name": gate.name, "type": gate.type, "why": gate.why}
    over = gate.params.get("median_over")
    if over:
        reduced = _medians(df, over)
        out = _evaluate_type(gate, reduced, result, expected)
        sizes = select(reduced, gate.params.get("where")).get("ensemble_size")
        size = ("" if sizes is None or sizes.empty else
                f" ({sizes.min()}-{sizes.max()} records each)" if sizes.min() != sizes.max()
                else f" ({sizes.min()} records each)")
        return {**out, "detail": f"median over {', '.join(over)}{size}: {out['detail']}"}
    return _evaluate_type(gate, df, result, expected)


def _evaluate_type(gate, df, result, expected):
    if gate.type == "best_decreasing":
        return _best_decreasing(df, gate, result, expected)
    out = _evaluate(gate, df, result)
    hole = _coverage(expected, gate.params.get("where"),
                     allow_failed=gate.type == "best_max")
    if hole:
        out = {**out, "passed": False, "detail": f"{out['detail']}; {hole}"}
    return out


def _evaluate(gate, df, result):
    p = gate.params
    metric = p["metric"]
    df = select(df, p.get("where"))
    if df.empty or metric not in df:
        return {**result, "passed": False, "detail": "no records match this gate"}
    missing = int(df[metric].isna().sum())
    if missing:
        # a selected case without the value (e.g. no reference to compare with)
        return {**result, "passed": False,
                "detail": f"{missing} of {len(df)} matching records have no {metric}"}
    if gate.type == "decreasing":
        ok, detail = _decreasing(df, metric, p.get("by", ["model", "layout"]))
        return {**result, "passed": ok, "detail": detail}
    if gate.type == "order_min":
        parts, ok = [], True
        for label, g in _groups(df, p.get("by", ["model", "layout"])):
            g = g.sort_values("n")
            x = g["N"] if p.get("vs", "N") == "N" else 1.0 / g["dx"]
            k = fit_order(x, g[metric])
            ok &= bool(np.isfinite(k) and k >= p["min"])
            parts.append(f"{label}: {k:.3f}")
        return {**result, "passed": ok, "detail": "; ".join(parts) + f" (min {p['min']})"}
    if gate.type == "max_value":
        worst = float(df[metric].max())
        return {**result, "passed": bool(worst <= p["max"]),
                "detail": f"max {metric} = {worst:.3e} (limit {p['max']:.3e}, {len(df)} rows)"}
    if gate.type == "best_max":
        best = df.loc[df[metric].idxmin()]
        who = f" ({best['model']})" if "model" in best else ""
        return {**result, "passed": bool(best[metric] <= p["max"]),
                "detail": f"best {metric} = {best[metric]:.3e}{who} "
                          f"(limit {p['max']:.3e}, {len(df)} rows)"}
    merged, m, match = _pairs(df, gate)
    if merged.empty:
        return {**result, "passed": False, "detail": "no matched pairs of a and b"}
    a, b = merged[m + "_a"].to_numpy(), merged[m + "_b"].to_numpy()
    if gate.type == "less_than":
        factor = p.get("factor", 1.0)
        ok = bool(np.all(a < factor * b))
        ratio = a / b
        return {**result, "passed": ok,
                "detail": f"a/b over {len(merged)} pairs: max {ratio.max():.3e} "
                          f"(must be < {factor:g})"}
    rel = np.abs(a - b) / np.abs(b)
    return {**result, "passed": bool(rel.max() <= p["max"]),
            "detail": f"max |a-b|/|b| = {rel.max():.3e} over {len(merged)} pairs "
                      f"(limit {p['max']:.1e})"}


def evaluate_all(gates, df, expected=None) -> list[dict]:
    return [evaluate(g, df, expected) for g in gates]


def evaluate_suite(suite, records) -> list[dict]:
    """The suite's gates on its records, against its full list of cases."""
    from .analysis import records_frame

    return evaluate_all(suite.gates, records_frame(records), expected_frame(suite, records))
