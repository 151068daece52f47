"""The views of a run that analysts work with: a pandas table of its trials, an xarray
dataset of its trajectories and its figures.

Both :class:`~ilc_opt.learning.runner.TrialHistory` (a run in memory) and
:class:`~ilc_opt.io.results.ResultStore` (a run on disk) build their views here, so a run
looks the same either way:

:func:`frame`
    One row per trial (a :class:`pandas.DataFrame` indexed by ``trial``). The unit of a
    column, where known, is in ``df.attrs["units"]`` (``{column: unit}``; a column
    without a unit is not listed). Missing values (a metric that does not apply to a
    trial) are NaN in numeric columns and None elsewhere.
:func:`trajectories`
    The time series of every trial as one :class:`xarray.Dataset` with dimensions
    ``trial x time x label``: one variable per series of :data:`TRAJECTORIES` that any
    trial holds (a trial without it holds NaN there). ``time`` is ``k dt`` [s] for the
    samples ``k = 0 .. N-1`` of the inputs, outputs and signals; the states ``x_0 .. x_N``
    run on ``state_time`` (``N + 1`` samples). Each label dimension (``input``,
    ``output``, ``state``, ``signal``, ``predicted_signal``, ``extra``) has the labels as
    its coordinate and their units as the coordinate ``<dim>_unit`` (``""`` where none
    is declared). The arrays are the trials' own: NumPy arrays in memory, Dask arrays
    that read the trial files on access for a stored run.
:func:`figure`
    The ``.plot()`` methods draw with the functions of :mod:`ilc_opt.plots`, the layer
    above the runner and the result store; they are imported when a figure is asked for
    (the one binding of a higher layer at call time, see ``tests/test_architecture.py``).

pandas and xarray are the optional ``analysis`` extra (``pip install
'ilc_opt[analysis]'``); without them a view raises :class:`MissingExtra` saying so.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from importlib import import_module
from typing import TYPE_CHECKING, Any

import numpy as np

from ..errors import IlcError, ShapeError

if TYPE_CHECKING:
    import xarray

__all__ = ["ANALYSIS_EXTRA", "PLOTS_PACKAGE", "MissingExtra", "Series", "TRAJECTORIES",
           "LABEL_DEFAULTS", "require_pandas", "require_xarray", "frame", "trajectories",
           "figure"]

ANALYSIS_EXTRA = "ilc_opt[analysis]"
#: the package the ``.plot()`` methods draw with (see :func:`figure`)
PLOTS_PACKAGE = "ilc_opt.plots"


class MissingExtra(IlcError, ImportError):
    """A view needs pandas or xarray (the ``analysis`` extra), which is not installed."""


def _missing(package: str, what: str) -> MissingExtra:
    return MissingExtra(f"{what} needs {package}: install {ANALYSIS_EXTRA} "
                        f"(pip install '{ANALYSIS_EXTRA}')")


def require_pandas(what: str) -> Any:
    """The :mod:`pandas` module, or :class:`MissingExtra` naming ``what`` needs it."""
    try:
        import pandas as pd  # type: ignore[import-untyped]
    except ImportError:
        raise _missing("pandas", what) from None
    return pd


def require_xarray(what: str) -> Any:
    """The :mod:`xarray` module, or :class:`MissingExtra` naming ``what`` needs it."""
    try:
        import xarray as xr
    except ImportError:
        raise _missing("xarray", what) from None
    return xr


# ------------------------------------------------------------------ the table
def frame(rows: Sequence[Mapping[str, Any]], *, units: Mapping[str, str] | None = None,
          index: str | None = "trial", attrs: Mapping[str, Any] | None = None) -> Any:
    """A :class:`pandas.DataFrame` of ``rows`` (one mapping each; the columns in the order
    the keys first appear), indexed by the column ``index`` (None: a range index).

    ``df.attrs["units"]`` maps every column that ``units`` names to its unit; the entries
    of ``attrs`` join ``df.attrs``.

    Examples
    --------
    >>> df = frame([{"trial": 0, "error_norm": 2.0}, {"trial": 1, "error_norm": 0.5}],
    ...            units={"error_norm": "m", "elsewhere": "s"})
    >>> df["error_norm"].tolist(), df.index.name, df.attrs["units"]
    ([2.0, 0.5], 'trial', {'error_norm': 'm'})
    """
    pd = require_pandas("a table of the trials")
    columns = list(dict.fromkeys(k for r in rows for k in r))
    df = pd.DataFrame(list(rows), columns=columns)
    if index is not None and index in df.columns:
        df = df.set_index(index)
    df.attrs.update(dict(attrs or {}))
    known = dict(units or {})
    df.attrs["units"] = {c: known[c] for c in columns if c in known}
    return df


# ------------------------------------------------------------------ the trajectories
@dataclass(frozen=True)
class Series:
    """One trajectory variable of :func:`trajectories`.

    Attributes
    ----------
    name : the variable's name and its key in a trial's arrays.
    labels : the kind of its labels in a run's ``labels`` (``"inputs"``, ``"outputs"``,
        ``"states"``, ``"signals"`` as the result store records them).
    dim : its label dimension.
    description : what it is (the variable's ``long_name``).
    """

    name: str
    labels: str
    dim: str
    description: str


#: every series a trial can hold, in the dataset's order
TRAJECTORIES: tuple[Series, ...] = (
    Series("u", "inputs", "input", "input u_j applied in trial j"),
    Series("u_next", "inputs", "input", "input u_{j+1} the update computed from trial j"),
    Series("y", "outputs", "output", "measured outputs y_j"),
    Series("e", "outputs", "output", "tracking error r - y_j (0 on untracked entries)"),
    Series("x", "states", "state", "measured states x_0 .. x_N"),
    Series("signals", "signals", "signal", "measured auxiliary signals"),
    Series("y_pred", "outputs", "output", "outputs of trial j+1 predicted by the update"),
    Series("e_pred", "outputs", "output", "error of trial j+1 predicted by the update"),
    Series("dx_pred", "states", "state", "state change of trial j+1 predicted by the update"),
    Series("signals_pred", "signals_pred", "predicted_signal",
           "constraint signals of trial j+1 predicted by the update"),
    Series("extras", "extras", "extra", "plant-side series of the measurement"),
)
#: the label prefix of a label dimension whose labels a run does not record
LABEL_DEFAULTS = {"input": "u", "output": "y", "state": "x", "signal": "s",
                  "predicted_signal": "s", "extra": "extra"}


def _stack(parts: list[Any], axis: int = 0) -> Any:
    """Arrays stacked along a new axis (a Dask array when any of them is one)."""
    if all(isinstance(p, np.ndarray) for p in parts):
        return np.stack(parts, axis=axis)
    import dask.array as da

    return da.stack([da.asarray(p) for p in parts], axis=axis)


def _extras(arrays: Mapping[str, Any]) -> Any:
    """The plant-side series of one trial as columns (a name -> ``(N,)`` mapping)."""
    named = arrays.get("extras") or {}
    return {str(k): v for k, v in dict(named).items()}


def _labels_for(series: Series, width: int, labels: Mapping[str, Sequence[str]]) -> list[str]:
    given = labels.get(series.labels)
    if given is None:
        return [f"{LABEL_DEFAULTS[series.dim]}{k}" for k in range(width)]
    out = [str(lab) for lab in given]
    if len(out) != width:
        raise ShapeError(f"labels[{series.labels!r}]: {len(out)} label(s) for the {width} "
                         f"column(s) of {series.name!r}")
    return out


def trajectories(
    trials: Mapping[int, Mapping[str, Any]],
    labels: Mapping[str, Sequence[str]] | None = None,
    units: Mapping[str, str] | None = None,
    dt: float | None = None,
    attrs: Mapping[str, Any] | None = None,
) -> xarray.Dataset:
    """The trajectories of ``trials`` as one :class:`xarray.Dataset` (see the module
    docstring for its dimensions and coordinates).

    Parameters
    ----------
    trials : ``{trial: arrays}``, in trial order; ``arrays`` maps the names of
        :data:`TRAJECTORIES` to ``(N, k)`` arrays (the states ``(N + 1, nx)`` or
        ``(N, nx)``; None or absent: the trial has no such series), except ``"extras"``,
        a mapping ``{name: (N,) array}``. NumPy or Dask arrays; they are stacked, never
        converted.
    labels : labels by kind (``{"inputs": [...], "outputs": [...], "states": [...],
        "signals": [...], "signals_pred": [...]}``); a kind not given is numbered
        (``u0``, ``u1``, ...).
    units : unit of each label.
    dt : sample time [s]; None: ``time`` counts samples.
    attrs : the dataset's attributes.

    Raises
    ------
    ShapeError
        No trial has an input ``u``; a series differs in shape between trials, has a
        length other than ``N`` (``N + 1`` for states), or other than as many columns as
        its labels. The message names the trial and the series.
    """
    xr = require_xarray("the trajectories of the trials")
    labels = dict(labels or {})
    units = dict(units or {})
    if not trials:
        return xr.Dataset(attrs=dict(attrs or {}))
    first = next(iter(trials.values()))
    if first.get("u") is None:
        raise ShapeError(f"trial {next(iter(trials))}: no input u")
    N = int(first["u"].shape[0])
    names = list(dict.fromkeys(k for a in trials.values() for k in _extras(a)))
    if names:
        labels["extras"] = names
    variables: dict[str, Any] = {}
    coords: dict[str, Any] = {"trial": ("trial", np.array(list(trials), dtype=int))}
    for series in TRAJECTORIES:
        parts = _parts(series, trials, names)
        present = {j: p for j, p in parts.items() if p is not None}
        if not present or any(0 in p.shape[1:] for p in present.values()):
            continue  # no trial has it, or it has no columns (a model without signals)
        j0, ref = next(iter(present.items()))
        for j, p in present.items():
            if tuple(p.shape) != tuple(ref.shape):
                raise ShapeError(f"trial {j}: {series.name} has shape {tuple(p.shape)}, "
                                 f"trial {j0} has {tuple(ref.shape)}")
        if len(ref.shape) != 2 or ref.shape[0] not in (N, N + 1):
            raise ShapeError(f"trial {j0}: {series.name} has shape {tuple(ref.shape)}, "
                             f"expected ({N}, k) or, for states, ({N + 1}, k)")
        time_dim = "time" if ref.shape[0] == N else "state_time"
        fill = np.full(tuple(ref.shape), np.nan)
        data = _stack([parts[j] if parts[j] is not None else fill for j in trials])
        labs = _labels_for(series, int(ref.shape[1]), labels)
        coords.setdefault(series.dim, (series.dim, labs))
        coords.setdefault(f"{series.dim}_unit",
                          (series.dim, [units.get(lab, "") for lab in labs]))
        variables[series.name] = xr.Variable(("trial", time_dim, series.dim), data,
                                             attrs={"long_name": series.description})
    dims = {d for v in variables.values() for d in v.dims}
    for name, length in (("time", N), ("state_time", N + 1)):
        if name in dims:
            coords[name] = xr.Variable(
                name, np.arange(length) * (float(dt) if dt is not None else 1.0),
                attrs={"units": "s" if dt is not None else "sample"})
    return xr.Dataset(variables, coords=coords, attrs=dict(attrs or {}))


def _parts(series: Series, trials: Mapping[int, Mapping[str, Any]],
           extras: Sequence[str]) -> dict[int, Any]:
    """Each trial's array of ``series`` (None where it has none); the plant-side series
    as the columns ``extras`` (NaN for one a trial lacks)."""
    if series.name != "extras":
        return {j: a.get(series.name) for j, a in trials.items()}
    out: dict[int, Any] = {}
    for j, a in trials.items():
        columns = _extras(a)
        if not columns:
            out[j] = None
            continue
        n = int(next(iter(columns.values())).shape[0])
        for name, v in columns.items():
            if tuple(v.shape) != (n,):
                raise ShapeError(f"trial {j}: extras[{name!r}] has shape {tuple(v.shape)}, "
                                 f"expected ({n},)")
        out[j] = _stack([columns[k] if k in columns else np.full(n, np.nan)
                         for k in extras], axis=1)
    return out


# ------------------------------------------------------------------ the figures
def figure(function: str, *args: Any, **kwargs: Any) -> Any:
    """``function(*args, **kwargs)`` of :mod:`ilc_opt.plots` (``function`` is its dotted
    name below the package, e.g. ``"plot_error_norms"`` or ``"report.stored_figure"``),
    imported now: the figure of a ``.plot()`` method."""
    module, _, name = f"{PLOTS_PACKAGE}.{function}".rpartition(".")
    return getattr(import_module(module), name)(*args, **kwargs)
