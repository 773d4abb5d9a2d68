import numpy as np
import pytest

from harness import particles


@pytest.mark.parametrize("dim", [2, 3])
def test_lattice_counts_and_inside_mask(dim):
    pos, inside = particles.lattice(10, dim, pad=3)
    assert pos.shape == ((16) ** dim, dim) and inside.sum() == 10**dim
    assert np.all((pos[inside] > 0) & (pos[inside] < 1))
    assert np.all(np.any((pos[~inside] < 0) | (pos[~inside] > 1), axis=1))


@pytest.mark.parametrize("generator", particles.GENERATORS)
def test_perturbation_bounded_and_seeded(generator):
    pos, _ = particles.lattice(20, 2, pad=2)
    dx = 0.05
    a = particles.perturb(pos, dx, 0.6, seed=4, generator=generator)
    b = particles.perturb(pos, dx, 0.6, seed=4, generator=generator)
    c = particles.perturb(pos, dx, 0.6, seed=5, generator=generator)
    assert np.array_equal(a, b) and not np.array_equal(a, c)
    shift = (a - pos) / dx
    assert np.abs(shift).max() <= 0.3 + 1e-12          # amplitude/2
    assert np.abs(shift.mean(axis=0)).max() < 0.02     # centred
    assert np.array_equal(particles.perturb(pos, dx, 0.0, 4, generator), pos)


def test_unknown_generator():
    with pytest.raises(ValueError, match="generator"):
        particles.perturb(np.zeros((3, 2)), 0.1, 1.0, 1, "sobol")
