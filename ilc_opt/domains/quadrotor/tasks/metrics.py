"""Task metrics measured on a (simulated or logged) trial.

A :class:`MetricsSpec` (built by :func:`~.compile.compile_task`) lists what to
measure; the functions here evaluate it on measured positions ``p_t`` ``(N, 3)`` and
velocities ``v_t`` ``(N, 3)`` (NED, m and m/s):

* waypoint error of a hold / transition / recharge ``w`` with target ``p_w`` over its
  samples ``S_w``: ``max_{t in S_w} |p_t - p_w|``;
* cable deviation of a follow segment with flight line ``q0 -> q1`` (stand-off applied),
  unit direction ``d = (q1 - q0)/|q1 - q0|``, over its samples:
  ``max_t |(I - d d^T)(p_t - q0)|`` (distance to the infinite line, the quantity the tube
  constraint bounds);
* dock errors at the dock sample ``t_d``: ``|p_{t_d} - p_dock|`` and ``|v_{t_d}|``.

:func:`task_metrics` reduces these to the summary metrics :data:`WAYPOINT_ERROR_MAX`,
:data:`CABLE_DEVIATION_MAX`, :data:`DOCK_POSITION_ERROR` and :data:`DOCK_SPEED` (maxima
over segments), declared here once as :class:`~ilc_opt.problems.domain.MetricSpec`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ...._validate import as_array
from ....errors import ShapeError
from ....problems.domain import MetricSpec

__all__ = [
    "WaypointSpec",
    "CableSpec",
    "DockSpec",
    "MetricsSpec",
    "waypoint_errors",
    "cable_deviation",
    "dock_errors",
    "task_metrics",
    "task_metric_specs",
    "WAYPOINT_ERROR_MAX",
    "CABLE_DEVIATION_MAX",
    "DOCK_POSITION_ERROR",
    "DOCK_SPEED",
]

WAYPOINT_ERROR_MAX = MetricSpec("waypoint_error_max", "waypoint max", "m", brief=True, fmt=".3f")
CABLE_DEVIATION_MAX = MetricSpec("cable_deviation_max", "cable deviation", "m", brief=True,
                                 fmt=".3f")
DOCK_POSITION_ERROR = MetricSpec("dock_position_error", "dock position", "m", brief=True, fmt=".3f")
DOCK_SPEED = MetricSpec("dock_speed", "dock speed", "m/s", brief=True, fmt=".3f")


@dataclass(frozen=True, eq=False)
class WaypointSpec:
    """Target ``position`` (3,) over ``samples``; ``kind`` is hold/transition/recharge."""

    name: str
    kind: str
    samples: tuple[int, ...]
    position: np.ndarray


@dataclass(frozen=True, eq=False)
class CableSpec:
    """Flight line ``p0 -> p1`` (stand-off applied) over ``samples``; tube radius ``tube``."""

    name: str
    samples: tuple[int, ...]
    p0: np.ndarray
    p1: np.ndarray
    tube: float


@dataclass(frozen=True, eq=False)
class DockSpec:
    """Dock target ``position`` (3,) at ``sample`` (at rest)."""

    name: str
    sample: int
    position: np.ndarray


@dataclass(frozen=True, eq=False)
class MetricsSpec:
    """Everything the result summary measures; names are the constraint-group names."""

    N: int
    waypoints: tuple[WaypointSpec, ...] = ()
    cables: tuple[CableSpec, ...] = ()
    docks: tuple[DockSpec, ...] = ()


def _traj(name: str, value: np.ndarray, N: int) -> np.ndarray:
    arr = as_array(name, value, (None, 3), finite=False)
    if arr.shape[0] != N:
        raise ShapeError(f"{name}: expected {N} samples (the task's N), got {arr.shape[0]}")
    return arr


def waypoint_errors(spec: MetricsSpec, positions: np.ndarray) -> dict[str, float]:
    """Max position error [m] of every waypoint, ``max_{t in S_w} |p_t - p_w|``."""
    p = _traj("positions", positions, spec.N)
    return {w.name: float(np.max(np.linalg.norm(p[list(w.samples)] - w.position, axis=1)))
            for w in spec.waypoints}


def cable_deviation(spec: MetricsSpec, positions: np.ndarray) -> dict[str, float]:
    """Max distance [m] of the measured position to each flight line over its interval."""
    p = _traj("positions", positions, spec.N)
    out = {}
    for c in spec.cables:
        d = c.p1 - c.p0
        d = d / np.linalg.norm(d)
        r = p[list(c.samples)] - c.p0
        perp = r - np.outer(r @ d, d)
        out[c.name] = float(np.max(np.linalg.norm(perp, axis=1)))
    return out


def dock_errors(spec: MetricsSpec, positions: np.ndarray, velocities: np.ndarray
                ) -> dict[str, tuple[float, float]]:
    """``(position error [m], speed [m/s])`` of every dock at its dock sample."""
    p = _traj("positions", positions, spec.N)
    v = _traj("velocities", velocities, spec.N)
    return {d.name: (float(np.linalg.norm(p[d.sample] - d.position)),
                     float(np.linalg.norm(v[d.sample]))) for d in spec.docks}


def task_metric_specs(spec: MetricsSpec) -> tuple[MetricSpec, ...]:
    """The summary metrics a task has: waypoint, cable and dock metrics for tasks with
    waypoints, conductor spans and docks."""
    return ((WAYPOINT_ERROR_MAX,) * bool(spec.waypoints)
            + (CABLE_DEVIATION_MAX,) * bool(spec.cables)
            + (DOCK_POSITION_ERROR, DOCK_SPEED) * bool(spec.docks))


def task_metrics(spec: MetricsSpec, positions: np.ndarray, velocities: np.ndarray
                 ) -> dict[str, float]:
    """Summary: :data:`WAYPOINT_ERROR_MAX`, :data:`CABLE_DEVIATION_MAX`,
    :data:`DOCK_POSITION_ERROR`, :data:`DOCK_SPEED` (maxima over the task's segments; NaN
    when the task has none)."""
    wp = waypoint_errors(spec, positions)
    cab = cable_deviation(spec, positions)
    dk = dock_errors(spec, positions, velocities)

    def mx(vals: list[float]) -> float:
        return float(max(vals)) if vals else float("nan")

    return {
        WAYPOINT_ERROR_MAX.name: mx(list(wp.values())),
        CABLE_DEVIATION_MAX.name: mx(list(cab.values())),
        DOCK_POSITION_ERROR.name: mx([e for e, _ in dk.values()]),
        DOCK_SPEED.name: mx([s for _, s in dk.values()]),
    }
