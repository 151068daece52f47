"""A MAVLink link to a PX4 vehicle (SITL or real): what a ground station does, no more.

:class:`Px4Link` connects (pymavlink), waits for PX4's heartbeat, sends a ground-station
heartbeat once a second, keeps the vehicle's state from its messages (armed, mode, local
position, the vehicle's clock, PX4's status texts) and sends commands with
their acknowledgement, parameters, and offboard setpoints (``SET_POSITION_TARGET_LOCAL_NED``,
NED, metres). The vehicle's clock is the ``time_boot_ms`` of its own messages: a flight
paced by it is the same flight at any simulated-time speed-up.

Every failure is a :class:`~.sitl.SitlError` whose message names the endpoint, the command
and PX4's own words (its last status texts).
"""

from __future__ import annotations

import math
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from ....errors import ValueRangeError
from .sitl import SitlError

__all__ = ["Px4Link", "LinkLost", "VehicleState", "PX4_OFFBOARD_MODE", "SETPOINT_TYPE_MASK",
           "UNUSED_STREAMS", "mavlink_module"]

#: PX4's custom main mode number of offboard control
PX4_OFFBOARD_MODE = 6
#: SET_POSITION_TARGET_LOCAL_NED type mask: position, velocity, acceleration and yaw used,
#: yaw rate ignored (bit 11), acceleration as acceleration, not force (bit 9 clear)
SETPOINT_TYPE_MASK = 2048
#: message ids a flight does not read: HIGHRES_IMU, ATTITUDE_QUATERNION,
#: GLOBAL_POSITION_INT, ODOMETRY, ALTITUDE, DISTANCE_SENSOR, ATTITUDE_TARGET,
#: POSITION_TARGET_LOCAL_NED, SERVO_OUTPUT_RAW, VFR_HUD, GPS_RAW_INT, SCALED_PRESSURE
UNUSED_STREAMS = (105, 31, 33, 331, 141, 132, 83, 85, 36, 74, 24, 29)


def mavlink_module() -> Any:
    """pymavlink's ``mavutil``, or a one-line error saying how to install it."""
    try:
        from pymavlink import mavutil
    except ImportError:  # pragma: no cover - depends on the environment
        raise ValueRangeError("flying PX4 needs pymavlink: pip install 'ilc_opt[px4]'"
                              ) from None
    return mavutil


def _three(v: ArrayLike) -> list[float]:
    return [float(a) for a in np.asarray(v, dtype=float).reshape(3)]


class LinkLost(SitlError):
    """No message from PX4 for the link's timeout (the vehicle's own failsafe has it)."""


@dataclass
class VehicleState:
    """What the link knows of the vehicle, from its latest messages.

    ``time_ms`` is the vehicle's clock (``time_boot_ms`` of its latest timed message),
    ``position``/``velocity`` its estimate (``LOCAL_POSITION_NED``), ``status`` its last
    status texts (newest last).
    """

    time_ms: int = -1
    armed: bool = False
    custom_mode: int = 0
    position: np.ndarray | None = None
    velocity: np.ndarray | None = None
    status: deque[str] = field(default_factory=lambda: deque(maxlen=8))
    last_message_wall: float = 0.0

    @property
    def main_mode(self) -> int:
        """PX4's custom main mode (6: offboard)."""
        return (self.custom_mode >> 16) & 0xFF


class Px4Link:
    """A ground-station link to PX4 (see the module docstring).

    Parameters
    ----------
    url : pymavlink connection string, e.g. ``udpin:127.0.0.1:14540`` (SITL's API link) or
        ``udpin:0.0.0.0:14550`` / a serial device of a real vehicle.
    heartbeat_timeout : seconds (wall) to wait for PX4's first heartbeat.
    link_timeout : seconds (wall) without any message after which the link counts as lost.

    Raises
    ------
    SitlError
        No heartbeat within ``heartbeat_timeout`` (the endpoint named).
    """

    def __init__(self, url: str, *, heartbeat_timeout: float = 30.0,
                 link_timeout: float = 3.0) -> None:
        mavutil = mavlink_module()
        self.url = url
        self.link_timeout = float(link_timeout)
        self.mavlink = mavutil.mavlink
        try:
            self._m = mavutil.mavlink_connection(url, source_system=255, source_component=190)
        except Exception as exc:  # pymavlink raises OSError and plain exceptions
            raise SitlError(f"MAVLink {url}: cannot open ({exc})") from None
        self.state = VehicleState()
        self._last_gcs = 0.0
        self._acks: list[Any] = []
        self._params: dict[str, float] = {}
        self._last_setpoint_ms = -1
        #: vehicle time [ms] between the last two setpoints sent
        self.setpoint_gap_ms = 0
        self._handlers: list[Callable[[Any], None]] = []
        end = time.monotonic() + heartbeat_timeout
        while time.monotonic() < end:
            self._send_gcs_heartbeat()
            msg = self._m.recv_match(type="HEARTBEAT", blocking=True, timeout=0.5)
            if msg is not None and msg.get_srcComponent() == 1 and msg.type != 6:
                self.target = (msg.get_srcSystem(), 1)
                self._on(msg)
                return
        self.close()
        raise SitlError(f"MAVLink {url}: no heartbeat from PX4 within {heartbeat_timeout:g} s "
                        "(is the vehicle on, and the endpoint right?)")

    # ----------------------------------------------------------------- receiving
    def add_handler(self, handler: Callable[[Any], None]) -> None:
        """Call ``handler(msg)`` on every message received from now on."""
        self._handlers.append(handler)

    def _send_gcs_heartbeat(self) -> None:
        now = time.monotonic()
        if now - self._last_gcs >= 1.0:
            self._m.mav.heartbeat_send(6, 8, 0, 0, 0)  # MAV_TYPE_GCS, MAV_AUTOPILOT_INVALID
            self._last_gcs = now

    def _on(self, msg: Any) -> None:
        st = self.state
        kind = msg.get_type()
        st.last_message_wall = time.monotonic()
        if kind == "BAD_DATA":
            return
        tb = getattr(msg, "time_boot_ms", None)
        if tb is not None and kind in ("ATTITUDE", "LOCAL_POSITION_NED", "SYSTEM_TIME"):
            st.time_ms = max(st.time_ms, int(tb))
        if kind == "HEARTBEAT" and msg.get_srcComponent() == 1:
            st.armed = bool(msg.base_mode & 128)  # MAV_MODE_FLAG_SAFETY_ARMED
            st.custom_mode = int(msg.custom_mode)
        elif kind == "LOCAL_POSITION_NED":
            st.position = np.array([msg.x, msg.y, msg.z])
            st.velocity = np.array([msg.vx, msg.vy, msg.vz])
        elif kind == "STATUSTEXT":
            st.status.append(str(msg.text))
        elif kind == "COMMAND_ACK":
            self._acks.append(msg)
        elif kind == "PARAM_VALUE":
            self._params[str(msg.param_id)] = float(msg.param_value)
        for h in self._handlers:
            h(msg)

    def pump(self, wait: float = 0.0, budget: float = 0.005) -> None:
        """Handle the messages waiting (blocking up to ``wait`` s for the first one) for at
        most ``budget`` s of wall time, send the ground-station heartbeat when due; a silent
        link raises. The budget keeps the caller's own sending going when messages arrive
        faster than they are handled (a simulator at a speed-up on a loaded machine: an
        unbounded drain once starved the setpoint stream for 4 s of vehicle time)."""
        self._send_gcs_heartbeat()
        msg = self._m.recv_match(blocking=wait > 0, timeout=wait if wait > 0 else None)
        end = time.monotonic() + budget
        while msg is not None:
            self._on(msg)
            if time.monotonic() > end:
                break
            msg = self._m.recv_match(blocking=False)
        if time.monotonic() - self.state.last_message_wall > self.link_timeout:
            raise LinkLost(f"MAVLink {self.url}: link lost (no message for "
                           f"{self.link_timeout:g} s)")

    def wait_vehicle_time(self, time_ms: float, *, wall_timeout: float = 10.0) -> None:
        """Pump until the vehicle's clock reaches ``time_ms``."""
        end = time.monotonic() + wall_timeout
        while self.state.time_ms < time_ms:
            if time.monotonic() > end:
                raise SitlError(f"MAVLink {self.url}: the vehicle clock stands at "
                                f"{self.state.time_ms} ms (waited for {time_ms:.0f} ms)")
            self.pump(0.002)

    def status_text(self) -> str:
        """PX4's last status texts, joined (for error messages)."""
        return " | ".join(self.state.status) or "no status text from PX4"

    # ------------------------------------------------------------------- sending
    def command(self, command: int, *params: float, timeout: float = 3.0,
                keep_alive: Callable[[], None] | None = None) -> int | None:
        """Send ``COMMAND_LONG`` and return PX4's result (0 accepted), None without an
        acknowledgement within ``timeout`` s; ``keep_alive`` runs while waiting (e.g. the
        setpoint stream offboard mode needs)."""
        p = [float(v) for v in params] + [0.0] * (7 - len(params))
        self._acks.clear()
        self._m.mav.command_long_send(*self.target, command, 0, *p)
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if keep_alive is not None:
                keep_alive()
            self.pump(0.01)
            for ack in self._acks:
                if ack.command == command:
                    return int(ack.result)
        return None

    def set_message_interval(self, message_id: int, rate_hz: float) -> int | None:
        """Ask PX4 to stream a message at ``rate_hz`` on this link (0: not at all)."""
        interval = 1e6 / rate_hz if rate_hz > 0 else -1  # -1: MAVLink's "disable"
        return self.command(511, message_id, interval)  # MAV_CMD_SET_MESSAGE_INTERVAL

    def quiet(self) -> None:
        """Stop the streams a flight does not use (:data:`UNUSED_STREAMS`): PX4's
        offboard link sends about 500 messages per second of vehicle time, which at a
        speed-up outruns the handling of what is needed."""
        for mid in UNUSED_STREAMS:
            self.set_message_interval(mid, 0.0)

    def set_param(self, name: str, value: float, *, integer: bool = False,
                  timeout: float = 3.0) -> None:
        """Set PX4 parameter ``name`` and wait for PX4 to echo it.

        Raises
        ------
        SitlError
            If PX4 does not confirm the value (an unknown name, a refused value).
        """
        if integer:  # MAVLink carries an INT32 parameter's bytes in the float field
            wire = float(np.array([int(value)], dtype=np.int32).view(np.float32)[0])
            kind = 6  # MAV_PARAM_TYPE_INT32
        else:
            wire, kind = float(value), 9  # MAV_PARAM_TYPE_REAL32
        self._params.pop(name, None)
        self._m.mav.param_set_send(*self.target, name.encode(), wire, kind)
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            self.pump(0.01)
            got = self._params.get(name)
            if got is not None and (got == wire or math.isclose(got, wire, rel_tol=1e-6)):
                return
        raise SitlError(f"PX4 parameter {name}={value}: not confirmed by the vehicle "
                        f"({self.status_text()})")

    def send_setpoint(self, position: ArrayLike, velocity: ArrayLike,
                      acceleration: ArrayLike, yaw: float) -> None:
        """One offboard setpoint (NED position [m], velocity [m/s], acceleration feed-forward
        [m/s^2], yaw [rad]) as ``SET_POSITION_TARGET_LOCAL_NED``; :attr:`setpoint_gap_ms`
        is the vehicle time since the previous one."""
        now = self.state.time_ms
        self.setpoint_gap_ms = now - self._last_setpoint_ms if self._last_setpoint_ms >= 0 else 0
        self._last_setpoint_ms = now
        self._m.mav.set_position_target_local_ned_send(
            max(self.state.time_ms, 0) & 0xFFFFFFFF, *self.target, 1,  # MAV_FRAME_LOCAL_NED
            SETPOINT_TYPE_MASK, *_three(position), *_three(velocity), *_three(acceleration),
            float(yaw), 0.0)

    def send_odometry(self, time_us: int, position: ArrayLike, quaternion: ArrayLike,
                      velocity: ArrayLike, position_variance: float,
                      velocity_variance: float) -> None:
        """An external position, attitude and velocity fix (``ODOMETRY``, pose and
        velocity in the local NED frame, the attitude quaternion ``w, x, y, z`` of the body
        FRD frame, as a vision or motion-capture system sends it; PX4 fuses it as vision
        only with the estimator type VISION) with the given variances [m^2],
        [m^2/s^2]."""
        pose = [0.0] * 21
        for i in (0, 6, 11):  # the upper triangle's x, y, z diagonal entries
            pose[i] = float(position_variance)
        for i in (15, 18, 20):
            pose[i] = 1e-4
        twist = [0.0] * 21
        for i in (0, 6, 11):
            twist[i] = float(velocity_variance)
        q = [float(a) for a in np.asarray(quaternion, dtype=float).reshape(4)]
        self._m.mav.odometry_send(int(time_us), 1, 1, *_three(position), q,  # LOCAL_NED
                                  *_three(velocity), float("nan"), float("nan"),
                                  float("nan"), pose, twist, 0, 2)  # MAV_ESTIMATOR_TYPE_VISION

    def close(self) -> None:
        """Close the connection."""
        try:
            self._m.close()
        except Exception:  # pragma: no cover - closing a dead socket
            pass
