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


def case_id(case) -> str:
    """Stable id: a readable prefix plus a hash of the canonical JSON of the fields.

    The same parameters give the same id on any machine and Python version.
    """
    fields = case_fields(case)
    blob = json.dumps(fields, sort_keys=True, separators=(",", ":"))
    digest = hashlib.sha1(blob.encode()).hexdigest()[:10]
    return f"{case.label()}-{digest}"


def require(cond: bool, field: str, value, expected: str) -> None:
    """Raise CaseError naming the field, its value and what was expected."""
    if not cond:
        raise CaseError(f"{field} = {value!r}: {expected}")
