"""Smooth nominal paths: piecewise minimum-jerk interpolation between knots.

A path is a contiguous list of :class:`PathPiece` on ``[0, T]``. On a piece
``[t0, t1]`` from ``q0`` to ``q1`` (vectors of any length, e.g. ``(x, y, z, psi)``)

    q(t) = q0 + (q1 - q0) s(tau),   tau = (t - t0) / (t1 - t0) in [0, 1],

with the normalised profile ``s`` of the piece:

* ``"min_jerk"`` (quintic, Flash & Hogan): ``s = 10 tau^3 - 15 tau^4 + 6 tau^5``; zero
  velocity and acceleration at both ends; peak speed ``1.875 D / tau_p`` at the middle,
  peak acceleration ``10/sqrt(3) D / tau_p^2 ~ 5.77 D / tau_p^2`` at
  ``tau = 1/2 -+ sqrt(3)/6`` (``D = |q1 - q0|``, ``tau_p = t1 - t0``);
* ``"cruise"``: speed ramps up with the quintic smoothstep ``S(sigma) = 10 sigma^3 -
  15 sigma^4 + 6 sigma^5`` over a fraction ``r`` of the piece, stays constant, ramps down
  symmetrically. With ``v(tau) = S(tau / r)`` (``tau < r``), 1, ``S((1 - tau) / r)``
  (``tau > 1 - r``), ``s = int_0^tau v / (1 - r)`` is analytic (``int_0^x S = 2.5 x^4 -
  3 x^5 + x^6``); cruise speed ``D / (tau_p (1 - r))``, peak acceleration
  ``1.875 D / (tau_p^2 r (1 - r))``;
* ``"hold"``: ``s = 0`` (``q0 == q1``).

Velocities and accelerations are the analytic derivatives ``(q1 - q0) s' / tau_p`` and
``(q1 - q0) s'' / tau_p^2``: position, velocity and acceleration are continuous across
pieces because every profile starts and ends at rest.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ....errors import ValueRangeError

__all__ = [
    "PathPiece",
    "min_jerk",
    "cruise",
    "evaluate_path",
    "MIN_JERK_PEAK_SPEED",
    "MIN_JERK_PEAK_ACCEL",
    "peak_speed",
    "peak_accel",
]

#: peak speed of a min-jerk move is ``MIN_JERK_PEAK_SPEED * D / tau``
MIN_JERK_PEAK_SPEED = 1.875
#: peak acceleration of a min-jerk move is ``MIN_JERK_PEAK_ACCEL * D / tau^2``
MIN_JERK_PEAK_ACCEL = 10.0 / np.sqrt(3.0)

PROFILES = ("min_jerk", "cruise", "hold")


def min_jerk(tau: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Quintic min-jerk profile ``s(tau)`` and its derivatives ``s'``, ``s''`` w.r.t. tau.

    ``s = 10 tau^3 - 15 tau^4 + 6 tau^5``, ``s' = 30 tau^2 (1 - tau)^2``,
    ``s'' = 60 tau (1 - tau)(1 - 2 tau)``; ``tau`` is clipped to ``[0, 1]``.
    """
    t = np.clip(np.asarray(tau, dtype=float), 0.0, 1.0)
    s = t**3 * (10.0 - 15.0 * t + 6.0 * t**2)
    ds = 30.0 * t**2 * (1.0 - t) ** 2
    dds = 60.0 * t * (1.0 - t) * (1.0 - 2.0 * t)
    return s, ds, dds


def _ramp_integral(x: np.ndarray) -> np.ndarray:
    """``int_0^x S(sigma) d sigma = 2.5 x^4 - 3 x^5 + x^6`` for the smoothstep S."""
    return x**4 * (2.5 - 3.0 * x + x**2)


def cruise(tau: np.ndarray, r: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Constant-speed profile with quintic speed ramps of fraction ``r`` (0 < r <= 0.5).

    Returns ``s, s', s''`` w.r.t. ``tau`` (see the module docstring); ``s(0) = 0``,
    ``s(1) = 1``, ``s'(0) = s'(1) = s''(0) = s''(1) = 0``.
    """
    t = np.clip(np.asarray(tau, dtype=float), 0.0, 1.0)
    r = float(r)
    c = 1.0 / (1.0 - r)  # cruise speed in s per unit tau
    up = np.clip(t / r, 0.0, 1.0)
    down = np.clip((1.0 - t) / r, 0.0, 1.0)
    s_up, ds_up, dds_up = min_jerk(up)
    s_dn, ds_dn, dds_dn = min_jerk(down)
    # distance: full ramp-up area r/2, cruise, ramp-down area by symmetry
    s = np.where(
        t <= r, r * _ramp_integral(up),
        np.where(t < 1.0 - r, r / 2 + (t - r), (1.0 - r) - r * _ramp_integral(down)),
    ) * c
    ds = np.where(t <= r, s_up, np.where(t < 1.0 - r, 1.0, s_dn)) * c
    dds = np.where(t <= r, ds_up / r, np.where(t < 1.0 - r, 0.0, -ds_dn / r)) * c
    return s, ds, dds


def peak_speed(distance: float, duration: float, profile: str = "min_jerk",
               r: float = 0.2) -> float:
    """Peak speed [m/s] of a move of ``distance`` in ``duration`` with ``profile``."""
    if profile == "cruise":
        return distance / (duration * (1.0 - r))
    return MIN_JERK_PEAK_SPEED * distance / duration


def peak_accel(distance: float, duration: float, profile: str = "min_jerk",
               r: float = 0.2) -> float:
    """Peak acceleration [m/s^2] of a move of ``distance`` in ``duration``."""
    if profile == "cruise":
        return MIN_JERK_PEAK_SPEED * distance / (duration**2 * r * (1.0 - r))
    return MIN_JERK_PEAK_ACCEL * distance / duration**2


@dataclass(frozen=True, eq=False)
class PathPiece:
    """One piece ``[t0, t1]`` of a path from ``q0`` to ``q1`` with a profile."""

    t0: float
    t1: float
    q0: np.ndarray
    q1: np.ndarray
    profile: str = "min_jerk"
    ramp: float = 0.2
    label: str = ""

    def evaluate(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Value, first and second time derivative at times ``t`` (``(k,)`` -> ``(k, n)``)."""
        t = np.asarray(t, dtype=float)
        q0 = np.asarray(self.q0, dtype=float)
        dq = np.asarray(self.q1, dtype=float) - q0
        dur = self.t1 - self.t0
        if self.profile == "hold" or dur <= 0:
            z = np.zeros((t.size, q0.size))
            return np.broadcast_to(q0, z.shape).copy(), z, z.copy()
        tau = (t - self.t0) / dur
        if self.profile == "cruise":
            s, ds, dds = cruise(tau, self.ramp)
        else:
            s, ds, dds = min_jerk(tau)
        return (q0 + s[:, None] * dq, (ds / dur)[:, None] * dq,
                (dds / dur**2)[:, None] * dq)


def evaluate_path(pieces: Sequence[PathPiece], t: np.ndarray
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Evaluate a contiguous path at times ``t`` ``(k,)``.

    Sample ``t`` is taken from the last piece with ``t0 <= t`` (so at a shared knot the later
    piece is used; both agree there). Times before the first piece use the first, after the
    last use the last (clipped profile: at rest at the end value).

    Returns
    -------
    q, dq, ddq : (k, n) arrays
        Value, velocity and acceleration.
    """
    if not pieces:
        raise ValueRangeError("evaluate_path: no pieces")
    t = np.asarray(t, dtype=float)
    n = np.asarray(pieces[0].q0).size
    starts = np.array([p.t0 for p in pieces])
    which = np.clip(np.searchsorted(starts, t, side="right") - 1, 0, len(pieces) - 1)
    q = np.zeros((t.size, n))
    dq = np.zeros_like(q)
    ddq = np.zeros_like(q)
    for i in np.unique(which):
        sel = which == i
        q[sel], dq[sel], ddq[sel] = pieces[i].evaluate(t[sel])
    return q, dq, ddq
