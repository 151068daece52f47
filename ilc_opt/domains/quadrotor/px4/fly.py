"""Fly a learned input on any PX4 vehicle over MAVLink: ``ilc-opt fly``.

:func:`check_setpoints` runs the checks a pilot expects before take-off on the setpoints
``ref + v`` an input file asks PX4 to fly (:class:`FlightCheck`):

* every value finite, one row per sample of the problem's trial;
* the setpoint's position within ``corridor`` metres of the task's nominal path at every
  sample (the airspace the task was planned in), and at least ``min_altitude`` metres
  above the take-off point;
* PX4's own limits on setpoints (the problem's groups on the setpoint signals:
  ``MPC_XY_VEL_MAX``, ``MPC_Z_VEL_MAX_UP/DN``, ``MPC_ACC_HOR_MAX``), evaluated exactly
  (a setpoint is a function of the input alone).

:func:`fly_input` prints what will be flown (``--dry-run`` stops there), then flies it with
:func:`~.flight.fly_setpoints`: take-off, settle at the start, the setpoints paced by the
vehicle's clock, landing. A lost link ends the flight at once: this program stops sending,
and PX4's own offboard-loss failsafe (``COM_OF_LOSS_T``, ``COM_OBL_RC_ACT``) takes over.
The vehicle time of sample 0 and the input flown are written as a flight record
(:mod:`ilc_opt.io.logs.flight_record`), with which ``ilc-opt update --trial FLIGHT.ulg
--flight RECORD --preset px4`` learns from the vehicle's ULog.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ....core.constraints import group_violation
from ....errors import ShapeError, ValueRangeError
from ....io.logs.flight_record import FlightRecordFile, write_flight_record
from .flight import FlightPlan, fly_setpoints
from .link import LinkLost, Px4Link
from .plant import SETPOINT_FIELDS, setpoints_of

__all__ = ["FlightCheck", "check_setpoints", "fly_input"]


@dataclass(frozen=True)
class FlightCheck:
    """The pre-flight checks of an input (see the module docstring): the largest distance
    of a setpoint from the nominal path [m], the lowest setpoint altitude [m], the largest
    horizontal and vertical setpoint speeds [m/s] and horizontal acceleration [m/s^2], and
    every failed check (empty: cleared to fly)."""

    setpoints: np.ndarray
    corridor_max: float
    altitude_min: float
    speed_xy_max: float
    speed_z_max: float
    accel_xy_max: float
    failures: tuple[str, ...]

    @property
    def ok(self) -> bool:
        """Whether every check passed."""
        return not self.failures


def check_setpoints(problem: Any, u: np.ndarray, *, corridor: float = 2.0,
                    min_altitude: float = 0.5) -> FlightCheck:
    """The pre-flight checks of the input ``u`` ``(N, 10)`` of a PX4 ``problem``."""
    model = problem.model
    N = problem.reference.N
    u = np.asarray(u, dtype=float)
    if u.shape != (N, model.nu):
        raise ShapeError(f"fly: the input has shape {u.shape}, the problem's trial needs "
                         f"({N}, {model.nu})")
    failures = []
    if not np.all(np.isfinite(u)):
        k = int(np.argmax(~np.all(np.isfinite(u), axis=1)))
        failures.append(f"sample {k} is not finite")
        u = np.nan_to_num(u)
    sp = setpoints_of(model, problem.model_exog, u)
    ref = setpoints_of(model, problem.model_exog, np.zeros_like(u))
    dev = np.linalg.norm(sp[:, :3] - ref[:, :3], axis=1)
    if dev.max() > corridor:
        k = int(np.argmax(dev))
        failures.append(f"sample {k} ({k * model.dt:.2f} s) is {dev[k]:.2f} m from the task's "
                        f"path (corridor {corridor:g} m)")
    altitude = -sp[:, 2]
    if altitude.min() < min_altitude:
        k = int(np.argmin(altitude))
        failures.append(f"sample {k} ({k * model.dt:.2f} s) is {altitude[k]:.2f} m above the "
                        f"take-off point (at least {min_altitude:g} m)")
    values = {f"sp_{f}": sp[:, i] for i, f in enumerate(SETPOINT_FIELDS)}
    for g in problem.constraints:
        if g.labels and all(lab in values for lab in g.labels):
            v = group_violation(g, values.__getitem__, N)
            if v > 1e-9:
                failures.append(f"{g.name} exceeded by {v:.3g} {g.unit}")
    return FlightCheck(
        setpoints=sp, corridor_max=float(dev.max()), altitude_min=float(altitude.min()),
        speed_xy_max=float(np.hypot(sp[:, 3], sp[:, 4]).max()),
        speed_z_max=float(np.abs(sp[:, 5]).max()),
        accel_xy_max=float(np.hypot(sp[:, 6], sp[:, 7]).max()), failures=tuple(failures))


def fly_input(problem: Any, u: np.ndarray, *, url: str, dry_run: bool = False,
              record: str | Path | None = None, corridor: float = 2.0,
              min_altitude: float = 0.5, heartbeat_timeout: float = 30.0,
              say: Callable[[str], None] = print) -> int:
    """Check, show and (unless ``dry_run``) fly the input ``u`` of a PX4 ``problem`` on
    the vehicle at ``url`` (module docstring); returns the exit status.

    Raises
    ------
    ValueRangeError
        A failed pre-flight check (every failure listed); nothing is sent.
    SitlError
        No heartbeat (the endpoint named), offboard or arming refused (PX4's words),
        link lost (PX4's failsafe has the vehicle).
    """
    chk = check_setpoints(problem, u, corridor=corridor, min_altitude=min_altitude)
    model = problem.model
    N, dt = u.shape[0], float(model.dt)
    start = chk.setpoints[0, :3]
    say(f"fly: {N} setpoints of {dt:g} s ({N * dt:.1f} s) after settling at "
        f"{np.round(start, 2).tolist()} (NED, m), heading {chk.setpoints[0, 9]:.2f} rad")
    lo, hi = chk.setpoints[:, :3].min(axis=0), chk.setpoints[:, :3].max(axis=0)
    say(f"  box north {lo[0]:.2f}..{hi[0]:.2f}, east {lo[1]:.2f}..{hi[1]:.2f}, altitude "
        f"{-hi[2]:.2f}..{-lo[2]:.2f} m; at most {chk.corridor_max:.2f} m from the task's path")
    say(f"  setpoint speed up to {chk.speed_xy_max:.2f} m/s horizontal, "
        f"{chk.speed_z_max:.2f} m/s vertical; acceleration up to {chk.accel_xy_max:.2f} m/s^2")
    if not chk.ok:
        raise ValueRangeError("fly: refused before take-off: " + "; ".join(chk.failures))
    say("  pre-flight checks passed")
    if dry_run:
        say(f"dry run: nothing sent to {url}")
        return 0
    link = Px4Link(url, heartbeat_timeout=heartbeat_timeout)
    try:
        flown = fly_setpoints(link, FlightPlan(chk.setpoints, dt, start,
                                               float(chk.setpoints[0, 9])))
    except LinkLost as exc:
        raise LinkLost(f"{exc}; stopped sending: PX4's offboard-loss failsafe has the "
                       "vehicle") from None
    finally:
        link.close()
    say(f"flown: sample 0 at vehicle time {flown.t0_us} us; {flown.wall_s:.1f} s in all")
    if record is not None:
        path = Path(record)
        write_flight_record(path, FlightRecordFile(
            t0_us=flown.t0_us, input=f"{path.stem}_input.csv", wall_s=flown.wall_s,
            trial_wall_s=flown.trial_wall_s, settle_s=flown.settle_s,
            late_max_s=flown.late_max_s), u, tuple(model.input_labels), dt)
        say(f"wrote {path}: learn from the vehicle's ULog with ilc-opt update PROBLEM "
            f"--trial FLIGHT.ulg --flight {path} --preset px4 --out NEXT.csv")
    return 0
