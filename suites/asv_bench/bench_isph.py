"""asv speed benchmark: one ISPH solver step on the cavity layout (the ISPH issue, section 3).

n = 100 and 200 particles per side: 10k and 40k fluid particles plus 4 wall
layers.  ``setup`` runs 12 steps first, so numba's JIT and the first pyamg
hierarchy are never timed; a timed step may include an AMG rebuild (every 10
steps), as a real run does.  The per-phase split is in the pytest-benchmark
twin, tests/benchmarks/test_bench_isph.py.
"""
# modules, not classes: asv instantiates every class in a benchmark module's namespace
from harness import isph
from harness.cases import cavity, isph_common


class TimeISPHStep:
    params = (["VISC-01", "VISC-04"], [100, 200])
    param_names = ["model", "n"]
    timeout = 300
    number = 1
    repeat = 10

    def setup(self, model, n):
        pos, vel, wall = cavity.cavity_layout(n)
        cfg = isph.SolverConfig(model=model, dx=1.0 / n, nu=1e-3, u_ref=1.0, dt=1e-3)
        self.solver = isph.Solver(cfg, isph_common.initial_state(pos, vel, wall),
                                 series_every=10**9)
        for _ in range(12):
            self.solver.step()

    def time_step(self, model, n):
        self.solver.step()


class TimeISPHStepDeveloped:
    """The step the dx = 0.005 cylinder campaign takes, past its first steps from rest.

    The case's own configuration (A = 20, CFL step, one wall-pressure sweep: two PPE
    solves); ``setup_cache`` runs 100 steps once (about a minute at n = 200) and hands
    the state on, and ``setup`` takes one more untimed step, so that the timed one
    neither builds a fresh hierarchy nor JIT-compiles.  After 100 steps a step needs
    about 19 CG iterations against about 25 at t = 4.9 in the campaign, so this still
    understates it (docs/speed.md).
    """

    params = [100, 200]
    param_names = ["n"]
    timeout = 900
    number = 1
    repeat = 10

    def _solver(self, n, state):
        case = cavity.CavityCase(model="VISC-04", n=n, re=1000.0, cylinder=True,
                                 wall_pressure_sweeps=1)
        cfg = isph_common.config_for(case, nu=1.0 / case.re, u_ref=1.0)
        return isph.Solver(cfg, state, series_every=10**9,
                           constraint=cavity.reflect_into(True),
                           wall_geometry=cavity.wall_geometry(True))

    def setup_cache(self):
        states = {}
        for n in self.params:
            pos, vel, wall = cavity.cavity_layout(n, cylinder=True)
            solver = self._solver(n, isph_common.initial_state(pos, vel, wall))
            for _ in range(100):
                solver.step()
            states[n] = solver.state
        return states

    def setup(self, states, n):
        self.solver = self._solver(n, states[n])
        self.solver.step()

    def time_step(self, states, n):
        self.solver.step()
