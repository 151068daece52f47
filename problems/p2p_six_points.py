"""Point-to-point ILC on the attitude rig: six roll targets, with or without LQR, 5 % input noise.

Thesis 6.2.4 / 6.3 (table 6.1, figs 6.2-6.9; docs/theory/tasks.rst): the roll angle
phi of the 3-DOF attitude rig must pass through ``[0.18, 0.3, 0.3, 0, -0.3, -0.3]`` rad at
``t = {1.5, 2, 3, 4, 5, 6}`` s of an 8 s trial; pitch and yaw are not tracked.

* ``feedback="lqr"`` (default): a hover LQR on the rig (x_trim = 0, u_trim = 0,
  Q = diag(1, 1, 1, 0.02, 0.02, 0.02), R = diag(2, 2, 2), i.e. roll gains 0.61 N m/rad
  and 0.143 N m s/rad) regulates all three angles to zero; the ILC signal is added to
  the LQR torques. ``feedback="none"``: the ILC input is the rig torque itself (the
  open-loop rig is a double integrator).
* ``law``: a law of :data:`ilc_opt.laws.LAWS` (``noilc``, ``gradient``, ...). NOILC:
  Q = ``q_weight``, R = ``r_input``. Gradient: ``beta="optimal"`` (5.60, zeta = ``zeta``)
  or a fixed number.
* ``points=True`` (default): point-to-point ILC, tracking only the six points (Q_t = 0 at
  every other sample: the selection Phi); ``points=False``: the standard study, tracking a
  full reference through the same points: the monotone cubic (PCHIP) interpolant of
  (0 s, 0), the six targets and (T, 0).
* plant: inertias +10 % (``inertia_scale``), rotor-speed saturation, and non-repeating
  normal input noise with std ``noise`` x |u| (default 5 %, thesis 6.3.1), seeded.

:func:`point_errors` gives the error at the six points of any trial (also of the
standard laws, whose reference has other entries too).
"""

from __future__ import annotations

import numpy as np
import scipy.interpolate

from ilc_opt import (
    Problem,
    Reference,
    SimulatedPlant,
    ValueRangeError,
    apply_settings,
    closed_loop,
    lqr_hover,
    make_law,
)
from ilc_opt.domains.quadrotor import QuadrotorParams, quadrotor
from ilc_opt.laws import LearningLaw

__all__ = ["DEFAULTS", "TARGET_TIMES", "TARGETS", "CHANNEL", "LQR_Q", "LQR_R",
           "point_reference", "smooth_reference", "point_errors", "parse_beta",
           "rig_problem", "build"]

DEFAULTS = {
    "trials": 16,
    "dt": 0.02,
    "T": 8.0,
    "feedback": "lqr",        # "lqr" or "none"
    "law": "noilc",           # a law of ilc_opt.laws.LAWS
    "points": True,           # track only the six points (else a full reference)
    "beta": "optimal",        # gradient step: "optimal" or a number
    "zeta": 1e-6,
    "q_weight": 1.0,          # NOILC Q = q I
    "r_input": 0.1,           # NOILC R = r I
    "noise": 0.05,            # input noise std as a fraction of |u|
    "inertia_scale": 1.10,    # plant inertia / model inertia
    "saturate": True,         # clip the plant's rotor speeds
    "seed": 0,
}

TARGET_TIMES = (1.5, 2.0, 3.0, 4.0, 5.0, 6.0)
TARGETS = (0.18, 0.3, 0.3, 0.0, -0.3, -0.3)
CHANNEL = "phi"
LQR_Q = (1.0, 1.0, 1.0, 0.02, 0.02, 0.02)
LQR_R = (2.0, 2.0, 2.0)
OUTPUTS = ("phi", "theta", "psi")


def point_reference(N: int, dt: float) -> Reference:
    """The six roll targets as a point-to-point reference on (phi, theta, psi)."""
    if TARGET_TIMES[-1] > (N - 1) * dt:
        raise ValueRangeError(
            f"--set T={N * dt:g}: the last target at {TARGET_TIMES[-1]} s is beyond the trial")
    return Reference.points_at_times(
        N, dt, OUTPUTS, [(t, CHANNEL, v) for t, v in zip(TARGET_TIMES, TARGETS, strict=True)])


def smooth_reference(N: int, dt: float) -> Reference:
    """Full roll reference through the targets (PCHIP through 0 at t = 0 and t = T)."""
    t = np.arange(N) * dt
    knots = np.r_[0.0, TARGET_TIMES, N * dt]
    vals = np.r_[0.0, TARGETS, 0.0]
    roll = scipy.interpolate.PchipInterpolator(knots, vals)(t)
    r = np.zeros((N, len(OUTPUTS)))
    r[:, 0] = roll
    return Reference.full(r, OUTPUTS, tracked=[CHANNEL])


def point_errors(y: np.ndarray, dt: float) -> np.ndarray:
    """Roll errors ``target - phi`` at the six target times, ``(6,)``, of outputs ``y``."""
    ref = point_reference(y.shape[0], dt)
    idx = np.flatnonzero(ref.mask[:, 0])
    return ref.values[idx, 0] - np.asarray(y)[idx, 0]


def parse_beta(text: object) -> float | str:
    """The gradient step setting: ``"optimal"`` or a number > 0."""
    if isinstance(text, str) and text != "optimal":
        try:
            return float(text)
        except ValueError:
            raise ValueRangeError(
                f"--set beta={text}: expected 'optimal' or a number > 0") from None
    return text  # type: ignore[return-value]


def rig_problem(s: dict, reference: Reference, law: LearningLaw, name: str,
                description: str, lqr_r: tuple[float, ...] = LQR_R) -> Problem:
    """The attitude-rig problem of settings ``s`` (``dt``, ``T``, ``feedback``, ``noise``,
    ``inertia_scale``, ``saturate``, ``seed``, ``trials``) learning with ``law`` to track
    ``reference``, with the hover LQR (input weight ``lqr_r``) or no feedback in the loop."""
    dt = s["dt"]
    N = int(round(s["T"] / dt))
    params = QuadrotorParams()
    rig = quadrotor("attitude", params, dt=dt)
    plant_rig = quadrotor("attitude", params, dt=dt, saturate=bool(s["saturate"]))
    if s["feedback"] == "lqr":
        ctrl = lqr_hover(rig, np.zeros(rig.nx), np.zeros(rig.nu), Q=LQR_Q, R=lqr_r)
        model = closed_loop(rig, ctrl, injection="input")
        plant_model = closed_loop(plant_rig, ctrl, injection="input")
        exog = {f"ref_{lab}": np.zeros(N) for lab in rig.state_labels}
    elif s["feedback"] == "none":
        model, plant_model, exog = rig, plant_rig, None
    else:
        raise ValueRangeError(f"--set feedback={s['feedback']}: expected 'lqr' or 'none'")
    k = s["inertia_scale"]
    x0 = np.zeros(model.nx)
    plant = SimulatedPlant(
        plant_model, x0=x0,
        params={"Ixx": params.Ixx * k, "Iyy": params.Iyy * k, "Izz": params.Izz * k},
        exog=exog, input_noise=s["noise"], seed=s["seed"])
    return Problem(
        name=name, model=model, plant=plant, reference=reference, law=law,
        trials=s["trials"], x0=x0, model_exog=exog, settings=s, description=description,
    )


def build(**overrides) -> Problem:
    """The six-point study with ``overrides`` applied to :data:`DEFAULTS`."""
    s = apply_settings(DEFAULTS, overrides)
    N = int(round(s["T"] / s["dt"]))
    reference = (point_reference(N, s["dt"]) if s["points"]
                 else smooth_reference(N, s["dt"]))
    law = make_law(s["law"], Q=s["q_weight"], R=s["r_input"], beta=parse_beta(s["beta"]),
                   zeta=s["zeta"])
    return rig_problem(s, reference, law, "p2p_six_points",
                       (__doc__ or "").strip().splitlines()[0])
