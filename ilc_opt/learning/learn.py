"""One learning step: from a measured trial to the next trial's input.

The same step serves :func:`ilc_opt.learning.runner.run_trials` and ``ilc-opt update`` (a logged
trial), so both compute the same next input from the same data:

1. the error the law learns from, ``e = r - F(y)``, with the problem's output filter F
   (identity when there is none);
2. the LTV linearisation along the *measured* trial: the plant's states when it reports
   them (``x_0..x_N``; ``x_N`` may be omitted, it enters no Jacobian), otherwise a
   simulation of the model with the applied input; the nominal output is ``F(y)`` and the
   nominal auxiliary signals are the plant's measured ones, so every constraint group is
   predicted as ``z_{j+1} = z_j^meas + G_z du`` exactly like the error;
3. for laws that accept a guard (constrained NOILC), the safeguards of
   :mod:`ilc_opt.core.safety`: the trust-region radius adapted by the reduction ratio of the
   previous update, the back-off per group from the previous prediction error, the
   acceptance test with retries, and, when every retry is rejected, the last safe input;
   the best trial so far, to which a worse trial outside the limits is undone and which
   is held after repeated ones (:class:`~ilc_opt.core.safety.KeepBest`), what the plant clipped
   itself counting as a violation (:mod:`ilc_opt.core.saturation`); a first trust radius from
   the problem when the region asks for it (:func:`first_radius`); for a group that
   states a violation probability (a chance constraint), the back-off from the
   non-repeating standard deviation of its rows and the measured violation rate of the
   last trials beside the stated one (:data:`CHANCE_TRIALS`).

What was decided is returned as a :class:`SafetyReport` and stored with the trial.
"""

from __future__ import annotations

import hashlib
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field, replace
from typing import Any, Protocol

import numpy as np

from .._validate import check_range
from .._vec import norm as vec_norm
from ..core.constraints import ConstraintGroup, group_violation, is_target, row_values
from ..core.ltv import LTV, Signal
from ..core.model import Model, Trajectory
from ..core.plants import Measurement, Plant, SimulatedPlant
from ..core.reference import Reference
from ..core.safety import (
    BackOff,
    ChanceRate,
    Guard,
    KeepBest,
    NoiseEstimate,
    TrustMemory,
    TrustRegion,
    TrustStep,
    apply_margin,
    chance_quantile,
    margin_in_group_units,
)
from ..core.saturation import Saturation, saturation_violation
from ..errors import ConstraintError, IlcError, ShapeError
from ..laws.base import LawUpdate, LearningLaw

__all__ = [
    "SIGNAL_SOURCES",
    "SafetyReport",
    "FlownTrial",
    "LearnResult",
    "learn_step",
    "repeating_error",
    "trial_gain_at",
    "repeating_rows",
    "linearize_trial",
    "model_signals",
    "check_measured_signals",
    "violation_warning",
    "first_radius",
    "FIRST_STEP_SHARE",
    "PERSISTENT_TRIALS",
    "predicted_cost",
    "CHANCE_TRIALS",
]

#: where the nominal values of auxiliary signals come from: the plant's measurement, or
#: (explicit opt-in) the model's simulation with the applied input
SIGNAL_SOURCES = ("measured", "model")


@dataclass
class SafetyReport:
    """The safeguards' decisions for one update (all violations in each group's units).

    Attributes
    ----------
    radius : list of float or None
        Trust-region radius per input channel used for the accepted update.
    radius_action : str
        ``"shrink"``, ``"grow"``, ``"keep"`` or ``"initial"``.
    radius_ceiling : list of float or None
        The largest radius the trust region may grow to, for a radius derived from the
        problem (:func:`first_radius`); None: ``max_fraction`` times the first radius.
    rho : float or None
        Reduction ratio of the previous update (measured / predicted cost reduction).
    margins : dict
        Back-off per group applied to this update, in the units of its QP rows.
    margins_group : dict
        The same back-off in each group's own units (how far its limits move: rad/s for
        rotor speeds, m, m/s).
    predicted_violation : dict
        The violation of this trial that the previous update predicted (group units).
    prediction_error : dict
        Largest ``|measured - predicted|`` row value per group on this trial (row units).
    measured_violation : dict
        Violation of each group by this trial's measured signals.
    limit_violation : dict
        The violation as the safeguards count it (a missed limit of the trust region, the
        last input within the limits, :class:`~ilc_opt.core.safety.KeepBest`): the
        measured one, except that a chance group measured within its noise band (its
        bounds widened by its chance margin, see :mod:`ilc_opt.core.safety`) counts as met.
        Empty in records written before it existed: the measured violation counts.
    recovery : bool
        This trial violated a (tightened) group, so the update may trade tracking for
        feasibility.
    action : str
        ``"accepted"``, ``"accepted after N retries"`` or ``"kept the input of trial K"``
        (with the reason).
    J, J_pred : float
        Tracked cost ``||e||_Q^2`` of this trial and the one predicted for the next.
    best_trial : int or None
        The best trial so far (:class:`~ilc_opt.core.safety.KeepBest`; None without it).
    failures : int
        Trials worse than the best one since it was flown.
    held : bool
        The law holds the best trial's input for the rest of the run.
    violated_for : dict
        Per limit group, the trials in a row (this one included) that violated it.
    noise_std, noise_weight, noise_dof : dict
        Per chance group (one stating a violation probability), the estimated
        non-repeating standard deviation of each of its rows (row units, pooled over its
        samples), the forgetting weight ``W_j`` of that estimate and its degrees of
        freedom (:class:`~ilc_opt.core.safety.NoiseEstimate`); its margin is
        ``t_{1-p, dof}`` times the deviation.
    chance : dict
        Per chance group, its stated probability and how many of the last
        :data:`CHANCE_TRIALS` trials flown under its chance margin (this one included)
        violated it (:class:`~ilc_opt.core.safety.ChanceRate`).
    innovation_cost : float or None
        ``J(nu_j)`` of this trial's innovation (its measured error minus the one the
        previous update predicted), or the last one measured when this trial had no
        prediction (an input kept or held); None before the first (see
        :func:`predicted_cost`).
    saturated_share : dict
        Per group with a measured saturation (:class:`~ilc_opt.core.saturation.Saturation`),
        the fraction of this trial's samples at which the plant clipped one of its series.
    """

    radius: list[float] | None
    radius_action: str
    rho: float | None
    margins: dict[str, float]
    prediction_error: dict[str, float]
    measured_violation: dict[str, float]
    recovery: bool
    action: str
    J: float
    J_pred: float | None
    radius0: list[float] | None = None
    radius_active: bool = False
    margins_group: dict[str, float] = field(default_factory=dict)
    predicted_violation: dict[str, float] = field(default_factory=dict)
    best_trial: int | None = None
    failures: int = 0
    held: bool = False
    violated_for: dict[str, int] = field(default_factory=dict)
    noise_std: dict[str, list[float]] = field(default_factory=dict)
    noise_weight: dict[str, float] = field(default_factory=dict)
    noise_dof: dict[str, float] = field(default_factory=dict)
    chance: dict[str, ChanceRate] = field(default_factory=dict)
    radius_ceiling: list[float] | None = None
    saturated_share: dict[str, float] = field(default_factory=dict)
    limit_violation: dict[str, float] = field(default_factory=dict)
    innovation_cost: float | None = None

    def __post_init__(self) -> None:
        # a stored report (JSON) holds each ChanceRate as its fields
        self.chance = {str(k): v if isinstance(v, ChanceRate) else ChanceRate(
            p=float(v["p"]), violated=int(v["violated"]), trials=int(v["trials"]))
            for k, v in self.chance.items()}

    def counted_violation(self) -> dict[str, float]:
        """:attr:`limit_violation`, or the measured violation in a record without it."""
        return dict(self.limit_violation or self.measured_violation)

    def trust_fraction(self) -> float | None:
        """Largest ``radius / radius0`` of the trust region over the inputs (None without
        one, or where neither is finite)."""
        if self.radius is None or self.radius0 is None:
            return None
        r = np.asarray(self.radius, dtype=float)
        r0 = np.asarray(self.radius0, dtype=float)
        ok = np.isfinite(r) & np.isfinite(r0) & (r0 > 0)
        return float(np.max(r[ok] / r0[ok])) if ok.any() else None


@dataclass
class LearnResult:
    """The outcome of :func:`learn_step`: the update, its safeguards, the linearisation it
    was computed on (None for model-free laws) and timings."""

    update: LawUpdate
    safety: SafetyReport | None = None
    timings: dict[str, float] = field(default_factory=dict)
    ltv: LTV | None = None
    learned_error_norm: float | None = None


class FlownTrial(Protocol):
    """What the safeguards read of an earlier trial (a
    :class:`~ilc_opt.learning.runner.TrialRecord`): its number and input, the update
    computed from it and that update's safeguard report."""

    @property
    def trial(self) -> int: ...
    @property
    def u(self) -> np.ndarray: ...
    @property
    def update(self) -> LawUpdate | None: ...
    @property
    def safety(self) -> SafetyReport | None: ...


# ------------------------------------------------------------ measurement
def _measured_states(model: Model, meas: Measurement, N: int) -> np.ndarray | None:
    if meas.x is None:
        return None
    x = np.asarray(meas.x, dtype=float)
    if x.shape == (N + 1, model.nx):
        return x
    if x.shape == (N, model.nx):  # x_N enters no Jacobian of samples 0..N-1
        return np.vstack([x, x[-1:]])
    raise ShapeError(f"measurement: states x have shape {x.shape}, expected ({N + 1}, "
                     f"{model.nx}) (x_0..x_N) or ({N}, {model.nx})")


def linearize_trial(
    model: Model,
    u: np.ndarray,
    meas: Measurement,
    x0: np.ndarray,
    model_exog: np.ndarray | Mapping[str, np.ndarray | float] | None,
    *,
    y: np.ndarray | None = None,
    signal_source: str = "measured",
) -> LTV:
    """LTV linearisation of ``model`` along a measured trial (see the module docstring).

    ``y`` is the nominal output (default the measured one); ``signal_source="model"``
    takes the auxiliary signals' nominal values from the model instead of the measurement
    (for plants that cannot report them): evaluated along the measured states, or from a
    simulation with the applied input when the states are not measured either.
    """
    if signal_source not in SIGNAL_SOURCES:
        raise ConstraintError(f"signal_source: expected one of {list(SIGNAL_SOURCES)}, "
                              f"got {signal_source!r}")
    N = u.shape[0]
    w = model.exog(model_exog, N)
    y_nom = meas.y if y is None else y
    x = _measured_states(model, meas, N)
    ns = len(model.signal_labels)
    sig = meas.signals if signal_source == "measured" else None
    if sig is not None and np.shape(sig) != (N, ns):
        raise ShapeError(f"measurement: signals have shape {np.shape(sig)}, expected "
                         f"({N}, {ns}) for {list(model.signal_labels)}")
    if x is None:
        sim = model.simulate(x0, u, w=w)
        x = sim.x
        if ns and sig is None:
            sig = sim.signals
    elif ns and sig is None:  # the model's signals along the measured states
        sig = model_signals(model, x, u, w)
    traj = Trajectory(x=x, u=u, w=w, y=y_nom, p=model.params(),
                      signals=sig if sig is not None else np.zeros((N, 0)))
    return model.linearize(traj)


def model_signals(model: Model, x: np.ndarray, u: np.ndarray, w: np.ndarray) -> np.ndarray:
    """The model's auxiliary signals ``(N, ns)`` evaluated along given states and inputs."""
    N = u.shape[0]
    h = model.h.map(N)
    p = np.broadcast_to(model.params(), (N, model.npar))
    return np.asarray(h(x[:N].T, u.T, w.T, p.T)[1]).T.reshape(N, len(model.signal_labels))


def _needed_signals(model: Model, groups: Sequence[ConstraintGroup]) -> list[tuple[str, str]]:
    """(group, label) pairs whose label is an auxiliary signal or a state (not an output
    and not an input, which every measurement has)."""
    out = []
    for g in groups:
        for lab in getattr(g, "labels", ()):
            if lab in model.output_labels or lab in model.input_labels:
                continue
            if lab in model.signal_labels or lab in model.state_labels:
                out.append((g.name, lab))
    return out


def check_measured_signals(
    model: Model | None,
    groups: Sequence[ConstraintGroup],
    *,
    plant: Plant | None = None,
    meas: Measurement | None = None,
    signal_source: str = "measured",
) -> None:
    """Refuse a plant (or a measurement) that lacks a signal a constraint group needs.

    A group on an auxiliary signal (e.g. the total thrust ``U1``) needs the plant to report
    ``signals``; a group on a state that is not an output needs ``x``. The plant is judged
    by its ``measures`` attribute (the labels it reports; :class:`SimulatedPlant` reports
    everything) and a measurement by what it holds. ``signal_source="model"`` is the
    explicit opt-in to predict missing auxiliary signals from the model.

    Raises
    ------
    ConstraintError
        Naming the group and the signal.
    """
    if model is None:
        return
    reported: set[str] | None = None
    if meas is not None:
        reported = set(model.output_labels)
        if meas.x is not None:
            reported |= set(model.state_labels)
        if meas.signals is not None:
            reported |= set(model.signal_labels if meas.measured_signals is None
                            else meas.measured_signals) | set(model.input_signal_labels)
    elif isinstance(plant, SimulatedPlant):
        return
    elif plant is not None and (measures := getattr(plant, "measures", None)) is not None:
        reported = set(model.output_labels) | set(measures)
    if reported is None:
        return
    for gname, lab in _needed_signals(model, groups):
        if lab in reported:
            continue
        if lab in model.signal_labels and signal_source == "model":
            continue
        if lab in model.state_labels and lab not in model.signal_labels:
            hint = "report the states x (x_0..x_N) from the plant"
        else:
            hint = ("report it in Measurement.signals, or opt in to the model's prediction "
                    "with signal_source='model'")
        raise ConstraintError(f"group {gname!r}: needs the signal {lab!r}, which the plant "
                              f"does not report; {hint}")


# ------------------------------------------------------- the learned error
def repeating_error(e: np.ndarray, previous: LawUpdate | None, gain: float) -> np.ndarray:
    """Cross-trial estimate of the repeating part of the error,
    ``e_bar_j = e_hat_j + beta (e_j - e_hat_j)``.

    ILC can only correct what repeats from trial to trial; sensor noise and gusts do not.
    Learning from the measured error ``e_j`` (``beta = 1``) feeds each trial's noise back
    in full, so the next trial carries two noise realisations. Starting from the error the
    previous update predicted, ``e_hat_j`` (``previous.e_pred``), and moving a fraction
    ``beta`` of the way to the measurement is a steady-state observer of the repeating
    error across trials (a Kalman filter with constant gain): white measurement noise of
    variance ``s^2`` enters the estimate with ``beta / (2 - beta) s^2``, and a model error
    is corrected at the rate ``beta`` per trial. Unlike a low-pass filter of the outputs it
    removes nothing that repeats, at any frequency. Without a previous prediction (the
    first trial, a law that predicts none, an update from a single log) ``e`` is returned.

    Raises
    ------
    ValueRangeError
        If ``gain`` is not in (0, 1].
    """
    check_range("trial_gain", gain, 0.0, 1.0, open_hi=False)
    e_hat = None if previous is None else previous.e_pred
    if gain == 1.0 or e_hat is None:
        return e
    e_hat = np.asarray(e_hat, dtype=float)
    if e_hat.shape != e.shape:
        return e
    return e_hat + gain * (e - e_hat)


def _error_innovation(e_meas: np.ndarray, previous: LawUpdate | None) -> np.ndarray | None:
    """The innovation ``nu_j = e_j - e_hat_j`` of a trial: its measured error minus the
    error the previous update predicted for it (None without a prediction of that shape)."""
    e_hat = None if previous is None or previous.e_pred is None else np.asarray(
        previous.e_pred, dtype=float)
    if e_hat is None or e_hat.shape != np.shape(e_meas):
        return None
    return np.asarray(e_meas, dtype=float) - e_hat


def trial_gain_at(gain: float, trial: int, decay: bool = False) -> float:
    """The gain ``beta_j`` of :func:`repeating_error` after trial ``j`` (0-based): ``gain``,
    or with ``decay`` ``max(gain, 1 / (j + 1))``.

    With the decaying gain the estimate is, until it reaches ``gain``, the mean of the
    ``j + 1`` measured errors each carried to the current input by the predicted changes
    (the Kalman gain of a repeating error the model predicts exactly, starting from no
    knowledge): the non-repeating part of ``j + 1`` trials enters it with ``1 / (j + 1)``
    of its variance instead of ``gain / (2 - gain)``, so the next trial carries
    ``sqrt(1 + 1 / (j + 1))`` times one trial's non-repeating error (``sqrt(1 + gain /
    (2 - gain))`` at the constant gain: 1.15 at 0.5). The floor ``gain`` keeps correcting
    what the model mispredicts, at that rate per trial.
    """
    check_range("trial_gain", gain, 0.0, 1.0, open_hi=False)
    return max(gain, 1.0 / (trial + 1)) if decay else gain


def repeating_rows(lin: LTV, groups: Sequence[ConstraintGroup],
                   predicted: Mapping[str, np.ndarray] | None, gain: float) -> LTV:
    """``lin`` whose nominal values of the signals the groups use are their cross-trial
    estimate ``s_bar_j = s_hat_j + beta (s_j - s_hat_j)``.

    The rows of a constrained update are predicted as ``s_bar_j + G_s du``. From the
    measured ``s_j`` alone (``beta = 1``) the prediction carries this trial's gusts and
    noise, which the next trial does not repeat: the update then corrects a realisation
    it will not meet again, and its prediction errs by two realisations. From the signal
    the previous update predicted, ``s_hat_j``, moved a fraction ``beta`` to the
    measurement, the rows start from the estimate of their repeating part, as the learned
    error does (:func:`repeating_error`): a target inside a band (a vehicle at rest) is
    then aimed at without chasing each trial's gusts. The estimate lags a repeating change
    the model did not predict, so the safeguards keep every *limit* row for the measured
    baseline as well: its margin grows by ``|H (s_bar_j - s_j)|`` row by row, and
    ``H (s_bar_j + G_s du) <= hi - m - |H (s_bar_j - s_j)|`` implies
    ``H (s_j + G_s du) <= hi - m``. The Jacobians stay those of the measured trial.
    Without a previous prediction, or with ``beta = 1``, ``lin`` is returned.
    """
    if gain == 1.0 or not predicted:
        return lin
    over: dict[str, Signal] = {}
    for g in groups:
        for lab in getattr(g, "labels", ()):
            if lab in over or lab not in predicted or lab in lin.input_labels:
                continue
            sig = lin.signal(lab)
            s_hat = np.asarray(predicted[lab], dtype=float)
            if s_hat.shape != np.shape(sig.value):
                continue
            over[lab] = Signal(s_hat + gain * (np.asarray(sig.value, float) - s_hat),
                               sig.Cx, sig.Du)
    return replace(lin, signals={**lin.signals, **over}) if over else lin


# ------------------------------------------------------------------ guards
def _lookup(arrays: Mapping[str, np.ndarray]) -> Callable[[str], np.ndarray]:
    return lambda lab: arrays[lab]


def _prediction_errors(
    groups: Sequence[ConstraintGroup], measured: Callable[[str], np.ndarray],
    predicted: Mapping[str, np.ndarray] | None, N: int,
) -> dict[str, float]:
    """Largest ``|H s_meas - H s_pred|`` per group, in the units of its rows (0 without a
    prediction)."""
    out: dict[str, float] = {}
    for g in groups:
        if predicted is None or any(lab not in predicted for lab in g.labels):
            out[g.name] = 0.0
            continue
        rm, _, _ = row_values(g, measured, N)
        rp, _, _ = row_values(g, _lookup(predicted), N)
        d = np.abs(rm - rp)
        out[g.name] = float(np.max(d[np.isfinite(d)], initial=0.0))
    return out


def _violates_tightened(
    groups: Sequence[ConstraintGroup], measured: Callable[[str], np.ndarray],
    margins: Mapping[str, float | np.ndarray], cap: float, N: int,
) -> tuple[str, ...]:
    """The groups whose tightened bounds the measured trial lies outside of."""
    out = []
    for g in groups:
        rows, lo, hi = row_values(g, measured, N)
        lo, hi = apply_margin(lo, hi, np.asarray(margins.get(g.name, 0.0), dtype=float),
                              cap)
        tol = 1e-9 * (1.0 + np.abs(np.where(np.isfinite(hi), hi, 0.0)))
        if np.any(rows < lo - tol) or np.any(rows > hi + tol):
            out.append(g.name)
    return tuple(out)


def _relative_margins(
    limits: Sequence[ConstraintGroup], measured: Callable[[str], np.ndarray],
    cand: LawUpdate, margins: Mapping[str, float | np.ndarray], kappa: float, cap: float,
    N: int,
    inputs: Sequence[str] = (),
) -> dict[str, np.ndarray] | None:
    """Row-wise margins ``max(m_g, kappa |predicted row change|)`` of the limit groups whose
    candidate prediction lies outside the bounds they give (None when every group's
    prediction keeps them: the candidate stands). Groups on the ILC inputs alone are
    skipped: the plant applies the input the update computes, so its change is exact."""
    pred = cand.signals_pred
    out: dict[str, np.ndarray] = {}
    short = False
    for g in limits:
        if any(lab not in pred for lab in g.labels) or set(g.labels) <= set(inputs):
            continue
        rm, lo, hi = row_values(g, measured, N)
        rp = row_values(g, _lookup(pred), N)[0]
        m = np.maximum(np.asarray(margins.get(g.name, 0.0), dtype=float),
                       kappa * np.abs(rp - rm))
        out[g.name] = m
        tlo, thi = apply_margin(lo, hi, m, cap)
        tol = 1e-6 * (1.0 + np.abs(np.where(np.isfinite(thi), thi, 0.0)))
        short = short or bool(np.any(rp < tlo - tol) or np.any(rp > thi + tol))
    return out if short else None


def _meets_limits(violation: Mapping[str, float], limits: set[str]) -> bool:
    """Whether measured violations (by group) leave every limit group met."""
    return max((v for k, v in violation.items() if k in limits), default=0.0) <= 1e-9


_FIRST_TRIAL = "the first trial"


def _last_safe_input(
    history: Sequence[FlownTrial], u_now: np.ndarray, viol_now: Mapping[str, float],
    limits: set[str],
) -> tuple[np.ndarray, str]:
    """The input of the latest trial that violated no limit group (this one included);
    the first trial's input (the user's starting point) when there is none."""
    if _meets_limits(viol_now, limits):
        return u_now, "this trial"
    for rec in reversed(list(history)):
        if rec.safety is not None and _meets_limits(rec.safety.counted_violation(), limits):
            return rec.u, f"trial {rec.trial}"
    first = history[0].u if len(history) else u_now
    return first, _FIRST_TRIAL


@dataclass(frozen=True)
class _TrialView:
    """What a guarded update starts from: this trial, the previous update's record and the
    baseline the QP's rows start from.

    ``e`` is the error learned from and ``e_meas`` the measured one; ``J_now = J(e)`` and
    ``J_meas = J(e_meas)`` their tracked costs ``||e||_Q^2``; ``lin_rows`` is ``lin``
    whose nominal row signals are the cross-trial estimate of their repeating part
    (:func:`repeating_rows`); ``limits`` are the groups that are no targets;
    ``viol_now`` the measured violation per group (of its rows, or what the plant clipped
    itself, ``saturated``, whichever is larger) and ``predicted_viol`` the violation of
    this trial that the previous update predicted (all in the groups' units); ``trial``
    the number of this trial; ``share`` per group with a measured saturation the fraction
    of the samples at which the plant clipped it; ``counted`` the violation the safeguards
    count (:func:`_counted_violation`; ``viol_now`` until the chance margins are known);
    ``innovation_cost`` the tracked cost of the measured error minus the error the
    previous update predicted for this trial (carried over from the previous record when
    this trial had no prediction; None before any) and ``trial_gain`` the gain ``beta`` of
    the estimate ``e`` (:func:`repeating_error`).
    """

    law: Any
    u: np.ndarray
    e: np.ndarray
    e_meas: np.ndarray
    reference: Reference
    lin: LTV
    lin_rows: LTV
    prev: SafetyReport | None
    prev_pred: dict[str, np.ndarray] | None
    predicted_viol: dict[str, float]
    J_now: float
    J_meas: float
    limits: list[ConstraintGroup]
    viol_now: dict[str, float]
    trial: int = 0
    saturated: dict[str, float] = field(default_factory=dict)
    share: dict[str, float] = field(default_factory=dict)
    counted: dict[str, float] = field(default_factory=dict)
    innovation_cost: float | None = None
    trial_gain: float = 1.0

    @property
    def N(self) -> int:
        """Samples of the trial."""
        return int(self.u.shape[0])

    def measured(self, lab: str) -> np.ndarray:
        """The measured nominal value ``s_j`` of the signal ``lab``."""
        return _signal_values(self.lin)(lab)

    def baseline(self, lab: str) -> np.ndarray:
        """The nominal value ``s_bar_j`` the QP's rows start from."""
        return _signal_values(self.lin_rows)(lab)


def _signal_values(lin: LTV) -> Callable[[str], np.ndarray]:
    """The nominal values of ``lin``'s signals by label."""
    return lambda lab: np.asarray(lin.signal(lab).value, dtype=float)


def _view_trial(
    law: Any, u: np.ndarray, e: np.ndarray, reference: Reference, lin: LTV,
    previous: FlownTrial | None, e_meas: np.ndarray | None, trial_gain: float,
    saturated: Mapping[str, float], trial: int, share: Mapping[str, float] | None = None,
) -> _TrialView:
    """Read the trial and the previous update's record (step 1 of :func:`_guarded_update`).

    A group of equality rows (a docking point, a cable line) is a target that noise never
    meets exactly: it decides neither recovery nor safety, so it is no limit."""
    N = u.shape[0]
    groups: Sequence[ConstraintGroup] = law.constraints
    prev = previous.safety if previous is not None else None
    prev_upd: LawUpdate | None = previous.update if previous is not None else None
    predicted_viol = dict(prev_upd.violation_pred) if prev_upd is not None else {}
    prev_pred = dict(prev_upd.signals_pred) if prev_upd is not None and prev_upd.signals_pred \
        else None
    lin_rows = repeating_rows(lin, groups, prev_pred, trial_gain)
    e_meas = e if e_meas is None else e_meas
    J_now = law.tracking_cost(e, reference)
    J_meas = J_now if e_meas is e else law.tracking_cost(e_meas, reference)
    viol_now = {g.name: max(group_violation(g, _signal_values(lin), N),
                            saturated.get(g.name, 0.0)) for g in groups}
    innovation = _error_innovation(e_meas, prev_upd)
    innovation_cost = (float(law.tracking_cost(innovation, reference)) if innovation is not None
                       else None if prev is None else prev.innovation_cost)
    return _TrialView(law, u, e, e_meas, reference, lin, lin_rows, prev, prev_pred,
                      predicted_viol, J_now, J_meas,
                      limits=[g for g in groups if not is_target(g, N)], viol_now=viol_now,
                      trial=trial, saturated=dict(saturated), share=dict(share or {}),
                      counted=dict(viol_now), innovation_cost=innovation_cost,
                      trial_gain=float(trial_gain))


def _learned_margins(bo: BackOff | None, groups: Sequence[ConstraintGroup],
                     prev: SafetyReport | None, pred_err: Mapping[str, float]
                     ) -> dict[str, float]:
    """The back-off per group, ``m_{g,j} = max(lambda m_{g,j-1}, prediction error)``
    (:meth:`~ilc_opt.core.safety.BackOff.update`; 0 without a back-off)."""
    margins: dict[str, float] = {}
    for g in groups:
        if bo is None:
            margins[g.name] = 0.0
        else:
            before = prev.margins.get(g.name, 0.0) if prev is not None else 0.0
            margins[g.name] = bo.update(before, pred_err[g.name])
    return margins


def _missed_limit(view: _TrialView) -> bool:
    """Whether the plant violated a limit group the previous update predicted met (a poor
    prediction, whatever the cost did)."""
    return any(view.counted[g.name] > view.predicted_viol.get(g.name, 0.0) + 1e-9
               for g in view.limits)


#: the trials (flown under a chance group's margin) over which its violation rate is
#: measured
CHANCE_TRIALS = 20


def _chance_noise(bo: BackOff | None, view: _TrialView) -> dict[str, NoiseEstimate]:
    """Per chance group, the non-repeating variance of each row after this trial
    (:meth:`~ilc_opt.core.safety.BackOff.noise` of the mean square innovation, measured
    rows minus the rows the previous update predicted, over the group's samples); the
    previous estimate is carried over a trial without a prediction (an input kept or
    held). Without a back-off, none."""
    out: dict[str, NoiseEstimate] = {}
    prev, pred, N = view.prev, view.prev_pred, view.N
    for g in view.limits:
        if g.probability is None or bo is None:
            continue
        before = None
        if prev is not None and g.name in prev.noise_std:
            w = float(prev.noise_weight[g.name])
            before = NoiseEstimate(np.square(np.asarray(prev.noise_std[g.name], dtype=float)),
                                   w, w**2 / float(prev.noise_dof[g.name]))
        nu = None
        if pred is not None and all(lab in pred for lab in g.labels):
            nu = row_values(g, view.measured, N)[0] - row_values(g, _lookup(pred), N)[0]
            nu = nu[np.all(np.isfinite(nu), axis=1)]
        if nu is not None and nu.size:
            out[g.name] = bo.noise(before, np.mean(np.square(nu), axis=0))
        elif before is not None:
            out[g.name] = before
    return out


def _chance_margins(view: _TrialView, noise: Mapping[str, NoiseEstimate],
                    cap: float) -> tuple[dict[str, np.ndarray], list[str]]:
    """The margin of each chance group with a noise estimate, ``t_{1-p, dof} sigma_k`` per
    row ``k`` (row units, :func:`~ilc_opt.core.safety.chance_quantile`), and a warning for
    each whose margin exceeds the cap on some row (``cap`` times the row's half-width:
    the band is too narrow for its probability)."""
    out: dict[str, np.ndarray] = {}
    warnings: list[str] = []
    for g in view.limits:
        if g.name not in noise or g.probability is None:
            continue
        est = noise[g.name]
        q = chance_quantile(g.probability, est.dof)
        out[g.name] = q * est.std
        _, lo, hi = row_values(g, view.measured, view.N)
        width = hi - lo
        half = np.where(np.isfinite(width), 0.5 * width, np.inf).min(axis=0)
        over = np.flatnonzero(np.isfinite(half) & (q * est.std > cap * half * (1 + 1e-9)))
        if over.size:
            k = int(over[np.argmax(q * est.std[over] / (cap * half[over]))])
            row = _row_name(g, view.N, k)
            warnings.append(
                f"group {g.name!r}: its stated probability {g.probability:g} needs a "
                f"back-off of {q * est.std[k]:.3g} on row {row} ({q:.3g} x its "
                f"non-repeating std {est.std[k]:.3g}), more than the cap "
                f"{cap * half[k]:.3g} ({cap:g} of the half-width): the band is too narrow "
                "for the noise to promise it")
    return out, warnings


def _counted_violation(view: _TrialView, chance_margins: Mapping[str, np.ndarray],
                       cap: float) -> dict[str, float]:
    """The violation per group that the safeguards count: the measured one, but 0 for a
    chance group whose measured rows all lie within its bounds widened by its chance
    margin ``m`` (the margin as :func:`~ilc_opt.core.safety.apply_margin` caps it),
    ``lo - m <= r <= hi + m``, and that the plant did not clip itself.

    The plan keeps such a group ``m = t_{1-p} sigma`` inside its bounds, so a flight of it
    lands beyond the bounds at the stated rate and beyond the widened ones (a deviation
    of more than ``2 m`` from the plan) only when the plant does what the noise does not
    explain: a model error, a task that cannot be flown within the limit. Counting every
    violation would make each flight at the limit a missed prediction (the trust region
    shrinks) and an input outside the limits, whatever the noise. (Whether the update is a
    recovery is decided by the tightened bounds, as for every group.)"""
    out = dict(view.viol_now)
    for g in view.limits:
        m = chance_margins.get(g.name)
        if m is None or out.get(g.name, 0.0) <= 0 or view.saturated.get(g.name, 0.0) > 0:
            continue
        rows, lo, hi = row_values(g, view.measured, view.N)
        tlo, thi = apply_margin(lo, hi, m, cap)
        with np.errstate(invalid="ignore"):  # inf - inf on the unbounded sides
            wlo = np.where(np.isfinite(lo), 2.0 * lo - tlo, lo)
            whi = np.where(np.isfinite(hi), 2.0 * hi - thi, hi)
        tol = 1e-9 * (1.0 + np.abs(np.where(np.isfinite(whi), whi, 0.0)))
        if not (np.any(rows < wlo - tol) or np.any(rows > whi + tol)):
            out[g.name] = 0.0
    return out


def _row_name(group: ConstraintGroup, N: int, k: int) -> str:
    """Row ``k`` of a group by the signal it bounds when it is one signal (a unit row of
    ``H``), else by the group's name for it."""
    gr = group.rows(N)
    nz = np.flatnonzero(gr.H[k])
    if nz.size == 1 and gr.H[k, nz[0]] == 1.0:
        return gr.terms[int(nz[0])][0]
    return group.row_names(gr.k)[k]


def _chance_rates(history: Sequence[FlownTrial], view: _TrialView
                  ) -> tuple[dict[str, ChanceRate], list[str]]:
    """Per chance group, how many of the last :data:`CHANCE_TRIALS` trials flown under its
    chance margin violated it (a trial is: the update before it had the group's noise
    estimate), this one included; and a warning for each whose rate lies outside the
    binomial 95 % interval of its probability."""
    out: dict[str, ChanceRate] = {}
    warnings: list[str] = []
    flown: list[tuple[SafetyReport | None, Mapping[str, float]]] = []
    reports = [rec.safety for rec in history]
    for i, rec in enumerate(reports):
        if rec is not None:
            flown.append((reports[i - 1] if i else None, rec.measured_violation))
    flown.append((view.prev, view.viol_now))
    for g in view.limits:
        if g.probability is None:
            continue
        under = [viol.get(g.name, 0.0) > 1e-9 for before, viol in flown
                 if before is not None and g.name in before.noise_std][-CHANCE_TRIALS:]
        rate = ChanceRate(p=float(g.probability), violated=int(sum(under)),
                          trials=len(under))
        out[g.name] = rate
        if rate.trials and rate.outside():
            lo, hi = rate.interval()
            why = ("above it: rows near their bounds add up over a trial, a learning "
                   "transient, or noise that is not Gaussian" if rate.rate > hi else
                   "below it: its rows stay clear of their tightened bounds")
            warnings.append(
                f"group {g.name!r}: violated on {rate.violated} of the last {rate.trials} "
                f"trials ({rate.rate:.1%}), outside the 95 % interval {lo:.1%}-{hi:.1%} of "
                f"its stated probability {rate.p:g} ({why})")
    return out, warnings


def _trust_memory(prev: SafetyReport | None) -> TrustMemory | None:
    """The trust-region state the previous update recorded (None: no previous update)."""
    if prev is None:
        return None
    return TrustMemory.of(prev.radius, prev.radius0, prev.radius_active, prev.J, prev.J_pred,
                          prev.radius_ceiling)


def _baseline_margins(view: _TrialView, margins: Mapping[str, float | np.ndarray],
                      chance: Mapping[str, object]) -> dict[str, float | np.ndarray]:
    """The margins for rows that start from the estimate ``s_bar_j``: a limit row holds for
    the measured baseline as for the estimate, so its margin grows row by row by
    ``|H (s_bar_j - s_j)|`` (a repeating change the estimate has not caught up with, a
    model error, never loosens a limit). A group under a chance margin (``chance``) keeps
    its margin: the innovations it comes from measure that gap's noise already."""
    out: dict[str, float | np.ndarray] = dict(margins)
    if view.lin_rows is not view.lin:
        N = view.N
        for g in view.limits:
            if g.name in chance:
                continue
            gap = np.abs(row_values(g, view.baseline, N)[0]
                         - row_values(g, view.measured, N)[0])
            if np.any(gap > 0):
                out[g.name] = margins[g.name] + gap
    return out


def _candidate(
    view: _TrialView, bound: np.ndarray | None, base_margins: Mapping[str, float | np.ndarray],
    row_margins: dict[str, float | np.ndarray], relax: tuple[str, ...], kappa: float,
    cap: float,
) -> tuple[LawUpdate | None, dict[str, float | np.ndarray], str | None]:
    """One candidate update under the bound ``bound`` and the margins ``row_margins``.

    A candidate whose predicted rows come closer to a bound than ``kappa`` times their
    predicted change is solved once more with those row-wise margins
    (:func:`_relative_margins`), which then stay for later solves. Returns the candidate
    (None when the law failed), the margins in force and the failure's message."""
    law = view.law
    try:
        cand = law.update(view.u, view.e, view.reference, view.lin_rows,
                          guard=Guard(radius=bound, margins=row_margins, relax=relax))
        if cand is not None and kappa > 0:
            wider = _relative_margins(view.limits, view.baseline, cand, base_margins, kappa,
                                      cap, view.N, view.lin.input_labels)
            if wider is not None:
                row_margins = {**base_margins, **wider}
                cand = law.update(view.u, view.e, view.reference, view.lin_rows,
                                  guard=Guard(radius=bound, margins=row_margins, relax=relax))
    except IlcError as exc:
        return None, row_margins, str(exc)
    return cand, row_margins, None


@dataclass
class _Search:
    """The outcome of the solves of one update: the accepted candidate (None: every one
    was rejected), its retries and predicted cost, the trust region's last word, the
    margins in force and the reasons of the rejections."""

    trust: TrustStep
    row_margins: dict[str, float | np.ndarray]
    upd: LawUpdate | None = None
    retries: int = 0
    J_pred: float | None = None
    reasons: list[str] = field(default_factory=list)


def _search(
    view: _TrialView, tr: TrustRegion | None, trust: TrustStep,
    base_margins: dict[str, float | np.ndarray], relax: tuple[str, ...], kappa: float,
    cap: float,
) -> _Search:
    """Solve, test and re-solve under a shrinking trust region (the acceptance test).

    A candidate is accepted when its predicted tracked cost ``J(\\hat e)`` does not exceed
    the current ``J(e)`` (relative tolerance 1e-9) or the update is a recovery (``relax``
    not empty); after a rejection the trust region decides the re-solve
    (:meth:`~ilc_opt.core.safety.TrustRegion.after_rejection`), at most ``retries`` times."""
    out = _Search(trust, dict(base_margins))
    recovery = bool(relax)
    law, u, e, e_meas, reference = view.law, view.u, view.e, view.e_meas, view.reference
    for attempt in range(1 if tr is None else tr.attempts):
        cand, out.row_margins, failure = _candidate(view, out.trust.bound(), base_margins,
                                                    out.row_margins, relax, kappa, cap)
        if failure is not None:
            out.reasons.append(failure)
        if cand is not None:
            J_cand = law.tracking_cost(cand.e_pred, reference)
            if recovery or J_cand <= view.J_now * (1.0 + 1e-9):
                out.J_pred = predicted_cost(law, e, e_meas, cand.e_pred, reference,
                                            view.innovation_cost, view.trial_gain)
                out.upd, out.retries = cand, attempt
                return out
            out.reasons.append(f"predicted tracked cost {J_cand:.4g} above the current "
                               f"{view.J_now:.4g}")
        if tr is None:
            break
        shrunk = tr.after_rejection(out.trust, u.shape[1],
                                    None if cand is None else cand.u_next - u)
        if shrunk is None:
            break
        out.trust = shrunk
    return out


def predicted_cost(law: Any, e: np.ndarray, e_meas: np.ndarray, e_pred: np.ndarray | None,
                   reference: Reference, innovation_cost: float | None = None,
                   gain: float = 1.0) -> float:
    """The tracked cost an update predicts for the *measured* error of the next trial,

    .. math::

        \\hat J_{j+1} = J\\big(e^{meas}_j - (\\bar e_j - \\hat e_{j+1})\\big)
                      + \\beta (2 - \\beta)\\, J(\\nu_j),

    the update changes the measured error as much as the error ``e`` (``\\bar e_j``) it
    learned from, predicted to become ``e_pred`` (``\\hat e_{j+1}``), and the next flight
    brings its own non-repeating part. ``e_meas - e = (1 - beta) nu_j`` keeps the part
    ``1 - beta`` of this trial's innovation ``nu_j`` (measured minus predicted error), as
    a repeating model error persists; were ``nu_j`` all noise of energy ``E|nu|^2``, the
    next flight would carry ``E|nu|^2`` (the innovation and the next flight's deviation
    from the prediction have one variance, ``2 s^2 / (2 - beta)``), of which the first
    term holds ``(1 - beta)^2``: the second adds the rest. Without it the prediction of a
    trial near its noise floor is biased low by that much, every step there seems to miss
    its prediction and the trust region shrinks for noise. ``innovation_cost`` is
    ``J(nu_j)`` (:attr:`SafetyReport.innovation_cost`; None before any innovation: the
    first term alone); NaN for an update that predicts no error."""
    if e_pred is None:
        return float("nan")
    base = e_pred if e_meas is e else e_meas - (e - e_pred)
    J = float(law.tracking_cost(base, reference))
    if innovation_cost is not None:
        J += gain * (2.0 - gain) * float(innovation_cost)
    return J


@dataclass(frozen=True)
class _ChanceState:
    """The chance groups' noise estimates (variance per row and weight) and measured
    violation rates after this trial."""

    noise: Mapping[str, NoiseEstimate]
    rates: Mapping[str, ChanceRate]


def _report(view: _TrialView, found: _Search, margins: Mapping[str, float | np.ndarray],
            pred_err: dict[str, float], recovery: bool, action: str, cap: float,
            keep: _Keep, chance: _ChanceState) -> SafetyReport:
    """The record of the safeguards' decisions (stored with the trial); the margin of a
    chance group, one per row, is recorded as its largest."""
    trust, N = found.trust, view.N
    groups: Sequence[ConstraintGroup] = view.law.constraints
    return SafetyReport(
        radius=None if trust.radius is None else [float(r) for r in trust.radius],
        radius_action=trust.action, rho=trust.rho,
        margins={k: float(np.max(v)) for k, v in margins.items()},
        prediction_error=pred_err, measured_violation=view.viol_now, recovery=recovery,
        action=action, J=view.J_meas, J_pred=found.J_pred,
        radius0=None if trust.radius0 is None else [float(r) for r in trust.radius0],
        radius_active=trust.active,
        margins_group={g.name: margin_in_group_units(g, *row_values(g, view.measured, N)[1:],
                                                     found.row_margins.get(g.name, 0.0), cap)
                       for g in groups},
        predicted_violation=view.predicted_viol,
        best_trial=None if keep.best is None else keep.best.trial, failures=keep.failures,
        held=keep.held, violated_for=keep.violated_for,
        noise_std={k: [float(v) for v in est.std] for k, est in chance.noise.items()},
        noise_weight={k: float(est.weight) for k, est in chance.noise.items()},
        noise_dof={k: float(est.dof) for k, est in chance.noise.items()},
        chance=dict(chance.rates),
        radius_ceiling=None if trust.ceiling is None else [float(r) for r in trust.ceiling],
        saturated_share=dict(view.share), limit_violation=dict(view.counted),
        innovation_cost=view.innovation_cost,
    )


#: the share of a limit row's half-width by which the model predicts a first step of the
#: default radius may move it at most (:func:`first_radius`)
FIRST_STEP_SHARE = 0.5


def _signal_changes(lin: LTV, du: np.ndarray, labels: Sequence[str]) -> dict[str, np.ndarray]:
    """The predicted change of each labelled signal, ``Cx_t dx_t + Du_t du_t`` along
    ``dx_{t+1} = A_t dx_t + B_t du_t`` from ``dx_0 = 0``."""
    N = lin.N
    dx = np.zeros((N, lin.nx))
    x = np.zeros(lin.nx)
    for t in range(N):
        dx[t] = x
        x = lin.A[t] @ x + lin.B[t] @ du[t]
    out = {}
    for lab in labels:
        sig = lin.signal(lab)
        out[lab] = (np.einsum("ti,ti->t", np.asarray(sig.Cx), dx)
                    + np.einsum("ti,ti->t", np.asarray(sig.Du), du))
    return out


def first_radius(lin: LTV, limits: Sequence[ConstraintGroup],
                 share: float = FIRST_STEP_SHARE) -> np.ndarray | None:
    """A first trust radius from the problem itself, for a trust region given none.

    For input channel ``i`` and each row ``r`` of a limit group with finite bounds, the
    model's gain ``g_{r,i}`` is the largest change of the row that a unit step of the
    input, ``du_i = 1`` throughout the trial, predicts (its step response). Then

    .. math::

        \\Delta_{0,i} = \\text{share} \\cdot \\min_r \\frac{w_r}{g_{r,i}},

    with ``w_r = (hi_r - lo_r) / 2`` the row's half-width (its distance to its one bound
    for a one-sided row), so a constant first step of the radius on one channel moves no
    limit row by more than ``share`` of its half-width as the model predicts (a step that
    changes sign can move it by up to ``Delta_0 sum_s |G_{r,ts}|``). The region grows
    this radius no further than ``Delta_0 / share``, the step predicted to move a row by
    its whole half-width (:attr:`~ilc_opt.core.safety.TrustStep.ceiling`): beyond it a
    single step could cross the band, where the back-off's margins, learned from the
    smaller steps before it, do not reach. None when no row bounds any input.
    """
    N, nu = lin.N, lin.nu
    rows = [g.rows(N) for g in limits]
    labels = sorted({lab for gr in rows for lab, _ in gr.terms})
    if not labels:
        return None
    radius = np.full(nu, np.inf)
    values = _signal_values(lin)
    for i in range(nu):
        du = np.zeros((N, nu))
        du[:, i] = 1.0
        change = _signal_changes(lin, du, labels)
        for gr in rows:
            gain = np.abs(gr.evaluate(change.__getitem__))
            now = gr.evaluate(values)
            width = np.where(np.isfinite(gr.upper) & np.isfinite(gr.lower),
                             0.5 * (gr.upper - gr.lower),
                             np.where(np.isfinite(gr.upper), gr.upper - now, now - gr.lower))
            ok = (gain > 1e-12) & np.isfinite(width) & (width > 0)
            if np.any(ok):
                radius[i] = min(radius[i], float(np.min(width[ok] / gain[ok])))
    if not np.any(np.isfinite(radius)):
        return None
    finite = np.isfinite(radius)
    return share * np.where(finite, radius, np.max(radius[finite]))


#: trials in a row that violate a limit group before it is reported as not met
PERSISTENT_TRIALS = 3


@dataclass(frozen=True)
class _Best:
    """An input as :class:`~ilc_opt.core.safety.KeepBest` ranks it: within the limits
    first, then by its measured saturation share (summed over groups), then by the tracked
    cost ``J`` of its measured error, over every flight of it (``flights`` of them;
    ``trial`` the first, ``J`` their mean, ``violation`` and ``share`` the largest per
    group, ``scatter`` the ratio of their largest cost to their smallest, ``share_spread``
    the largest difference of a group's share between them)."""

    trial: int
    u: np.ndarray
    J: float
    meets: bool
    violation: dict[str, float]
    flights: int = 1
    scatter: float = 1.0
    share: dict[str, float] = field(default_factory=dict)
    share_spread: float = 0.0

    @property
    def clipped(self) -> float:
        """The measured saturation share summed over the groups (0 without any)."""
        return float(sum(self.share.values()))


@dataclass
class _Keep:
    """What the best-trial rule decided for this update: the best trial, the trials worse
    than it since it was flown, whether this trial is one (``worse``: undo the update that
    led to it) and whether the law holds the best input; the trials in a row each limit
    group was violated; and the warnings to add."""

    best: _Best | None = None
    failures: int = 0
    worse: bool = False
    held: bool = False
    violated_for: dict[str, int] = field(default_factory=dict)
    warnings: list[str] = field(default_factory=list)


def _flown_inputs(history: Sequence[FlownTrial], view: _TrialView) -> list[_Best]:
    """Every input flown so far (the earlier trials and this one), each over all its
    flights: an input kept or held by :class:`~ilc_opt.core.safety.KeepBest` is flown
    again, and each flight measures its cost anew."""
    limits = {g.name for g in view.limits}
    flights = [(int(rec.trial), rec.u, float(rec.safety.J), rec.safety.counted_violation(),
                dict(rec.safety.saturated_share))
               for rec in history if rec.safety is not None and np.isfinite(rec.safety.J)]
    flights.append((view.trial, view.u, view.J_meas, dict(view.counted), dict(view.share)))
    by_input: dict[bytes, list[tuple[int, np.ndarray, float, dict[str, float],
                                     dict[str, float]]]] = {}
    for f in flights:
        key = hashlib.blake2b(np.ascontiguousarray(f[1], dtype=float).tobytes(),
                              digest_size=16).digest()
        by_input.setdefault(key, []).append(f)
    out = []
    for group in by_input.values():
        costs = [f[2] for f in group]
        groups = dict.fromkeys(k for f in group for k in f[3])
        viol = {k: max(f[3].get(k, 0.0) for f in group) for k in groups}
        clipped = dict.fromkeys(k for f in group for k in f[4])
        shares = {k: [f[4].get(k, 0.0) for f in group] for k in clipped}
        low = min(costs)
        out.append(_Best(group[0][0], group[0][1], float(np.mean(costs)),
                         _meets_limits(viol, limits), viol, len(group),
                         max(costs) / low if low > 0 else 1.0,
                         share={k: max(v) for k, v in shares.items()},
                         share_spread=max((max(v) - min(v) for v in shares.values()),
                                          default=0.0)))
    return out


def _best_trial(inputs: Sequence[_Best]) -> _Best:
    """The best of the flown inputs: within the limits first, then by the measured
    saturation share (outside the limits), then by mean cost."""
    return min(inputs, key=lambda b: (not b.meets, b.clipped, b.J))


def _sample_ranges(samples: np.ndarray, most: int = 4) -> str:
    """``"210-260, 400-420"``: sorted sample indices as ranges (the first ``most``)."""
    if samples.size == 0:
        return "none"
    breaks = np.flatnonzero(np.diff(samples) > 1)
    starts = np.r_[samples[0], samples[breaks + 1]]
    ends = np.r_[samples[breaks], samples[-1]]
    parts = [f"{a}" if a == b else f"{a}-{b}" for a, b in zip(starts, ends, strict=True)]
    return ", ".join(parts[:most]) + (f" and {len(parts) - most} more" if len(parts) > most
                                      else "")


def _violated_samples(group: ConstraintGroup, view: _TrialView,
                      clipped: np.ndarray | None) -> np.ndarray:
    """The samples at which this trial violates ``group``: its rows outside their bounds,
    or the plant clipped a series of it (``clipped``: a mask ``(N,)``)."""
    N = view.N
    rows, lo, hi = row_values(group, view.measured, N)
    tol = 1e-9 * (1.0 + np.abs(np.where(np.isfinite(hi), hi, 0.0)))
    out = np.asarray(group.rows(N).samples)[np.any((rows > hi + tol) | (rows < lo - tol),
                                                   axis=1)]
    if clipped is not None:
        out = np.union1d(out, np.flatnonzero(clipped))
    return np.unique(out)


def violation_warning(group: ConstraintGroup, trials: int, amount: float,
                      samples: np.ndarray, N: int, planned_met: bool = False) -> str:
    """The warning of a limit group that stayed violated: the group, the trials, the
    amount and the samples, and what it says. ``planned_met``: the update this trial flew
    predicted the group met, so the plant did not do what the model predicted (a model
    error, or the plant's flight-to-flight scatter); otherwise the plan itself could not
    meet it (a task that cannot be flown within the limit as it is)."""
    unit = f" {group.unit}" if getattr(group, "unit", "") else ""
    cause = ("where the update had planned it met: the plant did not do what the model "
             "predicted (a model error, or the plant's own flight-to-flight scatter: fly one "
             "input twice to tell; for scatter, a wider limit or a stated violation "
             "probability on the group)" if planned_met else
             "the task cannot be flown within this limit as it is (a slower task or a "
             "wider limit would be needed)")
    return (f"group {group.name!r} violated on {trials} trial{'s' * (trials != 1)} in a "
            f"row, on the last by up "
            f"to {amount:.4g}{unit} at samples {_sample_ranges(samples)} "
            f"({samples.size / max(N, 1):.0%} of the trial), {cause}")


def _clips_more(view: _TrialView, best: _Best, spread: float) -> bool:
    """Whether the plant clipped some group of this trial at a larger share of its samples
    than the best input's (:meth:`~ilc_opt.core.safety.KeepBest.clips_more`, beyond
    ``spread``, the plant's own scatter of the share)."""
    return any(KeepBest.clips_more(s, best.share.get(k, 0.0), spread)
               for k, s in view.share.items())


def _closer_to_limits(view: _TrialView, best: _Best, progress: float, spread: float) -> bool:
    """Whether this trial (outside its limits, as the best one is) violates every limit
    group by at most the best trial's violation, clips none at more of its samples, and
    violates some by less than ``1 - progress`` times the best one: a recovery that
    trades tracking for feasibility."""
    pairs = [(view.counted[g.name], best.violation.get(g.name, 0.0)) for g in view.limits]
    if best.meets or not pairs or _clips_more(view, best, spread):
        return False
    return all(v <= b for v, b in pairs) and any(v < (1.0 - progress) * b for v, b in pairs)


def _further_from_limits(view: _TrialView, best: _Best, progress: float, spread: float
                         ) -> bool:
    """Whether this trial violates some limit group by more than ``1 + progress`` times
    the best trial's violation, or the plant clipped one at a larger share of its samples
    (:func:`_clips_more`), both outside the limits (a recovery the plant answered the
    other way, or tracking bought by more clipping)."""
    return not best.meets and (_clips_more(view, best, spread) or any(
        view.counted[g.name] > (1.0 + progress) * best.violation.get(g.name, 0.0)
        for g in view.limits))


def _keep_best(kb: KeepBest | None, history: Sequence[FlownTrial], view: _TrialView,
               clipped: Mapping[str, np.ndarray]) -> _Keep:
    """The best-trial rule (:class:`~ilc_opt.core.safety.KeepBest`) and the persistence of each
    limit group's violation for this update."""
    prev = view.prev
    out = _Keep()
    for g in view.limits:
        before = prev.violated_for.get(g.name, 0) if prev is not None else 0
        out.violated_for[g.name] = before + 1 if view.counted[g.name] > 1e-9 else 0
    stuck = [g for g in view.limits if out.violated_for[g.name] == PERSISTENT_TRIALS]
    if kb is not None:
        inputs = _flown_inputs(history, view)
        best = _best_trial(inputs)
        same = prev is not None and prev.best_trial == best.trial
        out.best = best
        # the same input flown again may cost more than the tolerance allows: the plant's
        # own trial-to-trial scatter then sets how much worse counts as worse
        scatter = max(b.scatter for b in inputs)
        spread = max(b.share_spread for b in inputs)
        outside = not _meets_limits(view.counted, {g.name for g in view.limits})
        out.worse = (outside and best.trial != view.trial
                     and (kb.worse(view.J_meas, best.J, scatter)
                          or _further_from_limits(view, best, kb.progress, spread))
                     and not _closer_to_limits(view, best, kb.progress, spread))
        out.failures = (prev.failures if same and prev is not None else 0) + int(out.worse)
        was_held = prev is not None and prev.held
        mine = next(b for b in inputs if np.array_equal(b.u, view.u))
        if was_held and mine.flights > 1 and mine.scatter > kb.tolerance:
            # the held input flown again does not repeat its cost: its first flight was
            # luck, not a better input; judge by the mean of its flights and learn again
            was_held, out.failures = False, 0
            out.warnings.append(
                f"released the hold on the input of trial {mine.trial}: flown "
                f"{mine.flights} times its tracked cost varies {mine.scatter:.3g}x (above the "
                f"best-trial tolerance {kb.tolerance:g}x), so one flight cannot show an "
                "update worse; learning resumes, inputs ranked by the mean cost of their "
                "flights")
        out.held = was_held or out.failures >= kb.patience
        if out.held and not was_held:
            out.warnings.append(
                f"held at the input of trial {best.trial} (tracked cost {best.J:.4g}): "
                f"{out.failures} trials since it flew outside the limits and worse "
                f"(cost above {kb.bound(scatter):.3g} x its, a violation above "
                f"{1 + kb.progress:g} x its, or clipped by the plant at more samples), so "
                "the law stops learning")
            stuck = [g for g in view.limits if out.violated_for[g.name] > 0]
    for g in stuck:
        planned = view.predicted_viol.get(g.name)
        out.warnings.append(violation_warning(
            g, out.violated_for[g.name], view.counted[g.name],
            _violated_samples(g, view, clipped.get(g.name)), view.N,
            planned_met=planned is not None and planned <= 1e-9))
    return out


def _guarded_update(
    law: Any,
    u: np.ndarray,
    e: np.ndarray,
    reference: Reference,
    lin: LTV,
    previous: FlownTrial | None,
    history: Sequence[FlownTrial],
    e_meas: np.ndarray | None = None,
    trial_gain: float = 1.0,
    saturated: Mapping[str, float] | None = None,
    clipped: Mapping[str, np.ndarray] | None = None,
) -> tuple[LawUpdate, SafetyReport]:
    """Constrained update under the trust region, back-off and acceptance test.

    ``e`` is the error learned from; ``e_meas`` the measured one (default ``e``) by which
    the reduction ratio judges the previous prediction. The QP's rows start from the
    cross-trial estimate of their repeating part (:func:`repeating_rows`, gain
    ``trial_gain``); violations and prediction errors are of the measured values.

    The steps: read the trial (:func:`_view_trial`); the back-off per group from the
    previous prediction error; the groups whose tightened bounds the trial violates (a
    recovery); the trust region's radius (:meth:`~ilc_opt.core.safety.TrustRegion.begin`),
    which a recovery widens to reach the last input flown within the limits; the solves
    with the acceptance test (:func:`_search`); the accepted update, or the last safe
    input when every candidate was rejected; the report.

    With the law's :class:`~ilc_opt.core.safety.KeepBest`, a trial worse than the best one
    undoes the update that led to it (the best input is flown again, under a shrunk
    region), and after ``patience`` of them the best input is held; ``saturated`` is
    what the plant clipped itself per group (:mod:`ilc_opt.core.saturation`), counted as a
    violation, and ``clipped`` the samples it clipped (masks ``(N,)``, for the
    warnings)."""
    N, nu = u.shape
    tr: TrustRegion | None = law.trust_region
    bo: BackOff | None = law.backoff
    cap = bo.max_fraction if bo is not None else 0.0
    kappa = bo.relative if bo is not None else 0.0
    trial = int(history[-1].trial) + 1 if len(history) else 0
    view = _view_trial(law, u, e, reference, lin, previous, e_meas, trial_gain,
                       saturated or {}, trial,
                       {k: float(np.mean(m)) for k, m in (clipped or {}).items()})
    pred_err = _prediction_errors(law.constraints, view.measured, view.prev_pred, N)
    noise = _chance_noise(bo, view)
    chance_margins, chance_warnings = _chance_margins(view, noise, cap)
    chance, rate_warnings = _chance_rates(history, view)
    view = replace(view, counted=_counted_violation(view, chance_margins, cap))
    kb: KeepBest | None = getattr(law, "keep_best", None)
    keep = _keep_best(kb, history, view, clipped or {})
    margins: dict[str, float | np.ndarray] = {
        **_learned_margins(bo, law.constraints, view.prev, pred_err), **chance_margins}
    violated = _violates_tightened(view.limits, view.measured, margins, cap, N)
    recovery = bool(violated)
    # a recovery may always step back to the last input the plant flew within limits:
    # that input is known to be safe, so the region never blocks the way back. The first
    # trial's input, the fallback when no trial met the limits, is no such input: the
    # region alone bounds the step then (else the allowed step grows with the drift)
    u_safe, which_safe = _last_safe_input(history, u, view.counted,
                                          {g.name for g in view.limits})
    reach = (np.abs(u_safe - u).max(axis=0)
             if recovery and which_safe != _FIRST_TRIAL else None)
    memory = _trust_memory(view.prev)
    first = (first_radius(view.lin, view.limits)
             if tr is not None and tr.protect_first and tr.radius is None and memory is None
             else None)
    trust = (TrustStep(reach=reach) if tr is None else
             tr.begin(nu, memory, view.J_meas, missed=_missed_limit(view), reach=reach,
                      first=first,
                      ceiling=None if first is None else first / FIRST_STEP_SHARE))
    base = _baseline_margins(view, margins, chance_margins)
    keep.warnings += [*chance_warnings, *rate_warnings]
    extra = _ChanceState(noise, chance)
    if keep.best is not None and (keep.worse or keep.held):
        best = keep.best
        found = _Search(trust, dict(base))
        upd = LawUpdate(np.array(best.u, dtype=float, copy=True),
                        {"kept_safe_input": f"trial {best.trial}"}, warnings=keep.warnings)
        action = (f"held at the input of trial {best.trial}" if keep.held else
                  f"undone: this trial (tracked cost {view.J_meas:.4g}, outside the "
                  f"limits) is worse than trial {best.trial} ({best.J:.4g}), whose input "
                  "is flown again")
        if tr is not None:
            found.trust = tr.after_fallback(found.trust, memory)
        return upd, _report(view, found, margins, pred_err, recovery, action, cap, keep,
                            extra)
    found = _search(view, tr, trust, base, violated, kappa, cap)
    if found.upd is not None:
        upd = found.upd
        if tr is not None:
            found.trust = tr.accepted(found.trust, nu, upd.u_next - u)
        action = ("accepted" if found.retries == 0
                  else f"accepted after {found.retries} retries: {found.reasons[-1]}")
    else:
        upd = LawUpdate(np.array(u_safe, dtype=float, copy=True),
                        {"kept_safe_input": which_safe})
        action = f"kept the input of {which_safe}: {'; '.join(found.reasons)}"
        if tr is not None:
            # the next trial repeats a known input: shrink once from the radius it had
            found.trust = tr.after_fallback(found.trust, memory)
    upd.warnings = [*upd.warnings, *keep.warnings]
    return upd, _report(view, found, margins, pred_err, recovery, action, cap, keep, extra)


# --------------------------------------------------------------- the step
def learn_step(
    law: LearningLaw,
    reference: Reference,
    u: np.ndarray,
    meas: Measurement,
    *,
    model: Model | None = None,
    x0: np.ndarray | None = None,
    model_exog: np.ndarray | Mapping[str, np.ndarray | float] | None = None,
    ltv: LTV | None = None,
    output_filter: Callable[[np.ndarray], np.ndarray] | None = None,
    history: Sequence[FlownTrial] = (),
    signal_source: str = "measured",
    trial_gain: float = 1.0,
    constraint_filter: Callable[[np.ndarray], np.ndarray] | None = None,
    saturation: Sequence[Saturation] = (),
) -> LearnResult:
    """Compute the next trial's input from a measured trial.

    Parameters
    ----------
    law : LearningLaw
        The learning law; a law with ``accepts_guard`` gets the safeguards.
    reference : Reference
        Targets and tracked entries.
    u : (N, nu) array
        The input applied in the trial.
    meas : Measurement
        What the plant measured (``y``; ``x`` and ``signals`` when it has them).
    model, x0, model_exog :
        The learning model, its initial state and known exogenous inputs (for
        linearising; not needed with a fixed ``ltv`` or a model-free law).
    ltv : LTV, optional
        A fixed linearisation used instead of re-linearising.
    output_filter : callable, optional
        ``F`` applied to the measured output before the learned error is formed.
    constraint_filter : callable, optional
        Applied to the measured output to form the nominal values of output signals that
        constraint rows are predicted from (default: the output filter's result); a
        smoothing here keeps sensor noise out of the rows without hiding anything from
        the learned error.
    history : sequence of TrialRecord
        The earlier trials of the run (the last one carries the previous prediction and
        safeguard state).
    signal_source : {'measured', 'model'}
        Nominal auxiliary signals from the measurement (default) or the model.
    trial_gain : float
        ``beta`` in (0, 1] of the cross-trial estimate of the repeating error the law
        learns from, ``e_bar_j = e_hat_j + beta (e_j - e_hat_j)``, where ``e_hat_j`` is the
        error the previous update predicted for this trial (:func:`repeating_error`);
        1 (default): the measured error itself.
    saturation : sequence of Saturation
        Plant-side series (``meas.extras``) that show limits the plant enforced itself:
        what they clip counts as a violation of their group (:mod:`ilc_opt.core.saturation`).

    Returns
    -------
    LearnResult
    """
    timings: dict[str, float] = {}
    y = np.asarray(meas.y, dtype=float)
    y_learn = y if output_filter is None else output_filter(y)
    y_rows = y_learn if constraint_filter is None else constraint_filter(y)
    e_meas = reference.error(y_learn)
    e = repeating_error(e_meas, history[-1].update if len(history) else None, trial_gain)
    lin = ltv
    if law.needs_model and lin is None:
        if model is None:
            raise ShapeError(f"law {law.name!r} needs a model (or a fixed ltv) to learn from")
        groups = getattr(law, "constraints", ())
        check_measured_signals(model, groups, meas=meas, signal_source=signal_source)
        t1 = time.perf_counter()
        lin = linearize_trial(model, u, meas, np.zeros(model.nx) if x0 is None else x0,
                              model_exog, y=y_rows, signal_source=signal_source)
        timings["linearize"] = time.perf_counter() - t1
    t2 = time.perf_counter()
    safety = None
    if getattr(law, "accepts_guard", False) and lin is not None:
        clipped: dict[str, np.ndarray] = {}
        for sat in saturation:
            mask = sat.excess(meas.extras) > 0
            clipped[sat.group] = mask | clipped[sat.group] if sat.group in clipped else mask
        upd, safety = _guarded_update(law, u, e, reference, lin,
                                      history[-1] if len(history) else None, history, e_meas,
                                      trial_gain, saturation_violation(saturation, meas.extras),
                                      clipped)
    else:
        upd = law.update(u, e, reference, lin)
    timings["update"] = time.perf_counter() - t2
    return LearnResult(upd, safety, timings, lin, vec_norm(e))
