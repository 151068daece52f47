"""3-DOF attitude rig, 8 s: roll sine, 0.35 rad pitch step; PID in the loop, ILC at the input.

The attitude-tracking study of thesis 5.7-5.9 (tables 5.4-5.7, fig. 5.11;
docs/theory/tasks.rst). The vehicle is the 3-DOF spherical-joint rig
(``quadrotor("attitude")``: states phi, theta,
psi and their rates, inputs the torques U2, U3, U4 at constant rig thrust). A discrete PID
(thesis 5.5.3) closes the loop on phi, theta and psi; the learning law adds its signal to
the PID torques (``injection="input"``, thesis fig. 4.1), so the ``pid_only`` baseline is
the same loop with a zero ILC input.

References (fig. 5.11), sample time ``dt``, horizon ``T`` (default 8 s):

* ``reference="both"`` (default): roll phi carries the single-period sine
  ``0.35 sin(2 pi t / T)``, pitch theta the 0.35 rad step held on [1 s, 7 s);
* ``reference="sine"`` / ``"step"``: both phi and theta carry the sine / the step.

Yaw psi is tracked at 0 in every case.

PID gains (per axis, roll and pitch; yaw scaled by Izz/Ixx): ``kp = 0.685 N m/rad``,
``kd = 0.120 N m s/rad``, ``ki = 0.30 N m/(rad s)``, i.e. ``kp = Ixx wn^2`` and
``kd = 2 zeta wn Ixx`` with wn = 8 rad/s, zeta = 0.7 (a well damped loop, rise time
~0.3 s) plus a slow integral. The thesis' Kp = 5.3, Ki = 0.18, Kd = 0.01 belong to its
own input scaling (plant 1/(0.0732 s^2), 5.32) and would be an almost undamped loop here.

Disturbance (table 5.6): the thesis torque ``exp(-0.1 t) (sin t, cos t, 0)`` on
(phi, theta, psi) for t in (2, 6) s, multiplied by ``disturbance_scale`` (default 0.13 =
kp / 5.3: the ratio of this loop's stiffness to the thesis', so the disturbance deflects
the loop by the same ~0.1 rad as on the thesis' rig; unscaled, 0.74 N m would exceed the
rig's ~0.45 N m roll-torque authority). It is repeating, unknown to the learning model
and switched off with ``--set disturbance=off``.

Plant: the same rig with all inertias scaled by ``inertia_scale`` (+10 %), rotor speeds
clipped to [0, omega_max] (``saturate``) and optional non-repeating input noise
(``noise``: std as a fraction of |u|, seeded by ``seed``). Laws (``law``):

* ``noilc``: norm-optimal ILC, Q = ``q_weight`` I, R = ``r_input`` I (Riccati sweep);
* ``gradient``: fixed step ``beta`` (monotone below 2/||G||^2 ~ 0.82 here);
* ``gradient_optimal``: the optimal step (5.60) with zeta = ``zeta``;
* ``ptype``: ``u+ = u + gamma e`` (no lead, as in the thesis); ``dtype``: ``alpha``;
* ``none``: no learning (the PID-only baseline);

or any other law of :data:`ilc_opt.laws.LAWS` that these gains configure.
"""

from __future__ import annotations

import numpy as np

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
from ilc_opt.domains.quadrotor import QuadrotorParams, quadrotor, thesis_disturbance_torque

__all__ = ["DEFAULTS", "REFERENCES", "references", "build"]

DEFAULTS = {
    "trials": 16,
    "dt": 0.02,
    "T": 8.0,
    "reference": "both",        # "both" (phi sine, theta step), "sine" or "step"
    "disturbance": "on",        # "on" / "off": thesis torque (table 5.6)
    "disturbance_scale": 0.13,  # multiplies the thesis torque [N m]
    "law": "noilc",             # a law of ilc_opt.laws.LAWS (see the module docstring)
    "beta": 0.5,                # fixed gradient step
    "zeta": 1e-6,               # regulariser of the optimal step (5.60)
    "gamma": 0.2,               # P-type gain [N m / rad]
    "alpha": 1.0,               # D-type gain [N m / rad]
    "q_weight": 1.0,            # NOILC tracking weight Q = q I
    "r_input": 0.1,             # NOILC input-change weight R = r I
    "kp": 0.685,                # PID gains on roll and pitch (yaw: x Izz/Ixx)
    "ki": 0.30,
    "kd": 0.12,
    "inertia_scale": 1.10,      # plant inertia / model inertia
    "saturate": True,           # clip the plant's rotor speeds to [0, omega_max]
    "noise": 0.0,               # input noise std as a fraction of |u|
    "seed": 0,
}

REFERENCES = ("both", "sine", "step")
STEP_ON, STEP_OFF, AMPLITUDE = 1.0, 7.0, 0.35


def references(t: np.ndarray, T: float, kind: str = "both") -> np.ndarray:
    """Reference ``(N, 3)`` for (phi, theta, psi) at times ``t`` (see the module docstring)."""
    if kind not in REFERENCES:
        raise ValueRangeError(f"--set reference={kind}: expected one of {REFERENCES}")
    if T <= STEP_OFF:
        raise ValueRangeError(f"--set T={T}: must exceed the step's end at {STEP_OFF} s")
    sine = AMPLITUDE * np.sin(2 * np.pi * t / T)
    step = np.where((t >= STEP_ON - 1e-9) & (t < STEP_OFF - 1e-9), AMPLITUDE, 0.0)
    roll, pitch = {"both": (sine, step), "sine": (sine, sine), "step": (step, step)}[kind]
    return np.stack([roll, pitch, np.zeros_like(t)], axis=1)


def build(**overrides) -> Problem:
    """The attitude study with ``overrides`` applied to :data:`DEFAULTS`."""
    s = apply_settings(DEFAULTS, overrides)
    if s["disturbance"] not in ("on", "off"):
        raise ValueRangeError(f"--set disturbance={s['disturbance']}: expected 'on' or 'off'")
    dt, T = s["dt"], s["T"]
    N = int(round(T / dt))
    t = np.arange(N) * dt
    params = QuadrotorParams()
    yaw = params.Izz / params.Ixx
    pid = PID(labels=("phi", "theta", "psi"), rates=("dphi", "dtheta", "dpsi"),
              inputs=("U2", "U3", "U4"),
              kp=[s["kp"], s["kp"], s["kp"] * yaw], ki=[s["ki"], s["ki"], s["ki"] * yaw],
              kd=[s["kd"], s["kd"], s["kd"] * yaw])
    rig = quadrotor("attitude", params, dt=dt)
    model = closed_loop(rig, pid, injection="input")
    plant_rig = quadrotor("attitude", params, dt=dt, saturate=bool(s["saturate"]))
    r = references(t, T, s["reference"])
    ref_exog = {f"ref_{lab}": r[:, i] for i, lab in enumerate(("phi", "theta", "psi"))}
    exog = dict(ref_exog)
    if s["disturbance"] == "on":
        tau = s["disturbance_scale"] * thesis_disturbance_torque(t)
        exog.update({"tau_d_phi": tau[:, 0], "tau_d_theta": tau[:, 1], "tau_d_psi": tau[:, 2]})
    k = s["inertia_scale"]
    x0 = np.zeros(model.nx)
    plant = SimulatedPlant(
        closed_loop(plant_rig, pid, injection="input"), x0=x0,
        params={"Ixx": params.Ixx * k, "Iyy": params.Iyy * k, "Izz": params.Izz * k},
        exog=exog, input_noise=s["noise"], seed=s["seed"])
    return Problem(
        name="attitude_sine_step", model=model, plant=plant,
        reference=Reference.full(r, model.output_labels),
        law=make_law(s["law"], Q=s["q_weight"], R=s["r_input"], beta=s["beta"],
                     zeta=s["zeta"], gamma=s["gamma"], alpha=s["alpha"]),
        trials=s["trials"], x0=x0, model_exog=ref_exog, settings=s,
        description=(__doc__ or "").strip().splitlines()[0],
    )
