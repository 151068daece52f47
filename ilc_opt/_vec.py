"""Inner products and norms of long vectors without BLAS.

NumPy's ``a @ b`` and ``np.linalg.norm`` call a multi-threaded BLAS: for vectors of
10^4-10^5 entries it splits the sum over threads, and while the machine's other cores are
busy each call waits for a thread to be scheduled. Measured on a 2-core machine with one
core busy: ``np.linalg.norm`` of 16 000 entries 12 ms and a dot product of 128 000
entries 5-8 ms (median), against 0.05 ms in one thread. ``np.einsum`` sums in NumPy's own
(vectorised, single-threaded) loop at about 0.07 ms for 128 000 entries, loaded or not.
"""

from __future__ import annotations

import numpy as np

__all__ = ["dot", "norm"]


def dot(a: np.ndarray, b: np.ndarray) -> float:
    """``sum_i a_i b_i`` over all entries of two arrays of the same shape."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    return float(np.einsum("i,i->", a.ravel(), b.ravel()))


def norm(x: np.ndarray) -> float:
    """The Euclidean (Frobenius) norm ``sqrt(sum_i x_i^2)`` of all entries of ``x``."""
    return float(np.sqrt(dot(x, x)))
