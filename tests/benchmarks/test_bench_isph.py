"""One ISPH step on a cavity layout, by phase (pytest-benchmark; not in the default run).

Run:  pytest -m bench tests/benchmarks/test_bench_isph.py --benchmark-enable -s
n = 100 and 200 particles per side: 10k and 40k fluid particles (plus walls).
The goal of the ISPH issue: <= 60 ms per step at 40k on this 2-core machine.
"""
import numpy as np
import pytest

from harness.cases.cavity import cavity_layout
from harness.cases.isph_common import initial_state
from harness.isph import Solver, SolverConfig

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
