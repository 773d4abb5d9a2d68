"""HTML reports of a suite's records: ``build_report(suite, records, gates, out_dir)``.

The report writes ``out_dir/index.html`` (Jinja2 template in ``templates/``,
inline CSS, no external resources) and its PNG figures next to it.  It never
recomputes physics: every number comes from the records or the reference
tables.  One module per suite kind builds the kind-specific sections; the page
skeleton, provenance, gate table, failed-cases table and formula audit are
shared (:mod:`harness.report.common`).
"""
from __future__ import annotations

from pathlib import Path


def _patch(suite, records, gates, out_dir):
    from .patch import build

    return build(suite, records, gates, out_dir)


def _flows(suite, records, gates, out_dir):
    from .flows import build

    return build(suite, records, gates, out_dir)


def _cavity(suite, records, gates, out_dir):
    from .cavity import build

    return build(suite, records, gates, out_dir)


def _openfoam(suite, records, gates, out_dir):
    from .openfoam import build

    return build(suite, records, gates, out_dir)


#: suite kind -> builder(suite, records, gates, out_dir) -> Path of index.html
BUILDERS = {"patch": _patch, "taylor_green": _flows, "poiseuille": _flows, "couette": _flows,
            "hydrostatic": _flows, "cavity": _cavity, "openfoam": _openfoam}


#: report kinds whose pages use reruns of their cases from other suites of the store
#: (``suite["replicates"]``, :func:`harness.replicates.find_replicates`)
USES_REPLICATES = {"cavity"}


def build_report(suite: dict, records: list[dict], gates: list[dict], out_dir) -> Path:
    """Write ``out_dir/index.html`` and its figures for ``suite``; return the html path.

    ``suite``: dict with name, kind, description, path and provenance;
    ``records``: one flat dict per case (records whose status is not "ok" are
    listed as failed and excluded from the physics); ``gates``: dicts with
    name, type, why, passed, detail; ``suite["replicates"]`` (optional, kinds in
    :data:`USES_REPLICATES`): reruns of the suite's cases stored in other suites.  ValueError for an unknown ``suite["kind"]``.
    """
    kind = suite.get("kind") if isinstance(suite, dict) else None
    if kind not in BUILDERS:
        raise ValueError(f"no report for suite kind {kind!r}; known kinds: {sorted(BUILDERS)}")
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    return Path(BUILDERS[kind](suite, list(records), list(gates or []), out_dir))


__all__ = ["BUILDERS", "USES_REPLICATES", "build_report"]
