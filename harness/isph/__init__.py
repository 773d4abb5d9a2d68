"""Projection ISPH solver (Zheng, Ma & Shao 2018, Section 2, Eqs. 7-14).

The viscous term is any model of :mod:`harness.operators`; the solver never
chooses one itself.  See :mod:`harness.isph.solver` for the step.
"""
from .config import SolverConfig
from .solver import Solver, SolverDiverged
from .state import FlowState

__all__ = ["SolverConfig", "Solver", "SolverDiverged", "FlowState"]
