"""Cell-linked-list neighbour search against brute force."""
import numpy as np
import pytest

from harness.neighbours import brute_force_pairs, find_neighbours


def pairs_of(nb):
    out = set()
    for i in range(len(nb.indptr) - 1):
        for j in nb.indices[nb.indptr[i]:nb.indptr[i + 1]]:
            out.add((i, int(j)))
    return out


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_random_sets_match_brute_force(dim, seed):
    rng = np.random.default_rng(seed)
    pos = rng.random((600 if dim == 2 else 900, dim)) * [1.0, 0.7, 1.3][:dim]
    radius = 0.09
    nb = find_neighbours(pos, radius)
    got = pairs_of(nb)
    assert got == brute_force_pairs(pos, radius)
    assert nb.n_pairs == len(got)  # no pair listed twice


@pytest.mark.parametrize("dim", [2, 3])
def test_particles_on_cell_edges(dim):
    # lattice spacing equal to the cell size: neighbours at exactly r = radius
    # sit on cell edges and must be excluded (strict <), diagonals too
    radius = 0.25
    axes = [np.arange(0, 1.0001, radius)] * dim
    pos = np.stack([g.ravel() for g in np.meshgrid(*axes, indexing="ij")], 1)
    for rad in (radius, radius * (1 + 1e-12), radius * 1.5, radius * 2):
        assert pairs_of(find_neighbours(pos, rad)) == brute_force_pairs(pos, rad)


@pytest.mark.parametrize("dim", [2, 3])
def test_duplicate_positions(dim):
    rng = np.random.default_rng(5)
    base = rng.random((200, dim))
    pos = np.concatenate([base, base[:50], base[:10]])  # triples and doubles
    nb = find_neighbours(pos, 0.15)
    got = pairs_of(nb)
    assert got == brute_force_pairs(pos, 0.15)
    assert (0, 200) in got and (200, 250) in got


def test_targets_restrict_rows_but_not_neighbours():
    rng = np.random.default_rng(3)
    pos = rng.random((400, 2))
    mask = pos[:, 0] < 0.5
    nb = find_neighbours(pos, 0.1, targets=mask)
    full = brute_force_pairs(pos, 0.1)
    assert pairs_of(nb) == {(i, j) for (i, j) in full if mask[i]}


def test_bad_input():
    with pytest.raises(ValueError, match="shape"):
        find_neighbours(np.zeros((5, 4)), 0.1)
    with pytest.raises(ValueError, match="positive"):
        find_neighbours(np.zeros((5, 2)), 0.0)
    with pytest.raises(ValueError, match="NaN"):
        find_neighbours(np.full((5, 2), np.nan), 0.1)
