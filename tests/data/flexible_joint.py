"""Flexible joint: a motor drives a link through a spring, torque and torque-rate limits.

A problem outside the quadrotor domain written as a new user would: motor angle ``qm`` and
link angle ``ql`` coupled by a torsional spring of stiffness ``k``, gravity on the link,

.. math::

    J_m \\ddot q_m = \\tau - k (q_m - q_l) - b_m \\dot q_m, \\qquad
    J_l \\ddot q_l = k (q_m - q_l) - m g l \\sin q_l - b_l \\dot q_l,

a PD controller on the motor angle in the loop (the ILC signal added to its torque), the
link angle tracked. The limits are the hardware's, with no margin: the total motor torque
(PD + ILC) ``|tau| <= 1.3`` N m and its change ``|tau_{t+1} - tau_t| <= 0.2`` N m per
sample. The plant's spring is 15 % stiffer and its link 10 % heavier than the model's.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from ilc_opt import (
    PID,
    InputRate,
    Model,
    Problem,
    Reference,
    SignalBounds,
    SimulatedPlant,
    apply_settings,
    closed_loop,
)
from ilc_opt.laws.constrained import ConstrainedNormOptimal

NOMINAL = {"Jm": 0.01, "Jl": 0.02, "k": 2.0, "bm": 0.02, "bl": 0.01, "m": 0.5, "l": 0.2,
           "g": 9.81}
PLANT = {**NOMINAL, "k": 1.15 * NOMINAL["k"], "m": 1.1 * NOMINAL["m"]}
TAU_MAX = 1.3  # motor torque bound [N m]
RATE_MAX = 0.2  # torque-rate bound [N m per sample]


def joint_model(dt: float) -> Model:
    """States ``(qm, ql, dqm, dql)``, input the motor torque ``tau``, output ``ql``."""
    qm, ql, dqm, dql = (ca.SX.sym(n) for n in ("qm", "ql", "dqm", "dql"))
    tau = ca.SX.sym("tau")
    names = list(NOMINAL)
    p = ca.SX.sym("p", len(names))
    Jm, Jl, k, bm, bl, m, l, g = (p[i] for i in range(len(names)))
    spring = k * (qm - ql)
    ode = ca.vertcat(dqm, dql, (tau - spring - bm * dqm) / Jm,
                     (spring - m * g * l * ca.sin(ql) - bl * dql) / Jl)
    return Model.from_ode(
        ca.vertcat(qm, ql, dqm, dql), tau, ode, ca.vertcat(ql), dt=dt, p=p, p_values=NOMINAL,
        param_labels=names, state_labels=("qm", "ql", "dqm", "dql"), input_labels=("tau",),
        output_labels=("ql",), name="flexible_joint")


DEFAULTS = {
    "trials": 10,
    "dt": 0.02,
    "T": 3.0,             # trial length at time_scale 1 [s]
    "time_scale": 1.0,    # stretch the trial (and its swing) in time
    "margin": 0.0,        # fraction of each limit the law keeps in reserve (0: hardware's)
    "tau_max": TAU_MAX,   # motor torque bound [N m]
    "rate_max": RATE_MAX,  # torque-rate bound [N m per sample]
}


def build(**overrides: object) -> Problem:
    """The link swings from hanging (0) to 1.5 rad in the first 30 % of the trial and
    holds (times stretched by ``time_scale``)."""
    s = apply_settings(DEFAULTS, overrides)
    dt, T, margin = s["dt"], s["T"] * s["time_scale"], s["margin"]
    N = int(round(T / dt))
    pd = PID(labels=("qm",), rates=("dqm",), inputs=("tau",), kp=(2.0,), ki=(0.0,),
             kd=(0.1,))
    model = closed_loop(joint_model(dt), pd, injection="input")
    t = np.arange(N) * dt
    a = np.clip(t / (0.3 * T), 0.0, 1.0)
    r = 1.5 * a**3 * (10.0 - 15.0 * a + 6.0 * a**2)
    exog = {"ref_qm": r}
    x0 = np.zeros(model.nx)
    groups = [
        SignalBounds("torque", labels=("tau",), lower=-(1 - margin) * s["tau_max"],
                     upper=(1 - margin) * s["tau_max"], unit="N m"),
        InputRate("torque_rate", labels=("tau",), max_rate=(1 - margin) * s["rate_max"],
                  unit="N m"),
    ]
    return Problem(
        name="flexible_joint", model=model,
        plant=SimulatedPlant(model, x0=x0, params=PLANT, exog=exog),
        reference=Reference.full(r[:, None], model.output_labels),
        law=ConstrainedNormOptimal(Q=100.0, R=1e-3, constraints=groups),
        trials=s["trials"], x0=x0, model_exog=exog, settings=s,
        units={"qm": "rad", "ql": "rad", "dqm": "rad/s", "dql": "rad/s", "tau": "N m"},
    )
