"""The trial format of a logged trial, and resampling of log signals onto the trial grid.

A log reader (CSV, PX4 ULog, ROS 2 bag) turns a file into named :class:`Series` -- one
signal at its own timestamps -- and :func:`assemble_trial` resamples the series a problem
needs onto the uniform trial grid, returning a :class:`TrialData`.

Time
----
Timestamps may be floats or integers in any unit of :data:`TIME_UNITS` (``s``, ``ms``,
``us``, ``ns``); integer stamps are made relative to an integer origin *before* they are
converted to float seconds, so microsecond or nanosecond epoch stamps lose no precision.
Sample ``k`` of the trial is at ``t_k = start + k dt``, k = 0..N-1 (inputs, outputs,
signals) and k = 0..N (states: x_0..x_N).

Resampling (per series)
-----------------------
* **aligned**: when the series has exactly one sample within ``jitter_tol`` of every grid
  point (a log recorded at the trial rate whose stamps jitter), its samples *are* the trial
  samples and are used unchanged. A stamp's jitter is a delay of the clock that stamped
  it, not a different sampling instant, so nothing is interpolated. ``jitter_tol``
  defaults to ``dt / 4`` (:data:`DEFAULT_JITTER_FRACTION`), which keeps grid points
  unambiguous (any value below ``dt / 2`` does).
* otherwise (another rate, dropped samples): states, outputs, signals and extras are
  **linearly interpolated** at the grid points; inputs are **held** (zero-order hold: the
  last sample stamped at or before ``t_k + jitter_tol``), as an input is held over each
  sample period.

A grid point more than ``jitter_tol`` outside a series' span, non-increasing stamps, and,
within the trial's window, a gap between samples longer than ``max_gap`` (default
``10 dt``) or a non-finite value raise an error naming the signal; samples outside the
window (a whole flight's log) are not inspected. The final state x_N is often not logged
(a log of N samples): it is then held from x_{N-1}; it does not enter the linearisation of
samples 0..N-1.

Linearisation mode
------------------
With every state of the learning model in the log the model is linearised along the
logged states (``linearisation="logged states"``); otherwise along a simulation of the
model driven by the logged input (``"model simulation"``), and ``reason`` names the
missing states (for instance the internal states ``ctrl_z*`` of a PID in the loop).
"""

from __future__ import annotations

import os
import stat
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from ...errors import LabelError, ShapeError, ValueRangeError

if TYPE_CHECKING:
    from ...core.plants import Measurement

__all__ = [
    "TIME_UNITS",
    "DEFAULT_JITTER_FRACTION",
    "check_log_file",
    "Series",
    "TrialLayout",
    "TrialData",
    "to_seconds",
    "resample",
    "parse_column_map",
    "assemble_trial",
]

#: seconds per unit of a timestamp
TIME_UNITS: dict[str, float] = {"s": 1.0, "ms": 1e-3, "us": 1e-6, "ns": 1e-9}

#: default timestamp-jitter tolerance as a fraction of dt
DEFAULT_JITTER_FRACTION = 0.25


@dataclass(frozen=True)
class Series:
    """One logged signal: values ``v`` ``(n,)`` at increasing times ``t`` ``(n,)`` [s]
    (relative to the log's origin); ``source`` names it in error messages."""

    t: np.ndarray
    v: np.ndarray
    source: str = ""


@dataclass(frozen=True)
class TrialLayout:
    """What a trial of a problem consists of: ``N`` samples of ``dt`` seconds and the
    learning model's input, output, state and auxiliary-signal labels."""

    N: int
    dt: float
    input_labels: tuple[str, ...]
    output_labels: tuple[str, ...]
    state_labels: tuple[str, ...] = ()
    signal_labels: tuple[str, ...] = ()

    @classmethod
    def from_problem(cls, problem: Any) -> TrialLayout:
        """The layout of a :class:`~ilc_opt.problems.problem.Problem` (its model's labels)."""
        model = problem.model
        if model is None:
            raise ValueRangeError("trial log: the problem has no model, so its labels are "
                                  "unknown")
        return cls(N=problem.reference.N, dt=float(problem.dt),
                   input_labels=tuple(model.input_labels),
                   output_labels=tuple(model.output_labels),
                   state_labels=tuple(model.state_labels),
                   signal_labels=tuple(model.signal_labels))


@dataclass(frozen=True)
class TrialData:
    """One logged trial on the uniform trial grid (see the module docstring).

    Attributes
    ----------
    time : (N,) sample times [s] relative to the trial start, ``k dt``.
    dt : sample time [s].
    u : (N, nu) the learning input applied in the trial (``input_labels`` order).
    y : (N, ny) the measured outputs (``output_labels`` order).
    x : (N+1, nx) the states x_0..x_N when the log has every state, else None.
    states : the logged states that are present, ``{label: (N+1,)}``.
    signals : logged auxiliary signals of the model (e.g. total input ``U1``),
        ``{label: (N,)}``.
    extras : other mapped log signals (plant-side: rotor speeds, clipping), ``{name: (N,)}``.
    input_labels, output_labels, state_labels : the labels of the columns.
    linearisation : ``"logged states"`` or ``"model simulation"``.
    reason : why that linearisation mode applies.
    start : log time of sample 0 [s from the log origin].
    resampling : how each label was brought onto the grid (``aligned``, ``linear``,
        ``zoh``, ``given`` for an input supplied apart from the log).
    source : the log it came from; ``trial``: the trial index if known.
    """

    time: np.ndarray
    dt: float
    u: np.ndarray
    y: np.ndarray
    x: np.ndarray | None
    states: dict[str, np.ndarray]
    signals: dict[str, np.ndarray]
    extras: dict[str, np.ndarray]
    input_labels: tuple[str, ...]
    output_labels: tuple[str, ...]
    state_labels: tuple[str, ...]
    linearisation: str
    reason: str
    start: float = 0.0
    resampling: dict[str, str] = field(default_factory=dict)
    source: str = ""
    trial: int | None = None

    @property
    def N(self) -> int:
        return self.u.shape[0]

    def measurement(self, model: Any, x0: np.ndarray | None,
                    exog: np.ndarray | Mapping[str, Any] | None) -> Measurement:
        """The trial as the plant protocol's :class:`~ilc_opt.core.plants.Measurement`.

        Outputs, states (when all are logged) and input as logged; the auxiliary signals
        the log has are measured, the others are the model's values along the logged
        states, else along the model's simulation from ``x0`` driven by the input
        (``Measurement.measured_signals`` names the logged ones); extras as logged, and
        ``true_<output>`` extras (a simulator's ground truth) as the true outputs
        ``y_true``.
        """
        from ...core.plants import Measurement
        from ...learning.learn import model_signals

        labels = tuple(model.signal_labels)
        logged = tuple(lab for lab in labels if lab in self.signals)
        sig = self.signal_array(labels)
        if labels and sig is None and logged:
            w = model.exog(exog, self.N)
            x = self.x if self.x is not None else model.simulate(x0, self.u, w=w).x
            sig = model_signals(model, x, self.u, w)
            for lab in logged:
                sig[:, labels.index(lab)] = self.signals[lab]
        truth = [f"true_{lab}" for lab in self.output_labels]
        y_true = (np.stack([self.extras[k] for k in truth], axis=1)
                  if all(k in self.extras for k in truth) else None)
        return Measurement(y=self.y, x=self.x, signals=sig, u=self.u, y_true=y_true,
                           extras=dict(self.extras),
                           measured_signals=logged if sig is not None and
                           len(logged) < len(labels) else None)

    def signal_array(self, labels: Sequence[str]) -> np.ndarray | None:
        """``(N, len(labels))`` of the logged signals ``labels``, None unless all are logged."""
        if not labels or any(lab not in self.signals for lab in labels):
            return None
        return np.stack([self.signals[lab] for lab in labels], axis=1)


def check_log_file(path: str | Path, where: str) -> Path:
    """Return ``Path(path)`` if it is a regular file, else raise ValueRangeError naming
    ``where`` and what it is (missing, a directory, a FIFO, ...): a FIFO would block the
    reader forever, a directory is not "no such file"."""
    path = Path(path)
    try:
        mode = os.stat(path).st_mode
    except FileNotFoundError:
        raise ValueRangeError(f"{where}: no such file") from None
    except OSError as exc:
        raise ValueRangeError(f"{where}: cannot be read ({exc.strerror or exc})") from None
    if not stat.S_ISREG(mode):
        kind = ("a directory" if stat.S_ISDIR(mode) else "a FIFO (named pipe)"
                if stat.S_ISFIFO(mode) else "not a regular file")
        raise ValueRangeError(f"{where}: is {kind}; give a log file")
    return path


def _names(series: Mapping[str, Series], limit: int = 12) -> str:
    """The first ``limit`` signal names of a log, for a message."""
    names = list(series)
    shown = ", ".join(names[:limit]) + (f", ... ({len(names)} signals)"
                                        if len(names) > limit else "")
    return shown or "none"


def _time_unit_hint(series: Sequence[Series], dt: float) -> None:
    """Refuse signals sampled about 1e3, 1e6 or 1e9 times more slowly than ``dt``: stamps
    in ms, us or ns read as seconds (the gap check would fail without naming the cause)."""
    for s in series:
        steps = np.diff(np.asarray(s.t, float))
        if steps.size == 0:
            continue
        step = float(np.median(steps))
        for unit in ("ms", "us", "ns"):
            ratio = step * TIME_UNITS[unit] / dt
            if 0.5 <= ratio <= 2.0:
                raise ValueRangeError(
                    f"log signal {s.source!r}: a sample every {step:g} time units, but the "
                    f"trial's dt is {dt:g} s: are the stamps in {unit}? (--time-unit {unit})")


def to_seconds(stamps: np.ndarray, unit: str, origin: int | float | None = None
               ) -> np.ndarray:
    """Timestamps in ``unit`` to float seconds relative to ``origin`` (default: the first
    stamp); integer stamps are subtracted as integers first (no precision loss)."""
    if unit not in TIME_UNITS:
        raise ValueRangeError(f"time unit {unit!r}: expected one of {list(TIME_UNITS)}")
    s = np.asarray(stamps)
    if s.size == 0:
        return np.zeros(0)
    if origin is None:
        origin = s.flat[0]
    if np.issubdtype(s.dtype, np.integer):
        rel = s.astype(np.int64) - np.int64(origin)
        return rel.astype(float) * TIME_UNITS[unit]
    return (s.astype(float) - float(origin)) * TIME_UNITS[unit]


def resample(series: Series, grid: np.ndarray, method: str, jitter_tol: float,
             max_gap: float) -> tuple[np.ndarray, str]:
    """Values of ``series`` on ``grid`` [s] and how they were obtained (module docstring).

    ``method`` is ``"linear"`` or ``"zoh"``; returns ``(values (M,), "aligned" | method)``.
    """
    t, v, name = np.asarray(series.t, float), np.asarray(series.v, float), series.source
    if t.ndim != 1 or t.shape != v.shape:
        raise ShapeError(f"log signal {name!r}: times {t.shape} and values {v.shape} differ")
    if t.size == 0:
        raise ValueRangeError(f"log signal {name!r}: has no samples")
    steps = np.diff(t)
    if np.any(steps <= 0):
        i = int(np.argmax(steps <= 0)) + 1
        raise ValueRangeError(f"log signal {name!r}: timestamps do not increase at sample "
                              f"{i} (t = {t[i]:.6f} s after {t[i - 1]:.6f} s)")
    lo, hi = grid[0] - jitter_tol, grid[-1] + jitter_tol
    if grid[0] < t[0] - jitter_tol or grid[-1] > t[-1] + jitter_tol:
        raise ValueRangeError(
            f"log signal {name!r}: covers {t[0]:.6f}..{t[-1]:.6f} s, the trial needs "
            f"{grid[0]:.6f}..{grid[-1]:.6f} s (jitter tolerance {jitter_tol:g} s)")
    # only the trial's window and one sample either side matter from here on
    a = max(int(np.searchsorted(t, lo, side="left")) - 1, 0)
    b = int(np.searchsorted(t, hi, side="right")) + 1
    t, v = t[a:b], v[a:b]
    if not np.all(np.isfinite(v)):
        i = int(np.argmax(~np.isfinite(v)))
        raise ValueRangeError(f"log signal {name!r}: sample {a + i} (t = {t[i]:.6f} s) is "
                              "not finite")
    gaps = np.diff(t)
    if gaps.size and gaps.max() > max_gap:
        i = int(np.argmax(gaps))
        raise ValueRangeError(f"log signal {name!r}: no sample for {gaps[i]:.4f} s after "
                              f"t = {t[i]:.6f} s (max gap {max_gap:g} s)")
    inside = (t >= lo) & (t <= hi)
    ti = t[inside]
    if ti.size == grid.size and np.all(np.abs(ti - grid) <= jitter_tol):
        return v[inside].copy(), "aligned"
    if method == "linear":
        return np.interp(np.clip(grid, t[0], t[-1]), t, v), "linear"
    if method == "zoh":
        idx = np.searchsorted(t, grid + jitter_tol, side="right") - 1
        return v[np.clip(idx, 0, None)], "zoh"
    raise ValueRangeError(f"resample method {method!r}: expected 'linear' or 'zoh'")


def parse_column_map(items: Sequence[str] | Mapping[str, str] | None) -> dict[str, str]:
    """``["x=vehicle_local_position.x", ...]`` (or a mapping) -> ``{label: source}``.

    A source may start with ``-`` to negate it (``z=-alt`` for an up-positive altitude).
    """
    if items is None:
        return {}
    if isinstance(items, Mapping):
        return {str(k): str(v) for k, v in items.items()}
    out: dict[str, str] = {}
    for item in items:
        label, sep, source = item.partition("=")
        if not sep or not label.strip() or not source.strip():
            raise ValueRangeError(f"--map {item!r}: expected label=source")
        out[label.strip()] = source.strip()
    return out


def _lookup(series: Mapping[str, Series], source: str) -> Series | None:
    neg = source.startswith("-")
    s = series.get(source[1:] if neg else source)
    if s is None or not neg:
        return s
    return Series(s.t, -np.asarray(s.v, float), source)


def assemble_trial(
    series: Mapping[str, Series],
    layout: TrialLayout,
    column_map: Mapping[str, str] | None = None,
    *,
    start: float | None = None,
    jitter_tol: float | None = None,
    max_gap: float | None = None,
    applied_input: np.ndarray | None = None,
    extras: Sequence[str] = (),
    source: str = "",
    trial: int | None = None,
) -> TrialData:
    """Resample the log ``series`` onto the trial grid of ``layout``.

    Parameters
    ----------
    series : ``{name: Series}`` from a log reader (and a preset's derived signals).
    layout : the problem's trial layout.
    column_map : ``{label: source name}``; a label not in it is looked up under its own
        name. Names that are no label of the layout become ``extras``.
    start : log time of sample 0 [s]; default the latest first stamp of the required
        signals (inputs and outputs), so that every one of them covers the grid.
    jitter_tol : timestamp-jitter tolerance [s], default ``dt / 4``.
    max_gap : longest allowed gap between samples [s], default ``10 dt``.
    applied_input : ``(N, nu)`` the input applied in the trial when the log lacks it
        (e.g. the file the previous ``update`` wrote).
    extras : further series names kept as extras (a preset's plant-side signals).
    source, trial : recorded in the result.

    Raises
    ------
    LabelError
        A required input or output is in neither the log nor ``applied_input``.
    ValueRangeError
        A signal does not cover the grid, has a gap or bad stamps (see :func:`resample`).
    """
    cmap = dict(column_map or {})
    N, dt = layout.N, float(layout.dt)
    tol = DEFAULT_JITTER_FRACTION * dt if jitter_tol is None else float(jitter_tol)
    if not 0 <= tol < dt / 2:
        raise ValueRangeError(f"jitter tolerance {tol:g} s: must be in [0, dt/2) = "
                              f"[0, {dt / 2:g}) s")
    gap = 10 * dt if max_gap is None else float(max_gap)
    if not (np.isfinite(gap) and gap > 0):
        raise ValueRangeError(f"max gap {gap:g} s: must be finite and > 0")
    if start is not None and not np.isfinite(start):
        raise ValueRangeError(f"start {start!r}: the log time of sample 0 must be finite")

    def find(label: str) -> Series | None:
        s = _lookup(series, cmap.get(label, label))
        return None if s is None else Series(s.t, s.v, cmap.get(label, label))

    if applied_input is not None:
        u_given = np.asarray(applied_input, dtype=float)
        if u_given.shape != (N, len(layout.input_labels)):
            raise ShapeError(f"applied input: shape {u_given.shape}, the trial needs "
                             f"({N}, {len(layout.input_labels)})")
        in_series: dict[str, Series] = {}
    else:
        u_given = None
        in_series = {lab: s for lab in layout.input_labels if (s := find(lab)) is not None}
    out_series = {lab: s for lab in layout.output_labels if (s := find(lab)) is not None}
    missing = ([lab for lab in layout.input_labels if lab not in in_series]
               if u_given is None else [])
    missing += [lab for lab in layout.output_labels if lab not in out_series]
    if missing:
        named = [f"{lab} (as {cmap[lab]!r})" if lab in cmap else lab for lab in missing]
        raise LabelError(f"trial log {source!r}: no signal for {named}; map them with "
                         "--map label=source (inputs may come from --applied); the log has "
                         f"{_names(series)}")
    required = [*in_series.values(), *out_series.values()]
    _time_unit_hint(required, dt)
    if start is None:
        start = max(float(s.t[0]) for s in required) if required else 0.0
    grid = start + dt * np.arange(N)
    grid_x = start + dt * np.arange(N + 1)
    how: dict[str, str] = {}

    def on_grid(label: str, s: Series, method: str, g: np.ndarray = grid) -> np.ndarray:
        vals, how[label] = resample(s, g, method, tol, gap)
        return vals

    if u_given is None:
        u = np.stack([on_grid(lab, in_series[lab], "zoh") for lab in layout.input_labels],
                     axis=1)
    else:
        u = u_given.copy()
        how.update({lab: "given" for lab in layout.input_labels})
    y = np.stack([on_grid(lab, out_series[lab], "linear") for lab in layout.output_labels],
                 axis=1)
    states: dict[str, np.ndarray] = {}
    held_final = False
    for lab in layout.state_labels:
        s = find(lab)
        if s is None:
            continue
        if s.t[-1] >= grid_x[-1] - tol:
            states[lab] = on_grid(lab, s, "linear", grid_x)
        else:  # x_N not logged: hold x_{N-1}
            vals = on_grid(lab, s, "linear")
            states[lab] = np.append(vals, vals[-1])
            held_final = True
    signals = {lab: on_grid(lab, s, "linear") for lab in layout.signal_labels
               if lab not in layout.input_labels and (s := find(lab)) is not None}
    known = {*layout.input_labels, *layout.output_labels, *layout.state_labels,
             *layout.signal_labels}
    extra: dict[str, np.ndarray] = {}
    for name in dict.fromkeys([*cmap, *extras]):
        if name not in known:
            s = find(name)
            if s is None:
                raise LabelError(f"trial log {source!r}: --map {name}={cmap[name]}: no such "
                                 f"signal in the log; it has {_names(series)}")
            extra[name] = on_grid(name, s, "linear")
    absent = [lab for lab in layout.state_labels if lab not in states]
    if layout.state_labels and not absent:
        x = np.stack([states[lab] for lab in layout.state_labels], axis=1)
        mode = "logged states"
        reason = f"all {len(layout.state_labels)} model states are in the log"
        if held_final:
            reason += " (x_N not logged: held from x_{N-1})"
    else:
        x = None
        mode = "model simulation"
        reason = (f"the log lacks state(s) {absent}" if layout.state_labels
                  else "the model has no labelled states")
        if states:
            reason += f" (logged states {sorted(states)} are kept but not used)"
    return TrialData(
        time=dt * np.arange(N), dt=dt, u=u, y=y, x=x, states=states, signals=signals,
        extras=extra, input_labels=layout.input_labels, output_labels=layout.output_labels,
        state_labels=layout.state_labels, linearisation=mode, reason=reason,
        start=float(start), resampling=how, source=source, trial=trial,
    )
