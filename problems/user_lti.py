"""Your own LTI model: a mass-spring-damper from continuous matrices, learned by NOILC.

Edit ``A, B, C, D`` (continuous time, as from python-control's ``ssdata``) or replace them
by any discrete ``(Ad, Bd, Cd, Dd)``; the plant is the same system with a heavier mass and
measurement noise, so the learned input has to cope with model mismatch.
"""

from __future__ import annotations

import numpy as np
import scipy.signal

from ilc_opt import (
    LinearModel,
    Problem,
    Reference,
    SimulatedPlant,
    apply_settings,
    horizon_samples,
    make_law,
)

DEFAULTS = {
    "trials": 10,
    "dt": 0.01,
    "T": 4.0,
    "mass": 1.0,          # model mass [kg]
    "plant_mass": 1.2,    # true mass [kg] (model mismatch)
    "stiffness": 20.0,    # [N/m]
    "damping": 1.0,       # [N s/m]
    "law": "noilc",       # a law of ilc_opt.laws.LAWS
    "R": 1e-6,            # NOILC weight on the input change
    "noise": 1e-4,        # measurement noise std [m]
    "seed": 0,
}


def mass_spring_damper(m: float, k: float, c: float):
    """Continuous (A, B, C, D) of m q'' + c q' + k q = f, output q."""
    A = np.array([[0.0, 1.0], [-k / m, -c / m]])
    B = np.array([[0.0], [1.0 / m]])
    C = np.array([[1.0, 0.0]])
    D = np.array([[0.0]])
    return A, B, C, D


def build(**overrides) -> Problem:
    s = apply_settings(DEFAULTS, overrides)
    dt, N = s["dt"], horizon_samples(s["T"], s["dt"])  # T must be a multiple of dt
    discrete = lambda m: scipy.signal.cont2discrete(  # noqa: E731
        mass_spring_damper(m, s["stiffness"], s["damping"]), dt)
    labels = dict(state_labels=("q", "dq"), input_labels=("f",), output_labels=("q",))
    model = LinearModel(*discrete(s["mass"]), **labels, name="msd-model")
    true = LinearModel(*discrete(s["plant_mass"]), **labels, name="msd-plant")
    t = np.arange(N) * dt
    r = 0.1 * np.sin(2 * np.pi * t / s["T"]) ** 2
    return Problem(
        name="user_lti",
        model=model,
        plant=SimulatedPlant(true, x0=np.zeros(2), measurement_noise=s["noise"],
                             seed=s["seed"]),
        reference=Reference.full(r[:, None], model.output_labels),
        law=make_law(s["law"], Q=1.0, R=s["R"]),
        trials=s["trials"],
        x0=np.zeros(2),
        units={"q": "m", "dq": "m/s", "f": "N"},
        settings=s,
    )
