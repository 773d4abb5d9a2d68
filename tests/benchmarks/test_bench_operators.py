"""Speed benchmarks (pytest-benchmark); not in the default test run.

Run:  pytest -m bench tests/benchmarks --benchmark-enable
Layouts are the patch test's disordered lattices (Table 3's setting) with
padding: 100^2 (11k particles), 400^2 (168k), 1000^2 (1.02M).  numba's JIT
is triggered before timing.  Ratios against the NumPy/cKDTree baseline are
measured in the same run and printed, and kept in ``extra_info``.
"""
import numba
import numpy as np
import pytest

from harness import operators
from harness.baseline import visc01_numpy
from harness.cases.patch import PatchCase, _layout
from harness.kernels import support_radius
from harness.neighbours import find_neighbours
from harness.timing import median_time

pytestmark = pytest.mark.bench
SIZES = [100, 400, 1000]


def setup_layout(n):
    case = PatchCase(model="VISC-01", n=n, layout="disordered")
    _, pos, inside, dx, h = _layout(case)
    f = (pos**4).sum(1)
    nb = find_neighbours(pos, support_radius("cubic", h), inside)
    return pos, inside, dx, h, f, nb


@pytest.fixture(scope="module", params=SIZES, ids=lambda n: f"n{n}")
def layout(request):
    return setup_layout(request.param)


def test_neighbour_search(benchmark, layout):
    pos, inside, dx, h, f, nb = layout
    radius = support_radius("cubic", h)
    find_neighbours(pos, radius, inside)
    benchmark(find_neighbours, pos, radius, inside)
    benchmark.extra_info["pairs"] = nb.n_pairs


@pytest.mark.parametrize("model", operators.MODELS)
def test_operator(benchmark, layout, model):
    pos, inside, dx, h, f, nb = layout
    run = lambda: operators.laplacian(model, pos, f, dx * dx, h, neighbours=nb, targets=inside)
    run()
    benchmark(run)
    benchmark.extra_info["pairs_per_second"] = nb.n_pairs / benchmark.stats.stats.median


def test_visc01_with_neighbours_vs_numpy_baseline(benchmark, layout):
    """The goal: >= 10x the NumPy/cKDTree baseline at 400^2, neighbour search included."""
    pos, inside, dx, h, f, nb = layout
    run = lambda: operators.laplacian("VISC-01", pos, f, dx * dx, h, targets=inside)
    run()
    benchmark(run)
    ours = benchmark.stats.stats.median
    _, base = median_time(lambda: visc01_numpy(pos, f, dx * dx, h, targets=inside), 3)
    benchmark.extra_info.update(baseline_s=base, ratio=base / ours)
    print(f"\nn={int(round(1 / dx))}: VISC-01 + neighbours {ours * 1e3:.1f} ms, "
          f"NumPy/cKDTree baseline {base * 1e3:.1f} ms, ratio {base / ours:.1f}x")


def test_visc01_thread_scaling(benchmark):
    """The goal: >= 1.6x from 1 to 2 threads (400^2, neighbours given)."""
    if numba.config.NUMBA_NUM_THREADS < 2:
        pytest.skip("needs 2 numba threads")
    pos, inside, dx, h, f, nb = setup_layout(400)
    run = lambda: operators.laplacian("VISC-01", pos, f, dx * dx, h, neighbours=nb,
                                      targets=inside)
    old = numba.get_num_threads()
    try:
        numba.set_num_threads(1)
        _, one = median_time(run, 7)
        numba.set_num_threads(2)
        run()
        benchmark(run)
    finally:
        numba.set_num_threads(old)
    two = benchmark.stats.stats.median
    benchmark.extra_info.update(one_thread_s=one, speedup=one / two,
                                pairs_per_second=nb.n_pairs / two)
    print(f"\nVISC-01 400^2: 1 thread {one * 1e3:.1f} ms, 2 threads {two * 1e3:.1f} ms, "
          f"speed-up {one / two:.2f}x, {nb.n_pairs / two:.3g} pairs/s")
