"""Quadrotor attitude controllers for :func:`ilc_opt.core.feedback.closed_loop`.

:class:`Backstepping` is the integral backstepping attitude controller of thesis 5.6
(the "BCT" baseline of tables 5.4 and 5.7), derived here for the Euler-rate attitude
dynamics of the ``attitude`` and ``euler`` variants (docs/theory/models.rst). Per axis
``i`` in (phi, theta, psi), with the angle ``x_i``, its rate ``dx_i``, the inertia
``I_i``, the desired angle ``r_i`` and its first two time derivatives ``dr_i``, ``ddr_i``:

    z1 = r - x,   xi+ = xi + dt z1             (tracking error and its integral),
    v  = dr + c1 z1 + lam xi                    (virtual rate command),
    z2 = v - dx                                 (rate error),
    a  = ddr + (1 - c1^2 + lam) z1 + (c1 + c2) z2 - c1 lam xi,
    U  = I (a - f(x)),

where ``f`` is the Euler-rate coupling of the model: ``f_phi = a1 dtheta dpsi``,
``f_theta = a3 dphi dpsi``, ``f_psi = a5 dphi dtheta`` (a1 = (Iyy - Izz)/Ixx,
a3 = (Izz - Ixx)/Iyy, a5 = (Ixx - Iyy)/Izz), cancelled with the controller's *nominal*
inertias (the plant's may differ). The gyroscopic term is not cancelled (it needs the
rotor speeds, i.e. the torque being computed; Jp is 0.4 % of Ixx).

On the model the error dynamics are then linear, ``d xi = z1``,
``d z1 = -c1 z1 - lam xi + z2``, ``d z2 = -z1 - c2 z2``, and the Lyapunov function
``V = (z1^2 + lam xi^2 + z2^2) / 2`` has ``dV = -c1 z1^2 - c2 z2^2 <= 0``: for c1, c2,
lam > 0 the origin is asymptotically stable (LaSalle). Expanded, the law is a PID on
the angle error with reference feed-forward and coupling cancellation,

    a = ddr + (c1 + c2) (dr - dx) + (1 + lam + c1 c2) z1 + c2 lam xi,

so its continuous error polynomial is ``s^3 + (c1 + c2) s^2 + (1 + lam + c1 c2) s +
c2 lam``. The controller is sampled (zero-order hold at ``model.dt``), so the discrete
closed loop must be checked for a chosen dt (``tests/domains/quadrotor/test_controllers.py`` does).

The thesis' tuning values (alpha, beta, gamma of its (5.44)) belong to a law that is
not fully written out there; :data:`BACKSTEPPING_GAINS` is this toolkit's choice.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import casadi as ca
import numpy as np

from ..._validate import label_indices
from ...core.model import Model
from ...errors import ModelError, ValueRangeError

__all__ = ["ANGLES", "RATES", "ACCELERATIONS", "BACKSTEPPING_GAINS", "Backstepping",
           "reference_derivatives"]

ANGLES = ("phi", "theta", "psi")
RATES = ("dphi", "dtheta", "dpsi")
#: the names of the desired angular accelerations among the controller reference
ACCELERATIONS = ("ddphi", "ddtheta", "ddpsi")
_TORQUES = ("U2", "U3", "U4")

#: default (c1, c2, lam) per axis: error poles of s^3 + 12 s^2 + 41 s + 24 (all real
#: parts < 0), a loop as stiff as the attitude studies' PID (kp ~ Ixx wn^2, wn ~ 6 rad/s)
BACKSTEPPING_GAINS = (6.0, 6.0, 4.0)


@dataclass(frozen=True)
class Backstepping:
    """Integral backstepping attitude controller (see the module docstring).

    Parameters
    ----------
    c1, c2, lam : float or (3,) sequence
        Gains per axis (phi, theta, psi), all > 0 [1/s, 1/s, 1/s^2].
    inertia : (Ixx, Iyy, Izz)
        The controller's nominal inertias [kg m^2].
    u_trim : optional trim of the model's inputs (e.g. the thrust U1 of the ``euler``
        variant); the torques U2..U4 are computed by the law.

    The controller reference (exogenous inputs ``ref_<label>`` of the closed loop) is
    the desired angles, their rates and accelerations: ``ref_phi .. ref_psi``,
    ``ref_dphi .. ref_dpsi``, ``ref_ddphi .. ref_ddpsi`` (see
    :func:`reference_derivatives`). The controller state is the error integral xi.
    """

    inertia: tuple[float, float, float]
    c1: float | Sequence[float] = BACKSTEPPING_GAINS[0]
    c2: float | Sequence[float] = BACKSTEPPING_GAINS[1]
    lam: float | Sequence[float] = BACKSTEPPING_GAINS[2]
    u_trim: np.ndarray | None = None

    def gains(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(c1, c2, lam) as (3,) arrays, checked > 0."""
        out = []
        for name in ("c1", "c2", "lam"):
            g = np.broadcast_to(np.asarray(getattr(self, name), dtype=float), (3,)).copy()
            if not np.all(np.isfinite(g)) or np.any(g <= 0):
                raise ValueRangeError(f"Backstepping.{name}: gains must be finite and > 0, "
                                      f"got {getattr(self, name)!r}")
            out.append(g)
        return out[0], out[1], out[2]

    def reference_labels(self, model: Model) -> tuple[str, ...]:
        return (*ANGLES, *RATES, *ACCELERATIONS)

    def build(self, model: Model, r: ca.SX) -> tuple[ca.SX, ca.SX, ca.SX]:
        """(u expression, controller state symbol, controller state update)."""
        c1, c2, lam = self.gains()
        Ixx, Iyy, Izz = (float(v) for v in self.inertia)
        if min(Ixx, Iyy, Izz) <= 0:
            raise ValueRangeError(f"Backstepping.inertia: must be > 0, got {self.inertia}")
        missing = [s for s in (*ANGLES, *RATES) if s not in model.state_labels]
        if missing:
            raise ModelError(
                f"Backstepping: model {model.name!r} has no state(s) {missing}; it needs the "
                "Euler angles and their rates (quadrotor variants 'attitude' and 'euler')")
        xi_ = label_indices("state", model.state_labels, ANGLES)
        vi_ = label_indices("state", model.state_labels, RATES)
        ui = label_indices("input", model.input_labels, _TORQUES)
        ang = [model.x[i] for i in xi_]
        rate = [model.x[i] for i in vi_]
        coupling = (
            (Iyy - Izz) / Ixx * rate[1] * rate[2],
            (Izz - Ixx) / Iyy * rate[0] * rate[2],
            (Ixx - Iyy) / Izz * rate[0] * rate[1],
        )
        inertia = (Ixx, Iyy, Izz)
        ut = (np.zeros(model.nu) if self.u_trim is None
              else np.asarray(self.u_trim, dtype=float).reshape(model.nu))
        xi = ca.SX.sym("xi", 3)
        out = [ca.SX(v) for v in ut]
        z1s = []
        for k in range(3):
            z1 = r[k] - ang[k]
            z2 = r[3 + k] + c1[k] * z1 + lam[k] * xi[k] - rate[k]
            acc = (r[6 + k] + (1 - c1[k] ** 2 + lam[k]) * z1 + (c1[k] + c2[k]) * z2
                   - c1[k] * lam[k] * xi[k])
            out[ui[k]] = out[ui[k]] + inertia[k] * (acc - coupling[k])
            z1s.append(z1)
        return ca.vertcat(*out), xi, xi + model.dt * ca.vertcat(*z1s)


def reference_derivatives(angles: np.ndarray, dt: float) -> dict[str, np.ndarray]:
    """The backstepping reference ``{ref_<label>: (N,)}`` from desired angles ``(N, 3)``.

    Rates and accelerations are central differences (``numpy.gradient``, one-sided at
    the ends) of the sampled angles, so a step in the reference becomes a one-sample
    rate pulse and an acceleration doublet (the feed-forward a backstepping law gives a
    non-smooth reference).
    """
    angles = np.asarray(angles, dtype=float)
    if angles.ndim != 2 or angles.shape[1] != 3 or angles.shape[0] < 3:
        raise ValueRangeError(f"angles: expected an (N >= 3, 3) array, got {angles.shape}")
    rates = np.gradient(angles, dt, axis=0)
    acc = np.gradient(rates, dt, axis=0)
    out = {f"ref_{lab}": angles[:, k] for k, lab in enumerate(ANGLES)}
    out.update({f"ref_{lab}": rates[:, k] for k, lab in enumerate(RATES)})
    out.update({f"ref_{lab}": acc[:, k] for k, lab in enumerate(ACCELERATIONS)})
    return out
