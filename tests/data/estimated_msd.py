"""A mass-spring-damper whose mass, stiffness and damping are estimated from its trials."""

from __future__ import annotations

import casadi as ca
import numpy as np

from ilc_opt import Model, NormOptimal, Problem, Reference, SimulatedPlant, apply_settings
from ilc_opt.estimation import EstimatedParameter, Estimation

DEFAULTS = {"trials": 3, "dt": 0.01, "T": 3.0, "noise": 1e-4, "seed": 0, "estimate": "params",
            "plant_mass": 1.3, "plant_stiffness": 5.0, "frequency": 1.0}


def msd_model(dt: float) -> Model:
    """m q'' + c q' + k q = f with symbolic (m, k, c), nominal (1, 4, 0.5)."""
    x, u, p = ca.SX.sym("x", 2), ca.SX.sym("f"), ca.SX.sym("p", 3)
    ode = ca.vertcat(x[1], (u - p[1] * x[0] - p[2] * x[1]) / p[0])
    return Model.from_ode(x, u, ode, x[0], dt=dt, p=p, p_values=[1.0, 4.0, 0.5],
                          param_labels=("m", "k", "c"), state_labels=("q", "dq"),
                          input_labels=("f",), output_labels=("q",), name="msd")


def build(**overrides) -> Problem:
    s = apply_settings(DEFAULTS, overrides)
    model = msd_model(s["dt"])
    N = int(round(s["T"] / s["dt"]))
    t = np.arange(N) * s["dt"]
    plant = SimulatedPlant(model, x0=[0.0, 0.0], measurement_noise=s["noise"], seed=s["seed"],
                           params={"m": s["plant_mass"], "k": s["plant_stiffness"], "c": 0.3})
    est = Estimation([EstimatedParameter("m", 0.1, 10.0, 0.3),
                      EstimatedParameter("k", 0.1, 20.0, 1.0),
                      EstimatedParameter("c", 0.0, 5.0, 0.2)])
    return Problem(name="estimated_msd", model=model, plant=plant,
                   reference=Reference.full(0.1 * np.sin(2 * np.pi * s["frequency"] * t)[:, None]),
                   law=NormOptimal(Q=1.0, R=1e-6), trials=s["trials"], x0=np.zeros(2),
                   settings=s, estimation=est if s["estimate"] == "params" else None,
                   units={"q": "m", "dq": "m/s", "f": "N"})
