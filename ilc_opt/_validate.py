"""Argument checking shared by the public entry points (private module)."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from .errors import LabelError, ShapeError, ValueRangeError

__all__ = ["as_array", "as_trajectory", "check_positive", "check_range", "label_indices"]


def as_array(
    name: str,
    value: object,
    shape: tuple[int | None, ...],
    *,
    finite: bool = True,
) -> np.ndarray:
    """Return ``value`` as a float array of ``shape`` (None = any size) or raise ShapeError.

    A scalar is not broadcast. The message names ``name`` and both shapes.
    """
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ShapeError(f"{name}: cannot be converted to a float array ({exc})") from None
    dims = ["N" if s is None else str(s) for s in shape]
    want = "(" + ", ".join(dims) + ("," if len(dims) == 1 else "") + ")"
    if arr.ndim != len(shape) or any(
        s is not None and a != s for a, s in zip(arr.shape, shape, strict=True)
    ):
        raise ShapeError(f"{name}: expected shape {want}, got {arr.shape}")
    if finite and not np.all(np.isfinite(arr)):
        bad = np.argwhere(~np.isfinite(arr))[0]
        raise ValueRangeError(f"{name}: non-finite value at index {tuple(int(i) for i in bad)}")
    return arr


def as_trajectory(name: str, value: object, n: int, N: int | None = None) -> np.ndarray:
    """Return a time-major ``(N, n)`` trajectory; a 1-D array is accepted when ``n == 1``."""
    arr = np.asarray(value, dtype=float) if not isinstance(value, np.ndarray) else value
    if arr.ndim == 1 and n == 1:
        arr = arr[:, None]
    return as_array(name, arr, (N, n))


def check_positive(name: str, value: float, *, allow_zero: bool = False) -> float:
    """Return ``float(value)`` if it is finite and > 0 (>= 0 with ``allow_zero``)."""
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueRangeError(f"{name}: expected a number, got {value!r}") from None
    if not np.isfinite(v) or v < 0 or (v == 0 and not allow_zero):
        bound = ">= 0" if allow_zero else "> 0"
        raise ValueRangeError(f"{name}: must be finite and {bound}, got {value!r}")
    return v


def check_range(name: str, value: float, lo: float, hi: float, *, open_lo: bool = True,
                open_hi: bool = True) -> None:
    """Refuse a ``value`` that is not finite or lies outside ``(lo, hi)`` (a closed end with
    ``open_lo=False`` / ``open_hi=False``), naming ``name`` and the interval."""
    ok_lo = value > lo if open_lo else value >= lo
    ok_hi = value < hi if open_hi else value <= hi
    if not (np.isfinite(value) and ok_lo and ok_hi):
        lb = "(" if open_lo else "["
        rb = ")" if open_hi else "]"
        raise ValueRangeError(f"{name}: must lie in {lb}{lo:g}, {hi:g}{rb}, got {value!r}")


def label_indices(kind: str, labels: Sequence[str], wanted: Sequence[str] | str) -> list[int]:
    """Indices of ``wanted`` in ``labels``; raise LabelError naming unknown ones."""
    if isinstance(wanted, str):
        wanted = [wanted]
    index = {lab: i for i, lab in enumerate(labels)}
    missing = [w for w in wanted if w not in index]
    if missing:
        raise LabelError(f"unknown {kind} label(s) {missing}; known: {list(labels)}")
    return [index[w] for w in wanted]
