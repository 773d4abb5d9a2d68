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
