"""Argument checks shared by the model-based learning laws (private to ``ilc_opt.laws``)."""

from __future__ import annotations

import numpy as np

from .._validate import as_array
from ..core.ltv import LTV
from ..core.reference import Reference
from ..core.weights import expand_weight, masked_output_weight
from ..errors import ShapeError, ValueRangeError

__all__ = ["check_model_trial", "output_weight", "input_weight", "check_weight"]


def check_model_trial(
    u: np.ndarray, e: np.ndarray, reference: Reference, ltv: LTV | None
) -> tuple[np.ndarray, np.ndarray, LTV]:
    """Validate (u, e, reference, ltv) of a model-based update; return (u, masked e, ltv)."""
    if ltv is None:
        raise ValueRangeError("ltv: this learning law is model-based and needs the trial's LTV")
    if not isinstance(ltv, LTV):
        raise ShapeError(f"ltv: expected an LTV, got {type(ltv).__name__}")
    if reference.mask.shape != (ltv.N, ltv.ny):
        raise ShapeError(
            f"reference: mask shape {reference.mask.shape} does not match the model "
            f"(N, ny) = ({ltv.N}, {ltv.ny})"
        )
    u = as_array("u", u, (ltv.N, ltv.nu))
    e = as_array("e", e, (ltv.N, ltv.ny))
    return u, np.where(reference.mask, e, 0.0), ltv


def output_weight(name: str, Q: object, reference: Reference) -> np.ndarray:
    """Expand an output weight to ``(N, ny, ny)``, check Q_t >= 0, and apply the mask."""
    N, ny = reference.mask.shape
    Qs = expand_weight(name, Q, N, ny)
    _check_psd(name, Qs, strict=False)
    return masked_output_weight(Qs, reference.mask)


def input_weight(name: str, W: object, N: int, nu: int, *, strict: bool) -> np.ndarray:
    """Expand an input weight to ``(N, nu, nu)``; positive (semi)definite per ``strict``."""
    Ws = expand_weight(name, W, N, nu)
    _check_psd(name, Ws, strict=strict)
    return Ws


def check_weight(name: str, W: object, *, strict: bool = False) -> None:
    """Check a weight at a law's construction, before any trial: a finite scalar, vector
    ``(n,)``, square matrix ``(n, n)`` or stack ``(N, n, n)`` that is positive
    semidefinite (``strict``: definite). Sizes are checked at the first update, when
    ``N`` and ``n`` are known."""
    try:
        arr = np.asarray(W, dtype=float)
    except (TypeError, ValueError):
        raise ValueRangeError(f"{name}: expected a number or an array, got {W!r}") from None
    if arr.ndim > 3 or (arr.ndim >= 2 and arr.shape[-1] != arr.shape[-2]):
        raise ShapeError(f"{name}: expected a scalar, (n,), (n, n) or (N, n, n), "
                         f"got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueRangeError(f"{name}: non-finite weight")
    if arr.ndim <= 1:
        stack = np.diag(np.atleast_1d(arr))[None]
    else:
        stack = arr.reshape(-1, *arr.shape[-2:])
    _check_psd(name, 0.5 * (stack + np.swapaxes(stack, 1, 2)), strict=strict)


def _check_psd(name: str, W: np.ndarray, *, strict: bool) -> None:
    if W.shape[0] == 0:
        return
    # constant weights (broadcast stacks) need one check only
    Wc = W[:1] if np.all(W == W[:1]) else W
    lam = np.linalg.eigvalsh(Wc)
    lo = lam.min()
    tol = 1e-12 * max(1.0, float(np.abs(lam).max()))
    if strict and lo <= tol:
        raise ValueRangeError(f"{name}: must be positive definite (smallest eigenvalue {lo:.3g})")
    if not strict and lo < -tol:
        raise ValueRangeError(
            f"{name}: must be positive semidefinite (smallest eigenvalue {lo:.3g})"
        )
