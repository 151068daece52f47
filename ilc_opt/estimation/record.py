"""The stored form of a parameter fit: the ``estimate`` entry of a trial row of
``summary.json`` and of a parameter file, and reading the estimate back.

An ``estimate`` entry is ``{"parameters": {label: {"value", "std", "prior", "identified"[,
"reason"]}}, "condition": float | null, "fit_trials": int}``. A parameter file (``ilc-opt
identify --out FILE``) is ``{"format": PARAMETERS_FORMAT, "problem", "sources",
"estimate"}``.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from ..errors import IlcError
from .fit import ParameterFit

__all__ = ["estimate_entry", "read_estimate", "PARAMETERS_FORMAT", "SUMMARY_NAME"]

#: the ``format`` entry of a parameter file
PARAMETERS_FORMAT = "ilc_opt.parameters/1"
#: the file of a result directory whose trial rows hold the estimates
SUMMARY_NAME = "summary.json"


def estimate_entry(fit: ParameterFit) -> dict[str, Any]:
    """The ``estimate`` entry of a fit (module docstring); non-finite numbers as None."""
    reasons = {u.label: u.reason for u in fit.unidentified}
    out: dict[str, Any] = {}
    for lab, v, sd, pr in zip(fit.labels, fit.values, fit.std, fit.prior, strict=True):
        entry: dict[str, Any] = {"value": float(v), "std": float(sd), "prior": float(pr),
                                 "identified": lab in fit.identified}
        if lab in reasons:
            entry["reason"] = reasons[lab]
        out[lab] = entry
    return {"parameters": out,
            "condition": fit.condition if math.isfinite(fit.condition) else None,
            "fit_trials": int(fit.trials)}


def _values(est: Any) -> dict[str, float]:
    if not (isinstance(est, Mapping) and isinstance(est.get("parameters"), Mapping)):
        return {}
    return {str(k): float(v["value"]) for k, v in est["parameters"].items()
            if isinstance(v, Mapping) and isinstance(v.get("value"), int | float)
            and math.isfinite(float(v["value"]))}


def _load(path: Path) -> Any:
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise IlcError(f"{path}: cannot be read as a result summary or a parameter file "
                       f"({exc})") from None


def read_estimate(source: str | Path) -> dict[str, float]:
    """``{label: value}`` of a stored estimate: the last trial's of the run in result
    directory ``source`` (its ``summary.json``), or that of a parameter file; empty when
    the run holds none.

    Raises
    ------
    IlcError
        If ``source`` is neither a result directory nor a readable parameter file.
    """
    path = Path(source)
    if path.is_dir():
        body = _load(path / SUMMARY_NAME)
        rows = body.get("trials") if isinstance(body, Mapping) else None
        for row in reversed(rows if isinstance(rows, list) else []):
            values = _values(row.get("estimate") if isinstance(row, Mapping) else None)
            if values:
                return values
        return {}
    body = _load(path)
    if not isinstance(body, Mapping) or "estimate" not in body:
        raise IlcError(f"{path}: not a parameter file (no 'estimate' entry)")
    return _values(body["estimate"])
