"""Reruns of a suite's cases kept in other folders of the same store.

A long case is often rerun under another suite's name: the same parameters with
newer code (``suites/cavity_rerun.toml``), or from a start moved by a round-off-sized
amount (``suites/cavity_rerun_spread.toml``, ``suites/cavity_spread.toml``).  Such a
rerun is a *replicate* of the suite's case: the same scheme and parameters, differing
by round-off in the start or by code changes that keep the scheme (solver speed-ups,
another BLAS; each record's provenance names its commit), so the spread over
replicates is how far one run's number can be trusted.  The
cavity report sets its "not ranked" threshold from them where they exist.

Two records are replicates when every case field of their kind is equal except
``seed``, ``checkpoint_every`` (where the run pauses, not what it computes) and
``amplitude``, which may differ only below :data:`ROUNDOFF_AMPLITUDE` (a perturbation
of the start in units of dx; 0 is the exact lattice).
"""

from __future__ import annotations

import numpy as np

from .cases import field_names

#: starts moved by at most this many dx count as the same case (the spread suites
#: move the lattice by 1e-6 dx; disorder studies use 0.01-1 dx)
ROUNDOFF_AMPLITUDE = 1e-5

#: case fields that may differ between replicates (``amplitude`` within the bound)
FREE_FIELDS = ("seed", "checkpoint_every", "amplitude")


def _norm(value):
    # 1000 and 1000.0 (a TOML integer or float) are the same case
    if isinstance(value, bool) or value is None or isinstance(value, str):
        return value
    if isinstance(value, (int, float, np.integer, np.floating)):
        return float(value)
    return repr(value)


def replicate_key(record: dict, kind: str):
    """The fields that must agree for two records of ``kind`` to be replicates, or
    None for a record that is nobody's replicate (not ok, another kind, a start
    moved by more than round-off)."""
    if record.get("status", "ok") != "ok" or record.get("kind") != kind:
        return None
    if abs(float(record.get("amplitude") or 0.0)) > ROUNDOFF_AMPLITUDE:
        return None
    return tuple((f, _norm(record.get(f))) for f in field_names(kind) if f not in FREE_FIELDS)


def find_replicates(store, suite_name: str, kind: str, records: list[dict]) -> list[dict]:
    """Records in the other folders of ``store`` that replicate one of ``records``.

    Each folder is read as ``harness report`` reads its own suite (stale records left
    out, id-neutral fields filled, the cavity's comparisons recomputed), so a
    replicate's metrics are on the same footing as the suite's."""
    from .runner import folder_records

    wanted = {k for k in (replicate_key(r, kind) for r in records) if k is not None}
    root = store.root
    if not wanted or not root.is_dir():
        return []
    # one read of each folder per Store object: the index asks once per suite
    cache = store.__dict__.setdefault("_replicate_cache", {})
    out = []
    for d in sorted(p for p in root.iterdir() if p.is_dir()):
        if d.name == suite_name or d.name.startswith("."):
            continue
        if d.name not in cache:
            cache[d.name] = store.records(d.name)
        same_kind = [dict(r) for r in cache[d.name] if r.get("kind") == kind]
        if not same_kind:
            continue
        filled = folder_records(kind, same_kind, rescore=False)
        matched = [r for r in filled if replicate_key(r, kind) in wanted]
        if matched:
            out += folder_records(kind, matched)
    return out


def _run(r):
    """What tells two runs apart: a record copied unchanged into another folder (the
    campaign records kept beside cavity_dt's) is the same run, not a replicate."""
    prov = r.get("provenance") if isinstance(r.get("provenance"), dict) else {}
    return (r.get("case_id"), r.get("solver_wall_s"), r.get("steps"), prov.get("date"),
            r.get("u_min"))


def replicate_groups(records: list[dict], replicates: list[dict], kind: str) -> dict:
    """{case_id: [record, its replicates...]} for each ok record of ``records`` with at
    least one replicate in ``replicates`` (records of other suites: seeds within the
    suite are its own ensembles, not reruns); copies of the same run count once."""
    pool = {}
    for q in replicates:
        key = replicate_key(q, kind)
        if key is not None:
            pool.setdefault(key, {}).setdefault(_run(q), q)
    out = {}
    for r in records:
        key = replicate_key(r, kind)
        if key is None:
            continue
        others = [q for k, q in pool.get(key, {}).items() if k != _run(r)]
        if others:
            out[r["case_id"]] = [r] + others
    return out


def replicate_runs(records: list[dict], replicates: list[dict], kind: str,
                   metric: str) -> dict:
    """{case_id: [(suite, value), ...]} for each ok record of ``records`` with a
    finite ``metric``: its own value first, then those of its replicates in other
    suites (:func:`replicate_groups`), finite values only."""
    def value(r):
        v = r.get(metric)
        return float(v) if isinstance(v, (int, float)) and np.isfinite(v) else None

    groups = replicate_groups(records, replicates, kind)
    out = {}
    for r in records:
        if replicate_key(r, kind) is None or value(r) is None:
            continue
        runs = groups.get(r["case_id"], [r])
        out[r["case_id"]] = [(q.get("suite", ""), value(q)) for q in runs
                             if value(q) is not None]
    return out


def tie_width(case_ids, runs: dict):
    """The widest range (max - min) of a metric over the runs of one of ``case_ids``
    (from :func:`replicate_runs`), as (width, case_id, number of runs), or None when
    none of them has a rerun.  Two single runs whose values differ by less than this
    are not ranked: one case's runs alone already spread that far."""
    best = None
    for cid in case_ids:
        vals = [v for _, v in runs.get(cid, [])]
        if len(vals) >= 2:
            w = (max(vals) - min(vals), cid, len(vals))
            best = w if best is None or w[0] > best[0] else best
    return best


def pooled_error(runs: dict, case_id, ref=None):
    """A case's error from all its runs (:func:`replicate_runs`): the median of its
    values, or, given ``ref``, the distance of the median of its (signed) values from
    ``ref``; as (error, number of runs), None without values or with a non-finite
    ``ref``."""
    vals = [v for _, v in runs.get(case_id, [])]
    if not vals:
        return None
    if ref is None:
        return float(np.median(vals)), len(vals)
    if not np.isfinite(ref):
        return None
    return abs(float(np.median(vals)) - float(ref)), len(vals)


#: Err metrics as the distance of a signed value from a reference: with reruns, a
#: model's Err is that of the median of its runs' u_min, and the tie width is the
#: range of u_min over one case's runs (which bounds how far their Err can differ;
#: two runs on either side of the reference have close Err but far-apart u_min)
SIGNED = {"err_u_min": ("u_min", "ghia_u_min"), "err_u_min_of": ("u_min", "of_u_min")}


def case_error(runs: dict, row, metric: str):
    """:func:`pooled_error` of the case of ``row`` (a record row with ``case_id`` and,
    for the :data:`SIGNED` metrics, their reference) for ``metric``; ``runs`` holds the
    runs of :data:`SIGNED`'s signed value where ``metric`` has one."""
    case_id = getattr(row, "case_id", None)
    ref_key = SIGNED.get(metric, (metric, None))[1]
    if ref_key is None:
        return pooled_error(runs, case_id)
    ref = getattr(row, ref_key, None)
    return pooled_error(runs, case_id, float("nan") if ref is None else float(ref))


def spread(values) -> float | None:
    """(max - min) / median of ``values``; None below two values or a median <= 0."""
    v = np.asarray(list(values), dtype=float)
    if v.size < 2 or np.median(v) <= 0:
        return None
    return float((v.max() - v.min()) / np.median(v))


__all__ = ["FREE_FIELDS", "ROUNDOFF_AMPLITUDE", "SIGNED", "case_error", "find_replicates",
           "pooled_error", "replicate_groups", "replicate_key", "replicate_runs", "spread",
           "tie_width"]
