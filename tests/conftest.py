import numpy as np
import pytest

from harness import particles
from harness.kernels import support_radius


def make_lattice(n, dim=2, c=1.3, kernel="cubic", amplitude=0.0, seed=7):
    """Padded lattice on the unit box: (pos, inside, dx, h)."""
    dx = 1.0 / n
    h = c * dx
    pad = int(np.ceil(support_radius(kernel, h) / dx + 0.5 * amplitude)) + 1
    pos, inside = particles.lattice(n, dim, pad)
    pos = particles.perturb(pos, dx, amplitude, seed)
    return pos, inside, dx, h


@pytest.fixture
def lattice():
    return make_lattice
