"""The one JSON converter of the toolkit: plain JSON values and text from NumPy and Python
objects (result summaries, trial files, manifests, sweep metadata, exports, parameter files,
bench reports).

JSON has no NaN or infinity: every non-finite number is written as ``null`` (an unbounded
limit, a residual that was never computed and a failed measurement all read back as
``None``). Nothing writes ``Infinity``, ``NaN`` or the strings ``"inf"``/``"nan"``.
"""

from __future__ import annotations

import dataclasses
import json
import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["json_safe", "json_text", "json_float", "finite_or_none"]

#: nesting depth beyond which an object is written as its ``str``
_MAX_DEPTH = 32


def json_float(value: float | np.floating) -> float | None:
    """``float(value)``, or None when it is not finite (JSON has no NaN or inf)."""
    v = float(value)
    return v if math.isfinite(v) else None


def finite_or_none(value: Any) -> float | None:
    """``value`` as a finite float, or None (None, non-numbers, NaN and inf)."""
    try:
        return json_float(value) if value is not None else None
    except (TypeError, ValueError):
        return None


def json_safe(obj: Any, _depth: int = 0) -> Any:
    """Convert ``obj`` to plain JSON types.

    NumPy scalars and arrays become Python numbers and lists, non-finite floats become
    None, mappings get string keys, dataclasses and objects with ``to_dict()`` become
    dictionaries, and anything else becomes ``str(obj)``.
    """
    if _depth > _MAX_DEPTH:
        return str(obj)
    nxt = _depth + 1
    if obj is None or isinstance(obj, bool | str):
        return obj
    if isinstance(obj, np.bool_):
        return bool(obj)
    if isinstance(obj, int | np.integer):
        return int(obj)
    if isinstance(obj, float | np.floating):
        return json_float(obj)
    if isinstance(obj, np.ndarray):
        if obj.dtype.kind in "biuf":
            return json_safe(obj.tolist(), nxt)
        return [json_safe(v, nxt) for v in obj.ravel().tolist()] if obj.ndim else str(obj)
    if isinstance(obj, Mapping):
        return {str(k): json_safe(v, nxt) for k, v in obj.items()}
    if isinstance(obj, list | tuple | set | frozenset):
        return [json_safe(v, nxt) for v in obj]
    if isinstance(obj, Path):
        return str(obj)
    to_dict = getattr(obj, "to_dict", None)
    if callable(to_dict):
        try:
            return json_safe(to_dict(), nxt)
        except Exception:  # noqa: BLE001 - a broken to_dict must not lose the trial
            return str(obj)
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return {f.name: json_safe(getattr(obj, f.name), nxt) for f in dataclasses.fields(obj)}
    return str(obj)


def json_text(obj: Any, *, indent: int | None = None, sort_keys: bool = False) -> str:
    """``obj`` as JSON text (:func:`json_safe` first, so non-finite numbers are ``null``).

    >>> json_text({"upper": float("inf"), "x": np.arange(2)})
    '{"upper": null, "x": [0, 1]}'
    """
    return json.dumps(json_safe(obj), allow_nan=False, indent=indent, sort_keys=sort_keys)
