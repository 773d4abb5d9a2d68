"""Plain NumPy + scipy.spatial.cKDTree VISC-01: the *benchmark baseline only*.

Not used by any case or solver (those call :mod:`harness.operators`).  It
exists so benchmarks can report speed as a ratio against a straightforward
vectorised implementation measured in the same run.  The cubic-spline
factor F = W'/r is written out in NumPy here on purpose: the baseline must
not borrow the compiled code it is compared with.  ``tests/test_baseline.py``
checks it agrees with ``operators.laplacian("VISC-01", ...)``.
"""
from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree


def _cubic_f(r, h, dim):
    q = r / h
    sigma = 10.0 / (7.0 * np.pi * h * h) if dim == 2 else 1.0 / (np.pi * h**3)
    inner = sigma / h**2 * (-3.0 + 2.25 * q)
    outer = -0.75 * sigma / h**2 * (2.0 - q) ** 2 / np.where(q > 0, q, 1.0)
    return np.where(q < 1.0, inner, np.where(q < 2.0, outer, 0.0))


def visc01_numpy(pos, values, volume, h, eta=None, targets=None):
    """VISC-01 (Eq. 15) of scalar ``values``, cubic spline, neighbours by cKDTree."""
    pos = np.asarray(pos, dtype=float)
    n, dim = pos.shape
    eta = 0.01 * h if eta is None else eta
    vol = np.broadcast_to(np.asarray(volume, dtype=float), (n,))
    tree = cKDTree(pos)
    pairs = tree.query_pairs(2.0 * h, output_type="ndarray")
    i = np.concatenate([pairs[:, 0], pairs[:, 1]])
    j = np.concatenate([pairs[:, 1], pairs[:, 0]])
    if targets is not None:
        keep = np.asarray(targets)[i]
        i, j = i[keep], j[keep]
    d = pos[i] - pos[j]
    r2 = np.einsum("ij,ij->i", d, d)
    w = vol[j] * _cubic_f(np.sqrt(r2), h, dim) * r2 / (r2 + eta * eta)
    return 2.0 * np.bincount(i, weights=w * (values[i] - values[j]), minlength=n)
