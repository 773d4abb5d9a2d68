"""Two result stores side by side: which cases' errors or times changed.

``compare_stores(a, b, suite=None, threshold=0.1)`` matches the records of
each suite present in both stores by ``case_id`` and lists every metric whose
relative change ``(B - A) / |A|`` exceeds ``threshold``.  Compared metrics:
error measures (keys starting ``err_``) and times (keys starting ``time_``
and ``wall_time_s``), numeric scalars only.  Records whose status is not "ok"
are not compared; a case whose status differs between the stores is listed.
A record from before a scheme change of its kind that kept the ids (see
:func:`harness.cases.base.stale_record`) counts as status "stale", so it is
listed rather than compared with a record of the new scheme.
No physics is recomputed: this reads JSON records only.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

from .runner import Store

TIME_KEYS = ("wall_time_s",)


def is_error_metric(key: str) -> bool:
    return key.startswith("err_")


def is_time_metric(key: str) -> bool:
    return key.startswith("time_") or key in TIME_KEYS


def _number(value) -> float | None:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return None
    return float(value)


def relative_change(a: float, b: float) -> float:
    """(b - a) / |a|; 0 when both are equal (NaN == NaN here), inf when a = 0 != b."""
    if a == b or (math.isnan(a) and math.isnan(b)):
        return 0.0
    if math.isnan(a) or math.isnan(b):
        return math.nan
    if a == 0.0:
        return math.inf
    return (b - a) / abs(a)


@dataclass
class Change:
    suite: str
    case_id: str
    metric: str
    a: float
    b: float
    rel: float  # (b - a) / |a|; NaN when one side is NaN

    @property
    def kind(self) -> str:
        return "error" if is_error_metric(self.metric) else "time"


@dataclass
class SuiteComparison:
    suite: str
    matched: int = 0
    only_a: list = field(default_factory=list)
    only_b: list = field(default_factory=list)
    status_changed: list = field(default_factory=list)  # (case_id, status A, status B)
    changes: list = field(default_factory=list)


@dataclass
class Comparison:
    store_a: str
    store_b: str
    threshold: float
    suites: list = field(default_factory=list)

    @property
    def changes(self) -> list[Change]:
        return [c for s in self.suites for c in s.changes]


class CompareError(ValueError):
    """Stores that cannot be compared (missing, no common suite); one line."""


def store_suites(root) -> list[str]:
    """Names of the suite folders under a store root that hold records."""
    root = Path(root)
    if not root.is_dir():
        return []
    return sorted(p.name for p in root.iterdir()
                  if p.is_dir() and not p.name.startswith(".")
                  and any(not f.name.startswith(".") for f in p.glob("*.json")))


def _status(record: dict):
    from .cases import KINDS
    from .cases.base import record_status

    return record_status(KINDS.get(record.get("kind")), record)


def compare_records(suite: str, recs_a: list[dict], recs_b: list[dict],
                    threshold: float) -> SuiteComparison:
    """The changes between two lists of records of one suite."""
    by_a = {r["case_id"]: r for r in recs_a if "case_id" in r}
    by_b = {r["case_id"]: r for r in recs_b if "case_id" in r}
    out = SuiteComparison(suite)
    out.only_a = sorted(set(by_a) - set(by_b))
    out.only_b = sorted(set(by_b) - set(by_a))
    for cid in sorted(set(by_a) & set(by_b)):
        ra, rb = by_a[cid], by_b[cid]
        out.matched += 1
        sa, sb = _status(ra), _status(rb)
        if sa != sb:
            out.status_changed.append((cid, sa, sb))
        if sa != "ok" or sb != "ok":
            continue
        for key in sorted(set(ra) & set(rb)):
            if not (is_error_metric(key) or is_time_metric(key)):
                continue
            va, vb = _number(ra[key]), _number(rb[key])
            if va is None or vb is None:
                continue
            rel = relative_change(va, vb)
            if math.isnan(rel) or abs(rel) > threshold:
                out.changes.append(Change(suite, cid, key, va, vb, rel))
    # errors first, then times; within each the largest change first
    out.changes.sort(key=lambda c: (c.kind != "error", c.metric,
                                    -abs(c.rel) if not math.isnan(c.rel) else -math.inf,
                                    c.case_id))
    return out


def compare_stores(a, b, suite: str | None = None, threshold: float = 0.1) -> Comparison:
    """Compare the suites present in both stores (only ``suite`` when given)."""
    if threshold < 0 or math.isnan(threshold):
        raise CompareError(f"--threshold = {threshold}: must be >= 0")
    for root in (a, b):
        if not Path(root).is_dir():
            raise CompareError(f"{root}: no such result store directory")
    sa, sb = store_suites(a), store_suites(b)
    if suite is not None:
        missing = [str(r) for r, names in ((a, sa), (b, sb)) if suite not in names]
        if missing:
            raise CompareError(f"--suite = {suite!r}: no records in "
                               f"{' and '.join(missing)} (suites there: "
                               f"{', '.join(sorted(set(sa) | set(sb))) or 'none'})")
        names = [suite]
    else:
        names = sorted(set(sa) & set(sb))
        if not names:
            raise CompareError(f"{a} ({', '.join(sa) or 'empty'}) and {b} "
                               f"({', '.join(sb) or 'empty'}) have no suite in common")
    store_a, store_b = Store(a), Store(b)
    result = Comparison(str(a), str(b), threshold)
    for name in names:
        result.suites.append(compare_records(name, store_a.records(name),
                                             store_b.records(name), threshold))
    return result


# ---------------------------------------------------------------- text output
def _fmt_rel(rel: float) -> str:
    if math.isnan(rel):
        return "nan"
    if math.isinf(rel):
        return "+inf" if rel > 0 else "-inf"
    if abs(rel) >= 10:
        return f"x{1 + rel:.3g}"
    return f"{100 * rel:+.1f}%"


def _table(rows: list[list[str]], header: list[str], right: set[int]) -> list[str]:
    widths = [max(len(str(x)) for x in col) for col in zip(header, *rows)]

    def line(cells):
        return "  ".join(str(c).rjust(w) if i in right else str(c).ljust(w)
                         for i, (c, w) in enumerate(zip(cells, widths))).rstrip()

    return [line(header), line(["-" * w for w in widths]), *map(line, rows)]


def format_comparison(cmp: Comparison) -> str:
    """The comparison as plain-text tables (what ``harness compare`` prints)."""
    pct = f"{100 * cmp.threshold:g}%"
    lines = [f"A: {cmp.store_a}", f"B: {cmp.store_b}",
             f"listed: |B - A| / |A| > {pct} for err_* (errors), time_* and wall_time_s "
             "(times; only comparable between serial runs on one machine)"]
    for s in cmp.suites:
        n_err = sum(c.kind == "error" for c in s.changes)
        n_time = len(s.changes) - n_err
        lines += ["", f"suite {s.suite}: {s.matched} cases in both, {len(s.only_a)} only in A, "
                      f"{len(s.only_b)} only in B; {n_err} error and {n_time} time "
                      f"change(s) beyond {pct}"]
        for title, kind in (("errors", "error"), ("times", "time")):
            rows = [[c.case_id, c.metric, f"{c.a:.4g}", f"{c.b:.4g}", _fmt_rel(c.rel)]
                    for c in s.changes if c.kind == kind]
            if rows:
                lines += ["", f"  {title} changed:"]
                lines += ["  " + x for x in _table(rows, ["case_id", "metric", "A", "B",
                                                          "change"], {2, 3, 4})]
        if s.status_changed:
            lines += ["", "  status changed:"]
            lines += ["  " + x for x in _table([[cid, str(a), str(b)] for cid, a, b
                                                in s.status_changed],
                                               ["case_id", "A", "B"], set())]
        for label, ids in (("only in A", s.only_a), ("only in B", s.only_b)):
            if ids:
                shown = ", ".join(ids[:8]) + (f", ... ({len(ids)} in all)" if len(ids) > 8 else "")
                lines.append(f"  {label}: {shown}")
        if not s.changes and not s.status_changed:
            lines.append(f"  no error or time changed by more than {pct}")
    return "\n".join(lines)
