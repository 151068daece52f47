"""Table 6.1 in the thesis' setting: standard vs point-to-point gradient ILC on phi, theta, psi.

Thesis 6.2.4 / 6.3.1 (table 6.1, figs 6.1-6.7; docs/theory/tasks.rst), as the thesis sets
it up, so its numbers can be put beside ours:

* channels: roll phi, pitch theta and yaw psi of the 3-DOF attitude rig are all tracked;
* the **standard** law (``points=False``) tracks the whole-trajectory references of
  fig. 6.1/5.11 on every sample: phi and theta the single-period sine
  ``0.35 sin(2 pi t / T)`` (the thesis' equal phi/theta norms), psi the 0.35 rad step held
  on [1 s, 7 s) (``psi_reference="step"``; ``"sine"`` or ``"zero"`` are the alternatives).
  These references do not pass through the six targets;
* the **point-to-point** law (``points=True``) tracks only the six targets
  ``[0.18, 0.3, 0.3, 0, -0.3, -0.3]`` rad at ``t = {1.5, 2, 3, 4, 5, 6}`` s on each of
  phi, theta and psi (the one target vector of 6.2.4, applied to all three channels);
* metric: each law's own error, per channel -- the standard law's whole-trajectory norm,
  the p2p law's norm at its 6 x 3 points (``channel_norms`` of the runner);
* trials: 1000 (the thesis reports trials 500 and 1000);
* feedback: none (the ILC torque drives the rig) or the hover LQR of
  ``problems/p2p_six_points.py`` (the thesis states no LQR weights; ours are
  Q = diag(1, 1, 1, 0.02, 0.02, 0.02), R = ``lqr_r_scale`` x diag(2, 2, 2));
* law: gradient ILC (table 6.1 is gradient only) with the optimal step (5.60), zeta =
  ``zeta``, or a fixed ``beta``; ``law="noilc"`` (Q = ``q_weight``, R = ``r_input``,
  the thesis' p2p NOILC uses Q = R = I) also works;
* noise: non-repeating normal input noise, std ``noise`` x |u| (6.3.1: 5 %, the "with
  disturbance" columns); ``noise=0`` for the "without disturbance" columns;
* plant: inertias +10 % (``inertia_scale``) and rotor-speed saturation, as elsewhere.

The sample time is not stated in the thesis: dt = 0.02 s (N = 400) by default.
"""

from __future__ import annotations

import numpy as np
from attitude_sine_step import AMPLITUDE, STEP_OFF, STEP_ON
from p2p_six_points import LQR_R, TARGET_TIMES, TARGETS, parse_beta, rig_problem

from ilc_opt import (
    Problem,
    Reference,
    ValueRangeError,
    apply_settings,
    make_law,
)

__all__ = ["DEFAULTS", "OUTPUTS", "PSI_REFERENCES", "standard_reference", "point_reference",
           "build"]

DEFAULTS = {
    "trials": 1000,
    "dt": 0.02,
    "T": 8.0,
    "feedback": "none",        # "none" or "lqr"
    "lqr_r_scale": 1.0,        # LQR input weight R = lqr_r_scale x diag(2, 2, 2)
    "law": "gradient",         # a law of ilc_opt.laws.LAWS
    "points": True,            # True: the six points; False: the standard references
    "psi_reference": "step",   # standard law's yaw reference: "step", "sine" or "zero"
    "beta": "optimal",         # gradient step: "optimal" (5.60) or a number
    "zeta": 1e-6,
    "q_weight": 1.0,           # NOILC Q = q I
    "r_input": 1.0,            # NOILC R = r I (thesis 6.3.2: R = I)
    "noise": 0.05,             # input noise std as a fraction of |u|
    "inertia_scale": 1.10,     # plant inertia / model inertia
    "saturate": True,          # clip the plant's rotor speeds
    "seed": 0,
}

OUTPUTS = ("phi", "theta", "psi")
PSI_REFERENCES = ("step", "sine", "zero")


def standard_reference(N: int, dt: float, psi: str = "step") -> Reference:
    """Whole-trajectory references: sine on phi and theta, ``psi`` on yaw (docstring)."""
    if psi not in PSI_REFERENCES:
        raise ValueRangeError(f"--set psi_reference={psi}: expected one of {PSI_REFERENCES}")
    T = N * dt
    if T <= STEP_OFF:
        raise ValueRangeError(f"--set T={T:g}: must exceed the step's end at {STEP_OFF} s")
    t = np.arange(N) * dt
    sine = AMPLITUDE * np.sin(2 * np.pi * t / T)
    step = np.where((t >= STEP_ON - 1e-9) & (t < STEP_OFF - 1e-9), AMPLITUDE, 0.0)
    yaw = {"step": step, "sine": sine, "zero": np.zeros(N)}[psi]
    return Reference.full(np.stack([sine, sine, yaw], axis=1), OUTPUTS)


def point_reference(N: int, dt: float) -> Reference:
    """The six targets on each of phi, theta and psi (18 tracked entries)."""
    if TARGET_TIMES[-1] > (N - 1) * dt:
        raise ValueRangeError(
            f"--set T={N * dt:g}: the last target at {TARGET_TIMES[-1]} s is beyond the trial")
    return Reference.points_at_times(
        N, dt, OUTPUTS, [(t, c, v) for c in OUTPUTS
                         for t, v in zip(TARGET_TIMES, TARGETS, strict=True)])


def build(**overrides) -> Problem:
    """The table 6.1 study with ``overrides`` applied to :data:`DEFAULTS`."""
    s = apply_settings(DEFAULTS, overrides)
    dt = s["dt"]
    N = int(round(s["T"] / dt))
    reference = (point_reference(N, dt) if s["points"]
                 else standard_reference(N, dt, s["psi_reference"]))
    law = make_law(s["law"], Q=s["q_weight"], R=s["r_input"], beta=parse_beta(s["beta"]),
                   zeta=s["zeta"])
    return rig_problem(s, reference, law, "thesis_p2p",
                       (__doc__ or "").strip().splitlines()[0],
                       lqr_r=tuple(s["lqr_r_scale"] * v for v in LQR_R))
