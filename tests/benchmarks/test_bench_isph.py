"""One ISPH step on a cavity layout, by phase (pytest-benchmark; not in the default run).

Run:  pytest -m bench tests/benchmarks/test_bench_isph.py --benchmark-enable -s
n = 100 and 200 particles per side: 10k and 40k fluid particles (plus walls).
The goal of the ISPH issue: <= 60 ms per step at 40k on this 2-core machine.

``test_isph_step_developed`` times the step the dx = 0.005 campaigns take after 100
untimed steps from rest, once per PPE cycle from the same state (read the two
cycles' ratio): ``flow = "cylinder"``, the cylinder campaign's case (A = 20, the CFL
step, one wall-pressure sweep, so two PPE solves), and ``flow = "cavity"``, the Re =
1000 cavity campaign's (the paper's run the issue's goal is sized for: one solve),
both VISC-04, each with a series record every SERIES_EVERY steps as the cases take
them, so that the mean over the rounds is the campaign's cost per step.  In the
cylinder a step then needs about 19 CG iterations (both
solves) with pyamg's symmetric cycle and about 15.5 with ours (20 before its finest
level smoothed with the current matrix, 2026-12-17); the campaign at t = 4.9 needed
about 25 with the symmetric cycle (40 PPE systems captured there), so this still
understates the campaign's step, by less than the lattice-start benchmark does.  Run
both in one session and read their ratio.
"""
import copy
import dataclasses

import pytest

from harness.cases.cavity import SERIES_EVERY, cavity_layout
from harness.cases.isph_common import initial_state
from harness.isph import Solver, SolverConfig
from harness.isph.ppe import AMG_METHODS, PPE_CYCLES, PressureSolver, _amg_hierarchy

pytestmark = pytest.mark.bench


@pytest.mark.parametrize("n", [100, 200])
@pytest.mark.parametrize("model", ["VISC-01", "VISC-04"])
def test_isph_step(benchmark, n, model):
    pos, vel, wall = cavity_layout(n)
    cfg = SolverConfig(model=model, dx=1.0 / n, nu=1e-3, u_ref=1.0, dt=1e-3)
    solver = Solver(cfg, initial_state(pos, vel, wall), series_every=10**9)
    for _ in range(12):  # JIT and the first AMG set-up outside the timing
        solver.step()
    solver.timers.clear()
    steps = 20
    benchmark.pedantic(solver.step, rounds=steps, iterations=1)
    per_phase = {k: v / steps for k, v in solver.timers.items()}
    benchmark.extra_info.update({f"{k}_s": v for k, v in per_phase.items()})
    benchmark.extra_info["fluid_particles"] = int((~wall).sum())
    print(f"\nn={n} {model}: {benchmark.stats.stats.median * 1e3:.1f} ms/step; "
          + ", ".join(f"{k} {v * 1e3:.1f} ms" for k, v in sorted(per_phase.items(),
                                                                 key=lambda kv: -kv[1])))


_DEVELOPED = {}


def _developed_case(n, flow):
    from harness.cases.cavity import CavityCase, reflect_into, wall_geometry
    from harness.cases.isph_common import config_for

    # the campaign case's own solver configuration (shifting, alpha, CFL step) and its
    # series interval (until 2026-12-25 this took a record every step: about 6 ms a
    # step, a tenth of it, that the campaign pays once in SERIES_EVERY steps)
    cylinder = flow == "cylinder"
    case = CavityCase(model="VISC-04", n=n, re=1000.0, cylinder=cylinder,
                      wall_pressure_sweeps=1 if cylinder else 0)
    cfg = config_for(case, nu=1.0 / case.re, u_ref=1.0)
    kw = dict(series_every=SERIES_EVERY, constraint=reflect_into(cylinder),
              wall_geometry=wall_geometry(cylinder))
    return cfg, kw


def _developed_state(n, flow):
    """The state after 100 steps from rest, run once per (n, flow) and shared by the
    cycles."""
    if (n, flow) not in _DEVELOPED:
        cfg, kw = _developed_case(n, flow)
        pos, vel, wall = cavity_layout(n, cylinder=flow == "cylinder")
        solver = Solver(cfg, initial_state(pos, vel, wall), **kw)
        for _ in range(100):
            solver.step()
        _DEVELOPED[n, flow] = solver.state
    return copy.deepcopy(_DEVELOPED[n, flow])


@pytest.mark.parametrize("cycle", PPE_CYCLES)
@pytest.mark.parametrize("n", [100, 200])
@pytest.mark.parametrize("flow", ["cylinder", "cavity"])
def test_isph_step_developed(benchmark, flow, n, cycle):
    cfg, kw = _developed_case(n, flow)
    state = _developed_state(n, flow)
    wall = state.is_wall
    solver = Solver(dataclasses.replace(cfg, ppe_cycle=cycle), state, **kw)
    solver.step()  # this solver's first hierarchy, outside the timing
    solver.timers.clear()
    start = solver.state.ppe_iterations
    steps = 2 * SERIES_EVERY   # whole series intervals: the mean holds the records' share
    benchmark.pedantic(solver.step, rounds=steps, iterations=1)
    per_phase = {k: v / steps for k, v in solver.timers.items()}
    iters = (solver.state.ppe_iterations - start) / steps
    benchmark.extra_info.update({f"{k}_s": v for k, v in per_phase.items()})
    benchmark.extra_info.update(fluid_particles=int((~wall).sum()), cg_iterations=iters)
    solves = "one sweep, two solves" if flow == "cylinder" else "one solve"
    print(f"\nn={n} {flow}, developed, {solves}, {cycle} cycle: "
          f"{benchmark.stats.stats.median * 1e3:.1f} ms/step (median; mean "
          f"{benchmark.stats.stats.mean * 1e3:.1f} ms, the campaign's cost per step), "
          f"{iters:.1f} CG iterations per step; " + ", ".join(
              f"{k} {v * 1e3:.1f} ms" for k, v in sorted(per_phase.items(),
                                                          key=lambda kv: -kv[1])))


_LATTICE_PPE = {}


def _lattice_ppe():
    """The PPE system of the 13th step of the 40k lattice cavity (test_isph_step's)."""
    if not _LATTICE_PPE:
        from conftest import last_ppe_system

        n = 200
        pos, vel, wall = cavity_layout(n)
        cfg = SolverConfig(model="VISC-01", dx=1.0 / n, nu=1e-3, u_ref=1.0, dt=1e-3)
        _LATTICE_PPE.update(last_ppe_system(Solver(cfg, initial_state(pos, vel, wall),
                                                   series_every=10**9), 13))
    return _LATTICE_PPE


@pytest.mark.parametrize("amg", AMG_METHODS)
def test_ppe_amg_setup(benchmark, amg):
    """One AMG set-up on the 40k lattice cavity's PPE matrix, per hierarchy, and the
    CG iterations that hierarchy then needs for its system (extra_info).  The solver
    builds a hierarchy every amg_every = 10 steps, so a tenth of the set-up is its
    share of a step: read the methods' set-up ratio together with their iterations
    (each about 4 ms at this size: a V-cycle and CG's own work)."""
    system = _lattice_ppe()
    a = system["a"]
    benchmark.pedantic(lambda: _amg_hierarchy(a, amg), rounds=10, iterations=1)
    solver = PressureSolver(amg=amg)
    x, ok = solver.solve(a, system["rhs"], system["x0"], 0)
    assert ok
    benchmark.extra_info.update(unknowns=int(a.shape[0]), cg_iterations=solver.last_iterations)
    print(f"\n{amg}: set-up {benchmark.stats.stats.median * 1e3:.1f} ms, "
          f"{solver.last_iterations} CG iterations")
