"""Timed move: a mass pushed 1 m and held, its force limit known only to the plant.

A double integrator ``m p'' = f`` (position tracked, force the ILC input) moves 1 m along a
minimum-jerk path in the first 60 % of the trial and holds. The law's force bound is the
data sheet's ``f_max`` (3 N); the plant's amplifier clips the force at ``f_clip`` (2 N)
and reports the command it was given (extra ``f_cmd``), declared as saturation of the
force group. The path's peak force is ``5.77 m / (0.6 T s)^2`` (4.0 N at time scale 1),
so the task is infeasible on the plant below ``s = 1.41`` and on the model, under the
law's bound alone, below ``s = 1.15``; the feasibility check, which counts the plant's
declared clip, finds 1.41.
"""

from __future__ import annotations

import numpy as np
import scipy.signal

from ilc_opt import LinearModel, Problem, Reference, SignalBounds, apply_settings
from ilc_opt.core.plants import Measurement
from ilc_opt.core.saturation import Saturation
from ilc_opt.laws.constrained import ConstrainedNormOptimal

DEFAULTS = {
    "trials": 8,
    "dt": 0.02,
    "T": 2.0,            # trial length at time_scale 1 [s]
    "time_scale": 1.0,   # stretch the trial (and its move) in time
    "f_max": 3.0,        # the law's force bound [N]
    "f_clip": 2.0,       # the force at which the plant clips [N]
}


class ClippingPlant:
    """The model's double integrator with the force clipped at ``f_clip``; reports the
    commanded force as the extra ``f_cmd``."""

    def __init__(self, model: LinearModel, f_clip: float) -> None:
        self.model, self.f_clip = model, f_clip

    def run(self, u: np.ndarray, trial: int) -> Measurement:
        f = np.clip(u, -self.f_clip, self.f_clip)
        sim = self.model.simulate(np.zeros(2), f)
        return Measurement(y=sim.y, x=sim.x, extras={"f_cmd": np.asarray(u)[:, 0]})


def build(**overrides: object) -> Problem:
    s = apply_settings(DEFAULTS, overrides)
    dt, T = s["dt"], s["T"] * s["time_scale"]
    N = int(round(T / dt))
    A, B, C, D = np.array([[0.0, 1.0], [0.0, 0.0]]), np.array([[0.0], [1.0]]), \
        np.array([[1.0, 0.0]]), np.array([[0.0]])
    Ad, Bd, Cd, Dd, _ = scipy.signal.cont2discrete((A, B, C, D), dt)
    model = LinearModel(Ad, Bd, Cd, Dd, dt=dt, state_labels=("p", "v"), input_labels=("f",),
                        output_labels=("p",), name="mass")
    a = np.clip(np.arange(N) * dt / (0.6 * T), 0.0, 1.0)
    r = a**3 * (10.0 - 15.0 * a + 6.0 * a**2)
    force = SignalBounds("force", labels=("f",), lower=-s["f_max"], upper=s["f_max"],
                         unit="N")
    return Problem(
        name="timed_move", model=model, plant=ClippingPlant(model, s["f_clip"]),
        reference=Reference.full(r[:, None], model.output_labels),
        law=ConstrainedNormOptimal(Q=100.0, R=1e-4, constraints=[force]),
        trials=s["trials"], x0=np.zeros(2), settings=s,
        saturation=(Saturation("force", ("f_cmd",), lower=-s["f_clip"], upper=s["f_clip"]),),
        units={"p": "m", "v": "m/s", "f": "N"},
    )
