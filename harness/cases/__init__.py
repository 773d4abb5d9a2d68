"""Case kinds: one module per kind of case, each a frozen dataclass and a ``run``.

``KINDS`` maps a suite's ``kind`` to its case class; the class's ``run``
method returns the metrics of one case as a flat dict of plain values.
"""
from .base import CaseError, case_id
from .patch import PatchCase

KINDS = {PatchCase.kind: PatchCase}

__all__ = ["KINDS", "CaseError", "case_id", "PatchCase"]
