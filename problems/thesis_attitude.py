"""Tables 5.4-5.7 in the thesis' setting: one reference on phi and theta, the thesis' ILC gains.

The attitude study of thesis 5.5-5.9 (tables 5.4-5.7, figs 5.11-5.25;
docs/theory/tasks.rst) on the 3-DOF rig ``quadrotor("attitude")``, set up as the thesis
states it wherever it does:

* reference: one reference on **both** phi and theta (the thesis' phi and theta norms are
  equal in every row of tables 5.4-5.7): ``reference="sine"`` (default, the
  single-period ``0.35 sin(2 pi t / T)``), ``"step"`` (0.35 rad on [1 s, 7 s)) or
  ``"both"`` (roll sine, pitch step, the toolkit's ``attitude_sine_step``); yaw at 0;
* trials: 16 (tables 5.4, 5.5; tables 5.6, 5.7 report trials 1, 3, 7, 10);
* gains: gradient ``beta = 0.1`` (5.8.1) or the optimal step (5.60); NOILC
  ``Q = q_weight = 0.1`` (5.8.2) with ``R = r_input = 1`` (not stated in chapter 5:
  the thesis' p2p NOILC uses R = I); P-type ``gamma = 0.2`` and D-type ``alpha = 0.2``
  (the thesis tries 0.01-0.2, table 5.7 uses 0.2); PD-type (``gamma``, ``alpha``) and
  PID-type (``kp = gamma``, ``ki``, ``kd = alpha``); Newton ILC with Levenberg
  regularisation ``levenberg`` (0: undamped), a step ``newton_step`` in (0, 1] and at
  most ``newton_maxiter`` LSMR iterations per update;
* disturbance (table 5.6): ``exp(-0.1 t) (sin t, cos t, 0)`` on (phi, theta, psi) for t in
  (2, 6) s, in the thesis' input units (``disturbance_units="thesis"``): the thesis'
  loop (5.32) sees the rig as 1/(0.0732 s^2), so one of its input units is
  Ixx / 0.0732 = 0.146 N m here; ``"N m"`` applies it unscaled (0.74 N m peak, beyond the
  rig's ~0.45 N m roll authority); ``disturbance="off"`` for table 5.5;
* feedback: ``"pid"`` (default: ``pid_kp`` = 0.685, ``pid_ki`` = 0.30, ``pid_kd`` = 0.12
  per roll/pitch axis, yaw x Izz/Ixx -- a damped loop, wn = 8 rad/s; with the motor
  response (5.29) in the loop it needs more derivative action, e.g. pid_kd = 0.48),
  ``"pid_thesis"``
  (the thesis' Kp = 5.3, Ki = 0.18, Kd = 0.01 of 5.32, converted with the same 0.146 N m
  per unit; ``thesis_kp`` = 9.2 is its second tuning) or ``"bct"`` (the integral
  backstepping controller, :class:`ilc_opt.domains.quadrotor.Backstepping`, gains
  ``bct_gains`` = (c1, c2, lam));
* actuators: ``motor_dynamics`` = ``"on"`` adds the identified motor response (5.29) to
  each torque channel of model and plant; ``gyroscopic`` the rotor gyroscopic torque;
* plant: inertias +10 % (``inertia_scale``), rotor speeds clipped to [0, omega_max],
  optional non-repeating input noise (``noise`` x |u|).

Not stated in the thesis, so chosen: the sample time dt = 0.02 s (N = 400), R = 1, the
PID and backstepping gains of the damped loops. The ILC input is added to the
controller's torques (``injection="input"``).
"""

from __future__ import annotations

import numpy as np
from attitude_sine_step import REFERENCES, references

from ilc_opt import (
    PID,
    Problem,
    Reference,
    SimulatedPlant,
    ValueRangeError,
    apply_settings,
    closed_loop,
    make_law,
)
from ilc_opt.domains.quadrotor import (
    Backstepping,
    QuadrotorParams,
    quadrotor,
    reference_derivatives,
    thesis_disturbance_torque,
)

__all__ = ["DEFAULTS", "THESIS_PLANT_INERTIA", "FEEDBACKS", "thesis_unit", "controller",
           "build"]

DEFAULTS = {
    "trials": 16,
    "dt": 0.02,
    "T": 8.0,
    "reference": "sine",          # "sine" / "step" on phi and theta, or "both"
    "disturbance": "on",          # "on" / "off"
    "disturbance_units": "thesis",  # "thesis" (x Ixx/0.0732) or "N m" (unscaled)
    "feedback": "pid",            # "pid", "pid_thesis" or "bct"
    "law": "gradient",            # a law of ilc_opt.laws.LAWS
    "beta": 0.1,                  # fixed gradient step (5.8.1)
    "zeta": 1e-6,                 # regulariser of the optimal step (5.60)
    "q_weight": 0.1,              # NOILC Q = q I (5.8.2)
    "r_input": 1.0,               # NOILC R = r I (chosen)
    "gamma": 0.2,                 # P-type gain (PD: proportional, PID: kp)
    "alpha": 0.2,                 # D-type gain (PD: derivative, PID: kd)
    "ki": 0.05,                   # PID-type integral gain [per s]
    "levenberg": 0.0,             # Newton: Levenberg regularisation (0 = undamped)
    "newton_step": 1.0,           # Newton: step length in (0, 1]
    "newton_maxiter": 300,        # Newton: LSMR iteration limit per update
    "pid_kp": 0.685,              # the toolkit's PID (feedback="pid") on roll/pitch [N m/rad]
    "pid_ki": 0.30,               # its integral gain [N m/(rad s)]
    "pid_kd": 0.12,               # its derivative gain [N m s/rad]
    "thesis_kp": 5.3,             # the thesis' PID (feedback="pid_thesis"), 5.32 units
    "thesis_ki": 0.18,
    "thesis_kd": 0.01,
    "bct_gains": (6.0, 6.0, 4.0),  # backstepping (c1, c2, lam) per axis
    "motor_dynamics": "off",      # "off" or "on" (5.29, model and plant)
    "gyroscopic": False,
    "inertia_scale": 1.10,        # plant inertia / model inertia
    "saturate": True,
    "noise": 0.0,
    "seed": 0,
}

#: the thesis' roll/pitch plant 1/(0.0732 s^2) (5.32): its input unit is Ixx/0.0732 N m
THESIS_PLANT_INERTIA = 0.0732
FEEDBACKS = ("pid", "pid_thesis", "bct")
ANGLES = ("phi", "theta", "psi")
RATES = ("dphi", "dtheta", "dpsi")
TORQUES = ("U2", "U3", "U4")


def thesis_unit(params: QuadrotorParams) -> float:
    """One input unit of the thesis' loop (5.32) in N m on this rig: Ixx / 0.0732."""
    return params.Ixx / THESIS_PLANT_INERTIA


def controller(s: dict, params: QuadrotorParams) -> PID | Backstepping:
    """The feedback controller of settings ``s`` (see the module docstring)."""
    if s["feedback"] in ("pid", "pid_thesis"):
        prefix, unit = (("pid", 1.0) if s["feedback"] == "pid"
                        else ("thesis", thesis_unit(params)))
        yaw = params.Izz / params.Ixx
        gains = {k: s[f"{prefix}_{k}"] * unit for k in ("kp", "ki", "kd")}
        return PID(labels=ANGLES, rates=RATES, inputs=TORQUES,
                   **{k: [v, v, v * yaw] for k, v in gains.items()})
    if s["feedback"] == "bct":
        c1, c2, lam = (float(v) for v in s["bct_gains"])
        return Backstepping(inertia=(params.Ixx, params.Iyy, params.Izz), c1=c1, c2=c2,
                            lam=lam)
    raise ValueRangeError(f"--set feedback={s['feedback']}: expected one of {FEEDBACKS}")


def build(**overrides) -> Problem:
    """The thesis-setting attitude study with ``overrides`` applied to :data:`DEFAULTS`."""
    s = apply_settings(DEFAULTS, overrides)
    for key, allowed in (("disturbance", ("on", "off")),
                         ("disturbance_units", ("thesis", "N m")),
                         ("motor_dynamics", ("off", "on")),
                         ("reference", REFERENCES)):
        if s[key] not in allowed:
            raise ValueRangeError(f"--set {key}={s[key]}: expected one of {allowed}")
    if len(s["bct_gains"]) != 3:
        raise ValueRangeError(f"--set bct_gains={s['bct_gains']}: expected c1,c2,lam")
    dt, T = s["dt"], s["T"]
    N = int(round(T / dt))
    t = np.arange(N) * dt
    params = QuadrotorParams()
    ctrl = controller(s, params)
    gyro = bool(s["gyroscopic"])
    motors = s["motor_dynamics"] == "on"
    rig = quadrotor("attitude", params, dt=dt, gyroscopic=gyro, motor_dynamics=motors)
    plant_rig = quadrotor("attitude", params, dt=dt, gyroscopic=gyro,
                          saturate=bool(s["saturate"]), motor_dynamics=motors)
    model = closed_loop(rig, ctrl, injection="input")
    plant_model = closed_loop(plant_rig, ctrl, injection="input")
    r = references(t, T, s["reference"])
    if isinstance(ctrl, Backstepping):
        ref_exog = reference_derivatives(r, dt)
    else:
        ref_exog = {f"ref_{lab}": r[:, i] for i, lab in enumerate(ANGLES)}
    exog = dict(ref_exog)
    if s["disturbance"] == "on":
        unit = thesis_unit(params) if s["disturbance_units"] == "thesis" else 1.0
        tau = unit * thesis_disturbance_torque(t)
        exog.update({f"tau_d_{lab}": tau[:, i] for i, lab in enumerate(ANGLES)})
    k = s["inertia_scale"]
    plant = SimulatedPlant(
        plant_model, x0=np.zeros(plant_model.nx),
        params={"Ixx": params.Ixx * k, "Iyy": params.Iyy * k, "Izz": params.Izz * k},
        exog=exog, input_noise=s["noise"], seed=s["seed"])
    return Problem(
        name="thesis_attitude", model=model, plant=plant,
        reference=Reference.full(r, model.output_labels),
        law=make_law(s["law"], Q=s["q_weight"], R=s["r_input"], beta=s["beta"],
                     zeta=s["zeta"], gamma=s["gamma"], alpha=s["alpha"], kp=s["gamma"],
                     ki=s["ki"], kd=s["alpha"], levenberg=s["levenberg"],
                     step=s["newton_step"], maxiter=s["newton_maxiter"], dt=dt),
        trials=s["trials"], x0=np.zeros(model.nx), model_exog=ref_exog,
        settings=s, description=(__doc__ or "").strip().splitlines()[0],
    )
