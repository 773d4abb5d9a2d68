"""The step's compiled per-particle updates (harness.isph.arrays) against the NumPy
expressions they replace: the same values bit for bit, NaN rows outside the mask left
alone, the minimum image across a periodic wrap, non-finite values caught."""
import numpy as np
import pytest

from harness.isph import arrays


@pytest.fixture
def data():
    rng = np.random.default_rng(2)
    n, d = 500, 2
    mask = rng.random(n) < 0.7
    target = rng.standard_normal((n, d))
    inc = rng.standard_normal((n, d))
    inc[~mask] = np.nan                       # as lap u holds at walls
    return rng, n, d, mask, target, inc


def test_add_where_is_numpys_masked_add(data):
    rng, n, d, mask, target, inc = data
    expected = target.copy()
    np.add(expected, inc, out=expected, where=mask[:, None])
    got = target.copy()
    arrays.add_where(got, inc, mask)
    assert np.array_equal(got, expected)
    assert np.array_equal(got[~mask], target[~mask])


@pytest.mark.parametrize("dim", [2, 3])
def test_largest_move_takes_the_minimum_image(dim):
    rng = np.random.default_rng(3)
    per = np.array([1.0, 0.0, 2.0][:dim])
    built = rng.random((300, dim)) * np.where(per > 0, per, 1.0)
    moved = built + rng.uniform(-0.01, 0.01, built.shape)
    moved[7, 0] = (built[7, 0] + 0.03) % 1.0          # 0.03 across the wrap
    moved[9, 0] = built[9, 0] + 1.0 - 0.02            # a whole box away, less 0.02
    ref = moved - built
    for a in np.flatnonzero(per > 0):
        ref[:, a] -= per[a] * np.round(ref[:, a] / per[a])
    expected = np.sqrt((ref**2).sum(1).max())
    assert arrays.largest_move(built, moved, per) == pytest.approx(expected, rel=1e-15)
    assert expected >= 0.03 - 1e-12
    assert arrays.largest_move(built, built, per) == 0.0


def test_largest_speed2_catches_what_is_not_finite(data):
    rng, n, d, mask, target, inc = data
    speed2, finite = arrays.largest_speed2(target, target, mask)
    assert speed2 == np.max(np.einsum("nd,nd->n", target, target), where=mask, initial=0.0)
    assert finite
    v = target.copy()
    v[np.flatnonzero(~mask)[0]] = np.nan              # outside the mask: not counted
    assert arrays.largest_speed2(v, target, mask)[0] == speed2
    v[np.flatnonzero(mask)[3], 1] = np.inf
    assert arrays.largest_speed2(v, target, mask)[0] == np.inf
    v[np.flatnonzero(mask)[3], 1] = np.nan
    assert arrays.largest_speed2(v, target, mask)[0] == np.inf
    p = target.copy()
    p[np.flatnonzero(~mask)[1], 0] = np.nan           # any position, wall or fluid
    assert not arrays.largest_speed2(target, p, mask)[1]


@pytest.mark.parametrize("k", [1, 2, 3])
def test_first_order_carry_is_the_einsum(data, k):
    rng, n, d, mask, target, inc = data
    grad = rng.standard_normal((n, k, d))
    grad[~mask] = np.nan
    dr = rng.standard_normal((n, d))
    base = rng.standard_normal((n, k))
    expected = base.copy()
    np.add(expected, np.einsum("ncd,nd->nc", grad, dr), out=expected, where=mask[:, None])
    got = base.copy()
    arrays.add_first_order_carry(got, grad, dr, mask)
    assert np.array_equal(got, expected)


def test_wrap_is_numpys_mod_on_the_periodic_axes():
    """Values inside, below 0, at and beyond the period, and -0.0 / tiny negatives
    (np.mod(-1e-18, 1) rounds to 1.0): the same as np.mod bit for bit; open axes
    untouched."""
    rng = np.random.default_rng(4)
    per = np.array([1.0, 0.0, 0.7])
    pos = rng.uniform(-1.5, 2.5, (400, 3))
    pos[:6, 0] = [-0.0, -1e-18, 1.0, 2.0, -1.0, 1.0 - 1e-17]
    pos[6:9, 2] = [0.7, -0.7, 1.4 + 1e-16]
    expected = pos.copy()
    for a in (0, 2):
        expected[:, a] = np.mod(expected[:, a], per[a])
    got = pos.copy()
    arrays.wrap(got, per)
    assert np.array_equal(got, expected)
    assert np.array_equal(np.signbit(got), np.signbit(expected))
    assert np.array_equal(got[:, 1], pos[:, 1])
