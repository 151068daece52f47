"""Segments of a power-line inspection task (thesis 5.3; docs/theory/tasks.rst).

A :class:`Task` is an ordered list of named segments on one trial horizon ``[0, T]``,
in NED coordinates (x north, y east, z down; altitude is ``-z``), positions in m, times
in s, angles in rad. Each segment occupies a time interval ``[t_a, t_b]``
(:meth:`interval`; a single instant for point events):

* :class:`Hold` -- pylon / insulator inspection: position ``p_i`` and attitude ``o_i``
  held over ``[t_i, t_i + tau_i]`` (5.1, 5.2);
* :class:`Transition` -- pass through ``p_{n+1}`` above the pylon/conductor junction at
  ``t_{n+1}``;
* :class:`FollowConductor` -- fly along the straight conductor span, offset by a stand-off,
  inside a tube, on the line (the corrected (5.4)) or in its vertical plane (5.3);
* :class:`Dock` -- come to rest at the charging point ``p_{n+3}`` at ``t_{n+3}`` (5.6);
* :class:`Recharge` -- rest on the dock between sequences.

The dataclasses only store what the user wrote; :func:`ilc_opt.tasks.compile_task` checks
everything at once and reports every problem in one :class:`~ilc_opt.errors.TaskError`.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

__all__ = [
    "Hold",
    "Transition",
    "FollowConductor",
    "Dock",
    "Recharge",
    "Segment",
    "Task",
    "flight_line",
]

Vector3 = Sequence[float] | np.ndarray


@dataclass(frozen=True, eq=False)
class Hold:
    """Inspection hold: position and heading held over ``[start, start + duration]``.

    Parameters
    ----------
    name : str
        Segment name; constraint groups are called ``"hold:<name>"``.
    position : (3,) array
        NED position ``p_i`` [m].
    yaw : float
        Heading ``psi`` [rad] (``atan2`` convention: 0 north, pi/2 east).
    start, duration : float
        Hold interval ``[t_i, t_i + tau_i]`` [s]; ``duration > 0``.
    attitude : (3,) array, optional
        Full attitude ``o_i = (phi, theta, psi)``; default ``(0, 0, yaw)`` (hover). When
        given, its ``psi`` must equal ``yaw`` (mod 2 pi).
    tol : float, optional
        If given, a ``waypoint_hold`` constraint group keeps position (and yaw, or the full
        attitude if given) within ``tol`` over the hold.
    subsample : int
        Track the hold (point-to-point targets) and impose its constraint group, if any,
        every ``subsample``-th sample of the interval (and at its last sample).
    """

    kind: ClassVar[str] = "hold"
    name: str
    position: Vector3
    yaw: float
    start: float
    duration: float
    attitude: Vector3 | None = None
    tol: float | None = None
    subsample: int = 5

    def interval(self) -> tuple[float, float]:
        return float(self.start), float(self.start) + float(self.duration)


@dataclass(frozen=True, eq=False)
class Transition:
    """Pass through ``position`` (above the pylon/conductor junction) at ``time``.

    ``yaw`` defaults to the heading of the next :class:`FollowConductor` (the vehicle
    "points towards the cable"), else to the current heading. With ``tol`` a one-sample
    ``waypoint_hold`` group ``"transition:<name>"`` is added.
    """

    kind: ClassVar[str] = "transition"
    name: str
    position: Vector3
    time: float
    yaw: float | None = None
    tol: float | None = None

    def interval(self) -> tuple[float, float]:
        return float(self.time), float(self.time)


@dataclass(frozen=True, eq=False)
class FollowConductor:
    """Follow the straight conductor span ``start_point -> end_point``.

    The flight line is the conductor line shifted by the stand-off ``s``:
    ``q0 = start_point + s``, ``q1 = end_point + s``. A scalar stand-off is a distance
    *above* the line, ``s = (0, 0, -standoff)`` in NED; a (3,) vector is used as given.
    The vehicle flies from ``q0`` at ``start_time`` to ``q1`` at ``end_time`` and must stay
    in the tube of radius ``tube`` around the flight line (group ``"cable:<name>"``, imposed
    every ``subsample``-th sample). Heading: ``yaw`` or, by default, along the span,
    ``atan2(dy, dx)`` of ``end_point - start_point``.

    ``profile`` is the along-line timing: ``"min_jerk"`` (quintic, at rest at both ends) or
    ``"cruise"`` (constant speed ``D / (tau - r)`` with smooth quintic speed ramps of length
    ``r = ramp * tau`` at both ends, ``0 < ramp <= 0.5``). With ``track_points`` the
    reference tracks the nominal position every ``subsample``-th sample; otherwise only the
    end points are tracked and the timing along the line is left free to the constraint
    (the thesis' "timing t_{n+2} of this movement is arbitrary").

    ``form`` is the position constraint of the group ``"cable:<name>"``:

    * ``"tube"`` (default): inside the tube of radius ``tube`` around the flight line;
    * ``"line"``: on the flight line, two plane equalities (the corrected (5.4));
    * ``"plane"``: the single-plane form (5.3): within ``tube`` of the vertical plane that
      contains the flight line, ``|n . (p - q0)| <= tube`` with ``n`` the horizontal unit
      normal of the span; the height and the position along the span are free (the
      thesis' "or more generally to the x-z plane"). Needs a span that is not vertical.

    ``attitude_tol``: if given, the orientation constraint (5.5) on the span, group
    ``"cable_attitude:<name>"``: ``|phi|, |theta| <= attitude_tol`` and ``|psi - heading|
    <= attitude_tol`` [rad] every ``subsample``-th sample (a quadrotor cannot hold
    ``phi = theta = 0`` exactly while it accelerates along the span, so (5.5) is posed as a
    band: a level camera platform within ``attitude_tol``).
    """

    kind: ClassVar[str] = "cable"
    name: str
    start_point: Vector3
    end_point: Vector3
    start_time: float
    end_time: float
    tube: float = 0.1
    standoff: float | Vector3 = 0.5
    subsample: int = 10
    yaw: float | None = None
    profile: str = "min_jerk"
    ramp: float = 0.2
    track_points: bool = True
    form: str = "tube"
    attitude_tol: float | None = None

    def interval(self) -> tuple[float, float]:
        return float(self.start_time), float(self.end_time)

    def offset(self) -> np.ndarray:
        """Stand-off vector ``s`` (NED) [m]."""
        s = np.asarray(self.standoff, dtype=float)
        return np.array([0.0, 0.0, -float(s)]) if s.ndim == 0 else s


@dataclass(frozen=True, eq=False)
class Dock:
    """Dock at rest at ``position`` at ``time`` (5.6): position, zero velocity and, if
    given, heading ``yaw`` (or a full ``attitude``). The vehicle stays at rest there until
    the next segment (or ``T``). Group ``"dock:<name>"``; ``time`` must be before ``T``."""

    kind: ClassVar[str] = "dock"
    name: str
    position: Vector3
    time: float
    yaw: float | None = None
    attitude: Vector3 | None = None

    def interval(self) -> tuple[float, float]:
        return float(self.time), float(self.time)


@dataclass(frozen=True, eq=False)
class Recharge:
    """Rest on the dock over ``[start, start + duration]``: the vehicle stays at rest at
    the position of the preceding :class:`Dock`. With ``tol`` a group ``"recharge:<name>"``
    keeps position within ``tol`` of the dock and velocity within ``tol`` of 0 every
    ``subsample``-th sample, and a soft target ``"recharge:<name>:still"`` (velocity = 0
    on the same samples, an exact penalty) makes the learner aim at rest inside that band
    rather than at its edge. ``probability`` (with ``tol``, in (0, 0.5)) is the stated
    probability that a trial leaves the band (a chance constraint,
    :attr:`~ilc_opt.core.constraints.ConstraintGroup.probability`); None: never."""

    kind: ClassVar[str] = "recharge"
    name: str
    start: float
    duration: float
    tol: float | None = None
    subsample: int = 10
    probability: float | None = None

    def interval(self) -> tuple[float, float]:
        return float(self.start), float(self.start) + float(self.duration)


Segment = Hold | Transition | FollowConductor | Dock | Recharge


@dataclass(frozen=True, eq=False)
class Task:
    """An inspection task: ``segments`` in time order on the horizon ``[0, T]``.

    The vehicle starts at rest at ``start_position`` with heading ``start_yaw``.
    """

    segments: Sequence[Segment]
    T: float
    start_position: Vector3
    start_yaw: float = 0.0
    name: str = "task"


def flight_line(seg: FollowConductor) -> tuple[np.ndarray, np.ndarray]:
    """End points ``(q0, q1)`` of the flight line: the span shifted by the stand-off."""
    s = seg.offset()
    return (np.asarray(seg.start_point, dtype=float) + s,
            np.asarray(seg.end_point, dtype=float) + s)
