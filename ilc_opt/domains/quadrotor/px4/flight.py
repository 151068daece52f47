"""One PX4 flight of a trial: take off, settle at the start, stream, land.

:func:`fly_setpoints` flies a :class:`FlightPlan` over a :class:`~.link.Px4Link`:

1. PX4 parameters are set (a weaker vehicle, the positioning source);
2. the setpoint stream starts before offboard mode (PX4 refuses offboard without one),
   then offboard mode and arming are asked for until PX4 accepts (its preflight checks
   may need a few seconds after boot), quoting PX4's status text when it keeps refusing;
3. the vehicle climbs straight up to the start altitude, moves to the start at
   ``transfer_speed`` and settles there: position within ``SettleCriterion.position_tol``
   and speed within ``speed_tol`` for ``hold_s`` seconds of vehicle time;
4. the trial's setpoints are streamed **paced by the vehicle's clock**: sample ``k`` is
   sent as soon as the vehicle's time reaches ``t0 + k dt`` (``t0`` = its time at sample 0),
   so a simulated-time speed-up changes nothing but wall time;
5. the last setpoint's position is held for ``tail_s`` seconds, then PX4 lands and disarms.

The vehicle time of sample 0 (microseconds since PX4's boot, the clock of its ULog) is in
the returned :class:`FlightRecord`, so the flight log is cut onto the trial's grid exactly.
"""

from __future__ import annotations

import time
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from ....errors import ShapeError
from .link import PX4_OFFBOARD_MODE, Px4Link
from .sitl import SitlError

__all__ = ["FlightPlan", "SettleCriterion", "FlightRecord", "fly_setpoints", "SitlStall",
           "FlightAborted"]


class FlightAborted(SitlError):
    """The flight ended before its trial could be flown as planned (PX4 left offboard mode
    during take-off or settling, the stream stalled); flying it again may succeed."""


class SitlStall(FlightAborted):
    """The setpoint stream fell behind the simulated vehicle's clock (a starved process: a
    simulator does not wait for its ground station)."""


@dataclass(frozen=True)
class FlightPlan:
    """The setpoints of one trial.

    Parameters
    ----------
    setpoints : ``(N, 10)`` per sample ``[x, y, z, vx, vy, vz, ax, ay, az, yaw]`` (NED,
        metres, seconds, radians), each held for ``dt`` seconds.
    dt : sample time [s].
    start : ``(3,)`` start position (NED) the vehicle settles at before sample 0.
    start_yaw : heading at the start [rad].
    """

    setpoints: np.ndarray
    dt: float
    start: np.ndarray
    start_yaw: float = 0.0

    def __post_init__(self) -> None:
        sp = np.asarray(self.setpoints, dtype=float)
        if sp.ndim != 2 or sp.shape[1] != 10 or sp.shape[0] < 1:
            raise ShapeError(f"flight plan: setpoints of shape {sp.shape}, expected (N, 10)")
        if not np.all(np.isfinite(sp)):
            k = int(np.argmax(~np.all(np.isfinite(sp), axis=1)))
            raise ShapeError(f"flight plan: setpoint {k} is not finite")
        object.__setattr__(self, "setpoints", sp)
        object.__setattr__(self, "start", np.asarray(self.start, dtype=float).reshape(3))

    @property
    def N(self) -> int:
        """Number of samples."""
        return int(self.setpoints.shape[0])


@dataclass(frozen=True)
class SettleCriterion:
    """When the vehicle counts as settled at the start: within ``position_tol`` [m] of
    it and below ``speed_tol`` [m/s] for ``hold_s`` [s] of vehicle time, at most
    ``timeout_s`` [s] of vehicle time after reaching the start altitude."""

    position_tol: float = 0.3
    speed_tol: float = 0.3
    hold_s: float = 1.0
    timeout_s: float = 60.0


@dataclass(frozen=True)
class FlightRecord:
    """What a flight reports besides its log: the vehicle time of sample 0 and of the
    last sample [us since PX4's boot], the wall time of the whole flight and of the trial
    [s], the settle time [s of vehicle time], the latest a setpoint was sent after it was
    due [s of vehicle time; the clock's messages arrive every 10 ms] and PX4's status
    texts."""

    t0_us: int
    t_end_us: int
    wall_s: float
    trial_wall_s: float
    settle_s: float
    late_max_s: float
    status: tuple[str, ...]


#: the longest gap [s of vehicle time] between two setpoints before the trial; PX4 counts
#: offboard control as lost after COM_OF_LOSS_T (4 s in the SITL build's parameters)
MAX_SETPOINT_GAP_S = 0.5


def _hold_stream(link: Px4Link, position: np.ndarray, velocity: ArrayLike, yaw: float,
                 phase: str) -> None:
    """Send one setpoint of a phase before the trial; a stream that stalled for longer
    than :data:`MAX_SETPOINT_GAP_S` would lose offboard mode: :class:`SitlStall`."""
    link.send_setpoint(position, velocity, (0.0, 0.0, 0.0), yaw)
    if link.setpoint_gap_ms > MAX_SETPOINT_GAP_S * 1000:
        raise SitlStall(f"the setpoint stream stalled for {link.setpoint_gap_ms / 1000:.2f} s "
                        f"of vehicle time during {phase} (this process was not scheduled in "
                        "time; fly SITL at a lower speed-up, or on a less loaded machine)")


def _offboard_and_arm(link: Px4Link, hold: np.ndarray, yaw: float, attempts: int) -> None:
    zero = (0.0, 0.0, 0.0)

    def stream() -> None:
        link.send_setpoint(hold, zero, zero, yaw)

    t_end = link.state.time_ms + 1000
    while link.state.time_ms < t_end:  # a second of setpoints before asking for offboard
        stream()
        link.pump(0.02)
    mode = arm = None
    for _ in range(attempts):
        mode = link.command(176, 1, PX4_OFFBOARD_MODE, keep_alive=stream)  # DO_SET_MODE
        arm = link.command(400, 1, keep_alive=stream)  # COMPONENT_ARM_DISARM
        if mode == 0 and arm == 0:  # accepted: wait for the heartbeat to say so
            end = time.monotonic() + 5.0
            while time.monotonic() < end:
                stream()
                link.pump(0.02)
                if link.state.armed and link.state.main_mode == PX4_OFFBOARD_MODE:
                    return
        end = time.monotonic() + 0.5
        while time.monotonic() < end:
            stream()
            link.pump(0.02)
    raise SitlError(f"PX4 refused offboard mode (result {mode}) or arming (result {arm}) "
                    f"after {attempts} attempts: {link.status_text()}")


def _fly_to(link: Px4Link, target: np.ndarray, yaw: float, speed: float) -> None:
    """Stream a straight line from the current position to ``target`` at ``speed``."""
    assert link.state.position is not None
    start = link.state.position.copy()
    dist = float(np.linalg.norm(target - start))
    duration = dist / speed
    direction = (target - start) / dist if dist > 1e-6 else np.zeros(3)
    t0 = link.state.time_ms
    while True:
        s = (link.state.time_ms - t0) / 1000.0
        if s >= duration:
            break
        _hold_stream(link, start + direction * speed * s, direction * speed, yaw,
                     "the move to the start")
        link.pump(0.01)


def _settle(link: Px4Link, target: np.ndarray, yaw: float, crit: SettleCriterion) -> float:
    t0 = link.state.time_ms
    since: int | None = None
    while True:
        _hold_stream(link, target, (0.0, 0.0, 0.0), yaw, "settling")
        link.pump(0.01)
        st = link.state
        assert st.position is not None and st.velocity is not None
        ok = (np.linalg.norm(st.position - target) <= crit.position_tol
              and np.linalg.norm(st.velocity) <= crit.speed_tol)
        if ok:
            since = st.time_ms if since is None else since
            if st.time_ms - since >= crit.hold_s * 1000:
                return (st.time_ms - t0) / 1000.0
        else:
            since = None
        if st.time_ms - t0 > crit.timeout_s * 1000:
            raise SitlError(
                f"PX4 did not settle at the start {np.round(target, 2).tolist()} within "
                f"{crit.timeout_s:g} s (at {np.round(st.position, 2).tolist()}, speed "
                f"{np.linalg.norm(st.velocity):.2f} m/s): {link.status_text()}")


def fly_setpoints(link: Px4Link, plan: FlightPlan, *,
                  params: Mapping[str, float | int] | None = None,
                  settle: SettleCriterion | None = None, transfer_speed: float = 1.0,
                  tail_s: float = 1.0, arm_attempts: int = 40,
                  land_timeout_s: float = 60.0, max_late_s: float = 0.1,
                  wait_s: float = 0.0) -> FlightRecord:
    """Fly ``plan`` on the vehicle behind ``link`` (see the module docstring).

    Parameters
    ----------
    link : a connected :class:`~.link.Px4Link`.
    plan : the trial's setpoints.
    params : PX4 parameters set before arming (an ``int`` value as an INT32 parameter).
    settle : when the vehicle counts as settled at the start.
    transfer_speed : speed [m/s] of the move from above the take-off point to the start.
    tail_s : seconds the last setpoint's position is held before landing.
    arm_attempts : offboard + arm requests before giving up.
    land_timeout_s : vehicle seconds to wait for PX4 to land and disarm.
    max_late_s : a setpoint sent this many vehicle seconds after it was due ends the trial
        (:class:`SitlStall`): the trial would not be the one planned (a stall of 0.45 s on
        a loaded machine doubled a trial's error; the vehicle clock's messages come every
        10 ms, so 0.1 s is five samples).
    wait_s : vehicle seconds to hold at the start once settled, before sample 0 (a
        simulator whose noise is a fixed function of its clock flies a new noise
        realisation when the trial starts at another moment of it).

    Raises
    ------
    SitlError
        Offboard or arming refused (PX4's status text quoted), no settling, link lost,
        no landing.
    SitlStall
        The setpoint stream fell behind the vehicle's clock.
    """
    wall0 = time.monotonic()
    settle = settle or SettleCriterion()
    for name, value in (params or {}).items():
        link.set_param(name, value, integer=isinstance(value, int))
    link.quiet()
    link.set_message_interval(32, 50.0)   # LOCAL_POSITION_NED
    link.set_message_interval(30, 100.0)  # ATTITUDE: the pacing clock
    end = time.monotonic() + 30.0
    while link.state.position is None:
        if time.monotonic() > end:
            raise SitlError(f"PX4 sent no local position within 30 s: {link.status_text()}")
        link.pump(0.05)
    here = link.state.position.copy()
    climb = np.array([here[0], here[1], plan.start[2]])
    _offboard_and_arm(link, climb, plan.start_yaw, arm_attempts)
    t_climb = link.state.time_ms
    while abs(link.state.position[2] - plan.start[2]) > 0.3:
        _hold_stream(link, climb, (0.0, 0.0, 0.0), plan.start_yaw, "take-off")
        link.pump(0.01)
        if link.state.time_ms - t_climb > settle.timeout_s * 1000:
            raise SitlError(f"PX4 did not climb to {-plan.start[2]:.2f} m within "
                            f"{settle.timeout_s:g} s: {link.status_text()}")
        if link.state.main_mode != PX4_OFFBOARD_MODE:
            raise FlightAborted(f"PX4 left offboard mode during take-off: "
                                f"{link.status_text()}")
    _fly_to(link, plan.start, plan.start_yaw, transfer_speed)
    settle_s = _settle(link, plan.start, plan.start_yaw, settle)
    hold_until = link.state.time_ms + wait_s * 1000.0
    while link.state.time_ms < hold_until:
        _hold_stream(link, plan.start, (0.0, 0.0, 0.0), plan.start_yaw, "holding")
        link.pump(0.01)
    # the trial, paced by the vehicle's clock
    wall_trial = time.monotonic()
    t0 = link.state.time_ms
    dt_ms = plan.dt * 1000.0
    sp = plan.setpoints
    late_max = 0.0
    for k in range(plan.N):
        due = t0 + k * dt_ms
        link.wait_vehicle_time(due)
        late = link.state.time_ms - due
        late_max = max(late_max, late)
        if late > max_late_s * 1000:
            raise SitlStall(f"the setpoint stream fell {late / 1000:.2f} s behind the vehicle "
                            f"clock at sample {k} (this process was not scheduled in time; "
                            "fly SITL at a lower speed-up, or on a less loaded machine)")
        link.send_setpoint(sp[k, 0:3], sp[k, 3:6], sp[k, 6:9], sp[k, 9])
        if link.state.main_mode != PX4_OFFBOARD_MODE:
            raise SitlError(f"PX4 left offboard mode at sample {k} (main mode "
                            f"{link.state.main_mode}, armed {link.state.armed}, position "
                            f"{np.round(link.state.position, 2).tolist()}): "
                            f"{link.status_text()}")
    t_end = t0 + plan.N * dt_ms
    link.wait_vehicle_time(t_end)
    trial_wall = time.monotonic() - wall_trial
    hold_until = link.state.time_ms + tail_s * 1000
    while link.state.time_ms < hold_until:
        link.send_setpoint(sp[-1, 0:3], (0, 0, 0), (0, 0, 0), sp[-1, 9])
        link.pump(0.01)
    if link.command(21) != 0:  # MAV_CMD_NAV_LAND
        raise SitlError(f"PX4 refused to land: {link.status_text()}")
    t_land = link.state.time_ms
    while link.state.armed:
        link.pump(0.05)
        if link.state.time_ms - t_land > land_timeout_s * 1000:
            raise SitlError(f"PX4 did not land and disarm within {land_timeout_s:g} s: "
                            f"{link.status_text()}")
    return FlightRecord(t0_us=int(t0 * 1000), t_end_us=int(t_end * 1000),
                        wall_s=time.monotonic() - wall0, trial_wall_s=trial_wall,
                        settle_s=settle_s, late_max_s=late_max / 1000.0,
                        status=tuple(link.state.status))
