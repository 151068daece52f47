"""Compile an inspection :class:`~ilc_opt.tasks.segments.Task` for ILC (thesis 5.3).

``compile_task(task, dt)`` checks the task (collecting *every* problem into one
:class:`~ilc_opt.errors.TaskError`) and builds, on the grid ``t_k = k dt``,
``k = 0..N-1``, ``N = round(T / dt)``:

* a smooth nominal state trajectory for the feedback controller: a piecewise
  minimum-jerk path through the segment knots (at rest at every knot), constant over holds,
  along the flight line over a follow segment, with analytic velocities; the heading is
  interpolated the same way after unwrapping (every heading is taken within pi of the
  previous one, so the vehicle turns the short way and ``psi`` has no 2 pi jumps);
* a point-to-point :class:`~ilc_opt.core.reference.Reference` on the output labels;
* the constraint groups of docs/theory/qp.rst, each named ``"<kind>:<segment name>"``;
* a :class:`~ilc_opt.tasks.metrics.MetricsSpec` for the result summary.

Reachability uses :class:`VehicleLimits`: between consecutive knots at distance ``D`` with
``tau`` seconds available the task is rejected when the average speed ``D / tau`` exceeds
``max_speed`` or the min-jerk peak acceleration ``(10/sqrt 3) D / tau^2 ~ 5.77 D / tau^2``
exceeds ``max_accel`` (note the nominal min-jerk move peaks at ``1.875 D / tau``).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from ...._validate import check_positive, label_indices
from ....core.constraints import ConstraintGroup, samples_in
from ....core.reference import Reference
from ....errors import LabelError, TaskError
from ..constraints import cable_line, cable_plane, cable_tube, docking, waypoint_hold
from ..vehicle import QuadrotorParams
from .metrics import CableSpec, DockSpec, MetricsSpec, WaypointSpec, task_metrics
from .segments import Dock, FollowConductor, Hold, Recharge, Segment, Task, Transition
from .trajectory import (
    MIN_JERK_PEAK_ACCEL,
    PROFILES,
    PathPiece,
    evaluate_path,
    peak_accel,
)

__all__ = [
    "VehicleLimits",
    "CompiledTask",
    "compile_task",
    "validate_task",
    "segment_label",
    "EULER_STATE_LABELS",
    "CABLE_FORMS",
]

EULER_STATE_LABELS = ("phi", "theta", "psi", "x", "y", "z",
                      "dphi", "dtheta", "dpsi", "dx", "dy", "dz")
_POS = ("x", "y", "z")
_VEL = ("dx", "dy", "dz")
_EPS_D = 1e-9  # [m] distances below this count as "the same point"
#: the position constraints of a :class:`FollowConductor` (its ``form``)
CABLE_FORMS = ("tube", "line", "plane")


@dataclass(frozen=True)
class VehicleLimits:
    """Kinematic limits used to check that a task is flyable.

    Parameters
    ----------
    max_speed : float
        Maximum speed [m/s] (not derivable from the rigid-body model, which has no drag).
    max_accel : float
        Maximum acceleration magnitude [m/s^2] the nominal path may ask for.
    """

    max_speed: float = 5.0
    max_accel: float = 4.9

    def __post_init__(self) -> None:
        check_positive("VehicleLimits.max_speed", self.max_speed)
        check_positive("VehicleLimits.max_accel", self.max_accel)

    @classmethod
    def from_params(cls, params: QuadrotorParams | None = None, *, max_speed: float = 5.0,
                    margin: float = 0.5) -> VehicleLimits:
        """Limits from the airframe: with ``a_T = 4 b Om_max^2 / m`` the thrust
        acceleration, the acceleration available in every direction is
        ``min(a_T - g, sqrt(a_T^2 - g^2), g)`` (climb, level flight, descent at zero
        thrust); ``max_accel = margin`` times that, keeping ``1 - margin`` for control."""
        P = params or QuadrotorParams()
        check_positive("margin", margin)
        a_T = 4.0 * P.b * P.omega_max**2 / P.m
        avail = min(a_T - P.g, math.sqrt(max(a_T**2 - P.g**2, 0.0)), P.g)
        if avail <= 0:
            avail = 1e-6  # cannot even hover: every move will be reported unreachable
        return cls(max_speed=max_speed, max_accel=margin * avail)


@dataclass(frozen=True, eq=False)
class CompiledTask:
    """A task ready for ILC.

    Attributes
    ----------
    task : Task
    dt : float
        Sample time [s].
    N : int
        Samples, ``round(T / dt)``.
    time : (N,) array
        ``t_k = k dt``.
    state_labels, output_labels : tuple of str
    nominal_states : (N, nx) array
        Nominal state trajectory (``x, y, z, dx, dy, dz, psi, dpsi`` set, other states 0).
    nominal_outputs : (N, ny) array
        Nominal outputs for output labels that are state labels (NaN otherwise).
    nominal_acceleration : (N, 3) array
        Nominal acceleration ``(ddx, ddy, ddz)`` [m/s^2] (e.g. for a feed-forward).
    reference : Reference
        Point-to-point targets on ``output_labels``.
    constraints : list of ConstraintGroup
        Named ``"<kind>:<segment name>"``.
    metrics_spec : MetricsSpec
    segment_samples : dict
        Segment label -> samples of its interval.
    yaw : dict
        Segment label -> resolved (unwrapped) heading [rad].
    """

    task: Task
    dt: float
    N: int
    time: np.ndarray
    state_labels: tuple[str, ...]
    output_labels: tuple[str, ...]
    nominal_states: np.ndarray
    nominal_outputs: np.ndarray
    nominal_acceleration: np.ndarray
    reference: Reference
    constraints: list[ConstraintGroup]
    metrics_spec: MetricsSpec
    segment_samples: dict[str, tuple[int, ...]] = field(default_factory=dict)
    yaw: dict[str, float] = field(default_factory=dict)

    @property
    def x0(self) -> np.ndarray:
        """Initial state (at rest at the start position)."""
        return self.nominal_states[0].copy()

    def group(self, name: str) -> ConstraintGroup:
        """The constraint group called ``name``."""
        for g in self.constraints:
            if g.name == name:
                return g
        raise LabelError(f"no constraint group {name!r}; groups: "
                         f"{[g.name for g in self.constraints]}")

    def state(self, label: str) -> np.ndarray:
        """Nominal trajectory ``(N,)`` of the state ``label``."""
        (i,) = label_indices("state", self.state_labels, [label])
        return self.nominal_states[:, i]

    def metrics(self, positions: np.ndarray, velocities: np.ndarray) -> dict[str, float]:
        """Summary metrics of a trial (see :func:`ilc_opt.tasks.metrics.task_metrics`)."""
        return task_metrics(self.metrics_spec, positions, velocities)


def segment_label(seg: Segment) -> str:
    """``"<kind>:<name>"``, e.g. ``"hold:insulator_1"``; also the constraint-group name."""
    return f"{getattr(seg, 'kind', type(seg).__name__.lower())}:{getattr(seg, 'name', '?')}"


# ------------------------------------------------------------------ checking
@dataclass
class _Knot:
    """A checked segment: interval, end positions, heading (raw, then resolved)."""

    seg: Segment
    label: str
    t_a: float
    t_b: float
    p_a: np.ndarray
    p_b: np.ndarray
    yaw: float | None = None  # as given (None: free)
    attitude: np.ndarray | None = None
    profile: str = "hold"
    ramp: float = 0.2
    heading: float = 0.0  # resolved and unwrapped (validate_task)


def _vec3(problems: list[str], where: str, what: str, value: object) -> np.ndarray | None:
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        problems.append(f"{where}: {what} is not a numeric 3-vector: {value!r}")
        return None
    if arr.shape != (3,):
        problems.append(f"{where}: {what} must have 3 coordinates, got shape {arr.shape}")
        return None
    if not np.all(np.isfinite(arr)):
        problems.append(f"{where}: {what} has non-finite coordinates {arr.tolist()}")
        return None
    return arr


def _num(problems: list[str], where: str, what: str, value: object, *,
         positive: bool = False, nonneg: bool = False) -> float | None:
    try:
        v = float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        problems.append(f"{where}: {what} must be a number, got {value!r}")
        return None
    if not math.isfinite(v):
        problems.append(f"{where}: {what} must be finite, got {v}")
        return None
    if positive and v <= 0:
        problems.append(f"{where}: {what} must be > 0, got {v:g}")
        return None
    if nonneg and v < 0:
        problems.append(f"{where}: {what} must be >= 0, got {v:g}")
        return None
    return v


def _count(problems: list[str], where: str, what: str, value: object) -> int | None:
    if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < 1:
        problems.append(f"{where}: {what} must be an integer >= 1, got {value!r}")
        return None
    return int(value)


def _wrap(a: float) -> float:
    """Angle in (-pi, pi]."""
    return math.pi - (math.pi - a) % (2.0 * math.pi)


def _check_fields(seg: object, where: str, problems: list[str],
                  last_dock: np.ndarray | None) -> _Knot | None:
    """Field checks of one segment; a :class:`_Knot` if all its fields are usable."""
    n0 = len(problems)
    if isinstance(seg, Hold):
        p = _vec3(problems, where, "position", seg.position)
        yaw = _num(problems, where, "yaw", seg.yaw)
        t0 = _num(problems, where, "start", seg.start)
        dur = _num(problems, where, "duration", seg.duration, positive=True)
        att = None
        if seg.attitude is not None:
            att = _vec3(problems, where, "attitude", seg.attitude)
            if att is not None and yaw is not None and abs(_wrap(att[2] - yaw)) > 1e-9:
                problems.append(f"{where}: attitude psi = {att[2]:g} rad disagrees with "
                                f"yaw = {yaw:g} rad")
        if seg.tol is not None:
            _num(problems, where, "tol", seg.tol, nonneg=True)
        _count(problems, where, "subsample", seg.subsample)
        if len(problems) > n0 or p is None or t0 is None or dur is None:
            return None
        return _Knot(seg, where, t0, t0 + dur, p, p, yaw, att)
    if isinstance(seg, Transition):
        p = _vec3(problems, where, "position", seg.position)
        t = _num(problems, where, "time", seg.time)
        yaw = None if seg.yaw is None else _num(problems, where, "yaw", seg.yaw)
        if seg.tol is not None:
            _num(problems, where, "tol", seg.tol, nonneg=True)
        if len(problems) > n0 or p is None or t is None:
            return None
        return _Knot(seg, where, t, t, p, p, yaw)
    if isinstance(seg, FollowConductor):
        a = _vec3(problems, where, "start_point", seg.start_point)
        b = _vec3(problems, where, "end_point", seg.end_point)
        t0 = _num(problems, where, "start_time", seg.start_time)
        t1 = _num(problems, where, "end_time", seg.end_time)
        if t0 is not None and t1 is not None and t1 <= t0:
            problems.append(f"{where}: end_time {t1:g} s must be after start_time {t0:g} s "
                            f"(duration {t1 - t0:g} s)")
        _num(problems, where, "tube", seg.tube, positive=True)
        s = np.asarray(seg.standoff, dtype=float) if _is_numeric(seg.standoff) else None
        if s is None or s.shape not in ((), (3,)) or not np.all(np.isfinite(s)):
            problems.append(f"{where}: standoff must be a finite distance or a 3-vector, "
                            f"got {seg.standoff!r}")
        if a is not None and b is not None and np.linalg.norm(b - a) < _EPS_D:
            problems.append(f"{where}: zero-length conductor span (start_point == end_point "
                            f"= {a.tolist()})")
        yaw = None if seg.yaw is None else _num(problems, where, "yaw", seg.yaw)
        _count(problems, where, "subsample", seg.subsample)
        if seg.form not in CABLE_FORMS:
            problems.append(f"{where}: form must be one of {list(CABLE_FORMS)}, "
                            f"got {seg.form!r}")
        elif (seg.form == "plane" and a is not None and b is not None
              and math.hypot(*(b - a)[:2]) < _EPS_D):
            problems.append(f"{where}: form 'plane' needs a span that is not vertical "
                            "(its vertical plane is undefined)")
        if seg.attitude_tol is not None:
            _num(problems, where, "attitude_tol", seg.attitude_tol, nonneg=True)
        if seg.profile not in PROFILES[:2]:
            problems.append(f"{where}: profile must be 'min_jerk' or 'cruise', "
                            f"got {seg.profile!r}")
        elif seg.profile == "cruise":
            r = _num(problems, where, "ramp", seg.ramp, positive=True)
            if r is not None and r > 0.5:
                problems.append(f"{where}: ramp must be in (0, 0.5], got {r:g}")
        if len(problems) > n0 or a is None or b is None or t0 is None or t1 is None:
            return None
        q0, q1 = a + seg.offset(), b + seg.offset()
        if yaw is None:
            d = b - a
            yaw = math.atan2(d[1], d[0]) if math.hypot(d[0], d[1]) > _EPS_D else None
        return _Knot(seg, where, t0, t1, q0, q1, yaw, profile=seg.profile,
                     ramp=float(seg.ramp))
    if isinstance(seg, Dock):
        p = _vec3(problems, where, "position", seg.position)
        t = _num(problems, where, "time", seg.time)
        yaw = None if seg.yaw is None else _num(problems, where, "yaw", seg.yaw)
        att = None
        if seg.attitude is not None:
            att = _vec3(problems, where, "attitude", seg.attitude)
            if att is not None:
                if yaw is not None and abs(_wrap(att[2] - yaw)) > 1e-9:
                    problems.append(f"{where}: attitude psi = {att[2]:g} rad disagrees with "
                                    f"yaw = {yaw:g} rad")
                yaw = float(att[2])
        if len(problems) > n0 or p is None or t is None:
            return None
        return _Knot(seg, where, t, t, p, p, yaw, att)
    if isinstance(seg, Recharge):
        t0 = _num(problems, where, "start", seg.start)
        dur = _num(problems, where, "duration", seg.duration, positive=True)
        if seg.tol is not None:
            _num(problems, where, "tol", seg.tol, nonneg=True)
        if seg.probability is not None:
            prob = _num(problems, where, "probability", seg.probability)
            if seg.tol is None:
                problems.append(f"{where}: probability needs a tol (a band to violate)")
            elif prob is not None and not 0.0 < prob < 0.5:
                problems.append(f"{where}: probability must lie in (0, 0.5), got {prob:g}")
        _count(problems, where, "subsample", seg.subsample)
        if last_dock is None:
            problems.append(f"{where}: a recharge must directly follow a dock segment")
        if len(problems) > n0 or last_dock is None or t0 is None or dur is None:
            return None
        return _Knot(seg, where, t0, t0 + dur, last_dock, last_dock)
    problems.append(f"{where}: not a task segment (Hold, Transition, FollowConductor, "
                    f"Dock, Recharge): {type(seg).__name__}")
    return None


def _is_numeric(value: object) -> bool:
    try:
        np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        return False
    return True


def _move_problem(where: str, frm: str, D: float, tau: float, lim: VehicleLimits,
                  what: str = "move") -> str | None:
    """Reachability of a min-jerk move of ``D`` m in ``tau`` s (None if fine)."""
    if D < _EPS_D:
        return None
    if tau <= 0:
        return f"{where}: unreachable from {frm}: {what} of {D:.3g} m in 0 s"
    speed = D / tau
    acc = MIN_JERK_PEAK_ACCEL * D / tau**2
    out = []
    if speed > lim.max_speed:
        out.append(f"average speed {speed:.3g} m/s > max_speed {lim.max_speed:.3g} m/s")
    if acc > lim.max_accel:
        out.append(f"min-jerk peak acceleration {acc:.3g} m/s^2 > max_accel "
                   f"{lim.max_accel:.3g} m/s^2")
    if out:
        return (f"{where}: unreachable from {frm}: {what} of {D:.3g} m in {tau:.3g} s needs "
                + " and ".join(out))
    return None


def _resolve_limits(limits: VehicleLimits | QuadrotorParams | None) -> VehicleLimits:
    if limits is None:
        return VehicleLimits.from_params()
    if isinstance(limits, QuadrotorParams):
        return VehicleLimits.from_params(limits)
    return limits


def _check(task: Task, dt: float, limits: VehicleLimits
           ) -> tuple[list[str], list[_Knot], int]:
    """All problems of the task, the checked knots (headings resolved) and N."""
    problems: list[str] = []
    tname = f"task {getattr(task, 'name', '?')!r}"
    T = _num(problems, tname, "T", getattr(task, "T", None), positive=True)
    dtv = _num(problems, tname, "dt", dt, positive=True)
    N = 0
    if T is not None and dtv is not None:
        N = int(round(T / dtv))
        if N < 2:
            problems.append(f"{tname}: T = {T:g} s gives {N} sample(s) at dt = {dtv:g} s; "
                            "need at least 2")
            N = 0
    p_start = _vec3(problems, tname, "start_position", getattr(task, "start_position", None))
    yaw0 = _num(problems, tname, "start_yaw", getattr(task, "start_yaw", 0.0))
    segs = getattr(task, "segments", None)
    if isinstance(segs, str | bytes) or not isinstance(segs, Sequence):
        problems.append(f"{tname}: segments must be a list of segments")
        segs = []
    elif not segs:
        problems.append(f"{tname}: no segments")

    # --- fields, names, horizon
    knots: list[_Knot | None] = []
    seen: dict[str, int] = {}
    last_dock: np.ndarray | str | None = None  # "invalid": the dock had problems
    for i, seg in enumerate(segs):
        where = segment_label(seg)
        name = getattr(seg, "name", None)
        if not isinstance(seg, Hold | Transition | FollowConductor | Dock | Recharge):
            problems.append(f"segment {i}: not a task segment (Hold, Transition, "
                            f"FollowConductor, Dock, Recharge): {type(seg).__name__}")
            knots.append(None)
            last_dock = None
            continue
        if not isinstance(name, str) or not name:
            problems.append(f"segment {i} ({type(seg).__name__}): name must be a non-empty "
                            f"string, got {name!r}")
            where = f"segment {i} ({type(seg).__name__})"
        elif where in seen:
            problems.append(f"{where}: duplicate segment name (also segment {seen[where]})")
        seen.setdefault(where, i)
        if isinstance(seg, Recharge) and isinstance(last_dock, str):
            k = None  # its dock is invalid (already reported)
            _check_fields(seg, where, problems, np.zeros(3))
        else:
            k = _check_fields(seg, where, problems,
                              last_dock if isinstance(last_dock, np.ndarray) else None)
        if isinstance(seg, Dock):
            last_dock = "invalid" if k is None else k.p_a
        elif not isinstance(seg, Recharge):
            last_dock = None
        if k is not None and T is not None:
            if k.t_a < 0 or k.t_b > T:
                span = (f"time {k.t_a:g} s" if k.t_a == k.t_b
                        else f"interval [{k.t_a:g}, {k.t_b:g}] s")
                problems.append(f"{where}: {span} outside the horizon [0, {T:g}] s")
                k = None
            elif N and dtv and k.t_a == k.t_b and round(k.t_a / dtv) > N - 1:
                problems.append(f"{where}: time {k.t_a:g} s must be before T = {T:g} s "
                                f"(last sample at {(N - 1) * dtv:g} s)")
                k = None
            elif N and dtv and k.t_a < k.t_b and not samples_in(k.t_a, k.t_b, dtv, N):
                problems.append(f"{where}: interval [{k.t_a:g}, {k.t_b:g}] s contains no "
                                f"sample at dt = {dtv:g} s")
                k = None
        knots.append(k)

    # --- order between consecutive segments
    rest = (Hold, Recharge)
    for i in range(1, len(knots)):
        prev, cur = knots[i - 1], knots[i]
        if prev is None or cur is None:
            continue
        if cur.t_a < prev.t_b:
            if isinstance(prev.seg, rest) and isinstance(cur.seg, rest):
                problems.append(f"{cur.label}: overlaps {prev.label} (starts at {cur.t_a:g} s, "
                                f"{prev.label} ends at {prev.t_b:g} s)")
            else:
                problems.append(f"{cur.label}: starts at {cur.t_a:g} s, before {prev.label} "
                                f"ends at {prev.t_b:g} s (segments must be in time order)")
            knots[i] = None  # avoid follow-on reachability messages
        elif cur.t_a == prev.t_b and cur.t_a == cur.t_b and prev.t_a == prev.t_b:
            problems.append(f"{cur.label}: time {cur.t_a:g} s is not after {prev.label} at "
                            f"{prev.t_b:g} s (times must increase)")
            knots[i] = None

    # --- reachability between adjacent checked segments (and from the start)
    for i, k in enumerate(knots):
        if k is None:
            continue
        if i == 0:
            if p_start is None:
                continue
            frm, p_prev, t_prev = "the start position", p_start, 0.0
        else:
            prev = knots[i - 1]
            if prev is None:
                continue
            frm, p_prev, t_prev = prev.label, prev.p_b, prev.t_b
        msg = _move_problem(k.label, frm, float(np.linalg.norm(k.p_a - p_prev)),
                            k.t_a - t_prev, limits)
        if msg:
            problems.append(msg)
        if isinstance(k.seg, FollowConductor):
            problems.extend(_follow_problems(k, limits))
    if problems or yaw0 is None:
        return problems, [k for k in knots if k is not None], N

    # --- headings (unwrapped: each within pi of the previous one), on a valid task
    ks: list[_Knot] = knots  # type: ignore[assignment]
    prev_yaw, prev_t, frm = yaw0, 0.0, "the start position"
    for i, k in enumerate(ks):
        raw = k.yaw
        if raw is None and isinstance(k.seg, Transition):
            nxt = ks[i + 1] if i + 1 < len(ks) else None
            if nxt is not None and isinstance(nxt.seg, FollowConductor) and nxt.yaw is not None:
                raw = nxt.yaw
        k.heading = prev_yaw if raw is None else prev_yaw + _wrap(raw - prev_yaw)
        if k.attitude is not None:
            k.attitude = np.array([k.attitude[0], k.attitude[1], k.heading])
        if k.t_a == prev_t and abs(k.heading - prev_yaw) > 1e-9:
            problems.append(f"{k.label}: heading changes by {k.heading - prev_yaw:.3g} rad "
                            f"from {frm} in 0 s")
        prev_yaw, prev_t, frm = k.heading, k.t_b, k.label
    return problems, ks, N


def _follow_problems(k: _Knot, lim: VehicleLimits) -> list[str]:
    D = float(np.linalg.norm(k.p_b - k.p_a))
    tau = k.t_b - k.t_a
    if k.profile == "min_jerk":
        msg = _move_problem(k.label, "its start point", D, tau, lim, "span")
        return [msg] if msg else []
    v = D / (tau * (1.0 - k.ramp))
    a = peak_accel(D, tau, "cruise", k.ramp)
    out = []
    if v > lim.max_speed:
        out.append(f"cruise speed {v:.3g} m/s > max_speed {lim.max_speed:.3g} m/s")
    if a > lim.max_accel:
        out.append(f"ramp acceleration {a:.3g} m/s^2 > max_accel {lim.max_accel:.3g} m/s^2")
    if out:
        return [f"{k.label}: span of {D:.3g} m in {tau:.3g} s needs " + " and ".join(out)]
    return []


def validate_task(task: Task, dt: float,
                  limits: VehicleLimits | QuadrotorParams | None = None) -> list[str]:
    """Every problem of ``task`` at sample time ``dt`` (empty list: the task is valid)."""
    return _check(task, dt, _resolve_limits(limits))[0]


# ---------------------------------------------------------------- compiling
def _path(knots: list[_Knot], task: Task, T: float) -> list[PathPiece]:
    """Contiguous pieces on [0, T] of the 4-vector (x, y, z, psi)."""
    pieces: list[PathPiece] = []
    q = np.r_[np.asarray(task.start_position, dtype=float), float(task.start_yaw)]
    t = 0.0
    for k in knots:
        qa = np.r_[k.p_a, k.heading]
        if k.t_a > t:
            pieces.append(PathPiece(t, k.t_a, q, qa, "min_jerk", label=f"to {k.label}"))
        qb = np.r_[k.p_b, k.heading]
        if k.t_b > k.t_a:
            pieces.append(PathPiece(k.t_a, k.t_b, qa, qb, k.profile, k.ramp, label=k.label))
        q, t = qb, k.t_b
    if t < T or not pieces:
        pieces.append(PathPiece(t, max(T, t), q, q, "hold", label="rest"))
    return pieces


def _nominal_states(state_labels: tuple[str, ...], pos_yaw: np.ndarray,
                    vel_rate: np.ndarray) -> np.ndarray:
    """The nominal states ``(N, nx)``: position and velocity from the path, ``psi`` and
    ``dpsi`` from its heading when the model has them, every other state 0."""
    X = np.zeros((pos_yaw.shape[0], len(state_labels)))
    X[:, label_indices("state", state_labels, _POS)] = pos_yaw[:, :3]
    X[:, label_indices("state", state_labels, _VEL)] = vel_rate[:, :3]
    for lab, col in (("psi", pos_yaw[:, 3]), ("dpsi", vel_rate[:, 3])):
        if lab in state_labels:
            X[:, state_labels.index(lab)] = col
    return X


def _nominal_outputs(X: np.ndarray, state_labels: tuple[str, ...],
                     output_labels: tuple[str, ...]) -> np.ndarray:
    """The nominal outputs ``(N, ny)``: the nominal state of each output label that is a
    state label, NaN for the others."""
    Y = np.full((X.shape[0], len(output_labels)), np.nan)
    for j, lab in enumerate(output_labels):
        if lab in state_labels:
            Y[:, j] = X[:, state_labels.index(lab)]
    return Y


@dataclass
class _Targets:
    """The point targets of the reference, ``(sample, output label) -> value`` (a later
    target of the same entry replaces an earlier one), with what they are set from: the
    path's velocities and heading rate ``vel_rate`` (N, 4) and the labels the model has."""

    output_labels: tuple[str, ...]
    known: set[str]
    vel_rate: np.ndarray
    points: dict[tuple[int, str], float] = field(default_factory=dict)

    def add(self, t: int, p: np.ndarray, yaw: float, att: np.ndarray | None) -> None:
        """Targets at sample ``t``: position ``p``, heading ``yaw``, the path's velocity
        and heading rate, level attitude (``phi = theta = 0``) unless ``att`` gives it."""
        vals = dict(zip(_POS, p, strict=True))
        vals.update(zip(_VEL, self.vel_rate[t, :3], strict=True))
        vals.update(psi=yaw, dpsi=self.vel_rate[t, 3], phi=0.0, theta=0.0)
        if att is not None:
            vals.update(phi=att[0], theta=att[1])
        for lab in self.output_labels:
            if lab in vals:
                self.points[(t, lab)] = float(vals[lab])

    def yaw_part(self, k: _Knot,
                 given: bool) -> tuple[tuple[float, ...] | None, tuple[str, ...]]:
        """The attitude a group of ``k`` holds and its labels: the full attitude when the
        segment gives one, else the heading when it is ``given`` and the model has
        ``psi``, else none."""
        if k.attitude is not None:
            return tuple(k.attitude), ("phi", "theta", "psi")
        if given and "psi" in self.known:
            return (k.heading,), ("psi",)
        return None, ("phi", "theta", "psi")

    def reference(self, N: int) -> Reference:
        """The point-to-point reference of the targets, in (sample, label) order."""
        return Reference.points(N, self.output_labels,
                                [(t, lab, v) for (t, lab), v in sorted(self.points.items())])


@dataclass
class _Parts:
    """What the segments compile to: constraint groups, metrics items and each segment's
    samples (appended in segment order)."""

    groups: list[ConstraintGroup] = field(default_factory=list)
    waypoints: list[WaypointSpec] = field(default_factory=list)
    cables: list[CableSpec] = field(default_factory=list)
    docks: list[DockSpec] = field(default_factory=list)
    samples: dict[str, tuple[int, ...]] = field(default_factory=dict)


def _segment_samples(k: _Knot, dt: float, N: int) -> tuple[int, ...]:
    """The samples of a segment: those in ``[t_a, t_b]``, or the one nearest an instant."""
    if k.t_b > k.t_a:
        return samples_in(k.t_a, k.t_b, dt, N)
    return (int(round(k.t_a / dt)),)


def _compile_rest(k: _Knot, seg: Hold | Recharge, S: tuple[int, ...], dt: float, N: int,
                  targets: _Targets, parts: _Parts) -> None:
    """A hold or a recharge: targets at every ``subsample``-th sample; with ``tol`` a
    waypoint band (a recharge: on position and velocity, and a soft target at rest)."""
    for t in samples_in(k.t_a, k.t_b, dt, N, every=seg.subsample):
        targets.add(t, k.p_a, k.heading, k.attitude)
    parts.waypoints.append(WaypointSpec(k.label, seg.kind, S, k.p_a.copy()))
    if seg.tol is None:
        return
    sub = samples_in(k.t_a, k.t_b, dt, N, every=seg.subsample)
    if isinstance(seg, Hold):
        att, att_labels = targets.yaw_part(k, True)
        parts.groups.append(waypoint_hold(sub, k.p_a, att, tol=float(seg.tol),
                                          attitude_labels=att_labels, name=k.label))
        return
    parts.groups.append(waypoint_hold(sub, np.r_[k.p_a, 0.0, 0.0, 0.0], tol=float(seg.tol),
                                      position_labels=_POS + _VEL, name=k.label,
                                      probability=seg.probability))
    # ... and aims at rest: without a target inside the band the update leaves a resting
    # velocity at the band's edge, where the next gust carries it over
    parts.groups.append(waypoint_hold(sub, np.zeros(len(_VEL)), tol=0.0,
                                      position_labels=_VEL, soft=True,
                                      name=f"{k.label}:still"))


def _compile_transition(k: _Knot, seg: Transition, S: tuple[int, ...], targets: _Targets,
                        parts: _Parts) -> None:
    """A transition: a target at its instant; with ``tol`` a waypoint band there."""
    targets.add(S[0], k.p_a, k.heading, None)
    parts.waypoints.append(WaypointSpec(k.label, seg.kind, S, k.p_a.copy()))
    if seg.tol is not None:
        att, att_labels = targets.yaw_part(k, seg.yaw is not None)
        parts.groups.append(waypoint_hold(S, k.p_a, att, tol=float(seg.tol),
                                          attitude_labels=att_labels, name=k.label))


def _compile_follow(k: _Knot, seg: FollowConductor, S: tuple[int, ...], dt: float, N: int,
                    pos_yaw: np.ndarray, targets: _Targets, parts: _Parts) -> None:
    """A conductor span: targets on the path (every ``subsample``-th sample, or its ends
    only), the cable group of its ``form`` and, with ``attitude_tol``, a level-attitude
    band."""
    sub = samples_in(k.t_a, k.t_b, dt, N, every=seg.subsample)
    for t in (sub if seg.track_points else (sub[0], sub[-1])):
        targets.add(t, pos_yaw[t, :3], k.heading, None)
    if seg.form == "line":
        parts.groups.append(cable_line(k.p_a, k.p_b, sub, name=k.label))
    elif seg.form == "plane":
        parts.groups.append(cable_plane(k.p_a, k.p_b, float(seg.tube), sub, name=k.label))
    else:
        parts.groups.append(cable_tube(k.p_a, k.p_b, float(seg.tube), sub, name=k.label))
    if seg.attitude_tol is not None:
        parts.groups.append(waypoint_hold(sub, (), (0.0, 0.0, k.heading),
                                          tol=float(seg.attitude_tol), position_labels=(),
                                          name=f"cable_attitude:{seg.name}"))
    parts.cables.append(CableSpec(k.label, S, k.p_a.copy(), k.p_b.copy(), float(seg.tube)))


def _compile_dock(k: _Knot, seg: Dock, S: tuple[int, ...], targets: _Targets,
                  parts: _Parts) -> None:
    """A dock: a target and the docking group (at rest at the point) at its instant."""
    targets.add(S[0], k.p_a, k.heading, k.attitude)
    att, att_labels = targets.yaw_part(k, seg.yaw is not None)
    parts.groups.append(docking(S[0], k.p_a, att, attitude_labels=att_labels, name=k.label))
    parts.docks.append(DockSpec(k.label, S[0], k.p_a.copy()))


def _compile_segments(knots: list[_Knot], dt: float, N: int, pos_yaw: np.ndarray,
                      targets: _Targets) -> _Parts:
    """Every checked segment's targets, groups and metrics items, in segment order."""
    parts = _Parts()
    for k in knots:
        seg = k.seg
        S = _segment_samples(k, dt, N)
        parts.samples[k.label] = S
        if isinstance(seg, Hold | Recharge):
            _compile_rest(k, seg, S, dt, N, targets, parts)
        elif isinstance(seg, Transition):
            _compile_transition(k, seg, S, targets, parts)
        elif isinstance(seg, FollowConductor):
            _compile_follow(k, seg, S, dt, N, pos_yaw, targets, parts)
        elif isinstance(seg, Dock):
            _compile_dock(k, seg, S, targets, parts)
    return parts


def compile_task(
    task: Task,
    dt: float,
    *,
    state_labels: Sequence[str] = EULER_STATE_LABELS,
    output_labels: Sequence[str] = ("x", "y", "z", "psi"),
    limits: VehicleLimits | QuadrotorParams | None = None,
) -> CompiledTask:
    """Check and compile ``task`` on the grid ``t_k = k dt``.

    Parameters
    ----------
    task : Task
    dt : float
        Sample time [s]; ``N = round(T / dt)``.
    state_labels : sequence of str
        Model state labels (order of ``nominal_states``); must contain
        ``x, y, z, dx, dy, dz``; ``psi``/``dpsi`` are filled when present.
    output_labels : sequence of str
        Model output labels (channels of the reference). Targets are set for those among
        ``x, y, z, psi, phi, theta, dx, dy, dz, dpsi``.
    limits : VehicleLimits or QuadrotorParams, optional
        Reachability limits; default ``VehicleLimits.from_params()`` (Hummingbird).

    Returns
    -------
    CompiledTask

    Raises
    ------
    TaskError
        Listing every problem found, each naming its segment.
    LabelError
        If ``state_labels`` lacks a position or velocity label.
    """
    state_labels = tuple(state_labels)
    output_labels = tuple(output_labels)
    label_indices("state", state_labels, _POS + _VEL)
    lim = _resolve_limits(limits)
    problems, knots, N = _check(task, dt, lim)
    if problems:
        raise TaskError(problems)
    T, dt = float(task.T), float(dt)
    time = np.arange(N) * dt
    pos_yaw, vel_rate, acc = evaluate_path(_path(knots, task, T), time)
    X = _nominal_states(state_labels, pos_yaw, vel_rate)
    Y = _nominal_outputs(X, state_labels, output_labels)
    targets = _Targets(output_labels, set(state_labels) | set(output_labels), vel_rate)
    parts = _compile_segments(knots, dt, N, pos_yaw, targets)
    spec = MetricsSpec(N, tuple(parts.waypoints), tuple(parts.cables), tuple(parts.docks))
    return CompiledTask(
        task=task, dt=dt, N=N, time=time, state_labels=state_labels,
        output_labels=output_labels, nominal_states=X, nominal_outputs=Y,
        nominal_acceleration=acc[:, :3], reference=targets.reference(N),
        constraints=parts.groups, metrics_spec=spec, segment_samples=parts.samples,
        yaw={k.label: float(k.heading) for k in knots},
    )
