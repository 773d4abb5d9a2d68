"""Kernels: normalisation, derivatives against finite differences, compact support."""
import math

import numpy as np
import pytest
from scipy.integrate import quad

from harness import kernels as K

NAMES = list(K.KERNELS)


@pytest.mark.parametrize("name", NAMES)
@pytest.mark.parametrize("dim", [2, 3])
def test_normalisation_integrates_to_one(name, dim):
    h = 0.37
    rs = K.SUPPORT[name] * h
    shell = (lambda r: 2 * math.pi * r) if dim == 2 else (lambda r: 4 * math.pi * r * r)
    breaks = [k * h for k in range(1, int(K.SUPPORT[name]))]
    total, _ = quad(lambda r: K.W(np.array([r]), h, dim, name)[0] * shell(r), 0, rs,
                    points=breaks, epsabs=1e-13, epsrel=1e-12)
    assert total == pytest.approx(1.0, abs=1e-9)


@pytest.mark.parametrize("name", NAMES)
@pytest.mark.parametrize("dim", [2, 3])
def test_derivatives_match_finite_differences(name, dim):
    h = 0.5
    # stay off the spline knots, where d2W has a kink (central differences
    # straddling it would be first-order only)
    r = np.linspace(0.013, K.SUPPORT[name] * h - 0.013, 211)
    r = r[np.min(np.abs(r[:, None] / h - np.arange(4)[None, :]), axis=1) > 1e-3]
    eps = 1e-5
    fd1 = (K.W(r + eps, h, dim, name) - K.W(r - eps, h, dim, name)) / (2 * eps)
    fd2 = (K.dW(r + eps, h, dim, name) - K.dW(r - eps, h, dim, name)) / (2 * eps)
    scale1 = np.abs(K.dW(r, h, dim, name)).max()
    scale2 = np.abs(K.d2W(r, h, dim, name)).max()
    # central differences: error ~ eps^2 * W''' ~ 1e-10 relative
    assert np.abs(fd1 - K.dW(r, h, dim, name)).max() < 1e-7 * scale1
    assert np.abs(fd2 - K.d2W(r, h, dim, name)).max() < 1e-7 * scale2


@pytest.mark.parametrize("name", NAMES)
@pytest.mark.parametrize("dim", [2, 3])
def test_compact_support_and_continuity(name, dim):
    h = 0.8
    rs = K.SUPPORT[name] * h
    outside = np.array([rs, rs * 1.0001, rs * 2, 1e3])
    for fn in (K.W, K.dW, K.d2W, K.F):
        assert np.all(fn(outside, h, dim, name) == 0.0)
    # W and dW are continuous at the knots and at the support radius
    for knot in [k * h for k in range(1, int(K.SUPPORT[name]) + 1)]:
        for fn in (K.W, K.dW):
            lo, hi = fn(np.array([knot - 1e-9, knot + 1e-9]), h, dim, name)
            assert abs(lo - hi) < 1e-6 * abs(fn(np.array([0.5 * h]), h, dim, name)[0])


@pytest.mark.parametrize("name", NAMES)
def test_F_is_dW_over_r_and_finite_at_zero(name):
    h = 1.0
    r = np.linspace(0.05, 2.9, 50)
    r = r[r < K.SUPPORT[name] * h]
    assert np.allclose(K.F(r, h, 2, name), K.dW(r, h, 2, name) / r, rtol=1e-12, atol=0)
    f0 = K.F(np.array([0.0]), h, 2, name)[0]
    assert np.isfinite(f0) and f0 < 0
    assert K.F(np.array([1e-7]), h, 2, name)[0] == pytest.approx(f0, rel=1e-5)


def test_unknown_kernel_is_a_clear_error():
    with pytest.raises(ValueError, match="unknown kernel 'gauss'"):
        K.W(np.array([0.1]), 1.0, 2, "gauss")
