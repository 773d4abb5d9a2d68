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


@pytest.mark.parametrize("dim,period", [(2, (1.0, 0.0)), (2, (1.0, 0.8)), (3, (1.0, 1.0, 0.0)),
                                        (3, (0.9, 1.0, 1.1))])
def test_periodic_pairs_match_minimum_image_brute_force(dim, period):
    rng = np.random.default_rng(11)
    box = np.where(np.array(period) > 0, period, 1.0)
    pos = rng.random((500 if dim == 2 else 700, dim)) * box
    pos[:5] = 0.0                       # on the box edge
    pos[5:10, 0] = period[0] * (1 - 1e-12)
    radius = 0.12
    nb = find_neighbours(pos, radius, period=period)
    assert pairs_of(nb) == brute_force_pairs(pos, radius, period)
    assert np.array_equal(nb.period, period)


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("cells", [5, 6, 7])
def test_periodic_pairs_in_boxes_of_few_cells(dim, cells):
    """Boxes of 5 (the fewest allowed: period = 2.5 radius), 6 and 7 cells per axis:
    every row's cell range wraps on at least one side, so the scan's split into runs
    with their image shifts is exercised everywhere, and no cell is visited twice."""
    rng = np.random.default_rng(cells)
    radius = 0.2
    period = (cells * radius / 2,) * dim     # REACH = 2 cells per radius
    pos = rng.random((400 if dim == 2 else 600, dim)) * period[0]
    pos[:4] = 0.0
    pos[4:8, 0] = period[0] * (1 - 1e-12)
    pos[8:12, 0] = -1e-17                    # np.mod gives exactly the period
    nb = find_neighbours(pos, radius, period=period)
    want = brute_force_pairs(pos, radius, period)
    assert pairs_of(nb) == want
    assert nb.n_pairs == len(want)           # and no pair listed twice


@pytest.mark.parametrize("dim,side,reach", [(2, 10, 3.0), (2, 40, 2.0), (2, 20, 5 ** 0.5),
                                            (3, 10, 3.0)])
def test_periodic_lattice_pairs_at_exactly_the_radius_are_listed_both_ways(dim, side,
                                                                            reach):
    """On a lattice many pairs lie at exactly the radius, where the rounding of the
    separation decides.  The periodic scan must round it the same way for i -> j and
    j -> i (found by review: with fastmath's reassociation it listed such pairs one
    way only, 80 of them on the 40^2 lattice) and as the brute force does."""
    dx = 1.0 / side
    g = (np.arange(side) + 0.5) * dx
    pos = np.stack(np.meshgrid(*[g] * dim, indexing="ij"), -1).reshape(-1, dim)
    for period in ((1.0,) * dim, (1.0,) + (0.0,) * (dim - 1)):
        pairs = pairs_of(find_neighbours(pos, reach * dx, period=period))
        assert all((j, i) in pairs for i, j in pairs)
        assert pairs == brute_force_pairs(pos, reach * dx, period)


def test_periodic_wraps_coordinates_outside_the_box():
    rng = np.random.default_rng(2)
    pos = rng.random((300, 2))
    shifted = pos + np.array([1.0, -2.0])  # whole periods away
    a = pairs_of(find_neighbours(pos, 0.1, period=(1.0, 1.0)))
    b = pairs_of(find_neighbours(shifted, 0.1, period=(1.0, 1.0)))
    assert a == b


def test_periodic_box_too_small_is_an_error():
    with pytest.raises(ValueError, match="shorter than 2.5"):
        find_neighbours(np.zeros((4, 2)), 0.5, period=(1.0, 0.0))


def test_the_pair_loops_unsigned_views_hold_the_same_pairs_and_operators_agree():
    """Neighbours.loop_indptr / loop_indices are the lists viewed as unsigned (no
    copy), of the width each array has, and an operator given a Neighbours whose
    arrays are int64 (so their views are uint64) agrees bit for bit with the
    search's own int32 lists."""
    from harness import operators
    from harness.neighbours import Neighbours

    rng = np.random.default_rng(4)
    pos = rng.random((500, 2))
    nb = find_neighbours(pos, 0.1)
    for signed, view in ((nb.indptr, nb.loop_indptr), (nb.indices, nb.loop_indices)):
        assert view.dtype.kind == "u" and view.dtype.itemsize == signed.dtype.itemsize
        assert np.shares_memory(view, signed) and np.array_equal(view, signed)
    wide = Neighbours(nb.indptr.copy(), nb.indices.astype(np.int64), nb.radius, nb.period)
    assert wide.loop_indices.dtype == np.uint64
    vals = np.sin(3.0 * pos)
    for model in ("VISC-01", "VISC-04"):
        a = operators.laplacian(model, pos, vals, 1e-3, 0.04, neighbours=nb)
        b = operators.laplacian(model, pos, vals, 1e-3, 0.04, neighbours=wide)
        assert np.array_equal(a, b)
