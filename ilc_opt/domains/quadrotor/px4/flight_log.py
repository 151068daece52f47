"""A PX4 flight log (ULog) cut onto a trial's grid.

:func:`read_flight_log` reads the ULog of one flight (pyulog, through
:func:`ilc_opt.logs.ulog.read_ulog_series`) and resamples, onto the grid
``t_k = t0 + k dt`` (``t0`` the vehicle time of sample 0, microseconds since PX4's boot,
the clock of its log), what a PX4 trial measures:

=========================================  ===============================================
PX4 topic.field                            :class:`FlightLog` field
=========================================  ===============================================
``vehicle_local_position.x, y, z``         ``position`` (EKF2's estimate, NED) [m]
``vehicle_local_position.vx, vy, vz``      ``velocity`` [m/s]
``vehicle_local_position.heading``         ``yaw`` [rad], unwrapped
``vehicle_local_position_groundtruth``     ``true_position``, ``true_velocity`` (SIH's
                                           truth; None in a real vehicle's log)
``vehicle_attitude_groundtruth.q``         ``true_euler`` (Z-Y-X) [rad]
``vehicle_attitude.q``                     ``euler`` (EKF2's attitude, Z-Y-X) [rad]
``vehicle_angular_velocity.xyz``           ``rates`` body rates FRD [rad/s]
``actuator_motors.control[0..3]``          ``motors`` PX4's normalised motor commands
                                           (after its allocator's clipping to [0, 1])
``vehicle_thrust_setpoint.xyz[2]``         ``thrust_sp`` (normalised, negative up)
``trajectory_setpoint``                    ``setpoints`` ``(N, 10)`` the setpoint PX4 used
                                           over each sample, held
``control_allocator_status``               ``unallocated`` ``(N, 4)`` thrust z and the
                                           torques PX4 could not allocate, held
=========================================  ===============================================

Estimates and truths are interpolated linearly at ``t_k``; commands and setpoints are the
last value at or before the middle of the sample (what acted over it). A topic a trial
needs and the log lacks is refused, naming the topic and the file.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ....errors import ValueRangeError
from ....logs.trial_log import Series, resample
from ....logs.ulog import read_ulog_series
from .preset import quat_to_euler

__all__ = ["FlightLog", "read_flight_log", "REQUIRED_TOPICS"]

#: topics every PX4 trial log must hold
REQUIRED_TOPICS = ("vehicle_local_position", "actuator_motors", "vehicle_attitude",
                   "vehicle_angular_velocity")


@dataclass(frozen=True)
class FlightLog:
    """One flight on the trial grid (see the module docstring); every array has ``N``
    rows; ``time`` [s] is the vehicle time of each sample."""

    path: Path
    time: np.ndarray
    position: np.ndarray
    velocity: np.ndarray
    yaw: np.ndarray
    euler: np.ndarray
    rates: np.ndarray
    motors: np.ndarray
    thrust_sp: np.ndarray
    setpoints: np.ndarray | None
    unallocated: np.ndarray | None
    true_position: np.ndarray | None
    true_velocity: np.ndarray | None
    true_euler: np.ndarray | None

    @property
    def N(self) -> int:
        """Number of samples."""
        return int(self.time.size)


def _unwrap_euler(e: np.ndarray) -> np.ndarray:
    e = e.copy()
    e[:, 2] = np.unwrap(e[:, 2])
    return e


def read_flight_log(path: str | Path, t0_us: int, N: int, dt: float) -> FlightLog:
    """The flight log ``path`` on the grid ``t0 + k dt``, ``k = 0..N-1`` (module docstring).

    Raises
    ------
    ValueRangeError
        The file cannot be read, lacks a needed topic (named with the file), or does not
        cover the trial.
    """
    path = Path(path)
    series = read_ulog_series(path)
    topics = {name.split(".", 1)[0] for name in series}
    missing = [t for t in REQUIRED_TOPICS if t not in topics]
    if missing:
        raise ValueRangeError(f"ULog {str(path)!r}: lacks the topic {missing[0]!r} a PX4 "
                              "trial needs")
    from pyulog import ULog  # read_ulog_series has checked that pyulog is there

    origin = int(ULog(str(path), message_name_filter_list=[]).start_timestamp)
    grid = (int(t0_us) - origin) * 1e-6 + np.arange(N) * dt
    mid = grid + 0.5 * dt
    tol = 0.25 * dt

    def get(name: str, method: str = "linear", at: np.ndarray = grid,
            max_gap: float = 10 * dt) -> np.ndarray:
        if name not in series:
            raise ValueRangeError(f"ULog {str(path)!r}: lacks {name!r}")
        return resample(series[name], at, method, tol, max_gap)[0]

    def has(topic: str) -> bool:
        return topic in topics

    def many(topic: str, fields: tuple[str, ...], method: str = "linear",
             at: np.ndarray = grid, max_gap: float = 10 * dt) -> np.ndarray:
        return np.column_stack([get(f"{topic}.{f}", method, at, max_gap) for f in fields])

    def euler_of(topic: str) -> np.ndarray:
        q = [series[f"{topic}.q[{i}]"] for i in range(4)]
        t = q[0].t
        e = _unwrap_euler(quat_to_euler(np.column_stack([s.v for s in q])))
        return np.column_stack([resample(Series(t, e[:, i], f"{topic}.q"), grid, "linear",
                                         tol, 10 * dt)[0] for i in range(3)])

    lp = "vehicle_local_position"
    heading = series[f"{lp}.heading"]
    yaw = resample(Series(heading.t, np.unwrap(heading.v), heading.source), grid, "linear",
                   tol, 10 * dt)[0]
    setpoints = unallocated = None
    slow = max(0.5, 10 * dt)  # logged at 5 Hz in PX4's default profile
    if has("trajectory_setpoint"):
        ts = "trajectory_setpoint"
        setpoints = many(ts, (*(f"position[{i}]" for i in range(3)),
                              *(f"velocity[{i}]" for i in range(3)),
                              *(f"acceleration[{i}]" for i in range(3)), "yaw"),
                         "zoh", mid, slow)
    if has("control_allocator_status"):
        unallocated = many("control_allocator_status",
                           ("unallocated_thrust[2]", *(f"unallocated_torque[{i}]"
                                                        for i in range(3))), "zoh", mid, slow)
    gt = "vehicle_local_position_groundtruth"
    truth = has(gt)
    return FlightLog(
        path=path, time=grid,
        position=many(lp, ("x", "y", "z")), velocity=many(lp, ("vx", "vy", "vz")), yaw=yaw,
        euler=euler_of("vehicle_attitude"),
        rates=many("vehicle_angular_velocity", ("xyz[0]", "xyz[1]", "xyz[2]")),
        motors=many("actuator_motors", tuple(f"control[{i}]" for i in range(4)), "zoh", mid),
        thrust_sp=(get("vehicle_thrust_setpoint.xyz[2]", "zoh", mid)
                   if has("vehicle_thrust_setpoint") else np.full(N, np.nan)),
        setpoints=setpoints, unallocated=unallocated,
        true_position=many(gt, ("x", "y", "z")) if truth else None,
        true_velocity=many(gt, ("vx", "vy", "vz")) if truth else None,
        true_euler=(euler_of("vehicle_attitude_groundtruth")
                    if has("vehicle_attitude_groundtruth") else None),
    )
