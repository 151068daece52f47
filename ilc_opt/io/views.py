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
    and the update's predictions ``update.y_pred``, ``update.e_pred``,
    ``update.signals_pred`` and, of a QP update, ``update.qp.dx`` where the trial file
    holds them, :mod:`ilc_opt.io.trial_file`) as Dask arrays: opening reads the zip
    directory of each file and the header of the first file holding each series; the
    values are read, one file and series at a time, when they are used (``.values``,
    ``.load()``, a plot, a reduction), bit for bit as stored. Labels, units and ``dt``
    come from the summary, the predicted signals' labels from the update of the first
    file holding them (``update_json["signals_pred"]``).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import ShapeError
from ..learning.views import frame, trajectories
from ..problems.domain import MetricRegistry
from .trial_file import (
    EXTRA_PREFIX,
    QP_PREFIX,
    UPDATE_PREFIX,
    ResultsError,
    json_entry,
    npz_header,
    npz_names,
    read_npz,
)

__all__ = ["STORED_SERIES", "stored_frame", "stored_trajectories"]

#: the trial file's array of each series of :data:`~ilc_opt.learning.views.TRAJECTORIES`
#: (the plant's extras are every ``extra.<name>``)
STORED_SERIES: dict[str, str] = {
    "u": "u", "u_next": "u_next", "y": "y", "e": "e", "x": "x", "signals": "signals",
    **{name: UPDATE_PREFIX + name for name in ("y_pred", "e_pred", "signals_pred")},
    "dx_pred": QP_PREFIX + "dx",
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
    :class:`xarray.Dataset` of lazily read Dask arrays (one chunk per trial), labelled
    from ``summary`` (a parsed ``summary.json``; ``{}`` when there is none: numbered
    labels, ``time`` in samples).

    Raises
    ------
    ResultsError
        A file cannot be read or lacks the input ``u``, or the labels do not fit the
        arrays; reading a value raises it when a file's array differs in shape from the
        first file's (a file of another run, or one replaced since).
    """
    paths = list(files.values())
    names = [npz_names(p) for p in paths]
    for path, held in zip(paths, names, strict=True):
        if "u" not in held:
            raise ResultsError(f"{path}: no input array 'u' (incomplete or foreign file)")
    series: dict[str, Any] = {}
    for name, key in STORED_SERIES.items():
        arr = _stacked(paths, names, key)
        if arr is not None:
            series[name] = arr
    extras = list(dict.fromkeys(k for held in names for k in held
                                if k.startswith(EXTRA_PREFIX)))
    columns = [c for c in (_stacked(paths, names, k) for k in extras) if c is not None]
    if columns and len(columns) == len(extras):
        import dask.array as da

        series["extras"] = da.stack(columns, axis=2)
    labels = {str(k): list(v) for k, v in dict(summary.get("labels") or {}).items()}
    labels["extras"] = [k.removeprefix(EXTRA_PREFIX) for k in extras]
    if "signals_pred" in series:
        predicted = _predicted_labels(next(p for p, held in zip(paths, names, strict=True)
                                           if STORED_SERIES["signals_pred"] in held))
        if predicted is not None:
            labels["signals_pred"] = predicted
    try:
        return trajectories(series, list(files), labels, dict(summary.get("units") or {}),
                            summary.get("dt"), attrs={
                                "dt": summary.get("dt"),
                                **{k: summary.get(k) for k in _RUN_ATTRS}})
    except ShapeError as exc:
        raise ResultsError(f"{paths[0].parent}: {exc}") from None


def _stacked(paths: Sequence[Path], names: Sequence[Sequence[str]], key: str) -> Any:
    """The array ``key`` of every file stacked along a first axis as a Dask array, one
    chunk per file read on access (NaN for a file without it); its shape and dtype are
    those of the first file holding it. None when no file holds it or it is empty."""
    import dask.array as da
    from dask.base import tokenize

    first = next((p for p, held in zip(paths, names, strict=True) if key in held), None)
    if first is None:
        return None
    shape, dtype = npz_header(first, key)
    if 0 in shape:
        return None
    name = f"ilc_opt-{key}-{tokenize([str(p) for p in paths], key, shape)}"
    tail = (0,) * len(shape)
    graph = {(name, i, *tail): (_read_block, p, key, shape) if key in held
             else (_nan_block, shape, dtype)
             for i, (p, held) in enumerate(zip(paths, names, strict=True))}
    return da.Array(graph, name, chunks=((1,) * len(paths), *((n,) for n in shape)),
                    dtype=dtype)


def _read_block(path: Path, key: str, shape: tuple[int, ...]) -> np.ndarray:
    """The array ``key`` of ``path`` (which must have ``shape``) as a one-trial chunk."""
    arr = read_npz(path, (key,)).get(key)
    if arr is None or arr.shape != shape:
        found = "missing" if arr is None else f"of shape {arr.shape}"
        raise ResultsError(f"{path}: array {key!r} is {found}, expected shape {shape} "
                           "(the file differs from the run's other trials or was replaced)")
    return arr[None]


def _nan_block(shape: tuple[int, ...], dtype: np.dtype) -> np.ndarray:
    """The chunk of a trial without the series: NaN."""
    return np.full((1, *shape), np.nan, dtype=dtype)


def _predicted_labels(path: Path) -> list[str] | None:
    """The labels of the update's predicted signals (``update_json["signals_pred"]``)."""
    doc = json_entry(path, read_npz(path, ("update_json",)), "update_json")
    labels = doc.get("signals_pred") if isinstance(doc, Mapping) else None
    return [str(v) for v in labels] if isinstance(labels, list) else None
