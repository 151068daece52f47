"""The PX4 topic preset: the usual PX4 uORB topics -> the quadrotor problem's labels.

PX4 and the toolkit's quadrotor model share their frames: world NED (x north, y east,
z down), body FRD (x forward, y right, z down), attitude as Z-Y-X Euler angles
(yaw psi, pitch theta, roll phi; body-to-world R = Rz(psi) Ry(theta) Rx(phi)), thrust
along -z_body. So positions and velocities map one to one:

=============================================  =========================================
PX4 field                                      label
=============================================  =========================================
``vehicle_local_position.x, y, z``             ``x, y, z`` [m, NED]
``vehicle_local_position.vx, vy, vz``          ``dx, dy, dz`` [m/s, NED]
``vehicle_attitude.q[0..3]`` (w, x, y, z)      ``phi, theta, psi`` [rad], Z-Y-X Euler angles
                                               of the FRD->NED rotation; psi unwrapped
``vehicle_angular_velocity.xyz[0..2]``         body rates p, q, r [rad/s, FRD]: the ``full``
                                               model's ``p, q, r``; for the ``euler`` model
                                               converted to its Euler-angle rates
                                               ``dphi, dtheta, dpsi`` (see below)
``actuator_outputs.output[0..3]``              rotor speeds ``omega1..4`` (extras) and the
                                               wrench signals ``U1..U4`` = A omega^2
=============================================  =========================================

The ``euler`` model's rate states are **Euler-angle rates**, not body rates; the exact
kinematics (body rates -> Euler-angle rates, Z-Y-X) are

    dphi   = p + sin(phi) tan(theta) q + cos(phi) tan(theta) r
    dtheta = cos(phi) q - sin(phi) r
    dpsi   = (sin(phi) q + cos(phi) r) / cos(theta)

evaluated at the angular-velocity stamps with the attitude interpolated there.

Rotor speeds: ``omega_i = omega_max (out_i - out_min) / (out_max - out_min)`` (PWM 1000..2000
by default; a linear ESC map, an assumption to replace with the vehicle's identified one).
PX4's quad-X numbering is motor 1 front-right, 2 rear-left, 3 front-left, 4 rear-right with
1, 2 spinning counter-clockwise seen from above; :func:`px4_quad_x_allocation` is its
allocation ``U = A omega^2`` with the toolkit's sign conventions.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from ....errors import LabelError
from ....io.logs.trial_log import Series
from ..vehicle import QuadrotorParams

__all__ = ["PX4Preset", "px4_preset", "quat_to_euler", "body_to_euler_rates",
           "angular_rate_series", "px4_quad_x_allocation", "topic_series"]


def quat_to_euler(q: np.ndarray) -> np.ndarray:
    """Z-Y-X Euler angles ``(n, 3)`` [phi, theta, psi] of unit quaternions ``(n, 4)``
    (w, x, y, z; Hamilton convention, body-to-world as PX4's ``vehicle_attitude.q``)."""
    q = np.asarray(q, dtype=float)
    q = q / np.linalg.norm(q, axis=1, keepdims=True)
    w, x, y, z = q.T
    phi = np.arctan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    theta = np.arcsin(np.clip(2 * (w * y - z * x), -1.0, 1.0))
    psi = np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return np.stack([phi, theta, psi], axis=1)


def body_to_euler_rates(phi: np.ndarray, theta: np.ndarray, pqr: np.ndarray) -> np.ndarray:
    """Euler-angle rates ``(n, 3)`` from body rates ``pqr`` ``(n, 3)`` (module docstring)."""
    p, q, r = np.asarray(pqr, dtype=float).T
    sp, cp, tt, ct = np.sin(phi), np.cos(phi), np.tan(theta), np.cos(theta)
    return np.stack([p + sp * tt * q + cp * tt * r, cp * q - sp * r, (sp * q + cp * r) / ct],
                    axis=1)


def angular_rate_series(
    rates: str, t: np.ndarray, pqr: np.ndarray, t_att: np.ndarray, eul: np.ndarray,
) -> tuple[tuple[str, str, str], np.ndarray]:
    """The rate labels and values a preset gives: the body rates ``p, q, r`` as logged
    (``rates="body"``) or, for the ``euler`` model, the Euler-angle rates ``dphi, dtheta,
    dpsi`` with the attitude ``eul`` (sampled at ``t_att``) interpolated to the rates'
    times ``t``."""
    if rates == "body":
        return ("p", "q", "r"), pqr
    phi, theta = (np.interp(t, t_att, eul[:, i]) for i in (0, 1))
    return ("dphi", "dtheta", "dpsi"), body_to_euler_rates(phi, theta, pqr)


def topic_series(series: dict[str, Series], name: str, preset: str) -> Series:
    """The log's series ``name``; LabelError naming the ``preset`` and the topics present."""
    if name not in series:
        raise LabelError(f"{preset}: the log has no {name!r} (topics present: "
                         f"{sorted({k.split('.')[0] for k in series})})")
    return series[name]


def px4_quad_x_allocation(params: QuadrotorParams | None = None) -> np.ndarray:
    """Allocation ``U = A omega^2`` of PX4's quad-X numbering with arm length ``params.l``
    (rotors at 45 degrees), thrust coefficient b and yaw-moment coefficient d.

    Roll torque of a rotor at body (x_i, y_i) is ``-y_i b``, pitch ``x_i b``; a rotor
    spinning counter-clockwise seen from above gives a positive (NED) yaw reaction ``+d``.
    """
    P = params or QuadrotorParams()
    a = P.l / np.sqrt(2.0)
    pos = np.array([[a, a], [-a, -a], [a, -a], [-a, a]])  # front-right, rear-left, ...
    spin = np.array([1.0, 1.0, -1.0, -1.0])                 # CCW, CCW, CW, CW
    return np.vstack([np.full(4, P.b), -pos[:, 1] * P.b, pos[:, 0] * P.b, spin * P.d])


def _get(series: dict[str, Series], name: str) -> Series:
    return topic_series(series, name, "PX4 preset")


@dataclass(frozen=True)
class PX4Preset:
    """Derive the quadrotor labels from PX4 topics (see the module docstring).

    Parameters
    ----------
    rates : ``"euler"`` (the ``euler`` model: Euler-angle rates ``dphi, dtheta, dpsi``) or
        ``"body"`` (the ``full`` model: ``p, q, r``).
    allocation : ``(4, 4)`` allocation ``U = A omega^2`` of the logged motor order
        (default :func:`px4_quad_x_allocation` of the Hummingbird).
    omega_max : rotor speed at ``out_max`` [rad/s]; ``out_min, out_max``: output range.
    motors : whether to derive rotor speeds and ``U1..U4`` from ``actuator_outputs``.
    """

    rates: str = "euler"
    allocation: np.ndarray | None = None
    omega_max: float = 700.0
    out_min: float = 1000.0
    out_max: float = 2000.0
    motors: bool = True

    @property
    def extras(self) -> tuple[str, ...]:
        """Derived plant-side signals kept in the trial's extras."""
        return ("omega1", "omega2", "omega3", "omega4") if self.motors else ()

    def __call__(self, series: dict[str, Series]) -> dict[str, Series]:
        out: dict[str, Series] = {}
        lp = "vehicle_local_position"
        for lab, f in (("x", "x"), ("y", "y"), ("z", "z"), ("dx", "vx"), ("dy", "vy"),
                       ("dz", "vz")):
            s = _get(series, f"{lp}.{f}")
            out[lab] = Series(s.t, s.v, s.source)
        qs = [_get(series, f"vehicle_attitude.q[{i}]") for i in range(4)]
        eul = quat_to_euler(np.stack([s.v for s in qs], axis=1))
        eul[:, 2] = np.unwrap(eul[:, 2])
        ta = qs[0].t
        for i, lab in enumerate(("phi", "theta", "psi")):
            out[lab] = Series(ta, eul[:, i], f"vehicle_attitude.q -> {lab}")
        ws = [_get(series, f"vehicle_angular_velocity.xyz[{i}]") for i in range(3)]
        tw, pqr = ws[0].t, np.stack([s.v for s in ws], axis=1)
        names, vals = angular_rate_series(self.rates, tw, pqr, ta, eul)
        for i, lab in enumerate(names):
            out[lab] = Series(tw, vals[:, i], f"vehicle_angular_velocity.xyz -> {lab}")
        if self.motors:
            outs = [_get(series, f"actuator_outputs.output[{i}]") for i in range(4)]
            om = self.omega_max * (np.stack([s.v for s in outs], axis=1) - self.out_min) / (
                self.out_max - self.out_min)
            A = px4_quad_x_allocation() if self.allocation is None else np.asarray(
                self.allocation, float)
            U = (om ** 2) @ A.T
            for i in range(4):
                out[f"omega{i + 1}"] = Series(outs[i].t, om[:, i], f"actuator_outputs -> "
                                              f"omega{i + 1}")
                out[f"U{i + 1}"] = Series(outs[i].t, U[:, i], f"actuator_outputs -> U{i + 1}")
        return out



def px4_preset(layout: Any) -> PX4Preset:
    """The PX4 preset for a problem's trial layout: body rates ``p, q, r`` when the model
    has them as states, Euler-angle rates otherwise."""
    return PX4Preset(rates="body" if "p" in layout.state_labels else "euler")
