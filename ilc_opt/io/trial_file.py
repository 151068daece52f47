"""One trial file (``trial_NNN.npz``): a :class:`~ilc_opt.learning.runner.TrialRecord` as
named NumPy arrays and back, typed fields included.

Entries (every array numeric or boolean, every text a 0-d string array, so a file loads with
``allow_pickle=False``):

``trial``, ``error_norm``, ``p2p_error_max``, ``true_error_norm``, ``learned_error_norm``
    Scalars (the last two only when known).
``u``, ``y``, ``e``, ``channel_norms``, ``u_next``, ``x``, ``signals``
    The trial's arrays (the last three when present); ``u_next`` is also the update's.
``extra.<name>``
    The plant-side series of the measurement.
``update_json`` and ``update.*``
    The :class:`~ilc_opt.laws.base.LawUpdate` computed from the trial: its solve record,
    predicted violations, active rows, relaxed groups, warnings, the labels of its predicted
    signals and the scalar part of the law's ``info`` as JSON; ``update.e_pred``,
    ``update.y_pred``, ``update.signals_pred`` (columns in the order of the labels) and
    ``update.info.<key>`` (the law's numeric arrays). A QP update's
    :class:`~ilc_opt.qp.introspect.QPIntrospection` is stored in full: ``update.qp.du``,
    ``update.qp.dx``, ``update.qp.slack`` and, per group ``k`` (names and units in the
    JSON), ``update.qp.group<k>.samples|rows|lower|upper|active|dual|slack``.
``safety_json``
    The :class:`~ilc_opt.learning.learn.SafetyReport` of a constrained law's safeguards.
``timings_json``, ``row_json``
    The wall times of the trial's steps and its summary row.

JSON is written by :func:`ilc_opt._json.json_text`: a non-finite number is ``null`` and
reads back as NaN where the field is a float (``None`` where it may be None).

The files are read whole or by entry (:func:`read_npz`), or only their zip directory
(:func:`npz_names`) and an entry's header (:func:`npz_header`, shape and dtype without its
data: what a lazy view of a long run opens). Every reader opens the file itself
(``np.load`` leaks its handle when the zip is corrupt) and loads with
``allow_pickle=False``; an unreadable file raises :class:`ResultsError` naming it.
"""

from __future__ import annotations

import dataclasses
import json
import math
import zipfile
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any, TypeVar

import numpy as np

from .._json import json_text
from ..errors import IlcError
from ..laws.base import LawUpdate
from ..learning.learn import SafetyReport
from ..learning.runner import TrialRecord
from ..qp.introspect import GroupActivity, QPIntrospection
from ..qp.kkt import KKTResiduals
from ..qp.solvers import SolveRecord

__all__ = ["ResultsError", "EXTRA_PREFIX", "UPDATE_PREFIX", "QP_PREFIX", "record_arrays",
           "record_from_arrays", "json_entry", "read_npz", "npz_names", "npz_header"]

_ARRAYS_REQUIRED = ("u", "y", "e", "channel_norms")
_ARRAYS_OPTIONAL = ("u_next", "x", "signals")
_SCALARS_OPTIONAL = ("true_error_norm", "learned_error_norm")
#: the name prefix of the plant-side series (``extra.<name>``)
EXTRA_PREFIX = "extra."
#: the name prefix of the update's entries (``update.e_pred``, ...)
UPDATE_PREFIX = "update."
_LAW_INFO = UPDATE_PREFIX + "info."
#: the name prefix of a QP update's introspection (``update.qp.dx``, ...)
QP_PREFIX = UPDATE_PREFIX + "qp."
_READ_ERRORS = (OSError, ValueError, EOFError, zipfile.BadZipFile, KeyError, TypeError,
                AttributeError)
_GROUP_ARRAYS = ("samples", "rows", "lower", "upper", "active")
_GROUP_OPTIONAL = ("dual", "slack")

T = TypeVar("T")


class ResultsError(IlcError, ValueError):
    """A results directory is missing, empty or inconsistent; the message names the file."""


# ------------------------------------------------------------------ writing
def record_arrays(record: TrialRecord, row: Mapping[str, Any]) -> dict[str, np.ndarray]:
    """The entries of ``record``'s trial file (see the module docstring), ``row`` its
    summary row."""
    arrays: dict[str, np.ndarray] = {
        "trial": np.array(int(record.trial)),
        "error_norm": np.array(float(record.error_norm)),
        "p2p_error_max": np.array(float(record.p2p_error_max)),
        "u": np.asarray(record.u, dtype=float),
        "y": np.asarray(record.y, dtype=float),
        "e": np.asarray(record.e, dtype=float),
        "channel_norms": np.asarray(record.channel_norms, dtype=float),
    }
    for name in _ARRAYS_OPTIONAL:
        value = getattr(record, name)
        if value is not None:
            arrays[name] = np.asarray(value, dtype=float)
    for name in _SCALARS_OPTIONAL:
        value = getattr(record, name)
        if value is not None:
            arrays[name] = np.array(float(value))
    for key, value in (record.extras or {}).items():
        arrays[EXTRA_PREFIX + str(key)] = np.asarray(value, dtype=float)
    if record.update is not None:
        arrays.update(_update_arrays(record.update))
    if record.safety is not None:
        arrays["safety_json"] = np.array(json_text(record.safety))
    arrays["timings_json"] = np.array(json_text(dict(record.timings or {})))
    arrays["row_json"] = np.array(json_text(dict(row)))
    return arrays


def _update_arrays(upd: LawUpdate) -> dict[str, np.ndarray]:
    arrays: dict[str, np.ndarray] = {}
    law_info: dict[str, Any] = {}
    for key, value in upd.info.items():
        if isinstance(value, np.ndarray) and value.dtype.kind in "biuf" and value.ndim >= 1:
            arrays[_LAW_INFO + str(key)] = value
        else:
            law_info[str(key)] = value
    for name in ("e_pred", "y_pred"):
        value = getattr(upd, name)
        if value is not None:
            arrays[UPDATE_PREFIX + name] = np.asarray(value, dtype=float)
    if upd.signals_pred:
        arrays[UPDATE_PREFIX + "signals_pred"] = np.stack(
            [np.asarray(v, dtype=float) for v in upd.signals_pred.values()], axis=1)
    doc: dict[str, Any] = {
        "info": law_info, "solve": upd.solve, "violation_pred": upd.violation_pred,
        "active_rows": upd.active_rows, "relaxed": list(upd.relaxed),
        "warnings": list(upd.warnings), "signals_pred": list(upd.signals_pred),
    }
    intro = upd.introspection
    if intro is not None:
        arrays[QP_PREFIX + "du"] = np.asarray(intro.du, dtype=float)
        arrays[QP_PREFIX + "dx"] = np.asarray(intro.dx, dtype=float)
        arrays[QP_PREFIX + "slack"] = np.asarray(intro.slack, dtype=float)
        for k, g in enumerate(intro.groups.values()):
            for name in (*_GROUP_ARRAYS, *_GROUP_OPTIONAL):
                value = getattr(g, name)
                if value is not None:
                    arrays[f"{QP_PREFIX}group{k}.{name}"] = np.asarray(value)
        doc["qp"] = {"solver": intro.solver, "iterations": int(intro.iterations),
                     "kkt": intro.kkt, "warnings": list(intro.warnings),
                     "groups": [{"name": g.name, "unit": g.unit}
                                for g in intro.groups.values()]}
    arrays["update_json"] = np.array(json_text(doc))
    return arrays


# ------------------------------------------------------------------ reading
def read_npz(path: Path, keys: Sequence[str] | None = None) -> dict[str, np.ndarray]:
    """The arrays ``keys`` (default all) of an npz file, or ResultsError naming the file."""
    try:
        with open(path, "rb") as fh, np.load(fh, allow_pickle=False) as data:
            return {k: data[k] for k in data.files if keys is None or k in keys}
    except _READ_ERRORS as exc:
        raise ResultsError(f"{path}: cannot be read as a results file ({exc})") from None


def npz_names(path: Path) -> list[str]:
    """The array names of an npz file (its zip directory only, no data read)."""
    try:
        with zipfile.ZipFile(path) as zf:
            return [n.removesuffix(".npy") for n in zf.namelist()]
    except _READ_ERRORS as exc:
        raise ResultsError(f"{path}: cannot be read as a results file ({exc})") from None


def npz_header(path: Path, key: str) -> tuple[tuple[int, ...], np.dtype]:
    """Shape and dtype of the array ``key`` of an npz file (its header only, no data)."""
    try:
        with zipfile.ZipFile(path) as zf, zf.open(f"{key}.npy") as fh:
            version = np.lib.format.read_magic(fh)
            read = {(1, 0): np.lib.format.read_array_header_1_0,
                    (2, 0): np.lib.format.read_array_header_2_0}.get(version)
            if read is None:
                raise ValueError(f"npy format version {version} of {key!r}")
            shape, _, dtype = read(fh)
    except _READ_ERRORS as exc:
        raise ResultsError(f"{path}: cannot be read as a results file ({exc})") from None
    return tuple(int(n) for n in shape), np.dtype(dtype)


def json_entry(path: Path, data: Mapping[str, np.ndarray], key: str) -> Any:
    """The JSON text stored as entry ``key`` (``{}`` when absent)."""
    if key not in data:
        return {}
    try:
        return json.loads(str(data[key][()]))
    except (json.JSONDecodeError, ValueError) as exc:
        raise ResultsError(f"{path}: field {key!r} is not valid JSON ({exc})") from None


def record_from_arrays(path: Path, data: Mapping[str, np.ndarray], trial: int) -> TrialRecord:
    """The record stored as ``data`` (the entries of ``path``, which must hold ``trial``)."""
    missing = [k for k in (*_ARRAYS_REQUIRED, "trial", "error_norm", "p2p_error_max")
               if k not in data]
    if missing:
        raise ResultsError(f"{path}: missing arrays {missing} (incomplete or foreign file)")
    if "info_json" in data:
        raise ResultsError(f"{path}: written by an earlier ilc_opt (its update is stored "
                             "as 'info_json'); run the problem again to read it")
    stored = int(data["trial"])
    if stored != trial:
        raise ResultsError(f"{path}: holds trial {stored}, expected {trial}")
    u, y, e = data["u"], data["y"], data["e"]
    if u.ndim != 2 or y.ndim != 2 or e.shape != y.shape or u.shape[0] != y.shape[0]:
        raise ResultsError(f"{path}: inconsistent shapes u {u.shape}, y {y.shape}, "
                             f"e {e.shape}")
    u_next = data.get("u_next")
    try:
        update = _update_from(path, data, u_next) if "update_json" in data else None
        safety = (_typed(SafetyReport, json_entry(path, data, "safety_json"))
                  if "safety_json" in data else None)
    except (TypeError, ValueError, KeyError, IndexError) as exc:
        raise ResultsError(f"{path}: the stored update cannot be read ({exc})") from None
    optional: dict[str, Any] = {name: float(data[name]) for name in _SCALARS_OPTIONAL
                                if name in data}
    return TrialRecord(
        trial=stored, u=u, y=y, e=e,
        error_norm=float(data["error_norm"]),
        channel_norms=data["channel_norms"],
        p2p_error_max=float(data["p2p_error_max"]),
        u_next=u_next, x=data.get("x"), signals=data.get("signals"),
        update=update, safety=safety,
        timings={k: float(v) for k, v in json_entry(path, data, "timings_json").items()
                 if v is not None},
        **optional,
        extras={k[len(EXTRA_PREFIX):]: data[k] for k in data if k.startswith(EXTRA_PREFIX)},
    )


def _update_from(path: Path, data: Mapping[str, np.ndarray],
                 u_next: np.ndarray | None) -> LawUpdate:
    doc = json_entry(path, data, "update_json")
    if u_next is None:
        raise ResultsError(f"{path}: an update without 'u_next'")
    info: dict[str, Any] = dict(doc.get("info") or {})
    for key in data:
        if key.startswith(_LAW_INFO):
            info[key[len(_LAW_INFO):]] = data[key]
    labels = [str(s) for s in doc.get("signals_pred") or ()]
    stacked = data.get(UPDATE_PREFIX + "signals_pred")
    signals_pred = ({lab: stacked[:, i] for i, lab in enumerate(labels)}
                    if stacked is not None else {})
    solve = doc.get("solve")
    return LawUpdate(
        u_next=u_next, info=info,
        solve=_solve_record(solve) if solve is not None else None,
        e_pred=data.get(UPDATE_PREFIX + "e_pred"), y_pred=data.get(UPDATE_PREFIX + "y_pred"),
        signals_pred=signals_pred,
        violation_pred={str(k): _float(v) for k, v in (doc.get("violation_pred") or {}).items()},
        active_rows={str(k): int(v) for k, v in (doc.get("active_rows") or {}).items()},
        relaxed=tuple(str(g) for g in doc.get("relaxed") or ()),
        introspection=_introspection(data, doc["qp"]) if "qp" in doc else None,
        warnings=[str(w) for w in doc.get("warnings") or ()],
    )


def _introspection(data: Mapping[str, np.ndarray], doc: Mapping[str, Any]) -> QPIntrospection:
    groups: dict[str, GroupActivity] = {}
    for k, g in enumerate(doc["groups"]):
        key = f"{QP_PREFIX}group{k}."
        arrays = {name: data[key + name] for name in _GROUP_ARRAYS}
        optional = {name: data[key + name] for name in _GROUP_OPTIONAL if key + name in data}
        groups[str(g["name"])] = GroupActivity(name=str(g["name"]), unit=str(g["unit"]),
                                               **arrays, **optional)
    return QPIntrospection(
        du=data[QP_PREFIX + "du"], dx=data[QP_PREFIX + "dx"], slack=data[QP_PREFIX + "slack"],
        groups=groups,
        kkt=_typed(KKTResiduals, doc["kkt"]), solver=str(doc["solver"]),
        iterations=int(doc["iterations"]), warnings=[str(w) for w in doc["warnings"]])


def _solve_record(doc: Mapping[str, Any]) -> SolveRecord:
    """A stored solve record, the rejected attempts before it included."""
    rec = _typed(SolveRecord, {k: v for k, v in doc.items() if k != "attempts"})
    rec.attempts = [_typed(SolveRecord, a) for a in doc.get("attempts") or ()]
    return rec


def _float(value: Any) -> float:
    """A stored float (``null`` is a non-finite number: NaN)."""
    return math.nan if value is None else float(value)


def _typed(cls: type[T], doc: Mapping[str, Any]) -> T:
    """The dataclass ``cls`` from its stored fields: a ``float`` field stored as ``null``
    is NaN, a missing field takes its default (one without a default is an error)."""
    if not isinstance(doc, Mapping):
        raise TypeError(f"{cls.__name__}: expected an object, got {type(doc).__name__}")
    kwargs: dict[str, Any] = {}
    for f in dataclasses.fields(cls):  # type: ignore[arg-type]
        if f.name not in doc:
            continue
        value = doc[f.name]
        kwargs[f.name] = _float(value) if f.type in ("float", float) else value
    return cls(**kwargs)
