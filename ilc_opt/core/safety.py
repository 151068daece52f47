"""Safeguards of a constrained learning update: trust region, back-off margins, acceptance.

A model-based update is only as good as the model's prediction of the next trial. Three
mechanisms keep a constrained update safe on a plant the model does not describe exactly:

**Trust region.** The step is bounded per input channel, ``|du_{t,i}| <= Delta_i`` for
every sample ``t``. After each trial the bound adapts by the ratio of the measured to the
predicted reduction of the tracked cost ``J(e) = ||e||_Q^2``,

.. math::

    \\rho_j = \\frac{J(e_{j-1}) - J(e_j)}{J(e_{j-1}) - J(\\hat e_j)},

where :math:`J(\\hat e_j)` is the cost the previous update predicted for the measured
error of trial j, its own non-repeating part included
(:func:`ilc_opt.learning.learn.predicted_cost`):
``rho < eta_low`` (or a limit group that the update predicted met and the plant violated)
shrinks the region (``Delta <- shrink * Delta``); ``rho > eta_high`` with
the bound active on the previous step grows it (``Delta <- grow * Delta``), within
``[min_fraction, max_fraction] * Delta_0``. This is the radius rule of trust-region SQP.
A predicted reduction below ``noise_floor`` times the cost leaves the radius as it is
(measurement noise alone moves the measured cost by that much), unless the measured cost
rose above both the previous and the predicted one by more than that fraction: a step
the noise does not explain shrinks the region as a failed prediction does. A region given no
``Delta_0`` derives it from the problem (``protect_first``, the default): half the step
``W_i`` that the model predicts to move a limit row by its half-width, and the radius
then grows no further than ``W_i`` (:func:`ilc_opt.learning.learn.first_radius`).

**Back-off.** Per constraint group g, the bounds are tightened by a margin learned from
the measured prediction error of the group's rows ``H s``, in the units of those rows (the
squared speeds of rotor-speed rows: the linear prediction is wrong by about as many rad²/s²
near 0 as near the top, so the lower bound gets the wider margin in rad/s),

.. math::

    m_{g,j} = \\max\\big(\\lambda\\, m_{g,j-1},\\;
              \\max_{t,k} |(H s^{meas}_j)_{t,k} - (H \\hat s_j)_{t,k}|\\big),
    \\qquad 0 < \\lambda < 1,

so that a plant which behaves differently from the model's prediction by ``m`` still meets
the bound; the forgetting factor ``lambda`` lets the margin relax once the predictions are
good. Before any prediction error has been measured (the first update) and whenever a step
is larger than the steps the margin was learned from, the linear prediction of a row's
*change* is trusted only to within a fraction ``kappa`` of itself: row ``(t, k)`` gets at
least

.. math::

    m_{g,t,k} \\ge \\kappa\\, |(H \\hat s_{j+1})_{t,k} - (H s^{meas}_j)_{t,k}|,

the predicted change of the candidate update (a model with 10-20 % mismatch in mass,
inertia and thrust mispredicts a change by about that fraction). A candidate that comes
closer to a bound than this is solved once more with the row-wise margins (groups on the
ILC inputs alone get none: the plant applies exactly the input the update computes). The margin of
a row never exceeds ``max_fraction`` of the row's half-width ``(hi - lo) / 2`` (an
equality row gets none), so the feasible set never vanishes.

**Chance constraints.** A group may state a violation probability ``p`` instead of
"never" (:attr:`~ilc_opt.core.constraints.ConstraintGroup.probability`). Its back-off then
comes from the non-repeating part of its rows rather than from their worst prediction
error. The rows of an update are planned from their cross-trial estimate, ``r_bar_j +
G du`` (:func:`ilc_opt.learning.learn.repeating_rows`), and the plant answers with the
repeating part plus a new realisation of gusts and noise. The innovation of trial ``j``,

.. math::

    \\nu_{j,t,k} = r^{meas}_{j,t,k} - \\hat r_{j,t,k},

the measured row minus the row the previous update predicted, is distributed as the
error of the next plan: with white non-repeating noise of variance ``s^2`` and a perfect
model, the estimate errs by ``beta s^2 / (2 - beta)`` (``beta`` the trial gain) and the
next trial adds ``s^2``, so both have variance ``2 s^2 / (2 - beta)``; a model error adds
a bias to both. Per row ``k`` of the group (one variance per row of ``H``, pooled over the
group's samples: a band the vehicle rests or moves in steadily has one noise level along
it, and a variance per sample from a handful of trials would err by tens of percent,
which the quantile multiplies) the mean square of the innovations is averaged over the
trials with the forgetting factor ``lambda``,

.. math::

    W_j = \\lambda W_{j-1} + 1, \\qquad
    \\hat\\sigma^2_{j,k} = \\hat\\sigma^2_{j-1,k}
      + \\frac{1}{W_j}\\Big(\\tfrac{1}{n_t}\\textstyle\\sum_t \\nu_{j,t,k}^2
      - \\hat\\sigma^2_{j-1,k}\\Big)

(a mean square about zero, not about the mean: a bias, a repeating change the model
mispredicts, widens it), and the group's margin is

.. math::

    m_{g,t,k} = t_{1-p,\\,\\nu_j}\\, \\hat\\sigma_{j,k}, \\qquad
    \\nu_j = \\frac{W_j^2}{\\sum_i \\lambda^{2(j-i)}},

the Student quantile for ``nu_j`` degrees of freedom (Kish's effective number of the
weighted trials, at most ``(1 + lambda) / (1 - lambda)``, 9 for ``lambda = 0.8``) rather
than the normal ``z_{1-p}``: a new innovation exceeds ``t_{1-p, nu} sigma_hat`` with
probability ``p`` when ``sigma_hat`` is itself estimated from ``nu`` trials, where
``z_{1-p} sigma_hat`` would be exceeded more often (the estimate errs by about
``1 / sqrt(2 nu)``, a quarter at 9 trials, and the rate is convex in it). The samples of
a trial, correlated in time, are not counted as independent (conservative). This margin
replaces the learned worst-case margin and the gap to the measured baseline (both cover
noise the innovations already measure); the relative margin ``kappa`` of a
predicted change stays. A row planned at its tightened bound then leaves its bound with
probability ``p`` (Gaussian non-repeating part): an individual chance constraint. A trial
violates the group when any of its rows does, so a group with several rows near their
bounds in one trial violates more often than each of them, by at most their number times
``p`` (the union bound): the runner measures the rate of violated trials over the last
trials (:class:`ChanceRate`) and warns when it lies outside the binomial 95 % interval of
``p``, and when the margin exceeds the cap ``max_fraction`` (the band is then too narrow
for ``p`` to be promised). Before the first innovation (the first update) the learned
margin applies. A flight whose rows all lie within the bounds widened by the margin,
``lo - m <= r <= hi + m`` (what the noise explains: the plan keeps ``m`` inside), counts
as meeting the group for the safeguards — no missed limit for the trust region, an input
within the limits for the best trial and the way back — while its measured violation is
recorded and counted in the rate; beyond the widened bounds it counts as measured
(:attr:`~ilc_opt.learning.learn.SafetyReport.limit_violation`).

**Acceptance.** An update whose predicted tracked cost exceeds the current one is rejected
unless the current trial violated a constraint (then the update is a recovery step and
may trade tracking for feasibility, and the region always admits the step back to the last
input the plant flew within its limits, when a trial met them); the runner retries with
the trust region shrunk by ``shrink**2`` up to ``retries`` times and otherwise keeps the
last safe input. Under a trust region, targets (groups of equality rows: a docking point)
are exact penalties, met exactly whenever the region can reach them, so the QP stays
feasible.

**Best trial.** The update never walks away from the best trial flown so far: the trial of
least tracked cost among those within the limits (among all trials while none is), its
measured violation counting what the plant clipped itself (:mod:`ilc_opt.core.saturation`).
Within the limits the trust region judges each step by its reduction ratio; outside them
a recovery step is accepted whatever it predicts for tracking, and so it is judged by its
outcome: a trial ``j`` outside the limits whose cost exceeds the best one's by more than
the noise allows,

.. math::

    J(e_j) > \\tau \\, J(e_{best}),

or, both outside the limits, whose violation of a group exceeds the best one's by more
than the factor ``1 + progress`` (a recovery the plant answered the other way) or whose
share of samples at which the plant clipped a group's series (its measured saturation
share, :func:`~ilc_opt.core.saturation.saturated_share`) exceeds the best one's, unless
trial ``j`` comes materially closer to the limits (no group violated more than by the
best nor clipped at more of its samples, one violated by less than ``1 - progress`` times
it: a recovery trading tracking for feasibility), undoes the update that led to it: the
next
trial flies the best trial's input again, under a shrunk trust region. After ``patience``
such trials since the best one the law holds the best input for the rest of the run and
says so: a limit the task cannot be flown within is no reason to fly it ever worse.

Outside the limits, the inputs are ranked by their clipped share first (summed over the
groups with a measured saturation), then by cost: the plant enforces such a limit sample by
sample, so an update that buys tracking by clipping at more samples walks away from the
limit however small the excess at each (a vehicle whose rotors saturate longer at every
trial is flown ever closer to losing control), and it is undone as one that violates the
group more. A share counts as larger only beyond the largest difference between the shares
of one input's flights (0 for a plant that repeats itself).

Every flight of an input counts: an input flown again (the best one, after an undo or in a
hold) is ranked by the mean cost of its flights, and ``tau`` rises to the largest ratio of
the costs of one input's flights (the plant's own trial-to-trial scatter: a worse trial
must be worse by more than the same input varies). A held input whose cost, flown again,
does not repeat within ``tau`` was a lucky flight, not a better input: the hold is
released, with a warning, and learning resumes.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from statistics import NormalDist

import numpy as np

from .._validate import check_range
from ..errors import ValueRangeError
from .constraints import ConstraintGroup

__all__ = ["TrustRegion", "TrustMemory", "TrustStep", "BackOff", "KeepBest", "Guard",
           "ChanceRate", "NoiseEstimate", "chance_quantile", "reduction_ratio", "apply_margin",
           "margin_in_group_units"]


def _floats(values: Sequence[float] | np.ndarray | None) -> np.ndarray | None:
    """``values`` as a float array (None stays None)."""
    return None if values is None else np.asarray(values, dtype=float)


@dataclass(frozen=True)
class TrustMemory:
    """What the trust region of the previous update left for this one.

    Attributes
    ----------
    radius, radius0 : (nu,) array or None
        The radius ``Delta_{j-1}`` of the previous update and ``Delta_0`` (None: not known
        yet, the previous updates were unbounded).
    active : bool
        Whether the previous step reached the bound on some channel and sample.
    J, J_pred : float, float or None
        The tracked cost ``J(e_{j-1})`` the previous update started from and the one
        ``J(\\hat e_j)`` it predicted for this trial (None: it predicted none).
    ceiling : (nu,) array or None
        The largest radius the region may grow to (:attr:`TrustStep.ceiling`).
    """

    radius: np.ndarray | None
    radius0: np.ndarray | None
    active: bool
    J: float
    J_pred: float | None
    ceiling: np.ndarray | None = None

    @classmethod
    def of(cls, radius: Sequence[float] | np.ndarray | None,
           radius0: Sequence[float] | np.ndarray | None, active: bool, J: float,
           J_pred: float | None,
           ceiling: Sequence[float] | np.ndarray | None = None) -> TrustMemory:
        """The memory from recorded values (lists of floats as stored with a trial)."""
        return cls(_floats(radius), _floats(radius0), bool(active), J, J_pred,
                   _floats(ceiling))


@dataclass(frozen=True)
class TrustStep:
    """What the trust region decided for one update (see :class:`TrustRegion`).

    The default is the record of an update without a trust region.

    Attributes
    ----------
    radius : (nu,) array or None
        ``Delta_j``, the bound of the next solve (after the update: of the accepted one,
        or the radius the next trial starts from); None: unbounded.
    radius0 : (nu,) array or None
        ``Delta_0``, the scale of the clip ``[min_fraction, max_fraction] * Delta_0``.
    action : str
        How ``Delta_j`` came from ``Delta_{j-1}``: ``"shrink"``, ``"grow"``, ``"keep"`` or
        ``"initial"``.
    rho : float or None
        The reduction ratio of the previous update (None: not measured).
    active : bool
        Whether the accepted step reaches the bound, ``|du_{t,i}| >= (1 - 1e-6) Delta_i``
        for some ``t, i`` (a condition of growth after the next trial).
    reach : (nu,) array or None
        The step back to the last input the plant flew within its limits,
        ``max_t |u^safe_{t,i} - u_{t,i}|``, which a recovery's bound always admits
        (None: no such step).
    ceiling : (nu,) array or None
        The largest radius growth may reach, where it lies below ``max_fraction *
        Delta_0``: for a radius derived from the problem, the step the model predicts to
        move a limit row by its whole half-width
        (:func:`ilc_opt.learning.learn.first_radius`). None: ``max_fraction * Delta_0``
        alone.
    """

    radius: np.ndarray | None = None
    radius0: np.ndarray | None = None
    action: str = "initial"
    rho: float | None = None
    active: bool = False
    reach: np.ndarray | None = None
    ceiling: np.ndarray | None = None

    def bound(self) -> np.ndarray | None:
        """The bound a solve imposes, ``max(Delta_j, reach)`` per channel (None:
        unbounded)."""
        if self.radius is None:
            return None
        reach = np.zeros(self.radius.shape) if self.reach is None else self.reach
        return np.maximum(self.radius, reach)


@dataclass(frozen=True)
class TrustRegion:
    """Adaptive per-channel bound on the update ``|du_{t,i}| <= Delta_i``.

    The whole policy of the radius lives here; the learning step asks one question per
    decision and records the :class:`TrustStep` it gets:

    1. :meth:`begin`: ``Delta_j`` from ``Delta_{j-1}`` and the reduction ratio ``rho_j``
       of the previous update (:meth:`adapt`; ``rho_j`` is not used when the predicted
       reduction lies below the noise floor, and counts as 0 when the plant violated a
       limit the previous update predicted met), or ``Delta_0`` on the first update;
    2. :meth:`TrustStep.bound`: the bound of a solve, which a recovery widens to reach the
       last input flown within the limits;
    3. :meth:`after_rejection`: after a rejected candidate, the radius of the next solve,
       ``max(shrink^2 Delta, min_fraction Delta_0)`` (``Delta_0`` from the candidate's
       step when the solve was unbounded), or None when no re-solve can help;
    4. :meth:`accepted`: ``Delta_0`` from the accepted step when it was unbounded, and
       whether the step is active;
    5. :meth:`after_fallback`: when every candidate was rejected and the last safe input
       is repeated, ``max(shrink Delta_{j-1}, min_fraction Delta_0)``.

    Parameters
    ----------
    radius : float, sequence of float or None
        Initial radius ``Delta_0`` per input channel, in the inputs' units (a scalar applies
        to every channel). ``None`` (default): with ``protect_first`` (default), derived
        from the problem's limit rows and the model's gain
        (:func:`ilc_opt.learning.learn.first_radius`), and the radius then never grows
        beyond the step the model predicts to move a limit row by its whole half-width
        (:attr:`TrustStep.ceiling`); otherwise (or without limits on which an input acts)
        the first update is unbounded and its largest step per channel becomes
        ``Delta_0`` (channels that did not move get the largest of the others, so no
        channel is frozen).
    protect_first : bool
        Derive the first radius from the problem when ``radius`` is None (see above); the
        default. ``False``: the unbounded first step of earlier releases (the opt-out).
    shrink, grow : float
        Factors applied after a poor (``rho < eta_low``) or a good prediction with the bound
        active (``rho > eta_high``); ``0 < shrink < 1 < grow``.
    eta_low, eta_high : float
        Thresholds on the reduction ratio, ``0 <= eta_low < eta_high <= 1``.
    min_fraction, max_fraction : float
        The radius stays within ``[min_fraction, max_fraction] * Delta_0``.
    retries : int
        Re-solves with the radius times ``shrink**2`` after a rejected update.
    noise_floor : float
        The radius keeps its size (``rho`` is not used) when the previous update predicted
        a reduction of the tracked cost below ``noise_floor`` times the cost: with noisy
        measurements the measured cost moves by several percent from trial to trial (the
        default inspection study: ±15 % near convergence), so a small predicted reduction
        cannot tell a good prediction from a bad one, unless the cost rose beyond it
        (:meth:`worse_than_noise`). 0: every predicted reduction counts.

    Examples
    --------
    >>> tr = TrustRegion(radius=2.0)
    >>> r0 = tr.initial(2)
    >>> tr.adapt(r0, rho=0.1, active=True, radius0=r0)[0]
    array([1., 1.])
    >>> tr.adapt(r0, rho=0.9, active=True, radius0=r0)[0]
    array([4., 4.])
    """

    radius: float | Sequence[float] | np.ndarray | None = None
    shrink: float = 0.5
    grow: float = 2.0
    eta_low: float = 0.25
    eta_high: float = 0.75
    min_fraction: float = 1e-3
    max_fraction: float = 10.0
    retries: int = 2
    noise_floor: float = 0.0
    protect_first: bool = True

    def __post_init__(self) -> None:
        check_range("TrustRegion.shrink", self.shrink, 0.0, 1.0)
        check_range("TrustRegion.grow", self.grow, 1.0, np.inf)
        check_range("TrustRegion.eta_low", self.eta_low, 0.0, 1.0, open_lo=False)
        check_range("TrustRegion.eta_high", self.eta_high, self.eta_low, 1.0, open_hi=False)
        check_range("TrustRegion.min_fraction", self.min_fraction, 0.0, 1.0, open_hi=False)
        check_range("TrustRegion.noise_floor", self.noise_floor, 0.0, 1.0, open_lo=False)
        check_range("TrustRegion.max_fraction", self.max_fraction, 1.0, np.inf,
                     open_lo=False)
        if int(self.retries) != self.retries or self.retries < 0:
            raise ValueRangeError(f"TrustRegion.retries: must be an integer >= 0, "
                                  f"got {self.retries!r}")
        if self.radius is not None:
            r = np.asarray(self.radius, dtype=float)
            if r.ndim > 1 or not np.all(np.isfinite(r)) or np.any(r <= 0):
                raise ValueRangeError(f"TrustRegion.radius: must be finite and > 0 (a scalar "
                                      f"or one value per input), got {self.radius!r}")

    def initial(self, nu: int, first_step: np.ndarray | None = None) -> np.ndarray | None:
        """``Delta_0`` for ``nu`` inputs: the given radius, else from the first step
        ``(N, nu)`` (None when neither is known yet: the first update is unbounded)."""
        if self.radius is not None:
            r = np.broadcast_to(np.asarray(self.radius, dtype=float), (nu,))
            if r.shape != (nu,):
                raise ValueRangeError(f"TrustRegion.radius: expected 1 or {nu} values")
            return r.copy()
        if first_step is None:
            return None
        r = np.abs(np.asarray(first_step, dtype=float)).max(axis=0)
        if not np.any(r > 0):
            return None
        return np.where(r > 0, r, r.max())

    def adapt(
        self,
        radius: np.ndarray,
        rho: float | None,
        active: bool,
        radius0: np.ndarray,
        ceiling: np.ndarray | None = None,
    ) -> tuple[np.ndarray, str]:
        """New radius and the action taken (``"shrink"``, ``"grow"`` or ``"keep"``),
        within ``[min_fraction, max_fraction] * Delta_0`` and at most ``ceiling``
        (None: no ceiling)."""
        radius = np.asarray(radius, dtype=float)
        if rho is None:
            return radius.copy(), "keep"
        if rho < self.eta_low:
            new, action = radius * self.shrink, "shrink"
        elif rho > self.eta_high and active:
            new, action = radius * self.grow, "grow"
        else:
            return radius.copy(), "keep"
        r0 = np.asarray(radius0, dtype=float)
        top = self.max_fraction * r0
        if ceiling is not None:
            top = np.minimum(top, np.asarray(ceiling, dtype=float))
        return np.clip(new, self.min_fraction * r0, top), action

    @property
    def attempts(self) -> int:
        """Solves per update: the first one and ``retries`` re-solves."""
        return 1 + self.retries

    def begin(
        self,
        nu: int,
        previous: TrustMemory | None,
        J_now: float,
        *,
        missed: bool = False,
        reach: np.ndarray | None = None,
        first: np.ndarray | None = None,
        ceiling: np.ndarray | None = None,
    ) -> TrustStep:
        """The radius of this update's first solve.

        With a previous radius, ``Delta_j`` is :meth:`adapt` of ``Delta_{j-1}`` by

        .. math::

            \\rho_j = \\frac{J_{j-1} - J_j}{J_{j-1} - \\hat J_j}

        (:func:`reduction_ratio`, None when ``J_{j-1} - \\hat J_j`` is at most
        ``max(noise_floor, 1e-12) J_{j-1}``); a ``missed`` limit (a group the previous
        update predicted met and the plant violated) makes ``rho = 0`` and forbids growth,
        whatever the cost did, and so does a step too small to judge whose cost rose beyond
        the noise (:meth:`worse_than_noise`). Without one, ``Delta_0`` from :meth:`initial`
        (None: the first solve is unbounded).

        Parameters
        ----------
        nu : int
            Input channels.
        previous : TrustMemory or None
            What the previous update left (None: this is the first update).
        J_now : float
            The measured tracked cost ``J_j`` of this trial.
        missed : bool
            Whether this trial violated a limit the previous update predicted met.
        reach : (nu,) array, optional
            The step back to the last input flown within the limits (see
            :attr:`TrustStep.reach`).
        first, ceiling : (nu,) array, optional
            ``Delta_0`` derived from the problem and the largest radius it may grow to
            (:func:`ilc_opt.learning.learn.first_radius`), used when the region has no
            ``radius`` of its own (None: the first solve is unbounded).
        """
        if previous is None or previous.radius0 is None:
            r = self.initial(nu)
            top = None
            if r is None and first is not None:
                r = np.asarray(first, dtype=float).copy()
                top = None if ceiling is None else np.asarray(ceiling, dtype=float).copy()
            return TrustStep(radius=r, radius0=r, action="initial", reach=reach, ceiling=top)
        radius0 = previous.radius0
        rho = (reduction_ratio(previous.J, previous.J_pred, J_now,
                               max(self.noise_floor, 1e-12))
               if previous.J_pred is not None else None)
        failed = missed or (rho is None and self.worse_than_noise(previous, J_now))
        radius, action = self.adapt(np.asarray(previous.radius, float),
                                    0.0 if failed else rho,
                                    previous.active and not failed, radius0,
                                    previous.ceiling)
        return TrustStep(radius=radius, radius0=radius0, action=action, rho=rho, reach=reach,
                         ceiling=previous.ceiling)

    def worse_than_noise(self, previous: TrustMemory, J_now: float) -> bool:
        """Whether a step whose predicted reduction was too small to judge (``rho`` None:
        within the noise, or an increase) failed all the same: the measured cost exceeds
        both the cost it started from and the predicted one by more than the noise floor,
        ``J_j > (1 + noise_floor) max(J_{j-1}, \\hat J_j)`` (the prediction includes the
        next flight's own noise, so this is beyond what the noise explains)."""
        J_pred = previous.J_pred
        if J_pred is None or not (np.isfinite(J_pred) and np.isfinite(J_now)):
            return False
        return bool(J_now > (1.0 + self.noise_floor) * max(previous.J, J_pred) + 1e-12)

    def after_rejection(self, step: TrustStep, nu: int,
                        candidate_step: np.ndarray | None) -> TrustStep | None:
        """The radius of the re-solve after a rejected candidate (shrink and resolve).

        ``Delta <- max(shrink^2 Delta, min_fraction Delta_0)``; an unbounded solve first
        takes ``Delta_0`` from the rejected candidate's step ``(N, nu)``
        (:meth:`initial`). None when there is nothing to shrink (an unbounded solve that
        gave no candidate, or a candidate that did not move): a re-solve would repeat it.
        """
        radius, radius0 = step.radius, step.radius0
        if radius is None and candidate_step is not None:
            radius = self.initial(nu, first_step=candidate_step)
            radius0 = radius
        if radius is None:
            return None
        radius = np.maximum(radius * self.shrink**2, self.min_fraction * np.asarray(radius0))
        return replace(step, radius=radius, radius0=radius0)

    def accepted(self, step: TrustStep, nu: int, du: np.ndarray) -> TrustStep:
        """The record of an accepted step ``du`` ``(N, nu)``: ``Delta_0`` (and the radius)
        from ``du`` when the solve was unbounded, and whether the step is active,
        ``|du_{t,i}| >= (1 - 1e-6) Delta_i`` for some ``t, i``."""
        if step.radius0 is None:
            r = self.initial(nu, first_step=du)
            step = replace(step, radius=r, radius0=r, action="initial")
        active = bool(step.radius is not None and np.any(
            np.abs(du) >= (1.0 - 1e-6) * np.asarray(step.radius)[None, :]))
        return replace(step, active=active)

    def after_fallback(self, step: TrustStep, previous: TrustMemory | None) -> TrustStep:
        """The record when every candidate was rejected and the next trial repeats the last
        safe input: the radius shrinks once from the previous one,
        ``max(shrink Delta_{j-1}, min_fraction Delta_0)`` (kept as it is when either is
        unknown); the step is not active."""
        radius = step.radius
        if radius is not None and previous is not None and previous.radius is not None:
            radius = np.maximum(np.asarray(previous.radius, float) * self.shrink,
                                self.min_fraction * np.asarray(step.radius0))
        return replace(step, radius=radius, active=False)


@dataclass(frozen=True)
class BackOff:
    """Constraint back-off learned from prediction errors (see the module docstring).

    Parameters
    ----------
    forgetting : float
        ``lambda`` in ``m_j = max(lambda m_{j-1}, max |H s_meas - H s_pred|)``, in (0, 1).
    max_fraction : float
        Largest margin as a fraction of a row's half-width, in [0, 1).
    relative : float
        ``kappa``, the relative error assumed of a predicted row change, in [0, 1) (0: off).

    Examples
    --------
    >>> BackOff(forgetting=0.5).update(0.2, 0.04)
    0.1
    """

    forgetting: float = 0.8
    max_fraction: float = 0.5
    relative: float = 0.3

    def __post_init__(self) -> None:
        check_range("BackOff.forgetting", self.forgetting, 0.0, 1.0)
        check_range("BackOff.max_fraction", self.max_fraction, 0.0, 1.0, open_lo=False)
        check_range("BackOff.relative", self.relative, 0.0, 1.0, open_lo=False)

    def update(self, previous: float, prediction_error: float) -> float:
        """The next margin from the previous one and the last measured prediction error."""
        err = float(prediction_error) if np.isfinite(prediction_error) else 0.0
        return max(self.forgetting * float(previous), err)

    def noise(self, previous: NoiseEstimate | None, mean_square: np.ndarray
              ) -> NoiseEstimate:
        """The non-repeating variance per row of a chance group after one more trial's
        mean square innovation ``ms_j`` (see the module docstring): ``W_j = lambda W_{j-1}
        + 1``, ``var_j = var_{j-1} + (ms_j - var_{j-1}) / W_j`` (the forgetting-weighted
        mean of the trials' mean squares) and ``V_j = lambda^2 V_{j-1} + 1`` (the sum of
        the squared weights, for :attr:`NoiseEstimate.dof`). ``previous``: None before
        the first innovation.

        Examples
        --------
        >>> first = BackOff(forgetting=0.5).noise(None, np.array([4.0]))
        >>> est = BackOff(forgetting=0.5).noise(first, np.array([1.0]))
        >>> est.var, est.weight, round(est.dof, 3)
        (array([2.]), 1.5, 1.8)
        """
        ms = np.asarray(mean_square, dtype=float)
        if previous is None:
            return NoiseEstimate(ms.copy(), 1.0, 1.0)
        lam = self.forgetting
        weight = lam * previous.weight + 1.0
        var = previous.var + (ms - previous.var) / weight
        return NoiseEstimate(var, weight, lam**2 * previous.weight_sq + 1.0)


@dataclass(frozen=True)
class NoiseEstimate:
    """The non-repeating variance of a chance group's rows (see the module docstring).

    Attributes
    ----------
    var : (k,) array
        ``sigma_hat^2`` per row of the group (row units squared).
    weight, weight_sq : float
        ``W_j``, the sum of the trials' forgetting weights, and ``V_j``, the sum of their
        squares.
    """

    var: np.ndarray
    weight: float
    weight_sq: float

    @property
    def dof(self) -> float:
        """The degrees of freedom of the estimate, ``W_j^2 / V_j`` (Kish's effective
        number of trials: 1 after one trial, ``(1 + lambda) / (1 - lambda)`` in the
        limit)."""
        return self.weight**2 / self.weight_sq

    @property
    def std(self) -> np.ndarray:
        """``sigma_hat`` per row."""
        return np.sqrt(self.var)


def chance_quantile(p: float, dof: float | None = None) -> float:
    """The factor of a chance group's margin on its estimated non-repeating standard
    deviation: ``z_{1-p} = Phi^{-1}(1 - p)`` for a known deviation (``dof`` None), else
    the Student ``t`` quantile ``t_{1-p, dof}``: for innovations ``nu ~ N(0, s^2)`` and
    ``sigma_hat^2`` their mean square over ``dof`` independent trials, a new innovation
    exceeds ``t_{1-p, dof} sigma_hat`` with probability exactly ``p`` (``p`` in (0, 0.5)).

    Examples
    --------
    >>> round(chance_quantile(0.01), 4), round(chance_quantile(0.01, dof=9.0), 4)
    (2.3263, 2.8214)
    """
    check_range("violation probability p", p, 0.0, 0.5)
    if dof is None:
        return float(NormalDist().inv_cdf(1.0 - float(p)))
    from scipy.stats import t as student  # lazily: importing scipy.stats costs ~0.3 s

    return float(student.isf(float(p), float(dof)))


@dataclass(frozen=True)
class ChanceRate:
    """The measured violation rate of a chance group beside its stated probability.

    Attributes
    ----------
    p : float
        The stated probability that a trial violates the group.
    violated, trials : int
        Of the last ``trials`` trials flown under the group's chance margin, how many
        violated it.

    Examples
    --------
    >>> r = ChanceRate(p=0.01, violated=3, trials=20)
    >>> r.rate, r.interval(), r.outside()
    (0.15, (0.0, 0.05), True)
    """

    p: float
    violated: int
    trials: int

    @property
    def rate(self) -> float:
        """``violated / trials`` (0 before any trial)."""
        return self.violated / self.trials if self.trials else 0.0

    def interval(self, level: float = 0.95) -> tuple[float, float]:
        """The binomial ``level`` interval of the rate if ``p`` held: ``[k_lo, k_hi] /
        trials`` with ``k_lo`` and ``k_hi`` the ``(1 -+ level) / 2`` quantiles of the
        violated count ``K ~ Binomial(trials, p)``, so ``P(k_lo <= K <= k_hi) >= level``."""
        if not self.trials:
            return 0.0, 1.0
        from scipy.stats import binom  # lazily: importing scipy.stats costs ~0.3 s

        tail = 0.5 * (1.0 - level)
        lo, hi = binom.ppf([tail, 1.0 - tail], self.trials, self.p)
        return float(lo) / self.trials, float(hi) / self.trials

    def outside(self, level: float = 0.95) -> bool:
        """Whether the measured rate lies outside :meth:`interval`."""
        lo, hi = self.interval(level)
        return not lo - 1e-12 <= self.rate <= hi + 1e-12


@dataclass(frozen=True)
class KeepBest:
    """Never walk away from the best trial (see the module docstring).

    Parameters
    ----------
    tolerance : float
        ``tau > 1``: a trial is worse than the best when its tracked cost exceeds
        ``tau J(e_best)`` (1.3: 14 % in the error norm, beyond the trial-to-trial scatter
        of the same input flown again under measurement noise).
    patience : int
        Trials worse than the best (since it was flown) after which the law holds the best
        input, >= 1.
    progress : float
        The fraction in [0, 1) by which a costlier trial outside the limits must cut a
        group's violation (against the best trial's, also outside them) to count as a
        recovery rather than as worse, and beyond which a larger violation is worse.

    Examples
    --------
    >>> KeepBest().worse(1.5, 1.0)
    True
    >>> KeepBest().worse(1.2, 1.0)
    False
    >>> KeepBest().worse(1.5, 1.0, scatter=2.0)  # the same input varies 2x
    False
    """

    tolerance: float = 1.3
    patience: int = 2
    progress: float = 0.1

    def __post_init__(self) -> None:
        check_range("KeepBest.tolerance", self.tolerance, 1.0, np.inf)
        check_range("KeepBest.progress", self.progress, 0.0, 1.0, open_lo=False)
        if int(self.patience) != self.patience or self.patience < 1:
            raise ValueRangeError(f"KeepBest.patience: must be an integer >= 1, "
                                  f"got {self.patience!r}")

    def bound(self, scatter: float = 1.0) -> float:
        """The factor a cost must exceed the best one's by to be worse:
        ``max(tau, scatter)``, ``scatter`` the largest ratio of the costs of one input's
        flights (the plant's own trial-to-trial scatter)."""
        return max(self.tolerance, float(scatter))

    def worse(self, J: float, J_best: float, scatter: float = 1.0) -> bool:
        """Whether the cost ``J`` is worse than ``J_best`` by more than :meth:`bound`."""
        return bool(J > self.bound(scatter) * J_best)

    @staticmethod
    def clips_more(share: float, best_share: float, spread: float = 0.0) -> bool:
        """Whether a trial's measured saturation share of a group, ``share`` (the fraction
        of its samples at which the plant clipped a series of the group), exceeds the best
        input's ``best_share`` by more than ``spread``, the largest difference between the
        shares of one input's flights (the plant's own scatter; 0 when it repeats itself).

        Examples
        --------
        >>> KeepBest.clips_more(0.188, 0.182), KeepBest.clips_more(0.188, 0.182, 0.01)
        (True, False)
        """
        return bool(share > best_share + spread + 1e-12)


def apply_margin(
    lo: np.ndarray, hi: np.ndarray, margin: float | np.ndarray, max_fraction: float
) -> tuple[np.ndarray, np.ndarray]:
    """Bounds tightened by ``margin`` (a scalar or one value per row), capped per row at
    ``max_fraction`` of the half-width.

    A one-sided row (the other bound infinite) moves by the full margin; an equality row
    does not move.
    """
    lo = np.asarray(lo, dtype=float)
    hi = np.asarray(hi, dtype=float)
    if np.all(np.asarray(margin) <= 0):
        return lo, hi
    half = 0.5 * (hi - lo)
    cap = np.full(np.shape(half), np.inf)
    finite = np.isfinite(half)
    cap[finite] = max_fraction * half[finite]
    m = np.minimum(margin, cap)
    return lo + np.where(np.isfinite(lo), m, 0.0), hi - np.where(np.isfinite(hi), m, 0.0)


def margin_in_group_units(
    group: ConstraintGroup, lo: np.ndarray, hi: np.ndarray, margin: float | np.ndarray,
    max_fraction: float,
) -> float:
    """How far the limits of ``group`` move by ``margin`` (given in the units of its rows,
    as applied by :func:`apply_margin`), in the group's own units: the largest move of a
    finite upper bound (of a lower bound where the group has no upper one). For rotor-speed
    rows in squared speeds this is the rad/s the top limit comes down by; the lower limit,
    at 0, rises by far more rad/s for the same margin in squared speeds."""
    lo = np.asarray(lo, dtype=float)
    hi = np.asarray(hi, dtype=float)
    tlo, thi = apply_margin(lo, hi, margin, max_fraction)
    for t, b in ((thi, hi), (tlo, lo)):
        f = np.isfinite(b)
        if np.any(f):
            return float(np.max(np.abs(group.to_group_units(t[f]) - group.to_group_units(b[f]))))
    return 0.0


def reduction_ratio(J_before: float, J_predicted: float, J_after: float,
                    floor: float = 1e-12) -> float | None:
    """``rho = (J_before - J_after) / (J_before - J_predicted)``; None when the update
    predicted no reduction worth measuring (``J_before - J_predicted <= floor J_before``)."""
    predicted = J_before - J_predicted
    if not (np.isfinite(predicted) and np.isfinite(J_after)) or predicted <= floor * J_before:
        return None
    return float((J_before - J_after) / predicted)


@dataclass(frozen=True)
class Guard:
    """What the runner imposes on one constrained update.

    ``radius``: the trust-region bound per input channel (None: unbounded); ``margins``:
    the back-off per constraint group name in the units of its rows, one value or one per
    row (see :meth:`~ilc_opt.qp.builder.NormOptimalQP.fill`); ``relax``: the groups
    the current trial violates, relaxed first when the hard problem cannot be solved (the
    others only if that is not enough).
    """

    radius: np.ndarray | None = None
    margins: Mapping[str, float | np.ndarray] = field(default_factory=dict)
    relax: tuple[str, ...] = ()
