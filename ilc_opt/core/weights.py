"""Expansion of cost weights to time-varying matrices.

Learning laws accept a weight as a scalar ``w`` (w I), a vector ``(n,)`` (a diagonal), a
matrix ``(n, n)`` or a time-varying stack ``(N, n, n)``; :func:`expand_weight` turns any of
these into the ``(N, n, n)`` stack. :func:`masked_output_weight` applies the tracking mask
of a reference: Q_t <- M_t Q_t M_t with M_t = diag(mask_t), so untracked samples and
channels carry no weight (point-to-point tracking in the Riccati sweep).
:func:`weighted_sq_norm` is the cost ``sum_t w_t' Q_t w_t`` of a trajectory under a stack.
"""

from __future__ import annotations

import numpy as np

from ..errors import ShapeError, ValueRangeError

__all__ = ["expand_weight", "masked_output_weight", "weighted_sq_norm"]


def expand_weight(name: str, W: object, N: int, n: int) -> np.ndarray:
    """Return weight ``W`` as a symmetric ``(N, n, n)`` stack; see the module docstring."""
    arr = np.asarray(W, dtype=float)
    if arr.ndim == 0:
        one = float(arr) * np.eye(n)
    elif arr.ndim == 1 and arr.shape == (n,):
        one = np.diag(arr)
    elif arr.ndim == 2 and arr.shape == (n, n):
        one = arr
    elif arr.ndim == 3 and arr.shape == (N, n, n):
        if not np.all(np.isfinite(arr)):
            raise ValueRangeError(f"{name}: non-finite weight")
        return np.ascontiguousarray(0.5 * (arr + np.swapaxes(arr, 1, 2)))
    else:
        raise ShapeError(
            f"{name}: expected a scalar, ({n},), ({n}, {n}) or ({N}, {n}, {n}), got {arr.shape}"
        )
    if not np.all(np.isfinite(one)):
        raise ValueRangeError(f"{name}: non-finite weight")
    # a constant weight: symmetrised once, then repeated (one copy of the stack)
    return np.ascontiguousarray(np.broadcast_to(0.5 * (one + one.T), (N, n, n)))


def masked_output_weight(Q: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """Apply a tracking mask ``(N, ny)`` to a ``(N, ny, ny)`` output weight."""
    m = mask.astype(float)
    return Q * m[:, :, None] * m[:, None, :]


def weighted_sq_norm(Q: np.ndarray, w: np.ndarray) -> float:
    """``sum_t w_t' Q_t w_t`` for a ``(N, n, n)`` stack ``Q`` and a ``(N, n)`` trajectory."""
    return float(np.einsum("ti,tij,tj->", w, Q, w))
