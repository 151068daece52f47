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
           "LABEL_DEFAULTS", "require_pandas", "require_xarray", "frame", "stack_trials",
           "trajectories", "figure"]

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


def stack_trials(trials: Mapping[int, Mapping[str, Any]],
                 ) -> tuple[dict[str, np.ndarray], list[str]]:
    """The series of trials in memory stacked along a first ``trial`` axis (the input of
    :func:`trajectories`), and the names of the plant-side series (the ``extras``
    labels).

    ``trials`` is ``{trial: arrays}`` in trial order, ``arrays`` maps names of
    :data:`TRAJECTORIES` to ``(rows, k)`` arrays (None or absent: the trial has no such
    series) except ``"extras"``, a mapping ``{name: (rows,) array}``: its names become the
    columns of ``extras``. A trial without a series another trial has holds NaN there; a
    series no trial has, or one without columns, is left out.

    Raises
    ------
    ShapeError
        A series differs in shape between trials; the message names both trials.
    """
    out: dict[str, Any] = {}
    names = list(dict.fromkeys(str(k) for a in trials.values()
                               for k in dict(a.get("extras") or {})))
    for series in TRAJECTORIES:
        if series.name == "extras":
            parts = {j: _columns(j, dict(a.get("extras") or {}), names)
                     for j, a in trials.items()}
        else:
            parts = {j: a.get(series.name) for j, a in trials.items()}
        present = {j: np.asarray(v) for j, v in parts.items() if v is not None}
        if not present:
            continue
        j0, ref = next(iter(present.items()))
        for j, v in present.items():
            if v.shape != ref.shape:
                raise ShapeError(f"trial {j}: {series.name} has shape {v.shape}, "
                                 f"trial {j0} has {ref.shape}")
        if ref.ndim == 2 and ref.shape[1] == 0:
            continue  # no columns (a model without signals)
        fill = np.full(ref.shape, np.nan)
        out[series.name] = np.stack([present.get(j, fill) for j in trials])
    return out, names


def _columns(trial: int, columns: Mapping[str, Any], names: Sequence[str]) -> Any:
    """The named ``(rows,)`` series of one trial as ``(rows, len(names))`` columns (NaN
    for a name the trial lacks); None without any."""
    if not columns:
        return None
    arrays = {k: np.asarray(v) for k, v in columns.items()}
    n = next(iter(arrays.values())).shape[0]
    for name, v in arrays.items():
        if v.shape != (n,):
            raise ShapeError(f"trial {trial}: extras[{name!r}] has shape {v.shape}, "
                             f"expected ({n},)")
    return np.stack([arrays.get(k, np.full(n, np.nan)) for k in names], axis=1)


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
    series: Mapping[str, Any],
    trials: Sequence[int],
    labels: Mapping[str, Sequence[str]] | None = None,
    units: Mapping[str, str] | None = None,
    dt: float | None = None,
    attrs: Mapping[str, Any] | None = None,
) -> xarray.Dataset:
    """The trajectories of a run as one :class:`xarray.Dataset` (see the module docstring
    for its dimensions and coordinates).

    Parameters
    ----------
    series : ``{name: (n_trials, rows, k) array}`` for names of :data:`TRAJECTORIES`
        (NumPy, e.g. from :func:`stack_trials`, or Dask; used as they are, not copied);
        ``rows`` is ``N`` (the length of ``u``), or ``N + 1`` for states.
    trials : the trial index of each row of the arrays.
    labels : labels by kind, ``{kind: [label, ...]}`` for the kinds ``inputs``,
        ``outputs``, ``states``, ``signals``, ``signals_pred`` and ``extras``; a kind not
        given is numbered (``u0``, ``u1``, ...).
    units : unit of each label.
    dt : sample time [s]; None: ``time`` counts samples.
    attrs : the dataset's attributes.

    Raises
    ------
    ShapeError
        There is no input ``u`` while other series exist; a series has other than
        ``len(trials)`` rows, a length other than ``N`` (``N + 1`` for states), or other
        than as many columns as its labels. The message names the series.
    """
    xr = require_xarray("the trajectories of the trials")
    labels = dict(labels or {})
    units = dict(units or {})
    known = [s for s in TRAJECTORIES if s.name in series]
    if not known:
        return xr.Dataset(coords={"trial": ("trial", np.array(trials, dtype=int))},
                          attrs=dict(attrs or {}))
    if "u" not in series:
        raise ShapeError("series: no input u (it sets the number of samples N)")
    N = int(series["u"].shape[1])
    variables: dict[str, Any] = {}
    coords: dict[str, Any] = {"trial": ("trial", np.array(trials, dtype=int))}
    for s in known:
        data = series[s.name]
        shape = tuple(int(n) for n in data.shape)
        if len(shape) != 3 or shape[0] != len(trials) or shape[1] not in (N, N + 1):
            raise ShapeError(f"{s.name}: shape {shape}, expected ({len(trials)}, {N}, k) or, "
                             f"for states, ({len(trials)}, {N + 1}, k)")
        labs = _labels_for(s, shape[2], labels)
        coords.setdefault(s.dim, (s.dim, labs))
        coords.setdefault(f"{s.dim}_unit", (s.dim, [units.get(lab, "") for lab in labs]))
        time_dim = "time" if shape[1] == N else "state_time"
        variables[s.name] = xr.Variable(("trial", time_dim, s.dim), data,
                                        attrs={"long_name": s.description})
    dims = {d for v in variables.values() for d in v.dims}
    for name, length in (("time", N), ("state_time", N + 1)):
        if name in dims:
            coords[name] = xr.Variable(
                name, np.arange(length) * (float(dt) if dt is not None else 1.0),
                attrs={"units": "s" if dt is not None else "sample"})
    return xr.Dataset(variables, coords=coords, attrs=dict(attrs or {}))


# ------------------------------------------------------------------ the figures
def figure(function: str, *args: Any, **kwargs: Any) -> Any:
    """``function(*args, **kwargs)`` of :mod:`ilc_opt.plots` (``function`` is its dotted
    name below the package, e.g. ``"plot_error_norms"`` or ``"report.stored_figure"``),
    imported now: the figure of a ``.plot()`` method."""
    module, _, name = f"{PLOTS_PACKAGE}.{function}".rpartition(".")
    return getattr(import_module(module), name)(*args, **kwargs)
