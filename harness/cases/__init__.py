"""Case kinds: one module per kind of case, each a frozen dataclass and a ``run``.

``KINDS`` maps a suite's ``kind`` to its case class; the class's ``run``
method returns the metrics of one case as a flat dict of plain values.
"""
from .base import CaseError, case_id
from .cavity import CavityCase
from .channel import CouetteCase, PoiseuilleCase
from .hydrostatic import HydrostaticCase
from .openfoam import OpenFOAMCase
from .patch import PatchCase
from .taylor_green import TaylorGreenCase

KINDS = {cls.kind: cls for cls in (PatchCase, TaylorGreenCase, PoiseuilleCase, CouetteCase,
                                   HydrostaticCase, OpenFOAMCase, CavityCase)}

__all__ = ["KINDS", "CaseError", "case_id", "PatchCase", "TaylorGreenCase", "PoiseuilleCase",
           "CouetteCase", "HydrostaticCase", "OpenFOAMCase", "CavityCase"]
