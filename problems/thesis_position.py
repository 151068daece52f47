"""Position control, 8 s 3-D excursion: gradient or norm-optimal ILC with a cascaded PID or LQR.

The position-control study of thesis 5.9 (figs 5.26, 5.27, table 5.8; docs/theory/tasks.rst):
the Hummingbird (``euler`` model, outputs the NED position x, y, z) tracks a 3-D
reference with a feedback controller in the loop, and the learning law adds its signal to
the controller's wrench command (``injection="input"``, thesis fig. 4.1). Trial 0 (zero ILC
input) is the feedback controller alone: the "baseline feedback controller" of table 5.8.

The thesis states neither the reference, nor the trial count, the gains, the noise or the
number of repetitions of this study; the values chosen here (each a ``--set`` key):

* horizon ``T = 8 s`` and ``dt = 0.02 s`` as in the attitude studies of the same chapter,
  16 trials (fig. 5.11's count);
* reference (NED, from hover at the origin, at rest at both ends): one excursion to the
  north-east and back, ``x = y = A sin^2(pi t/T)`` (one reference on both horizontal axes,
  as the thesis' equal x and y norms of table 5.8 suggest), and a climb and descent
  ``z = -h sin^2(pi t/T)``, with ``A = amplitude = 1 m``, ``h = climb = 0.5 m``; unlike
  the attitude sine of fig. 5.11 it starts at rest, so no part of the error is
  unreachable by construction; the controllers get the reference velocity as a
  feed-forward;
* ``feedback="pid"``: the cascaded position PID of :mod:`ilc_opt.domains.quadrotor.cascade`
  (position loop ``wn = pos_wn = 3 rad/s``, ``zeta = 0.8``, integral ``ki = 1 /s^3``;
  attitude PID ``kp = 0.685 N m/rad``, ``kd = 0.12 N m s/rad``, ``ki = 0.3`` as in the
  attitude study);
  ``feedback="lqr"``: the hover LQR of the inspection problems (position weight
  ``lqr_position = 300``, velocity ``lqr_velocity = 8``; R = diag(1, 40, 40, 40));
* laws: ``gradient_optimal`` (default; the thesis' G-ILC, whose step is computed by
  (5.60) every trial), ``gradient`` with a fixed ``beta`` (the thesis' 0.1 of ch. 5),
  ``noilc`` with the thesis' ``Q = 0.1 I`` (fig. 5.25's choice) and ``R = r_input I``,
  ``r_input = 0.1`` (the thesis gives no R here; Q/R = 1 as in its 6.3.2, Q = R = I),
  or ``none``;
* ``disturbance="on"``: non-repeating force noise on the vehicle, the thesis' "5 % of the
  input" (6.3.1) read as a random force of standard deviation ``noise = 5 %`` of the hover
  thrust m g on each NED axis, white (correlation time ``noise_tau = 0.005 s``, below the
  sample time; a fresh draw every trial and every repetition ``seed``); ``"off"``: none,
  so every repetition is the same;
* the plant is the model (the thesis' simulation) unless ``mass_scale``,
  ``inertia_scale`` or ``thrust_scale`` differ from 1; rotor speeds are clipped to
  ``[0, omega_max]`` on the plant.

The domain reports the per-axis error norms ``error_norm_x/_y/_z`` (2-norms over the
trial, measured error) that table 5.8 lists.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from ilc_opt import (
    GustModel,
    Problem,
    Reference,
    SimulatedPlant,
    ValueRangeError,
    apply_settings,
    closed_loop,
    lqr_hover,
    make_law,
)
from ilc_opt.domains.quadrotor import WIND_FORCES, QuadrotorParams, quadrotor
from ilc_opt.domains.quadrotor.cascade import CascadedPID
from ilc_opt.learning.runner import TrialRecord
from ilc_opt.problems.domain import MetricSpec, PlotContext, SignalLookup

__all__ = ["DEFAULTS", "FEEDBACK", "reference", "build", "AxisErrorNorms"]

DEFAULTS = {
    "trials": 16,
    "dt": 0.02,
    "T": 8.0,
    "amplitude": 1.0,          # A [m]
    "climb": 0.5,              # h [m]
    "feedback": "pid",         # "pid" (cascaded) or "lqr"
    "law": "gradient_optimal", # a law of ilc_opt.laws.LAWS
    "beta": 0.1,               # fixed gradient step (thesis ch. 5)
    "zeta": 1e-6,              # regulariser of the optimal step (5.60)
    "q_weight": 0.1,           # NOILC Q = q I (thesis fig. 5.25)
    "r_input": 0.1,            # NOILC R = r I (Q/R = 1 as in thesis 6.3.2)
    "disturbance": "on",       # "on" / "off": non-repeating force noise
    "noise": 0.05,             # force noise std / (m g)
    "noise_tau": 0.005,        # its correlation time [s] (< dt: white)
    "pos_wn": 3.0,             # cascaded PID: position-loop natural frequency [rad/s]
    "pos_zeta": 0.8,           # ... and damping
    "pos_ki": 1.0,             # ... integral gain [1/s^3]
    "lqr_position": 300.0,     # LQR weights (as the inspection problems)
    "lqr_velocity": 8.0,
    "mass_scale": 1.0,         # plant / model
    "inertia_scale": 1.0,
    "thrust_scale": 1.0,
    "seed": 0,
}

FEEDBACK = ("pid", "lqr")
_POS = ("x", "y", "z")


def reference(t: np.ndarray, T: float, amplitude: float, climb: float
              ) -> tuple[np.ndarray, np.ndarray]:
    """Reference positions and velocities ``(N, 3)`` each (see the module docstring)."""
    w = np.pi / T
    s, ds = np.sin(w * t) ** 2, w * np.sin(2 * w * t)  # sin^2(w t) and its derivative
    pos = np.stack([amplitude * s, amplitude * s, -climb * s], axis=1)
    vel = np.stack([amplitude * ds, amplitude * ds, -climb * ds], axis=1)
    return pos, vel


@dataclass(frozen=True)
class AxisErrorNorms:
    """Domain of the study: the 2-norm of the measured error per position axis."""

    dt: float
    output_labels: tuple[str, ...] = _POS
    plot_files: tuple[str, ...] = ()

    @property
    def units(self) -> Mapping[str, str]:
        return {c: "m" for c in self.output_labels}

    @property
    def metrics(self) -> tuple[MetricSpec, ...]:
        return tuple(MetricSpec(f"error_norm_{c}", f"||e_{c}||", "m", brief=True)
                     for c in self.output_labels)

    def measure(self, record: TrialRecord, values: SignalLookup) -> dict[str, float | None]:
        e = np.asarray(record.e, dtype=float)
        return {f"error_norm_{c}": float(np.linalg.norm(e[:, i]))
                for i, c in enumerate(self.output_labels)}

    def draw_plots(self, ctx: PlotContext) -> None:
        return None


def build(**overrides) -> Problem:
    """The position study with ``overrides`` applied to :data:`DEFAULTS`."""
    s = apply_settings(DEFAULTS, overrides)
    if s["feedback"] not in FEEDBACK:
        raise ValueRangeError(f"--set feedback={s['feedback']}: expected one of {FEEDBACK}")
    if s["disturbance"] not in ("on", "off"):
        raise ValueRangeError(f"--set disturbance={s['disturbance']}: expected 'on' or 'off'")
    dt, T = s["dt"], s["T"]
    N = int(round(T / dt))
    t = np.arange(N) * dt
    P = QuadrotorParams()
    model_quad = quadrotor("euler", P, dt=dt, outputs=_POS)
    plant_quad = quadrotor("euler", P, dt=dt, outputs=_POS, saturate=True)
    pos, vel = reference(t, T, s["amplitude"], s["climb"])
    if s["feedback"] == "pid":
        wn, zeta = s["pos_wn"], s["pos_zeta"]
        ctrl = CascadedPID(P, kp_pos=wn**2, kd_pos=2 * zeta * wn, ki_pos=s["pos_ki"])
        ref = {"x": pos[:, 0], "y": pos[:, 1], "z": pos[:, 2], "psi": 0.0,
               "dx": vel[:, 0], "dy": vel[:, 1], "dz": vel[:, 2]}
    else:
        ctrl = lqr_hover(model_quad, model_quad.hover_state(), model_quad.hover_input(),
                         Q=[20, 20, 5, *[s["lqr_position"]] * 3, 1, 1, 1,
                            *[s["lqr_velocity"]] * 3], R=[1.0, 40.0, 40.0, 40.0])
        ref = {lab: 0.0 for lab in model_quad.state_labels}
        ref.update(x=pos[:, 0], y=pos[:, 1], z=pos[:, 2], dx=vel[:, 0], dy=vel[:, 1],
                   dz=vel[:, 2])
    model = closed_loop(model_quad, ctrl, injection="input")
    ref_exog = {f"ref_{k}": np.broadcast_to(v, (N,)).astype(float) for k, v in ref.items()}
    x0 = np.zeros(model.nx)
    noisy = s["disturbance"] == "on" and s["noise"] > 0
    plant = SimulatedPlant(
        closed_loop(plant_quad, ctrl, injection="input"), x0=x0,
        params={"m": P.m * s["mass_scale"], "Ixx": P.Ixx * s["inertia_scale"],
                "Iyy": P.Iyy * s["inertia_scale"], "Izz": P.Izz * s["inertia_scale"],
                "thrust_scale": s["thrust_scale"]},
        exog=ref_exog,
        gusts=GustModel(WIND_FORCES, sigma=s["noise"] * P.m * P.g, tau=s["noise_tau"])
        if noisy else None,
        seed=s["seed"])
    return Problem(
        name="thesis_position", model=model, plant=plant,
        reference=Reference.full(pos, model.output_labels),
        law=make_law(s["law"], Q=s["q_weight"], R=s["r_input"], beta=s["beta"],
                     zeta=s["zeta"]),
        trials=s["trials"], x0=x0, model_exog=ref_exog, settings=s,
        domain=AxisErrorNorms(dt=dt),
        description=(__doc__ or "").strip().splitlines()[0],
    )
