import numpy as np

from harness import operators
from harness.baseline import visc01_numpy
from conftest import make_lattice


def test_numpy_baseline_agrees_with_the_registry():
    pos, inside, dx, h = make_lattice(30, 2, amplitude=0.7)
    f = (pos**4).sum(1)
    ours = operators.laplacian("VISC-01", pos, f, dx**2, h, targets=inside)[inside]
    base = visc01_numpy(pos, f, dx**2, h, targets=inside)[inside]
    assert np.allclose(base, ours, rtol=1e-10, atol=1e-10 * np.abs(ours).max())
