"""RotorPy as a plant: one trial of a quadrotor problem's closed loop in RotorPy.

RotorPy (the ``rotorpy`` extra) is an independent multirotor simulator: full rigid-body
dynamics with quaternions, first-order motor dynamics (time constant ``tau_m``), parasitic
and rotor drag, its own control allocator and rotor-speed clipping. :class:`RotorPyPlant`
closes the problem's in-loop controller around it:

* every ``dt`` the toolkit's controller is evaluated on the RotorPy state converted to the
  model's state (the closed-loop model's auxiliary signals ``U1..U4`` at
  ``(x_t, v_t, r_t)``: controller output plus the ILC input), and held over the sample;
* the wrench goes to RotorPy as collective thrust and body moments (``cmd_ctbm``), which
  RotorPy's allocator turns into rotor-speed commands, clipped to its rotor limits;
* the states after the 12 rigid-body states (a PID's integrators, a motor-filter model's
  states) are propagated by the closed-loop model's own update.

Frames. The toolkit uses world NED / body FRD, RotorPy a z-up world and body FLU. The map is
the 180-degree rotation about x, ``T = diag(1, -1, -1)`` (its own inverse): positions,
velocities and body rates map by ``T``, rotations by ``R_rp = T R_ned T``, moments by ``T``
and the collective thrust is the same number (along ``-z`` FRD = ``+z`` FLU). So RotorPy's
world is (north, west, up). Attitude is then read back as Z-Y-X Euler angles of ``R_ned``
(psi unwrapped) and, for the ``euler`` model, body rates are converted to Euler-angle rates.

Vehicles: :func:`rotorpy_hummingbird` (RotorPy's own Hummingbird: another parameter set, X
rotor layout, drag, 5 ms motor lag) or :func:`toolkit_airframe` (the toolkit's airframe in
RotorPy's terms: '+' layout, the same b, d and rotor limit, optional drag and lag) -- the
latter is the cross-check setting. :func:`rotorpy_rotors` reads a RotorPy vehicle's rotors
(its allocator, coefficients and limits) as :class:`~.vehicle.QuadrotorParams`.

In the quadrotor problems ``--set plant=rotorpy`` flies RotorPy's Hummingbird with the
problem's controller and ILC input; the rotor-limit group, the trust region and the rotor
metrics and plot then describe RotorPy's rotors ('x' layout, ``k_eta``, ``k_m``, its rotor
limits), and each trial's measurement carries RotorPy's rotor speeds and its allocator's
commands as plant-side extras ``omega1..4`` and ``omega_cmd1..4`` (RotorPy's numbering).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy.spatial.transform import Rotation

from ...core.plants import Measurement
from ...errors import ShapeError, ValueRangeError
from .px4 import body_to_euler_rates
from .vehicle import QuadrotorParams

__all__ = ["RotorPyPlant", "RotorPyTrial", "rotorpy_hummingbird", "toolkit_airframe",
           "ned_to_rotorpy", "rotorpy_to_ned", "rotorpy_rotors", "rotorpy_drag"]

_T = np.diag([1.0, -1.0, -1.0])
_BODY = ("phi", "theta", "psi", "x", "y", "z")


_MISSING = ("the RotorPy plant (--set plant=rotorpy) needs RotorPy: "
            "pip install 'ilc_opt[rotorpy]'")


def _multirotor():
    try:
        from rotorpy.vehicles.multirotor import Multirotor
    except ImportError:  # pragma: no cover - depends on the environment
        raise ValueRangeError(_MISSING) from None
    return Multirotor


def rotorpy_hummingbird(thrust_to_weight: float = 0.0, **overrides: Any) -> dict[str, Any]:
    """RotorPy's Hummingbird parameters (a copy), with ``overrides``; ``thrust_to_weight``
    > 1 sets ``rotor_speed_max`` so that all four rotors at it lift that multiple of the
    weight, ``4 k_eta omega_max^2 = (T/W) m g`` (0: RotorPy's 1500 rad/s)."""
    try:
        from rotorpy.vehicles.hummingbird_params import quad_params
    except ImportError:  # pragma: no cover - depends on the environment
        raise ValueRangeError(_MISSING) from None
    params = {**quad_params, **overrides}
    if thrust_to_weight:
        if not (np.isfinite(thrust_to_weight) and thrust_to_weight > 1.0):
            raise ValueRangeError(f"thrust_to_weight={thrust_to_weight}: must be > 1 (0 keeps "
                                  "the vehicle's rotor limit)")
        params["rotor_speed_max"] = float(np.sqrt(
            thrust_to_weight * params["mass"] * 9.81 / (4.0 * params["k_eta"])))
    return params


def toolkit_airframe(params: QuadrotorParams | None = None, *, tau_m: float = 1e-4,
                     aero: Mapping[str, float] | None = None) -> dict[str, Any]:
    """The toolkit's airframe as RotorPy parameters: mass, inertia, '+' layout with arm
    ``l`` (toolkit rotor i = RotorPy rotor i: front, left, rear, right in FLU), thrust
    coefficient b, yaw-moment coefficient d (spin directions per the toolkit's mixing),
    rotor speeds in [0, omega_max]; drag coefficients zero unless given in ``aero``."""
    P = params or QuadrotorParams()
    l = P.l
    drag = {"c_Dx": 0.0, "c_Dy": 0.0, "c_Dz": 0.0, "k_d": 0.0, "k_z": 0.0, "k_h": 0.0,
            "k_flap": 0.0, **(aero or {})}
    return {
        "mass": P.m, "Ixx": P.Ixx, "Iyy": P.Iyy, "Izz": P.Izz, "Ixy": 0.0, "Iyz": 0.0,
        "Ixz": 0.0, "num_rotors": 4, "rotor_radius": 0.1,
        "rotor_pos": {"r1": np.array([l, 0.0, 0.0]), "r2": np.array([0.0, l, 0.0]),
                      "r3": np.array([-l, 0.0, 0.0]), "r4": np.array([0.0, -l, 0.0])},
        # toolkit yaw row [-d, d, -d, d] about +z FRD is [d, -d, d, -d] about +z FLU
        "rotor_directions": np.array([1, -1, 1, -1]), "rI": np.zeros(3),
        **drag, "k_eta": P.b, "k_m": P.d, "tau_m": float(tau_m), "rotor_speed_min": 0.0,
        "rotor_speed_max": P.omega_max, "motor_noise_std": 0.0,
    }


def ned_to_rotorpy(euler: np.ndarray, pos: np.ndarray, vel: np.ndarray,
                   body_rates: np.ndarray) -> dict[str, np.ndarray]:
    """RotorPy state parts ``x, v, q, w`` of a NED/FRD state (Z-Y-X Euler angles)."""
    R = Rotation.from_euler("ZYX", [euler[2], euler[1], euler[0]]).as_matrix()
    q = Rotation.from_matrix(_T @ R @ _T).as_quat()
    return {"x": _T @ pos, "v": _T @ vel, "q": q, "w": _T @ body_rates}


def rotorpy_to_ned(state: Mapping[str, np.ndarray], psi_prev: float | None = None
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``(euler [phi, theta, psi], position, velocity, body rates)`` in NED/FRD of a RotorPy
    state; psi is moved by multiples of 2 pi to be continuous with ``psi_prev``."""
    R = _T @ Rotation.from_quat(state["q"]).as_matrix() @ _T
    psi, theta, phi = Rotation.from_matrix(R).as_euler("ZYX")
    if psi_prev is not None:
        psi += 2 * np.pi * np.round((psi_prev - psi) / (2 * np.pi))
    return (np.array([phi, theta, psi]), _T @ state["x"], _T @ state["v"],
            _T @ state["w"])


def rotorpy_rotors(vehicle: Mapping[str, Any]) -> QuadrotorParams:
    """The rotors of a RotorPy vehicle (its parameter dict) as :class:`QuadrotorParams`:
    mass, inertia, arm length, ``b = k_eta``, ``d = k_m``, the rotor limits
    ``[rotor_speed_min, rotor_speed_max]`` and, as ``allocation``, RotorPy's own allocator
    ``f_to_TM`` in the toolkit's frames, ``M = diag(1, 1, -1, -1) k_eta f_to_TM`` (body FLU
    moments to FRD), in RotorPy's rotor numbering. For its Hummingbird this is the toolkit's
    'x' layout (rotor 1 front-left, 2 front-right, 3 rear-right, 4 rear-left)."""
    Multirotor = _multirotor()
    veh = Multirotor(dict(vehicle), control_abstraction="cmd_ctbm", aero=False)
    if veh.num_rotors != 4:
        raise ValueRangeError(f"RotorPy vehicle: {veh.num_rotors} rotors; the quadrotor "
                              "problems need 4")
    M = np.diag([1.0, 1.0, -1.0, -1.0]) @ veh.f_to_TM * veh.k_eta
    arm = float(np.mean([np.linalg.norm(veh.rotor_geometry[i, :2]) for i in range(4)]))
    return QuadrotorParams(
        m=float(veh.mass), l=arm, Ixx=float(veh.Ixx), Iyy=float(veh.Iyy), Izz=float(veh.Izz),
        b=float(veh.k_eta), d=float(veh.k_m), omega_max=float(veh.rotor_speed_max),
        omega_min=float(veh.rotor_speed_min), allocation=M)


def rotorpy_drag(vehicle: Mapping[str, Any]) -> dict[str, float]:
    """RotorPy's rotor drag as the toolkit model's drag coefficients
    (:data:`~.vehicle.DRAG_LABELS`), linearised at hover.

    RotorPy's rotor ``i`` at body position ``r_i`` spinning at ``Om_i`` feels the H force
    ``-Om_i diag(k_d, k_d, k_z) (v_b + w x r_i)`` (``v_b`` the body air velocity, ``w`` the
    body rates). With every rotor at the hover speed ``Om_h = sqrt(m g / (n k_eta))`` and the
    rotors in the body x-y plane, the force is ``-n Om_h diag(k_d, k_d, k_z) v_b`` and its
    moment ``-diag(K_p, K_q, K_r) w`` with ``K_p = k_z Om_h sum y_i^2``,
    ``K_q = k_z Om_h sum x_i^2``, ``K_r = k_d Om_h sum (x_i^2 + y_i^2)`` (the same numbers
    in FLU and FRD). Not represented: the parasitic drag ``c_D |v| v`` (quadratic; at
    1 m/s 2 % of the Hummingbird's rotor drag), the translational lift ``k_h``, the flapping
    moment ``k_flap`` and the variation of ``Om_i`` with the thrust."""
    Multirotor = _multirotor()
    veh = Multirotor(dict(vehicle), control_abstraction="cmd_ctbm", aero=True)
    n = int(veh.num_rotors)
    om = float(np.sqrt(veh.mass * veh.g / (n * veh.k_eta)))
    r = np.asarray(veh.rotor_geometry, dtype=float)
    if np.abs(r[:, 2]).max() > 1e-9 * np.abs(r).max():
        raise ValueRangeError(f"rotorpy_drag: rotor heights {r[:, 2].tolist()} m: the "
                              "drag coefficients assume the rotors in the body x-y plane")
    x2, y2 = float((r[:, 0] ** 2).sum()), float((r[:, 1] ** 2).sum())
    return {"drag_xy": n * veh.k_d * om, "drag_z": n * veh.k_z * om,
            "damping_p": veh.k_z * om * y2, "damping_q": veh.k_z * om * x2,
            "damping_r": veh.k_d * om * (x2 + y2)}


@dataclass(frozen=True)
class RotorPyTrial:
    """One RotorPy trial: the measurement and RotorPy's rotor speeds ``(N+1, 4)``
    [rad/s] (its own rotor numbering) and the commanded, unclipped speeds ``(N, 4)``.

    The measurement carries them as plant-side extras at the output samples:
    ``omega1..4`` (speeds at ``x_0..x_{N-1}``) and ``omega_cmd1..4``.
    """

    measurement: Measurement
    rotor_speeds: np.ndarray
    rotor_commands: np.ndarray


@dataclass
class RotorPyPlant:
    """A problem's closed loop flown in RotorPy (see the module docstring).

    Parameters
    ----------
    model : the problem's learning model (a quadrotor ``euler`` or ``full`` model with its
        controller in the loop, auxiliary signals ``U1..U4`` = total wrench).
    x0 : the model's initial state (hover at the start).
    exog : the model's known exogenous inputs (the controller reference).
    vehicle : RotorPy parameters (default :func:`rotorpy_hummingbird`).
    aero : RotorPy's aerodynamic drag on or off.
    wind : steady wind velocity [m/s, NED] (acts through drag only).
    measurement_noise : std of additive output noise, scalar or per output, drawn from
        ``default_rng((seed, trial))``.
    integrator : keyword arguments of ``scipy.integrate.solve_ivp`` per sample.
    """

    model: Any
    x0: np.ndarray
    exog: Any = None
    vehicle: dict[str, Any] = field(default_factory=dict)
    aero: bool = True
    wind: np.ndarray | None = None
    measurement_noise: float | np.ndarray = 0.0
    seed: int = 0
    integrator: dict[str, Any] = field(default_factory=lambda: {"method": "RK45",
                                                                "rtol": 1e-6, "atol": 1e-8})

    def __post_init__(self) -> None:
        labels = self.model.state_labels
        missing = [s for s in (*_BODY, "dx", "dy", "dz") if s not in labels]
        if missing or not {"U1", "U2", "U3", "U4"} <= set(self.model.signal_labels):
            raise ValueRangeError(f"RotorPy plant: model {self.model.name!r} is no quadrotor "
                                  f"closed loop (states lack {missing} or signals U1..U4)")
        if all(s in labels for s in ("p", "q", "r")):
            self._rates, self._body_rates = ("p", "q", "r"), True
        else:
            self._rates, self._body_rates = ("dphi", "dtheta", "dpsi"), False
        self._idx = {s: labels.index(s) for s in (*_BODY, *self._rates, "dx", "dy", "dz")}
        self._nb = 12  # body states; the rest (controller states) follow the model
        if not self.vehicle:
            self.vehicle = rotorpy_hummingbird()
        self.x0 = np.asarray(self.x0, dtype=float)

    @property
    def measures(self) -> tuple[str, ...]:
        """Every state and auxiliary signal of the model (the plant protocol's
        ``measures``): RotorPy reports the full state and the commanded wrench."""
        return (*self.model.state_labels, *self.model.signal_labels)

    def _toolkit_state(self, state: Mapping[str, np.ndarray], z: np.ndarray,
                       psi_prev: float) -> np.ndarray:
        eul, pos, vel, w = rotorpy_to_ned(state, psi_prev)
        rates = w if self._body_rates else body_to_euler_rates(
            eul[0:1], eul[1:2], w[None, :])[0]
        x = np.zeros(self.model.nx)
        for i, s in enumerate(("phi", "theta", "psi")):
            x[self._idx[s]] = eul[i]
        for i, s in enumerate(("x", "y", "z")):
            x[self._idx[s]] = pos[i]
        for i, s in enumerate(self._rates):
            x[self._idx[s]] = rates[i]
        for i, s in enumerate(("dx", "dy", "dz")):
            x[self._idx[s]] = vel[i]
        x[self._nb:] = z
        return x

    def _initial(self, vehicle: Any) -> dict[str, np.ndarray]:
        x = self.x0
        ix = self._idx
        eul = x[[ix["phi"], ix["theta"], ix["psi"]]]
        rates = x[[ix[s] for s in self._rates]]
        if not self._body_rates:  # Euler-angle rates -> body rates (Z-Y-X)
            phi, theta = eul[0], eul[1]
            M = np.array([[1, 0, -np.sin(theta)],
                          [0, np.cos(phi), np.sin(phi) * np.cos(theta)],
                          [0, -np.sin(phi), np.cos(phi) * np.cos(theta)]])
            rates = M @ rates
        st = ned_to_rotorpy(eul, x[[ix["x"], ix["y"], ix["z"]]],
                            x[[ix["dx"], ix["dy"], ix["dz"]]], rates)
        hover = np.sqrt(vehicle.mass * vehicle.g / (4 * vehicle.k_eta))
        wind = np.zeros(3) if self.wind is None else _T @ np.asarray(self.wind, float)
        return {**st, "wind": wind, "rotor_speeds": np.full(4, hover)}

    def run_trial(self, u: np.ndarray, trial: int = 0) -> RotorPyTrial:
        """Fly one trial with ILC input ``u`` ``(N, nu)``."""
        Multirotor = _multirotor()
        model = self.model
        u = np.asarray(u, dtype=float)
        if u.ndim != 2 or u.shape[1] != model.nu:
            raise ShapeError(f"RotorPy plant: u has shape {u.shape}, expected (N, {model.nu})")
        N, dt = u.shape[0], model.dt
        W = model.exog(self.exog, N)
        p = model.params()
        sig = [model.signal_labels.index(f"U{i}") for i in range(1, 5)]
        vehicle = Multirotor(self.vehicle, control_abstraction="cmd_ctbm", aero=self.aero,
                             integrator_kwargs=dict(self.integrator))
        state = self._initial(vehicle)
        X = np.empty((N + 1, model.nx))
        X[0] = self.x0
        Y = np.empty((N, model.ny))
        S = np.empty((N, len(model.signal_labels)))
        speeds = np.empty((N + 1, 4))
        speeds[0] = state["rotor_speeds"]
        cmds = np.empty((N, 4))
        for t in range(N):
            x = X[t]
            y, s = model.h(x, u[t], W[t], p)
            Y[t], S[t] = np.asarray(y).ravel(), np.asarray(s).ravel()
            U = S[t, sig]
            control = {"cmd_thrust": U[0], "cmd_moment": _T @ U[1:4]}
            cmds[t] = vehicle.get_cmd_motor_speeds(state, control)
            state = vehicle.step(state, control, dt)
            if not all(np.all(np.isfinite(v)) for v in state.values()):
                raise ValueRangeError(f"RotorPy plant: trial {trial} diverged at sample {t}")
            z = np.asarray(model.F(x, u[t], W[t], p)).ravel()[self._nb:]
            X[t + 1] = self._toolkit_state(state, z, X[t, self._idx["psi"]])
            speeds[t + 1] = state["rotor_speeds"]
        Y_true = Y.copy()
        sigma = np.broadcast_to(np.asarray(self.measurement_noise, float), (model.ny,))
        if np.any(sigma > 0):
            Y = Y + sigma * np.random.default_rng((self.seed, trial)).standard_normal(Y.shape)
        extras = {**{f"omega{i + 1}": speeds[:N, i] for i in range(4)},
                  **{f"omega_cmd{i + 1}": cmds[:, i] for i in range(4)}}
        meas = Measurement(y=Y, x=X, signals=S, u=u, w=W, extras=extras, y_true=Y_true)
        return RotorPyTrial(meas, speeds, cmds)

    def run(self, u: np.ndarray, trial: int) -> Measurement:
        """The plant protocol: one trial's :class:`~ilc_opt.core.plants.Measurement`."""
        return self.run_trial(u, trial).measurement
