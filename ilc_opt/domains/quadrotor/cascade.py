"""Cascaded position PID of a quadrotor: position loop -> attitude and thrust setpoints ->
attitude PID (docs/theory/models.rst).

:class:`CascadedPID` is a feedback controller for :func:`ilc_opt.core.feedback.closed_loop` on
the ``euler`` and ``full`` quadrotor models (NED, states ``x, y, z, dx, dy, dz``, Euler
angles ``phi, theta, psi`` and their rates or body rates). Per sample, with the
reference ``r = (x, y, z, psi, dx, dy, dz)_ref``:

1. **Position loop** (world frame, PID with the derivative acting on the velocity error,
   the reference velocity as feed-forward)::

       a_des = kp_pos (p_ref - p) + ki_pos z_p + kd_pos (v_ref - v),   z_p+ = z_p + dt (p_ref - p)

2. **Thrust and attitude setpoints**: the thrust vector that gives ``a_des`` against
   gravity, ``F = m (g e_z - a_des)`` (NED, thrust along ``-z_body``), rotated into the
   heading frame ``(F_f, F_l) = Rz(psi)^T (F_x, F_y)``; since the thrust direction is
   ``R e_z = Rz(psi) (cos phi sin theta, -sin phi, cos phi cos theta)``::

       U1 = |F|,   theta_des = atan2(F_f, F_z),   phi_des = asin(-F_l / |F|),

   both clipped to ``[-max_tilt, max_tilt]`` (a nose-down pitch accelerates north, a
   positive roll east).
3. **Attitude loop** (PID per axis, derivative on the measured rate, no derivative kick)::

       U_{2,3,4} = kp_att e + ki_att z_a - kd_att rate,   e = (phi_des - phi, theta_des - theta,
       psi_ref - psi),   z_a+ = z_a + dt e

   (yaw gains are those of roll scaled by ``Izz / Ixx``).

The controller states are the six integrals ``(z_p, z_a)``. ``m`` and ``g`` are the
controller's own (nominal) values, so a plant with another mass sees a mismatched
thrust feed-forward that the integrals remove. All expressions are smooth except the tilt
clip, so the closed-loop Jacobians are the exact LTV system of the cascade.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from ...core.model import Model
from ...errors import ValueRangeError
from .vehicle import QuadrotorParams

__all__ = ["CascadedPID", "REFERENCE_LABELS", "thrust_attitude_setpoints"]

#: controller reference labels of :class:`CascadedPID` (position, heading, velocity)
REFERENCE_LABELS = ("x", "y", "z", "psi", "dx", "dy", "dz")

_RATES = {"euler": ("dphi", "dtheta", "dpsi"), "full": ("p", "q", "r")}


def thrust_attitude_setpoints(F: ca.SX, psi: ca.SX) -> tuple[ca.SX, ca.SX, ca.SX]:
    """Thrust ``U1`` and roll/pitch ``(phi, theta)`` whose thrust vector ``U1 R e_z`` is
    ``F`` (NED, heading ``psi``): ``U1 = |F|``, ``theta = atan2(F_f, F_z)``,
    ``phi = asin(-F_l / |F|)`` with ``(F_f, F_l) = Rz(psi)^T (F_x, F_y)``."""
    c, s = ca.cos(psi), ca.sin(psi)
    F_f = c * F[0] + s * F[1]
    F_l = -s * F[0] + c * F[1]
    U1 = ca.sqrt(ca.sumsqr(F))
    return U1, ca.asin(-F_l / U1), ca.atan2(F_f, F[2])


@dataclass(frozen=True)
class CascadedPID:
    """Cascaded position/attitude PID (see the module docstring).

    Parameters
    ----------
    params : QuadrotorParams
        Nominal airframe (mass ``m``, gravity ``g``, inertias for the yaw gain scale).
    kp_pos, ki_pos, kd_pos : float or (3,)
        Position-loop gains per axis (x, y, z) [1/s^2, 1/s^3, 1/s]: with ``kp = wn^2``,
        ``kd = 2 zeta wn`` the loop is a damped second-order one of natural frequency
        ``wn`` (for an ideal inner loop).
    kp_att, ki_att, kd_att : float
        Roll/pitch gains [N m/rad, N m/(rad s), N m s/rad]; yaw uses them times
        ``Izz / Ixx``.
    max_tilt : float
        Limit of the roll and pitch setpoints [rad].
    """

    params: QuadrotorParams = QuadrotorParams()
    kp_pos: float | tuple[float, float, float] = 4.0
    ki_pos: float | tuple[float, float, float] = 1.0
    kd_pos: float | tuple[float, float, float] = 3.2
    kp_att: float = 0.685
    ki_att: float = 0.3
    kd_att: float = 0.12
    max_tilt: float = 0.6

    def __post_init__(self) -> None:
        for name in ("kp_pos", "ki_pos", "kd_pos"):
            v = np.broadcast_to(np.asarray(getattr(self, name), dtype=float), (3,))
            if not np.all(np.isfinite(v)) or np.any(v < 0):
                raise ValueRangeError(f"CascadedPID.{name}: expected 3 finite gains >= 0, "
                                      f"got {getattr(self, name)!r}")
        for name in ("kp_att", "ki_att", "kd_att"):
            gain = float(getattr(self, name))
            if not np.isfinite(gain) or gain < 0:
                raise ValueRangeError(f"CascadedPID.{name}: expected a finite gain >= 0, "
                                      f"got {gain!r}")
        if not 0 < self.max_tilt < np.pi / 2:
            raise ValueRangeError(f"CascadedPID.max_tilt: expected 0 < max_tilt < pi/2, "
                                  f"got {self.max_tilt!r}")

    def reference_labels(self, model: Model) -> tuple[str, ...]:
        """The controller reference: :data:`REFERENCE_LABELS`."""
        return REFERENCE_LABELS

    def _gains(self, name: str) -> np.ndarray:
        return np.broadcast_to(np.asarray(getattr(self, name), dtype=float), (3,)).copy()

    def build(self, model: Model, r: ca.SX) -> tuple[ca.SX, ca.SX, ca.SX]:
        """(wrench ``U1..U4``, controller state, controller state update) for ``model``."""
        variant = getattr(model, "variant", None)
        if variant not in _RATES or tuple(model.input_labels) != ("U1", "U2", "U3", "U4"):
            raise ValueRangeError("CascadedPID: needs a 6-DOF quadrotor model ('euler' or "
                                  f"'full', inputs U1..U4), got {model.name!r}")
        x = model.x

        def state(label: str) -> ca.SX:
            return x[model.state_labels.index(label)]

        P = self.params
        pos = ca.vertcat(*[state(c) for c in ("x", "y", "z")])
        vel = ca.vertcat(*[state(c) for c in ("dx", "dy", "dz")])
        phi, theta, psi = (state(c) for c in ("phi", "theta", "psi"))
        rates = ca.vertcat(*[state(c) for c in _RATES[variant]])
        p_ref, psi_ref, v_ref = r[0:3], r[3], r[4:7]

        z = ca.SX.sym("z", 6)
        z_p, z_a = z[0:3], z[3:6]
        e_p = p_ref - pos
        kp, ki, kd = (ca.DM(self._gains(k)) for k in ("kp_pos", "ki_pos", "kd_pos"))
        a_des = kp * e_p + ki * z_p + kd * (v_ref - vel)
        F = P.m * (ca.DM([0.0, 0.0, P.g]) - a_des)
        U1, phi_des, theta_des = thrust_attitude_setpoints(F, psi)
        tilt = self.max_tilt
        phi_des = ca.fmin(ca.fmax(phi_des, -tilt), tilt)
        theta_des = ca.fmin(ca.fmax(theta_des, -tilt), tilt)

        e_a = ca.vertcat(phi_des - phi, theta_des - theta, psi_ref - psi)
        yaw = P.Izz / P.Ixx
        scale = ca.DM([1.0, 1.0, yaw])
        torques = scale * (self.kp_att * e_a + self.ki_att * z_a - self.kd_att * rates)
        u = ca.vertcat(U1, torques)
        dt = model.dt
        return u, z, ca.vertcat(z_p + dt * e_p, z_a + dt * e_a)
