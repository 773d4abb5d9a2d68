"""What every case kind shares: a stable id and field validation helpers."""
from __future__ import annotations

import dataclasses
import hashlib
import json


class CaseError(ValueError):
    """A case whose parameters are invalid (a user mistake, not a bug)."""


def case_fields(case) -> dict:
    """The case's parameters as a plain dict (the kind included)."""
    out = {"kind": case.kind}
    out.update(dataclasses.asdict(case))
    return out


def id_neutral(default, *, recorded_in=()):
    """A case field added after records existed: at ``default`` (which must
    reproduce the behaviour from before the field) it is left out of the id
    hash, so finished records keep their ids and are not recomputed.

    ``recorded_in``: case kinds in which ``default`` does *not* reproduce the
    old behaviour (a scheme change that matters only there).  Their records from
    before the field, which lack it, are stale (:func:`stale_record`): rerun by
    ``harness run`` and not read, so that they are never taken for the default."""
    return dataclasses.field(default=default, metadata={"id_omit_default": True,
                                                        "recorded_in": tuple(recorded_in)})


def stale_record(cls, record: dict) -> bool:
    """True for a record of ``cls`` written before an id-neutral field whose
    default changed the scheme for this kind (see :func:`id_neutral`)."""
    kind = getattr(cls, "kind", None)
    return any(kind in f.metadata.get("recorded_in", ()) and f.name not in record
               for f in dataclasses.fields(cls))


def record_status(cls, record: dict):
    """The record's status, with "stale" for a finished record of ``cls`` from
    before a scheme change of its kind (:func:`stale_record`; ``cls`` None: as
    stored).  What ``harness run``, ``list`` and ``compare`` go by."""
    status = record.get("status")
    if status == "ok" and cls is not None and stale_record(cls, record):
        return "stale"
    return status


def fill_id_neutral(cls, records: list[dict]) -> list[dict]:
    """Records written before an id-neutral field existed ran at its default."""
    for f in dataclasses.fields(cls):
        if f.metadata.get("id_omit_default"):
            for r in records:
                r.setdefault(f.name, f.default)
    return records


def case_id(case) -> str:
    """Stable id: a readable prefix plus a hash of the canonical JSON of the fields.

    The same parameters give the same id on any machine and Python version.
    Fields declared with :func:`id_neutral` count only when not at their default.
    """
    fields = case_fields(case)
    for f in dataclasses.fields(case):
        if f.metadata.get("id_omit_default") and fields[f.name] == f.default:
            del fields[f.name]
    blob = json.dumps(fields, sort_keys=True, separators=(",", ":"))
    digest = hashlib.sha1(blob.encode()).hexdigest()[:10]
    return f"{case.label()}-{digest}"


def require(cond: bool, field: str, value, expected: str) -> None:
    """Raise CaseError naming the field, its value and what was expected."""
    if not cond:
        raise CaseError(f"{field} = {value!r}: {expected}")
