"""Quadrotor task problems: model, LQR in the loop, mismatched plant and law from a task.

The inspection-style problem files (``problems/opl_inspection.py``,
``problems/docking.py``) differ only in their task. Everything else -- the Hummingbird
model with an LQR about hover in the loop, the plant with model mismatch, steady wind,
seeded gusts, position noise, gyroscopic effects and rotor saturation, and the
(constrained) point-to-point norm-optimal learning law -- is built here by
:func:`inspection_problem` from a task and the problem's settings. A problem file merges
its own keys into :data:`QUADROTOR_DEFAULTS` and calls :func:`inspection_problem`.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import replace
from typing import Any

import numpy as np

from ...core.feedback import StateFeedback, closed_loop, lqr_hover
from ...core.filters import NoiseMatchedLowpass, ZeroPhaseLowpass
from ...core.plants import GustModel, Plant, SimulatedPlant
from ...core.safety import BackOff, KeepBest, TrustRegion
from ...core.saturation import Saturation
from ...errors import ValueRangeError
from ...estimation import ESTIMATE_MODES, EstimatedParameter, Estimation
from ...laws import make_law
from ...problems.problem import Problem
from .cascade import CascadedPID
from .constraints import rotor_speed_limits
from .domain import QuadrotorDomain
from .tasks import CompiledTask, FollowConductor, Task, compile_task
from .vehicle import (
    FORCE_LABELS,
    HEADING_FRAME,
    LAYOUTS,
    WIND_FORCES,
    QuadrotorParams,
    quadrotor,
)

__all__ = ["QUADROTOR_DEFAULTS", "SWITCH", "PLANTS", "inspection_problem", "with_tube",
           "airframe_estimation",
           "rotor_limit_for", "wrench_authority"]

#: Settings every quadrotor task problem accepts (``--set key=value``).
QUADROTOR_DEFAULTS: dict[str, Any] = {
    "trials": 10,
    "dt": 0.02,
    "law": "constrained",        # a law of ilc_opt.laws.LAWS: "constrained" (QP), "noilc", ...
    "solver": "auto",
    "mass_scale": 1.10,          # plant mass / model mass
    "inertia_scale": 1.15,       # plant inertia / model inertia
    "thrust_scale": 0.95,        # plant thrust coefficient / model thrust coefficient
    "wind_north": 0.15,          # steady wind force [N]
    "wind_east": -0.10,
    "gust_sigma": 0.03,          # gust force std [N] (0: no gusts)
    "gust_tau": 2.0,             # gust correlation time [s]
    "position_noise": 0.01,      # position measurement noise std [m]
    "output_filter": "noise",    # zero-phase low-pass of the learned-from outputs: "noise"
                                 # (cut-off per output where its noise outweighs its
                                 # motion), "lowpass" (at filter_hz) or "off"
    "filter_hz": 1.0,            # cut-off of output_filter="lowpass" [Hz]
    "rows_filter_hz": 1.0,       # low-pass of the outputs constraint rows start from (0: off)
    "trial_gain": 0.3,           # gain of the cross-trial estimate of the repeating error
    "q_position": 1.0,           # NOILC weight on position errors at the targets
    "q_yaw": 0.1,                # NOILC weight on yaw errors at the targets
    "r_input": 1e-3,             # NOILC weight on the change of the ILC input
    "lqr_position": 300.0,       # LQR state weight on position errors
    "lqr_velocity": 8.0,         # LQR state weight on velocity errors
    "time_scale": 1.0,           # stretch all task times (and T)
    "seed": 0,
    "thrust_to_weight": 0.0,     # plant's max thrust / weight from the rotor limit (0: airframe's)
    "safety": "on",              # trust region + back-off of the constrained update ("off")
    "layout": "+",               # rotor layout of the airframe: "+" (thesis) or "x"
    "plant": "model",            # "model" (the toolkit's plant) or "rotorpy" (RotorPy's X
                                 # Hummingbird; the mismatch, wind and gust settings are
                                 # the toolkit plant's and do not apply to it)
    "feedback": "lqr",           # "lqr" (hover LQR) or "pid" (cascaded position PID)
    "estimate": "off",           # "params": fit mass, inertias and thrust gain (and the
                                 # drag with drag=on, the force with force=on) after every
                                 # trial (ilc_opt.estimation); learn on the corrected model
    "drag": "off",               # "on": the model has a linear drag force and rate damping
                                 # (coefficients 0 unless estimated or from model_from)
    "force": "off",              # "on": the model has a steady external force F_x, F_y,
                                 # F_z [N] (NED; 0 unless estimated or from model_from)
}

#: Accepted values of the on/off settings (``safety``, ``drag``, ``force``) and of ``plant``.
SWITCH = ("on", "off")
PLANTS = ("model", "rotorpy")
#: Accepted values of the ``feedback`` setting.
FEEDBACK = ("lqr", "pid")
#: Accepted values of the ``output_filter`` setting.
OUTPUT_FILTERS = ("noise", "lowpass", "off")


def _output_filter(s: Mapping[str, Any],
                   dt: float) -> NoiseMatchedLowpass | ZeroPhaseLowpass | None:
    """The learned-from outputs' filter of the settings ``output_filter`` and ``filter_hz``."""
    if s["output_filter"] == "noise":
        return NoiseMatchedLowpass(dt)
    if s["output_filter"] == "lowpass" and s["filter_hz"] > 0:
        return ZeroPhaseLowpass(s["filter_hz"], dt)
    return None


def airframe_estimation(params: QuadrotorParams, drag: bool = False,
                        force: bool = False) -> Estimation:
    """What a quadrotor flight can correct in its model (``--set estimate=params``): mass,
    the three inertias, with ``drag`` (a model built with ``drag=True``) the drag and
    rate-damping coefficients (:data:`~.vehicle.DRAG_LABELS`), with ``force`` (a model
    built with ``force=True``) the steady external force (:data:`~.vehicle.FORCE_LABELS`),
    and the thrust gain, in this priority order. Priors at the nominal airframe: std 20 %
    of the mass and the thrust gain, 50 % of an inertia; a drag coefficient's prior std is
    the one that decelerates the nominal vehicle at 1/s (``m`` x 1/s for ``drag_xy,
    drag_z`` [N s/m], ``I_ii`` x 1/s for ``damping_p, q, r`` [N m s/rad]), its prior mean
    the airframe's (0 unless given); a force component's prior mean is the model's (0
    unless from ``model_from``), its std 5 % of the nominal weight ``m g`` (0.27 N for the
    Hummingbird). Bounds 0.2-5x (inertias 0.1-10x, thrust gain 0.5-1.5, drag coefficients
    0 to 20 prior stds, force components +-50 % of the weight: a steady force the rotors
    must hold against beyond that is no condition to fly in). The motion sees the thrust
    gain only through ``thrust_scale / m`` and ``thrust_scale / I``: the fit then keeps it
    at its prior (1) and the mass and inertias absorb it (what the closed loop needs).
    Measured states are fitted by one-step prediction over the last two trials."""
    inertia = [EstimatedParameter(lab, 0.1 * v, 10.0 * v, 0.5 * v)
               for lab, v in (("Ixx", params.Ixx), ("Iyy", params.Iyy), ("Izz", params.Izz))]
    rate = 1.0  # [1/s]: the deceleration rate of one prior std of a drag coefficient
    drag_scales = {"drag_xy": params.m, "drag_z": params.m, "damping_p": params.Ixx,
                   "damping_q": params.Iyy, "damping_r": params.Izz}
    aero = [EstimatedParameter(lab, 0.0, 20.0 * rate * scale, rate * scale)
            for lab, scale in drag_scales.items()] if drag else []
    weight = params.hover_thrust()
    steady = [EstimatedParameter(lab, -0.5 * weight, 0.5 * weight, 0.05 * weight)
              for lab in FORCE_LABELS] if force else []
    return Estimation([EstimatedParameter("m", 0.2 * params.m, 5.0 * params.m, 0.2 * params.m),
                       *inertia, *aero, *steady,
                       EstimatedParameter("thrust_scale", 0.5, 1.5, 0.2)],
                      segment=1, window=2)


def rotor_limit_for(params: QuadrotorParams, thrust_to_weight: float, mass_scale: float,
                    thrust_scale: float) -> float:
    """The rotor-speed limit [rad/s] at which the *plant* (mass and thrust coefficient
    scaled by the mismatch) reaches ``thrust_to_weight`` with all four rotors at it:
    ``4 b s_T omega^2 = (T/W) m s_m g``."""
    if not (np.isfinite(thrust_to_weight) and thrust_to_weight > 1.0):
        raise ValueRangeError(f"--set thrust_to_weight={thrust_to_weight}: must be > 1 "
                              "(0 keeps the airframe's rotor limit)")
    weight = params.m * mass_scale * params.g
    return float(np.sqrt(thrust_to_weight * weight / (4.0 * params.b * thrust_scale)))


def wrench_authority(params: QuadrotorParams) -> np.ndarray:
    """Largest change of thrust and of each torque from hover that the rotors can make,
    ``max_i |U_i - U_i^hover|`` over squared rotor speeds in ``[omega_min^2, omega_max^2]``:
    the trust-region radius of the ILC input (a step beyond it is physically meaningless)."""
    M = params.mixing()
    lo, hi = params.omega_min**2, params.omega_max**2
    U_max = np.clip(M, 0.0, None).sum(axis=1) * hi + np.clip(M, None, 0.0).sum(axis=1) * lo
    U_min = np.clip(M, None, 0.0).sum(axis=1) * hi + np.clip(M, 0.0, None).sum(axis=1) * lo
    hover = np.array([params.hover_thrust(), 0.0, 0.0, 0.0])
    return np.maximum(U_max - hover, hover - U_min)


def with_tube(task: Task, tube: float) -> Task:
    """``task`` with the tube radius of every :class:`FollowConductor` set to ``tube``."""
    return replace(task, segments=[
        replace(g, tube=float(tube)) if isinstance(g, FollowConductor) else g
        for g in task.segments])


def inspection_problem(
    task: Task | CompiledTask,
    settings: Mapping[str, Any],
    name: str,
    description: str = "",
    *,
    params: QuadrotorParams | None = None,
) -> Problem:
    """Build the quadrotor task problem for ``task`` with the given settings.

    Parameters
    ----------
    task : Task or CompiledTask
        The flight; a :class:`Task` is compiled on ``settings["dt"]``. The vehicle starts
        hovering at ``task.start_position`` with heading ``task.start_yaw``.
    settings : mapping
        The merged settings (:func:`ilc_opt.problems.problem.apply_settings` of a dict extending
        :data:`QUADROTOR_DEFAULTS`); every key of :data:`QUADROTOR_DEFAULTS` except
        ``time_scale`` is used here. Stored in ``Problem.settings``.
    name, description : str
        Problem name and one-line description.
    params : QuadrotorParams, optional
        Airframe of the model (default Hummingbird, its rotor layout from the ``layout``
        setting unless it has its own ``allocation``); the toolkit's plant uses it scaled
        by the mismatch settings. With ``plant="rotorpy"`` the plant is RotorPy's
        Hummingbird (:mod:`.rotorpy_plant`) and the rotor-limit group, the trust region and
        the rotor metrics and plot describe *its* rotors (RotorPy's 'x' allocation,
        ``k_eta``, ``k_m``, rotor limits, :func:`~.rotorpy_plant.rotorpy_rotors`); the model
        stays the toolkit's, so the plant differs from it as a real vehicle would.

    Returns
    -------
    Problem
        Learning model = Euler quadrotor with the LQR about hover in the loop, or with
        ``feedback="pid"`` the cascaded position PID (:class:`~.cascade.CascadedPID`)
        (inputs ``v_U1..v_U4`` added to the controller's command, exogenous
        ``ref_<state>`` = the task's nominal trajectory); plant = the same loop with
        saturation and gyroscopic effects,
        mismatched mass/inertia/thrust, steady wind, gusts and position noise (with
        ``drag="on"`` or an airframe with drag coefficients the model has the drag force and
        rate damping of :func:`~.vehicle.quadrotor`, the toolkit's plant only the
        airframe's; with ``force="on"`` the model has the steady external force, the plant
        never: its wind stays an exogenous input); law =
        :func:`ilc_opt.laws.make_law` of ``settings["law"]`` with ``Q``, ``R``, the
        solver and the constraint groups (the rotor-speed limits and the task's), which
        every trial is judged against whatever the law; domain = a
        :class:`~.domain.QuadrotorDomain` of the task and the plant's vehicle.

    Raises
    ------
    ValueRangeError
        If ``settings["law"]`` is not a registered law, settings are missing or out of
        range, ``plant="rotorpy"`` without RotorPy installed, or a
        compiled ``task`` has another sample time than ``settings["dt"]`` (the
        :class:`~ilc_opt.problems.problem.Problem` checks its domain against its model).
    """
    s = dict(settings)
    missing = sorted(set(QUADROTOR_DEFAULTS) - {"time_scale"} - set(s))
    if missing:
        raise ValueRangeError(f"problem {name!r}: settings lack {missing}")
    for key, allowed in (("safety", SWITCH), ("drag", SWITCH), ("force", SWITCH),
                         ("plant", PLANTS), ("layout", LAYOUTS),
                         ("feedback", FEEDBACK), ("output_filter", OUTPUT_FILTERS),
                         ("estimate", ESTIMATE_MODES)):
        if s[key] not in allowed:
            raise ValueRangeError(f"--set {key}={s[key]}: expected one of {list(allowed)}")
    dt = float(s["dt"])
    params = replace(params or QuadrotorParams(), layout=s["layout"])
    if s["thrust_to_weight"]:
        params = replace(params, omega_max=rotor_limit_for(
            params, float(s["thrust_to_weight"]), s["mass_scale"], s["thrust_scale"]))
    rotors, vehicle = params, None  # the plant's rotors; RotorPy's vehicle parameters
    if s["plant"] == "rotorpy":
        from .rotorpy_plant import rotorpy_hummingbird, rotorpy_rotors

        vehicle = rotorpy_hummingbird(thrust_to_weight=float(s["thrust_to_weight"]))
        rotors = rotorpy_rotors(vehicle)
    compiled = task if isinstance(task, CompiledTask) else compile_task(task, dt, limits=params)
    raw = compiled.task
    drag = s["drag"] == "on" or params.has_drag()
    force = s["force"] == "on"
    model_quad = quadrotor("euler", params, dt=dt, drag=drag, force=force)
    plant_quad = quadrotor("euler", params, dt=dt, saturate=True, gyroscopic=True,
                           drag=params.has_drag())
    x0 = model_quad.hover_state(np.asarray(raw.start_position, float), yaw=float(raw.start_yaw))
    if s["feedback"] == "pid":
        ctrl: CascadedPID | StateFeedback = CascadedPID(params)
    else:
        ctrl = lqr_hover(model_quad, x0, model_quad.hover_input(),
                         Q=[20, 20, 5, *[s["lqr_position"]] * 3, 1, 1, 1,
                            *[s["lqr_velocity"]] * 3],
                         R=[1.0, 40.0, 40.0, 40.0], heading_frame=HEADING_FRAME)
    model = closed_loop(model_quad, ctrl)
    plant_model = closed_loop(plant_quad, ctrl)
    ref_exog = {f"ref_{lab}": compiled.nominal_states[:, i]
                for i, lab in enumerate(model_quad.state_labels)
                if f"ref_{lab}" in model.exog_labels}
    x0 = np.r_[x0, np.zeros(model.nx - x0.size)]  # controller states (PID integrals) at 0
    plant: Plant = SimulatedPlant(
        plant_model, x0=x0,
        params={"m": params.m * s["mass_scale"], "Ixx": params.Ixx * s["inertia_scale"],
                "Iyy": params.Iyy * s["inertia_scale"], "Izz": params.Izz * s["inertia_scale"],
                "thrust_scale": s["thrust_scale"]},
        exog={**ref_exog, "F_wind_x": s["wind_north"], "F_wind_y": s["wind_east"]},
        gusts=(GustModel(WIND_FORCES, sigma=s["gust_sigma"], tau=s["gust_tau"])
               if s["gust_sigma"] > 0 else None),
        measurement_noise=np.array([s["position_noise"]] * 3 + [0.0]),
        seed=s["seed"],
    )
    if vehicle is not None:
        from .rotorpy_plant import RotorPyPlant

        plant = RotorPyPlant(model, x0, ref_exog, vehicle=vehicle, seed=s["seed"],
                             measurement_noise=np.array([s["position_noise"]] * 3 + [0.0]))
    Q = np.array([s["q_position"]] * 3 + [s["q_yaw"]])
    groups = [rotor_speed_limits(rotors, name="rotor_limits"), *compiled.constraints]
    safe = s["safety"] == "on"
    law = make_law(s["law"], Q=Q, R=s["r_input"], constraints=groups, solver=s["solver"],
                   trust_region=TrustRegion(radius=0.25 * wrench_authority(rotors),
                                            max_fraction=2.0, min_fraction=0.05,
                                            noise_floor=0.1) if safe else None,
                   backoff=BackOff() if safe else None,
                   keep_best=KeepBest() if safe else None)
    return Problem(
        name=name, model=model, plant=plant, reference=compiled.reference,
        law=law, trials=s["trials"], x0=x0, model_exog=ref_exog, constraints=groups,
        domain=QuadrotorDomain(task=compiled, vehicle=plant_quad, rotors=rotors), settings=s,
        description=description,
        output_filter=_output_filter(s, dt),
        saturation=() if vehicle is None else (
            Saturation("rotor_limits", tuple(f"omega_cmd{i}" for i in range(1, 5)),
                       lower=rotors.omega_min, upper=rotors.omega_max),),
        trial_gain=float(s["trial_gain"]),
        constraint_filter=(ZeroPhaseLowpass(s["rows_filter_hz"], dt)
                           if s["rows_filter_hz"] > 0 else None),
        estimation=(airframe_estimation(params, drag, force) if s["estimate"] == "params"
                    else None),
    )
