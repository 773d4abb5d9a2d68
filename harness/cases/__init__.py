"""Case kinds: one module per kind of case, each a frozen dataclass and a ``run``.

``KINDS`` maps a suite's ``kind`` to its case class; the class's ``run``
method returns the metrics of one case as a flat dict of plain values.
"""
import dataclasses

from .base import CaseError, case_id
from .cavity import CavityCase
from .channel import CouetteCase, PoiseuilleCase
from .hydrostatic import HydrostaticCase
from .openfoam import OpenFOAMCase
from .patch import PatchCase
from .taylor_green import TaylorGreenCase

KINDS = {cls.kind: cls for cls in (PatchCase, TaylorGreenCase, PoiseuilleCase, CouetteCase,
                                   HydrostaticCase, OpenFOAMCase, CavityCase)}


def field_names(kind) -> list:
    """The case fields of ``kind``, in order; [] for an unknown kind."""
    cls = KINDS.get(kind)
    return [f.name for f in dataclasses.fields(cls)] if cls is not None else []

__all__ = ["KINDS", "CaseError", "case_id", "field_names", "PatchCase", "TaylorGreenCase", "PoiseuilleCase",
           "CouetteCase", "HydrostaticCase", "OpenFOAMCase", "CavityCase"]
