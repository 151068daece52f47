"""Quadrotor models (thesis ch. 3, 5.4, app. C; docs/theory/models.rst), NED frame.

State order (5.27): ``[phi, theta, psi, x, y, z, dphi, dtheta, dpsi, dx, dy, dz]``
(the ``full`` variant has body rates ``p, q, r`` in place of the Euler-angle rates).
Inputs ``[U1, U2, U3, U4]``: total thrust [N] and roll, pitch, yaw torques [N m].
Exogenous inputs: disturbance torques ``tau_d_*`` [N m] and wind forces ``F_wind_*`` [N].

``euler`` variant (5.4, with the corrections of docs/theory/thesis_corrections.rst:
thrust along -z_body, U2/Ixx)::

    ddphi   = a1 dtheta dpsi + a2 dtheta Om_r + (U2 + tau_phi)/Ixx
    ddtheta = a3 dphi dpsi   - a4 dphi Om_r   + (U3 + tau_theta)/Iyy
    ddpsi   = a5 dphi dtheta                  + (U4 + tau_psi)/Izz
    ddx = -(c phi s theta c psi + s phi s psi) U1/m + F_x/m
    ddy = -(c phi s theta s psi - s phi c psi) U1/m + F_y/m
    ddz = g - c phi c theta U1/m                    + F_z/m

with a1 = (Iyy-Izz)/Ixx, a2 = Jp/Ixx, a3 = (Izz-Ixx)/Iyy, a4 = Jp/Iyy, a5 = (Ixx-Iyy)/Izz
and Om_r = Om1 - Om2 + Om3 - Om4 (gyroscopic term, off by default; in general
``sum_i spin_i Om_i`` with the rotors' spin senses, :meth:`QuadrotorParams.spins`).

Aerodynamic drag (``drag=True``; nominally all coefficients 0): a linear drag force and a
linear body-rate damping moment, the leading terms of rotor drag (the H force of a rotor
moving edgewise through the air: proportional to its speed and to its hub's air velocity,
here summed over the rotors at hover speed)::

    F_drag = -R D R' v = -drag_xy v - (drag_z - drag_xy) (b3 . v) b3,
             D = diag(drag_xy, drag_xy, drag_z)                                [N s/m]
    tau_damp = -K w,     K = diag(damping_p, damping_q, damping_r)             [N m s/rad]

with ``R`` the body-to-world (NED) rotation of the Z-Y-X Euler angles, ``b3 = R e_z`` the
body z axis (minus the thrust direction), ``v = (dx, dy, dz)`` the velocity relative to
still air (the wind inputs remain forces) and ``w`` the body rates (``dphi, dtheta, dpsi``
in the ``euler`` variant, ``p, q, r`` in ``full``). ``F_drag / m`` is added to the
translational rows and ``tau_damp_i / I_i`` to the rotational ones (the attitude rig has the
damping only). The drag is the same along body x and y (rotor drag is: every rotor drags
alike edgewise). Without ``drag`` the terms are not in the equations at all (the
linearisation of a model with them costs more, and its rounding differs even at 0).

Steady external force (``force=True``; the ``euler`` and ``full`` variants): a constant
force ``F_p = (F_x, F_y, F_z)`` [N] in the world (NED) frame added to the wind inputs::

    ddx += F_x/m,   ddy += F_y/m,   ddz += F_z/m

-- the steady part of the conditions flown (the mean wind, a payload hung off the centre,
a tether's pull) that the model's exogenous inputs do not carry. Its parameters
(:data:`FORCE_LABELS`, after the drag ones) are 0 in the nominal model and meant to be
estimated; as with ``drag``, without ``force`` the term is not in the equations at all.

Rotor mixing (3.17): ``U = M Om^2``, ``M = [[b,b,b,b],[0,lb,0,-lb],[lb,0,-lb,0],[-d,d,-d,d]]``
for the thesis' '+' layout (rotor 1 front, 2 left, 3 rear, 4 right). A rotor at body
position ``(x_i, y_i)`` (FRD) makes roll torque ``-y_i b`` and pitch torque ``x_i b``; a rotor
turning counter-clockwise seen from above makes yaw torque ``+d`` (NED), so the '+' rotors 1, 3
turn clockwise. The 'x' layout (:data:`LAYOUTS`) has the rotors at 45 degrees on arms of length
``l``: 1 front-left, 2 front-right, 3 rear-right, 4 rear-left, spins as the '+' layout
(1, 3 clockwise) -- RotorPy's Hummingbird numbering --, so with ``a = l / sqrt 2``
``M = [[b,b,b,b],[ab,-ab,-ab,ab],[ab,ab,-ab,-ab],[-d,d,-d,d]]``. Any other vehicle gives its
own ``allocation`` (the ``(4, 4)`` M of its rotor numbering), which then replaces the layout.
Model mismatch of the thrust coefficient is the parameter ``thrust_scale`` (true b / nominal
b): the applied wrench is ``thrust_scale * U`` (d scales with b). With ``saturate=True`` the
commanded rotor speeds are clipped to ``[omega_min, omega_max]`` before the wrench is applied,
as on the real vehicle.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from ..._validate import check_positive
from ...core.model import Model
from ...errors import ValueRangeError

__all__ = [
    "QuadrotorParams",
    "QuadrotorModel",
    "quadrotor",
    "VARIANTS",
    "MOTOR_TF",
    "WIND_FORCES",
    "HEADING_FRAME",
    "LAYOUTS",
    "DRAG_LABELS",
    "FORCE_LABELS",
    "thesis_disturbance_torque",
]

#: rotor layouts of :meth:`QuadrotorParams.mixing` (module docstring)
LAYOUTS = ("+", "x")

VARIANTS = ("euler", "full", "attitude")
#: exogenous wind-force inputs [N] of the ``euler`` and ``full`` variants (NED)
WIND_FORCES = ("F_wind_x", "F_wind_y", "F_wind_z")
#: horizontal position, velocity and heading states: the ``heading_frame`` of a hover LQR
#: (:func:`ilc_opt.core.feedback.lqr_hover`) of the ``euler`` and ``full`` variants
HEADING_FRAME = ("x", "y", "dx", "dy", "psi")

#: identified motor response (5.29): (1.763 s + 4.67) / (s^2 + 24 s + 4.62)
MOTOR_TF = {"num": (1.763, 4.67), "den": (1.0, 24.0, 4.62)}

_EULER_STATES = ("phi", "theta", "psi", "x", "y", "z",
                 "dphi", "dtheta", "dpsi", "dx", "dy", "dz")
_FULL_STATES = ("phi", "theta", "psi", "x", "y", "z", "p", "q", "r", "dx", "dy", "dz")
_ATT_STATES = ("phi", "theta", "psi", "dphi", "dtheta", "dpsi")
_PARAM_LABELS = ("m", "Ixx", "Iyy", "Izz", "Jp", "g", "thrust_scale")
#: the aerodynamic parameters of a model built with ``drag=True`` (module docstring),
#: after :data:`_PARAM_LABELS`: [N s/m] and [N m s/rad]
DRAG_LABELS = ("drag_xy", "drag_z", "damping_p", "damping_q", "damping_r")
#: the steady external force [N] (world NED frame) of a model built with ``force=True``
#: (module docstring), after :data:`DRAG_LABELS` when both are on; nominally 0
FORCE_LABELS = ("F_x", "F_y", "F_z")


@dataclass(frozen=True)
class QuadrotorParams:
    """Physical parameters; defaults are the AscTec Hummingbird (thesis Table 5.2, B.1).

    ``d`` (yaw-moment coefficient) defaults to 0.0245*b and ``omega_max`` to 700 rad/s
    (max total thrust ~3.4x hover weight): both are documented assumptions
    (docs/theory/models.rst). ``layout`` is the rotor geometry of :meth:`mixing` ('+' or
    'x', see the module docstring); ``allocation``, when given, is the vehicle's own
    ``(4, 4)`` mixing matrix ``U = M Om^2`` and replaces the layout (``b``, ``d`` and ``l``
    then describe the model only). Rotor speeds lie in ``[omega_min, omega_max]``.
    ``drag_xy, drag_z`` [N s/m] and ``damping_p, damping_q, damping_r`` [N m s/rad] are
    the aerodynamic coefficients of the module docstring (>= 0; default 0, no drag).
    """

    m: float = 0.547
    l: float = 0.168
    Ixx: float = 10.7e-3
    Iyy: float = 10.7e-3
    Izz: float = 18.4e-3
    Jp: float = 47e-6
    g: float = 9.81
    b: float = 9.19e-6
    d: float | None = None
    omega_max: float = 700.0
    thrust_scale: float = 1.0
    rig_thrust: float | None = field(default=None)
    layout: str = "+"
    allocation: Sequence[Sequence[float]] | np.ndarray | None = None
    omega_min: float = 0.0
    drag_xy: float = 0.0
    drag_z: float = 0.0
    damping_p: float = 0.0
    damping_q: float = 0.0
    damping_r: float = 0.0

    def __post_init__(self) -> None:
        for name in ("m", "l", "Ixx", "Iyy", "Izz", "g", "b", "omega_max", "thrust_scale"):
            check_positive(f"QuadrotorParams.{name}", getattr(self, name))
        for name in ("Jp", *DRAG_LABELS):
            check_positive(f"QuadrotorParams.{name}", getattr(self, name), allow_zero=True)
        d = 0.0245 * self.b if self.d is None else self.d
        object.__setattr__(self, "d", d)
        check_positive("QuadrotorParams.d", d)
        if self.layout not in LAYOUTS:
            raise ValueRangeError(f"QuadrotorParams.layout: expected one of {LAYOUTS}, got "
                                  f"{self.layout!r}")
        if not (0.0 <= self.omega_min < self.omega_max):
            raise ValueRangeError(f"QuadrotorParams.omega_min={self.omega_min}: must be in "
                                  f"[0, omega_max={self.omega_max})")
        if self.allocation is not None:
            M = np.asarray(self.allocation, dtype=float)
            if M.shape != (4, 4) or not np.all(np.isfinite(M)):
                raise ValueRangeError(f"QuadrotorParams.allocation: expected a finite (4, 4) "
                                      f"matrix, got shape {M.shape}")
            if np.linalg.cond(M) > 1e12:
                raise ValueRangeError("QuadrotorParams.allocation: singular (the thrust and "
                                      "torques cannot be allocated to the four rotors)")
            object.__setattr__(self, "allocation", tuple(map(tuple, M.tolist())))

    def mixing(self) -> np.ndarray:
        """Rotor mixing matrix M with U = M Om^2 (3.17, yaw sign per 5.26; the layout or the
        given allocation, see the module docstring)."""
        if self.allocation is not None:
            return np.array(self.allocation, dtype=float)
        b, d = self.b, float(self.d or 0.0)  # d is set by __post_init__
        if self.layout == "x":
            ab = self.l * self.b / np.sqrt(2.0)
            return np.array([[b, b, b, b], [ab, -ab, -ab, ab], [ab, ab, -ab, -ab],
                             [-d, d, -d, d]])
        lb = self.l * b
        return np.array([[b, b, b, b], [0, lb, 0, -lb], [lb, 0, -lb, 0], [-d, d, -d, d]])

    def mixing_inv(self) -> np.ndarray:
        """M^{-1}: squared rotor speeds from thrust and torques."""
        return np.linalg.inv(self.mixing())

    def spins(self) -> np.ndarray:
        """Spin sense of each rotor, +1 clockwise seen from above (the sign of the
        gyroscopic rotor speed ``Om_r = sum_i spin_i Om_i``): minus the sign of its yaw
        column."""
        return -np.sign(self.mixing()[3])

    def rotor_speeds(self, U: np.ndarray) -> np.ndarray:
        """Rotor speeds [rad/s] commanded by total wrenches ``U`` ``(N, 4)``
        (negative squared speeds are reported as negative speeds)."""
        sq = np.asarray(U, dtype=float) @ self.mixing_inv().T
        return np.sign(sq) * np.sqrt(np.abs(sq))

    def rotor_names(self) -> tuple[str, ...]:
        """Where each rotor sits ("front", "front-left", ...), read off the roll
        (``-y_i b``) and pitch (``x_i b``) columns of :meth:`mixing`."""
        M = self.mixing()
        scale = np.abs(M[1:3]).max()
        names = []
        for i in range(4):
            pitch, roll = M[2, i] / scale, M[1, i] / scale
            fr = "front" if pitch > 1e-6 else "rear" if pitch < -1e-6 else ""
            lr = "left" if roll > 1e-6 else "right" if roll < -1e-6 else ""
            names.append("-".join(n for n in (fr, lr) if n) or "centre")
        return tuple(names)

    def hover_thrust(self) -> float:
        """Total thrust balancing gravity, m g [N]."""
        return self.m * self.g

    def has_drag(self) -> bool:
        """Whether any aerodynamic coefficient (:data:`DRAG_LABELS`) is nonzero."""
        return any(getattr(self, k) != 0.0 for k in DRAG_LABELS)

    def vector(self, drag: bool = False) -> np.ndarray:
        """Values of the symbolic parameters, in ``_PARAM_LABELS`` order (then
        :data:`DRAG_LABELS` with ``drag``)."""
        extra = [getattr(self, k) for k in DRAG_LABELS] if drag else []
        return np.array([self.m, self.Ixx, self.Iyy, self.Izz, self.Jp, self.g,
                         self.thrust_scale, *extra])


class QuadrotorModel(Model):
    """A :class:`Model` with the quadrotor's physical data attached."""

    physical: QuadrotorParams
    variant: str
    motor_states: int

    def mixing(self) -> np.ndarray:
        return self.physical.mixing()

    def mixing_inv(self) -> np.ndarray:
        return self.physical.mixing_inv()

    @property
    def omega_max(self) -> float:
        return self.physical.omega_max

    def rotor_speeds(self, U: np.ndarray) -> np.ndarray:
        """Rotor speeds [rad/s] commanded by total wrenches ``U`` ``(N, 4)``
        (:meth:`QuadrotorParams.rotor_speeds`)."""
        return self.physical.rotor_speeds(U)

    def hover_input(self) -> np.ndarray:
        """Trim input at hover (for the attitude rig: zero torques)."""
        gain = MOTOR_TF["num"][1] / MOTOR_TF["den"][2] if self.motor_states else 1.0
        if self.variant == "attitude":
            return np.zeros(3)
        return np.array([self.physical.hover_thrust() / (self.physical.thrust_scale * gain),
                         0.0, 0.0, 0.0])

    def hover_state(self, position: Sequence[float] | np.ndarray = (0.0, 0.0, 0.0),
                    yaw: float = 0.0) -> np.ndarray:
        """Equilibrium state at ``position`` (NED) with heading ``yaw``; motor filter
        states at their steady value for the hover input."""
        x = np.zeros(self.nx)
        x[self.state_index("psi")] = yaw
        if self.variant != "attitude":
            x[self.state_index(["x", "y", "z"])] = position
        if self.motor_states:
            u0 = self.hover_input()
            base = self.nx - 2 * len(u0)
            x[base:self.nx:2] = u0 / MOTOR_TF["den"][2]
        return x


def quadrotor(
    variant: str = "euler",
    params: QuadrotorParams | None = None,
    *,
    dt: float = 0.02,
    method: str = "rk4",
    substeps: int = 1,
    outputs: Sequence[str] | None = None,
    gyroscopic: bool = False,
    motor_dynamics: bool = False,
    saturate: bool = False,
    drag: bool = False,
    force: bool = False,
) -> QuadrotorModel:
    """Build a quadrotor model (see the module docstring).

    Parameters
    ----------
    variant : {"euler", "full", "attitude"}
        ``euler``: body rates approximated by Euler-angle rates (thesis 5.4);
        ``full``: body rates p, q, r with the Euler-rate kinematics (3.10) and Euler's
        rotation equations (app. C); ``attitude``: the 3-DOF spherical-joint rig
        (attitude states only, inputs U2..U4, constant thrust ``rig_thrust``).
    params : QuadrotorParams
        Nominal physical data; m, inertias, Jp, g and thrust_scale (and with ``drag`` the
        coefficients :data:`DRAG_LABELS`, with ``force`` the force :data:`FORCE_LABELS`,
        nominally 0) are also symbolic parameters
        (``model.param_labels``) so a plant or an estimate can use other values.
    dt, method, substeps : discretisation (RK4 by default).
    outputs : state labels measured as outputs; default ``("x", "y", "z", "psi")``,
        for the attitude rig ``("phi", "theta", "psi")``.
    gyroscopic : include the rotor gyroscopic term (Om_r from the commanded speeds).
    motor_dynamics : add the identified 2nd-order motor response (5.29) per input channel
        (two states each; DC gain 4.67/4.62 ~ 1.01 is kept as identified).
    saturate : clip the commanded rotor speeds to [omega_min, omega_max] (for plants).
    drag : include the aerodynamic drag force and rate damping (module docstring), their
        coefficients taken from ``params`` (0 by default, to be estimated).
    force : include the steady external force ``F_x, F_y, F_z`` (module docstring), 0 in
        the nominal model (to be estimated); not for the ``attitude`` rig.

    Raises
    ------
    ValueRangeError
        For an unknown variant or output, or ``params`` with drag coefficients and
        ``drag=False`` (they would be ignored), or ``force`` on the ``attitude`` rig.
    """
    if variant not in VARIANTS:
        raise ValueRangeError(f"variant: expected one of {VARIANTS}, got {variant!r}")
    if force and variant == "attitude":
        raise ValueRangeError("quadrotor: force=True needs a translating variant "
                              "('euler' or 'full'); the attitude rig does not translate")
    P = params or QuadrotorParams()
    if P.has_drag() and not drag:
        given = [f"{k}={getattr(P, k)}" for k in DRAG_LABELS if getattr(P, k) != 0.0]
        raise ValueRangeError(f"quadrotor: params have drag coefficients ({', '.join(given)})"
                              "; build the model with drag=True")
    labels = _PARAM_LABELS + (DRAG_LABELS if drag else ()) + (FORCE_LABELS if force else ())
    sym = ca.SX.sym
    p = sym("p", len(labels))
    m, Ixx, Iyy, Izz, Jp, g, kb = (p[i] for i in range(len(_PARAM_LABELS)))
    attitude = variant == "attitude"
    states = {"euler": _EULER_STATES, "full": _FULL_STATES, "attitude": _ATT_STATES}[variant]
    inputs = ("U2", "U3", "U4") if attitude else ("U1", "U2", "U3", "U4")
    exog = ("tau_d_phi", "tau_d_theta", "tau_d_psi") + (
        () if attitude else WIND_FORCES)
    nu = len(inputs)
    x_body = sym("x", len(states))
    u = sym("u", nu)
    w = sym("w", len(exog))
    motor = sym("xm", 2 * nu) if motor_dynamics else sym("xm", 0)
    x = ca.vertcat(x_body, motor)

    # commanded wrench after the optional motor response
    if motor_dynamics:
        n1, n0 = MOTOR_TF["num"]
        _, a1m, a0m = MOTOR_TF["den"]
        s0, s1 = motor[0::2], motor[1::2]
        wrench_cmd = n0 * s0 + n1 * s1
        motor_ode = ca.vertcat(*[ca.vertcat(s1[i], -a0m * s0[i] - a1m * s1[i] + u[i])
                                 for i in range(nu)])
    else:
        wrench_cmd = u
        motor_ode = ca.SX(0, 1)
    rig_thrust = P.rig_thrust if P.rig_thrust is not None else P.hover_thrust()
    U_full = ca.vertcat(rig_thrust, wrench_cmd) if attitude else wrench_cmd
    Minv = ca.DM(P.mixing_inv())
    om_sq = ca.mtimes(Minv, U_full)
    if saturate:
        om_sq = ca.fmin(ca.fmax(om_sq, P.omega_min**2), P.omega_max**2)
        U_full = ca.mtimes(ca.DM(P.mixing()), om_sq)
    U_app = kb * U_full
    U1, U2, U3, U4 = (U_app[i] for i in range(4))
    if gyroscopic:
        om = ca.sqrt(ca.fmax(om_sq, 1e-9))
        Om_r = ca.dot(ca.DM(P.spins()), om)
    else:
        Om_r = ca.SX(0.0)

    a1, a2, a3 = (Iyy - Izz) / Ixx, Jp / Ixx, (Izz - Ixx) / Iyy
    a4, a5 = Jp / Iyy, (Ixx - Iyy) / Izz
    tau = w[0:3]
    phi, theta, psi = x_body[0], x_body[1], x_body[2]
    if attitude:
        w1, w2, w3 = x_body[3], x_body[4], x_body[5]
    else:
        w1, w2, w3 = x_body[6], x_body[7], x_body[8]
    rot = ca.vertcat(
        a1 * w2 * w3 + a2 * w2 * Om_r + (U2 + tau[0]) / Ixx,
        a3 * w1 * w3 - a4 * w1 * Om_r + (U3 + tau[1]) / Iyy,
        a5 * w1 * w2 + (U4 + tau[2]) / Izz,
    )
    if drag:
        D_xy, D_z, K_p, K_q, K_r = (p[len(_PARAM_LABELS) + i] for i in range(5))
        rot = rot + ca.vertcat(-K_p * w1 / Ixx, -K_q * w2 / Iyy, -K_r * w3 / Izz)
    if variant == "full":
        # Euler-angle rates from body rates (3.10)
        cphi, sphi, cth, tth = ca.cos(phi), ca.sin(phi), ca.cos(theta), ca.tan(theta)
        angle_rates = ca.vertcat(w1 + sphi * tth * w2 + cphi * tth * w3,
                                 cphi * w2 - sphi * w3,
                                 (sphi * w2 + cphi * w3) / cth)
    else:
        angle_rates = ca.vertcat(w1, w2, w3)
    if attitude:
        ode_body = ca.vertcat(angle_rates, rot)
    else:
        F = w[3:6]
        cphi, sphi = ca.cos(phi), ca.sin(phi)
        cth, sth = ca.cos(theta), ca.sin(theta)
        cpsi, spsi = ca.cos(psi), ca.sin(psi)
        acc = ca.vertcat(
            -(cphi * sth * cpsi + sphi * spsi) * U1 / m + F[0] / m,
            -(cphi * sth * spsi - sphi * cpsi) * U1 / m + F[1] / m,
            g - cphi * cth * U1 / m + F[2] / m,
        )
        vel = x_body[9:12]
        if drag:  # -R D R' v with D = diag(D_xy, D_xy, D_z): along b3 and across it
            b3 = ca.vertcat(cphi * sth * cpsi + sphi * spsi, cphi * sth * spsi - sphi * cpsi,
                            cphi * cth)
            acc = acc - (D_xy * vel + (D_z - D_xy) * ca.dot(b3, vel) * b3) / m
        if force:
            acc = acc + p[len(labels) - len(FORCE_LABELS):] / m
        ode_body = ca.vertcat(angle_rates, vel, rot, acc)
    ode = ca.vertcat(ode_body, motor_ode)

    state_labels = list(states) + [f"motor{i // 2 + 1}_s{i % 2}" for i in range(motor.numel())]
    outputs = tuple(outputs) if outputs is not None else (
        ("phi", "theta", "psi") if attitude else ("x", "y", "z", "psi"))
    idx = [state_labels.index(o) if o in state_labels else -1 for o in outputs]
    if -1 in idx:
        bad = [o for o, i in zip(outputs, idx, strict=True) if i < 0]
        raise ValueRangeError(f"outputs: unknown state label(s) {bad}; known: {state_labels}")
    y = ca.vertcat(*[x[i] for i in idx])

    model = QuadrotorModel.from_ode(
        x, u, ode, y, dt=dt, method=method, substeps=substeps, w=w, p=p,
        p_values=np.r_[P.vector(drag), np.zeros(len(FORCE_LABELS) if force else 0)],
        state_labels=state_labels, input_labels=inputs,
        output_labels=outputs, exog_labels=exog, param_labels=labels,
        name=f"quadrotor-{variant}",
    )
    model.physical = P
    model.variant = variant
    model.motor_states = motor.numel()
    return model


def thesis_disturbance_torque(t: np.ndarray, t_on: float = 2.0, t_off: float = 6.0
                              ) -> np.ndarray:
    """Thesis table 5.6 disturbance: ``exp(-0.1 t) (sin t, cos t, 0)`` [N m] on
    (phi, theta, psi) for t in (t_on, t_off), zero elsewhere; returns ``(N, 3)``."""
    t = np.asarray(t, dtype=float)
    on = (t > t_on) & (t < t_off)
    env = np.exp(-0.1 * t) * on
    return np.stack([env * np.sin(t), env * np.cos(t), np.zeros_like(t)], axis=1)
