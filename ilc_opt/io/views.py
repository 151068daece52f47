"""The views of a stored run (:class:`~ilc_opt.io.results.ResultStore`): the table of its
``summary.json`` and the trajectories of its trial files, opened lazily.

:func:`stored_frame`
    The summary's rows as they are stored (every metric of the run's registry, the
    solver, the timings, the active rows, violations and back-offs per group, ...); no
    trial file is opened, so a table of a long run costs the summary only. The metric
    units of the stored registry are in ``df.attrs["units"]``; ``df.attrs`` also holds the
    run's ``problem``, ``status`` and ``message``.
:func:`stored_trajectories`
    The series of every trial file (:data:`~ilc_opt.learning.views.TRAJECTORIES`: the
    applied and next inputs, the outputs and errors, states, signals, the plant's extras
    and the update's predictions ``info.y_pred``, ``info.e_pred``, ``info.dx_pred``,
    ``info.signals_pred`` where the law stored them) as Dask arrays: opening reads the
    zip directory of each file and the header of the first file holding each series; the
    values are read, one file and series at a time, when they are used (``.values``,
    ``.load()``, a plot, a reduction), bit for bit as stored. Labels, units and ``dt``
    come from the summary.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import ShapeError
from ..learning.views import frame, trajectories
from ..problems.domain import MetricRegistry
from ._npz import EXTRA_PREFIX, INFO_PREFIX, ResultsError, npz_header, npz_names, read_npz

__all__ = ["STORED_SERIES", "stored_frame", "stored_trajectories"]

#: the trial file's array of each series of :data:`~ilc_opt.learning.views.TRAJECTORIES`
#: (the plant's extras are every ``extra.<name>``)
STORED_SERIES: dict[str, str] = {
    "u": "u", "u_next": "u_next", "y": "y", "e": "e", "x": "x", "signals": "signals",
    **{name: INFO_PREFIX + name for name in ("y_pred", "e_pred", "dx_pred", "signals_pred")},
}
#: the summary's fields that join a view's attributes
_RUN_ATTRS = ("problem", "status", "message")


def stored_frame(summary: Mapping[str, Any]) -> Any:
    """The rows of a parsed ``summary.json`` as a :class:`pandas.DataFrame` indexed by
    ``trial`` (:func:`~ilc_opt.learning.views.frame`), with the units of its metric
    registry."""
    units = MetricRegistry.from_list(summary.get("metrics")).units()
    return frame(list(summary.get("trials") or []), units=units,
                 attrs={k: summary.get(k) for k in _RUN_ATTRS})


def stored_trajectories(files: Mapping[int, Path], summary: Mapping[str, Any]) -> Any:
    """The trajectories of the trial files ``files`` (``{trial: path}``) as an
    :class:`xarray.Dataset` of lazily read Dask arrays, labelled from ``summary`` (a
    parsed ``summary.json``; ``{}`` when there is none: numbered labels, ``time`` in
    samples).

    Raises
    ------
    ResultsError
        A file cannot be read, lacks the input ``u``, or a series' shape differs between
        files; reading a value raises it when the file changed since it was opened.
    """
    names = {j: set(npz_names(p)) for j, p in files.items()}
    shapes: dict[str, tuple[tuple[int, ...], np.dtype]] = {}
    trials: dict[int, dict[str, Any]] = {}
    pred_labels: list[str] | None = None
    for j, path in files.items():
        if "u" not in names[j]:
            raise ResultsError(f"{path}: no input array 'u' (incomplete or foreign file)")
        arrays: dict[str, Any] = {}
        for series, key in STORED_SERIES.items():
            if key in names[j]:
                arrays[series] = _lazy(path, key, shapes)
        arrays["extras"] = {k.removeprefix(EXTRA_PREFIX): _lazy(path, k, shapes)
                            for k in sorted(names[j]) if k.startswith(EXTRA_PREFIX)}
        if pred_labels is None and "signals_pred" in arrays:
            pred_labels = _predicted_labels(path)
        trials[j] = arrays
    labels = {str(k): list(v) for k, v in dict(summary.get("labels") or {}).items()}
    if pred_labels is not None:
        labels["signals_pred"] = pred_labels
    try:
        return trajectories(trials, labels, dict(summary.get("units") or {}),
                            summary.get("dt"), attrs={
                                "dt": summary.get("dt"),
                                **{k: summary.get(k) for k in _RUN_ATTRS}})
    except ShapeError as exc:
        raise ResultsError(f"{next(iter(files.values())).parent}: {exc}") from None


def _lazy(path: Path, key: str, shapes: dict[str, tuple[tuple[int, ...], np.dtype]]) -> Any:
    """The array ``key`` of ``path`` as a Dask array read on access; its shape and dtype
    those of the first file's header of ``key`` (``shapes`` caches them), checked when
    the array is read."""
    import dask
    import dask.array as da

    if key not in shapes:
        shapes[key] = npz_header(path, key)
    shape, dtype = shapes[key]
    return da.from_delayed(dask.delayed(_read_member, pure=True)(path, key, shape), shape,
                           dtype=dtype)


def _read_member(path: Path, key: str, shape: tuple[int, ...]) -> np.ndarray:
    """The array ``key`` of ``path``, which must have ``shape``."""
    arr = read_npz(path, (key,)).get(key)
    if arr is None or arr.shape != shape:
        found = "missing" if arr is None else f"of shape {arr.shape}"
        raise ResultsError(f"{path}: array {key!r} is {found}, expected shape {shape} "
                           "(the file differs from the run's other trials or was replaced)")
    return arr


def _predicted_labels(path: Path) -> list[str] | None:
    """The labels of the update's predicted signals (the ``info`` of a trial file)."""
    raw = read_npz(path, ("info_json",)).get("info_json")
    try:
        info = json.loads(str(raw[()])) if raw is not None else {}
    except (json.JSONDecodeError, ValueError) as exc:
        raise ResultsError(f"{path}: field 'info_json' is not valid JSON ({exc})") from None
    labels = info.get("signals_pred_labels") if isinstance(info, Mapping) else None
    return [str(v) for v in labels] if isinstance(labels, list) else None
