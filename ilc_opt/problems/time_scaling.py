"""Learn slow, then speed up: a timed task learned at a feasible pace, then tightened.

A task the plant cannot fly within its limits at the requested pace may be learned at a
slower one first and brought towards the requested pace stage by stage (the time-scaling
idea of Hehn and D'Andrea for quadrotor manoeuvres): the task stretched in time by ``s``
asks for accelerations scaled by ``1 / s^2``. :func:`run_time_scaled` flies
``trials_per_scale`` trials at each scale of

.. math::

    s_0 = \\text{start}, \\qquad s_{k+1} = \\max(\\text{target},\\; \\text{factor}\\; s_k),

carrying the input learned at ``s_k`` to ``s_{k+1}`` time-warped: with ``tau = t / T_s``
the normalised time of the trial, ``u_{k+1}(tau) = u_k(tau)`` (linear interpolation onto
the new samples, :func:`warp_input`). It stops at the requested scale, or at the first
stage whose last trial leaves the limits (the plant's clipping counted,
:mod:`ilc_opt.core.saturation`): the fastest scale flown within the limits is the one before.

``ilc-opt run PROBLEM --set learn_slow=on`` does this for a problem with a ``time_scale``
setting (:func:`learn_slow_start` chooses the first scale), each stage a results
directory of its own and the stages in the run's ``summary.json``
(:meth:`ScaledRun.summary`).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field, replace

import numpy as np

from .._validate import check_range
from ..core.constraints import is_target
from ..errors import ValueRangeError
from ..learning.runner import TrialHistory, TrialRecord
from .feasibility import feasible_time_scale
from .problem import Problem

__all__ = ["warp_input", "ScaledStage", "ScaledRun", "run_time_scaled", "learn_slow_start",
           "LEARN_SLOW", "LEARN_SLOW_TRIALS", "FACTOR", "TRIALS_PER_SCALE"]

#: the setting (of a problem with a ``time_scale``) that learns slow, then speeds up:
#: ``off``, ``on`` (start at the model's feasible scale) or the scale to start at
LEARN_SLOW = "learn_slow"
#: the setting of the trials flown at each scale
LEARN_SLOW_TRIALS = "learn_slow_trials"
#: the scale's factor from stage to stage and the trials per scale (defaults)
FACTOR = 0.9
TRIALS_PER_SCALE = 3


def warp_input(u: np.ndarray, N: int) -> np.ndarray:
    """``u`` ``(M, nu)`` on ``N`` samples at the same normalised times ``k / N``
    (linear interpolation, held at the ends)."""
    u = np.asarray(u, dtype=float)
    src = np.arange(u.shape[0]) / u.shape[0]
    dst = np.arange(N) / N
    return np.stack([np.interp(dst, src, u[:, i]) for i in range(u.shape[1])], axis=1)


def _within_limits(record: TrialRecord) -> bool:
    """Whether the safeguards found the trial within every limit group (no group counted
    as violated on it); False without their record."""
    if record.safety is None:
        return False
    return all(int(n) == 0 for n in record.safety.violated_for.values())


@dataclass
class ScaledStage:
    """The trials flown at one time scale and whether its last one met the limits."""

    time_scale: float
    history: TrialHistory
    within_limits: bool


@dataclass
class ScaledRun:
    """The stages of :func:`run_time_scaled`; ``fastest`` is the fastest scale whose last
    trial met the limits (None: not even the first)."""

    stages: list[ScaledStage] = field(default_factory=list)
    fastest: float | None = None
    target: float | None = None

    def summary(self) -> dict[str, object]:
        """The run as ``summary.json`` records it: the requested scale, per stage its
        scale, trials and whether its last trial met the limits, and the fastest scale
        flown within them."""
        return {"requested": self.target, "fastest": self.fastest,
                "stages": [{"time_scale": st.time_scale, "trials": len(st.history),
                            "within_limits": st.within_limits, "status": st.history.status}
                           for st in self.stages]}

    def message(self) -> str:
        """One sentence: the scales flown and the fastest within the limits."""
        flown = ", ".join(f"{st.time_scale:.4g}" for st in self.stages)
        if self.fastest is None:
            return (f"learn_slow: time_scale {flown} flown; not even the first stayed within "
                    "the limits (start slower: --set learn_slow=<scale>)")
        reached = ("the requested one" if self.target is not None
                   and self.fastest <= self.target else "the fastest within the limits")
        return f"learn_slow: time_scale {flown} flown; {self.fastest:.4g} is {reached}"


def run_time_scaled(
    build: Callable[[float], Problem],
    start: float,
    target: float = 1.0,
    *,
    factor: float = FACTOR,
    trials_per_scale: int = TRIALS_PER_SCALE,
    run_stage: Callable[[Problem, float, int], TrialHistory] | None = None,
) -> ScaledRun:
    """Learn a timed task from the scale ``start`` towards ``target`` (module docstring).

    Parameters
    ----------
    build : callable
        The problem at a time scale (a problem file's ``time_scale`` setting).
    start, target : float
        The scale to start at (e.g. :func:`ilc_opt.problems.feasibility.feasible_time_scale`) and
        the requested one, ``start >= target > 0``.
    factor : float
        The scale's factor from stage to stage, in (0, 1).
    trials_per_scale : int
        Trials flown at each scale, >= 1.
    run_stage : callable, optional
        ``(problem, scale, trials) -> history``: flies one stage (the command line saves
        and shows its trials); default ``problem.run(trials)``.

    Raises
    ------
    ValueRangeError
        On a parameter out of range (naming it).
    """
    check_range("run_time_scaled: factor", factor, 0.0, 1.0)
    if not 0 < target <= start:
        raise ValueRangeError(f"run_time_scaled: need start >= target > 0, got start="
                              f"{start}, target={target}")
    if int(trials_per_scale) != trials_per_scale or trials_per_scale < 1:
        raise ValueRangeError(f"run_time_scaled: trials_per_scale must be an integer >= 1, "
                              f"got {trials_per_scale!r}")
    out = ScaledRun(target=float(target))
    s, u = float(start), None
    while True:
        problem = build(s)
        if u is not None:
            problem = replace(problem, u0=warp_input(u, problem.reference.N))
        hist = (problem.run(trials_per_scale) if run_stage is None
                else run_stage(problem, s, trials_per_scale))
        within = bool(hist.records) and _within_limits(hist.records[-1])
        out.stages.append(ScaledStage(s, hist, within))
        if not within:
            return out
        out.fastest = s
        last = hist.records[-1]
        u = last.u_next if last.u_next is not None else last.u
        if s <= target:
            return out
        s = max(float(target), factor * s)


def learn_slow_start(build: Callable[[float], Problem], value: str, target: float) -> float:
    """The first scale of ``--set learn_slow=VALUE`` for a task requested at ``target``:
    ``on``, the smallest scale in ``[target, 4 target]`` at which the model meets every
    limit group (:func:`~ilc_opt.problems.feasibility.feasible_time_scale`); a number, that
    scale (``>= target``).

    Raises
    ------
    ValueRangeError
        A value that is neither, a scale below ``target``, or a task the model meets at
        no scale up to ``4 target``.
    """
    text = str(value).strip().lower()
    if text == "on":
        problem = build(target)
        N = problem.reference.N
        groups = [g.name for g in problem.constraints or () if not is_target(g, N)]
        start = feasible_time_scale(build, groups, start=target, stop=4.0 * target)
        if start is None:
            raise ValueRangeError(f"--set {LEARN_SLOW}=on: the model meets its limits at no "
                                  f"time_scale up to {4.0 * target:g}")
        return start
    try:
        start = float(text)
    except ValueError:
        raise ValueRangeError(f"--set {LEARN_SLOW}={value}: expected on, off or the "
                              "time_scale to start at") from None
    if not (np.isfinite(start) and start >= target):
        raise ValueRangeError(f"--set {LEARN_SLOW}={value}: the start must be a time_scale "
                              f">= the requested {target:g}")
    return start
