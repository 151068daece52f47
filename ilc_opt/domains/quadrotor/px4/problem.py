"""PX4 task problems: learn the offboard setpoints of a quadrotor task through PX4.

:func:`px4_problem` builds, from a :class:`~..tasks.Task` and the settings of
:data:`PX4_DEFAULTS`, a problem whose

* **model** is PX4's control cascade closed around SIH's quadrotor
  (:func:`~.cascade.px4_closed_loop`), with PX4's parameters (:class:`~.cascade.PX4Params`;
  a ULog's parameters with ``--set px4_params=FLIGHT.ulg``), its allocator passing the
  motor demand on unsaturated (``motor_saturation=False``: the plan keeps the demand
  within the motor limits, where PX4's allocator does the same, and a saturated trial
  linearised with the saturation mispredicts the plan that leaves it);
* **ILC input** is the offset ``v`` of the ten offboard setpoint fields (position,
  velocity, acceleration feed-forward, yaw) from the task's nominal setpoint ``ref``
  (its minimum-jerk path: position, velocity, acceleration, heading), so trial 0 is PX4
  flying the plain reference with its own feed-forward;
* **plant** is PX4 SITL (:class:`~.plant.PX4SitlPlant`, ``plant=sitl``) or, for studies
  without SITL, the cascade with PX4's saturating allocator and position noise
  (``plant=model``);
* **constraints** are the task's (holds, the conductor tube, docking at rest) and PX4's
  limits, predicted from the measured signals: the setpoint's horizontal speed within
  ``MPC_XY_VEL_MAX`` and its vertical speed within ``-MPC_Z_VEL_MAX_UP .. MPC_Z_VEL_MAX_DN``,
  its horizontal acceleration within ``MPC_ACC_HOR_MAX`` (both horizontal limits as the
  octagon inscribed in the circle), the predicted tilt of the thrust setpoint within
  ``tilt_fraction * MPC_TILTMAX_AIR``, and the motor commands the allocator is asked for
  (``md1..md4``, before its desaturation) within ``[motor_margin, 1 - motor_margin]``: PX4
  desaturates and clips its outputs to [0, 1], so a plan at a bound is already saturated,
  and a desaturated output no longer says how far the demand lies beyond, while the
  demand does;
* **domain** is :class:`~.domain.PX4Domain` (task metrics on the estimate and the truth,
  the estimator's error, motor saturation).

``positioning`` says where PX4's position comes from: ``px4`` (its own EKF2 on SIH's
GPS-grade sensors: the estimate errs by about half a metre, mostly a bias that changes
from boot to boot, so no tube tighter than that can hold on the truth) or ``precise``
(SITL's ground truth fed back to EKF2 as an external vision source with
``precise_noise`` [m] of white noise, like RTK or motion capture; see
:class:`~.plant.PX4SitlPlant`).
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Mapping
from dataclasses import replace
from typing import Any

import numpy as np

from ....core.constraints import ConstraintGroup, LinearRows, SignalBounds
from ....core.filters import NoiseMatchedLowpass, ZeroPhaseLowpass
from ....core.model import Model
from ....core.plants import Plant, SimulatedPlant
from ....core.safety import BackOff, TrustRegion
from ....errors import IlcWarning, ValueRangeError
from ....estimation import ESTIMATE_MODES, EstimatedParameter, Estimation
from ....laws import make_law
from ....problems.problem import Problem
from ..tasks import CompiledTask, FollowConductor, Task, VehicleLimits, compile_task
from .cascade import (
    SETPOINT_LABELS,
    PX4Params,
    px4_allocation_matrix,
    px4_closed_loop,
    px4_hover_state,
)
from .domain import PX4Domain
from .flight import SettleCriterion
from .plant import PX4SitlPlant

__all__ = ["PX4_DEFAULTS", "px4_problem", "px4_limit_groups", "nominal_setpoints",
           "POSITIONING", "sih_estimation"]

#: settings every PX4 task problem accepts (``--set key=value``)
PX4_DEFAULTS: dict[str, Any] = {
    "trials": 9,
    "dt": 0.02,
    "law": "constrained",
    "solver": "auto",
    "plant": "sitl",             # "sitl" (PX4 SITL with SIH) or "model" (the PX4 model)
    "px4_sitl": "",              # run-sitl (default: ILC_OPT_PX4_SITL, else the PATH)
    "px4_params": "",            # a ULog whose parameters the model takes (default: PX4's)
    "speed": 4.0,                # SITL's simulated-time speed-up (wall time only)
    "instance": -1,              # SITL instance index (MAVLink port offset; -1: a free one)
    "positioning": "px4",        # "px4" (EKF2 on GPS-grade sensors) or "precise"
    "precise_noise": 0.01,       # std [m] of the precise position fed to EKF2
    "t_max": 0.0,                # SIH_T_MAX: thrust per rotor [N] (0: PX4's default)
    "motor_margin": 0.05,        # motor commands kept in [margin, 1 - margin]
    "accel_margin": 0.5,         # the task's nominal path may ask this share of the
                                 # acceleration the vehicle's thrust leaves beyond hover
    "tilt_fraction": 0.9,        # predicted tilt kept within this share of MPC_TILTMAX_AIR
    "q_position": 1.0,           # NOILC weight on position errors at the targets
    "q_yaw": 0.1,                # NOILC weight on yaw errors at the targets
    "r_position": 1e-3,          # weights on the change of the position offsets [1/m^2]
    "r_velocity": 1e-2,          # ... of the velocity offsets
    "r_acceleration": 1e-2,      # ... of the acceleration feed-forward offsets
    "r_yaw": 1e-2,               # ... of the yaw offset
    "trial_gain": 0.2,           # gain of the cross-trial estimate of the repeating error
    "trial_gain_decay": "on",    # "on": the mean of the trials so far until it falls to
                                 # trial_gain (no SIH flight repeats another's noise)
    "output_filter": "noise",    # zero-phase low-pass of the learned-from outputs
    "safety": "on",
    "position_noise": 0.02,      # plant=model: position measurement noise std [m]
    "seed": 0,
    "time_scale": 1.0,           # stretch every task time
    "estimate": "off",           # "params": fit SIH's mass, inertias, drag, motor lag and
                                 # thrust after every trial and learn on the corrected model
}

#: when the vehicle counts as settled at the start, per positioning: every trial should
#: start from the same state, so as tight as the vehicle holds still. In SIH, PX4's tilt
#: estimate wanders by about a degree even on a precise position (SIH's IMU noise), which
#: moves the hovering vehicle by several centimetres; its GPS-grade estimate wanders by
#: tenths of a metre
SETTLE = {"px4": SettleCriterion(position_tol=0.3, speed_tol=0.3, hold_s=1.0),
          "precise": SettleCriterion(position_tol=0.1, speed_tol=0.1, hold_s=0.5)}
#: accepted values of ``positioning``, ``plant``
POSITIONING = ("px4", "precise")
_PLANTS = ("sitl", "model")
_OCTAGON = np.array([[math.cos(a), math.sin(a)] for a in np.arange(8) * math.pi / 4])


def _cascade(params: PX4Params, dt: float, *, motor_saturation: bool = True) -> Model:
    """PX4's closed loop (:func:`~.cascade.px4_closed_loop`) with the estimated velocity
    ``dx, dy, dz`` as signals (measured, though no state PX4's log gives with the rest),
    interpreted: gcc -O3 on the generated linearisation of this 41-state map with its
    substeps unrolled took minutes and 5 GB; interpreted it is seconds per trial."""
    model = px4_closed_loop(params, dt=dt, motor_saturation=motor_saturation)
    model = model.with_signals({lab: model.x[model.state_index(lab)[0]]
                                for lab in ("dx", "dy", "dz")})
    model.codegen = False
    return model


def nominal_setpoints(compiled: CompiledTask) -> dict[str, np.ndarray]:
    """The task's nominal offboard setpoint ``{ref_<l>: (N,)}``: position, velocity and
    acceleration of its minimum-jerk path and its heading."""
    X = compiled.nominal_states
    col = {lab: X[:, i] for i, lab in enumerate(compiled.state_labels)}
    acc = compiled.nominal_acceleration
    values = {"x": col["x"], "y": col["y"], "z": col["z"], "vx": col["dx"], "vy": col["dy"],
              "vz": col["dz"], "ax": acc[:, 0], "ay": acc[:, 1], "az": acc[:, 2],
              "yaw": col["psi"]}
    return {f"ref_{lab}": np.asarray(values[lab], float).copy() for lab in SETPOINT_LABELS}


def px4_limit_groups(params: PX4Params, *, motor_margin: float,
                     tilt_fraction: float) -> list[ConstraintGroup]:
    """PX4's limits on what is planned and on what PX4 will do with it (module docstring).

    The horizontal limits are the regular octagon inscribed in the circle of radius ``r``,
    rows ``(cos a_i, sin a_i) . v <= r cos(pi/8)``, ``a_i = i pi/4``: inside the circle, so
    a plan that meets them meets PX4's limit.
    """
    if not 0.0 <= motor_margin < 0.5:
        raise ValueRangeError(f"--set motor_margin={motor_margin}: expected 0 <= margin < 0.5")
    if not 0.0 < tilt_fraction <= 1.0:
        raise ValueRangeError(f"--set tilt_fraction={tilt_fraction}: expected 0 < f <= 1")
    shrink = math.cos(math.pi / 8)
    vxy = float(params.MPC_XY_VEL_MAX) * shrink
    axy = float(params.MPC_ACC_HOR_MAX) * shrink
    tilt_max = tilt_fraction * math.radians(float(params.MPC_TILTMAX_AIR))
    return [
        LinearRows("px4:setpoint_speed_xy", labels=("sp_vx", "sp_vy"), H=_OCTAGON,
                   lower=np.full(8, -np.inf), upper=np.full(8, vxy), unit="m/s"),
        SignalBounds("px4:setpoint_speed_z", labels=("sp_vz",),
                     lower=-float(params.MPC_Z_VEL_MAX_UP), upper=float(params.MPC_Z_VEL_MAX_DN),
                     unit="m/s"),
        LinearRows("px4:setpoint_accel_xy", labels=("sp_ax", "sp_ay"), H=_OCTAGON,
                   lower=np.full(8, -np.inf), upper=np.full(8, axy), unit="m/s^2"),
        # a tilt is never negative: the lower bound -tilt_max changes no plan and caps the
        # back-off at half the limit (a one-sided row takes any back-off, and one sample's
        # prediction error of the tilt on SITL reached 0.9 rad)
        SignalBounds("px4:tilt", labels=("tilt",), lower=-tilt_max, upper=tilt_max,
                     unit="rad"),
        SignalBounds("px4:motors", labels=("md1", "md2", "md3", "md4"), lower=motor_margin,
                     upper=1.0 - motor_margin, unit="1"),
    ]


def _weights(s: Mapping[str, Any]) -> np.ndarray:
    per = {"x": "r_position", "y": "r_position", "z": "r_position", "vx": "r_velocity",
           "vy": "r_velocity", "vz": "r_velocity", "ax": "r_acceleration",
           "ay": "r_acceleration", "az": "r_acceleration", "yaw": "r_yaw"}
    return np.array([float(s[per[lab]]) for lab in SETPOINT_LABELS])


def px4_problem(task: Task | CompiledTask, settings: Mapping[str, Any], name: str,
                description: str = "") -> Problem:
    """Build the PX4 task problem for ``task`` with the given settings (module docstring).

    Parameters
    ----------
    task : the flight (a :class:`Task` is compiled on ``settings["dt"]`` with the
        limits of PX4's vehicle); the vehicle settles at ``task.start_position`` with
        heading ``task.start_yaw`` before sample 0.
    settings : the merged settings (every key of :data:`PX4_DEFAULTS` but ``time_scale``).
    name, description : the problem's name and one-line description.

    Raises
    ------
    ValueRangeError
        A setting out of range or of the wrong choice, a missing setting.
    """
    s = dict(settings)
    missing = sorted(set(PX4_DEFAULTS) - {"time_scale"} - set(s))
    if missing:
        raise ValueRangeError(f"problem {name!r}: settings lack {missing}")
    for key, allowed in (("positioning", POSITIONING), ("plant", _PLANTS),
                         ("estimate", ESTIMATE_MODES),
                         ("safety", ("on", "off")), ("output_filter", ("noise", "off")),
                         ("trial_gain_decay", ("on", "off"))):
        if s[key] not in allowed:
            raise ValueRangeError(f"--set {key}={s[key]}: expected one of {list(allowed)}")
    dt = float(s["dt"])
    params = PX4Params.from_ulog(s["px4_params"]) if s["px4_params"] else PX4Params()
    vehicle: dict[str, float | int] = {}
    if s["t_max"]:
        if not (np.isfinite(s["t_max"]) and s["t_max"] > 0):
            raise ValueRangeError(f"--set t_max={s['t_max']}: expected a thrust > 0 [N]")
        params = replace(params, SIH_T_MAX=float(s["t_max"]))
        # PX4 starts from the weaker vehicle's hover thrust (its estimator refines it)
        params = replace(params, MPC_THR_HOVER=round(params.hover_thrust(), 4))
        vehicle.update(SIH_T_MAX=float(s["t_max"]), MPC_THR_HOVER=params.MPC_THR_HOVER)
    lift = 4 * params.SIH_T_MAX / (params.SIH_MASS * params.gravity())
    if not 0.0 < float(s["accel_margin"]) <= 1.0:
        raise ValueRangeError(f"--set accel_margin={s['accel_margin']}: expected 0 < m <= 1")
    limits = VehicleLimits(max_speed=float(params.MPC_XY_VEL_MAX), max_accel=max(
        float(s["accel_margin"]) * min(lift - 1.0, 1.0) * params.gravity(), 0.1))
    compiled = task if isinstance(task, CompiledTask) else compile_task(task, dt, limits=limits)
    raw = compiled.task
    # the model learnt with passes the allocator's demand on: the plan keeps it within the
    # motor limits, where PX4's allocator does the same (px4_closed_loop)
    model = _cascade(params, dt, motor_saturation=False)
    ref = nominal_setpoints(compiled)
    start = np.asarray(raw.start_position, float)
    x0 = px4_hover_state(params, tuple(start), yaw=float(raw.start_yaw))
    noise = float(s["precise_noise"])
    if s["positioning"] == "precise":
        if not (np.isfinite(noise) and noise > 0):
            raise ValueRangeError(f"--set precise_noise={noise}: expected a std > 0 [m]")
    allocation = px4_allocation_matrix(params)
    plant: Plant
    if s["plant"] == "sitl":
        plant = PX4SitlPlant(model, x0, ref, start, float(raw.start_yaw), params=vehicle,
                             settle=SETTLE[s["positioning"]],
                             run_sitl=s["px4_sitl"] or None, speed=float(s["speed"]),
                             instance=None if int(s["instance"]) < 0 else int(s["instance"]),
                             precise_noise=noise if s["positioning"] == "precise" else None,
                             seed=int(s["seed"]), allocation=allocation)
    else:
        plant = SimulatedPlant(_cascade(params, dt), x0=x0, exog=ref, seed=int(s["seed"]),
                               measurement_noise=np.array([s["position_noise"]] * 3 + [0.0]))
    groups = [*compiled.constraints, *px4_limit_groups(
        params, motor_margin=float(s["motor_margin"]), tilt_fraction=float(s["tilt_fraction"]))]
    _warn_tighter_than_positioning(compiled, s)
    safe = s["safety"] == "on"
    radius = np.array([1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 2.0, 2.0, 2.0, 0.3])
    Q = np.array([s["q_position"]] * 3 + [s["q_yaw"]])
    law = make_law(s["law"], Q=Q, R=_weights(s), constraints=groups, solver=s["solver"],
                   trust_region=TrustRegion(radius=radius, max_fraction=2.0,
                                            min_fraction=0.05, noise_floor=0.1)
                   if safe else None,
                   backoff=BackOff() if safe else None)
    return Problem(
        name=name, model=model, plant=plant, reference=compiled.reference, law=law,
        trials=int(s["trials"]), x0=x0, model_exog=ref, constraints=groups,
        domain=PX4Domain(task=compiled, allocation=allocation), settings=s, description=description,
        output_filter=NoiseMatchedLowpass(dt) if s["output_filter"] == "noise" else None,
        trial_gain=float(s["trial_gain"]), trial_gain_decay=s["trial_gain_decay"] == "on",
        constraint_filter=ZeroPhaseLowpass(1.0, dt),
        estimation=sih_estimation(params) if s["estimate"] == "params" else None,
    )


def sih_estimation(params: PX4Params) -> Estimation:
    """What a flight through PX4 can correct in the model (``--set estimate=params``): SIH's
    mass, inertias, linear drag, motor time constant and thrust, in this priority order,
    priors at ``params`` (std 20 %; the motor lag 50 %), bounds 0.2-5x. The motion sees the
    thrust only relative to the mass and the inertias (gravity alone is absolute), so the
    fit keeps ``SIH_T_MAX`` at its prior unless the trial tells them apart. PX4's
    controller gains are PX4's parameters, known from the log: never estimated."""
    def par(label: str, rel: float = 0.2) -> EstimatedParameter:
        v = float(getattr(params, label))
        return EstimatedParameter(label, 0.2 * v, 5.0 * v, rel * v)

    return Estimation([par("SIH_MASS"), par("SIH_IXX"), par("SIH_IYY"), par("SIH_IZZ"),
                       par("SIH_KDV"), par("SIH_T_TAU", 0.5), par("SIH_T_MAX")],
                      segment=1, window=2)


#: RMS of EKF2's position error on SIH's GPS-grade sensors, measured (docs/px4.md)
GPS_GRADE_ERROR = 0.5


def _warn_tighter_than_positioning(compiled: CompiledTask, s: Mapping[str, Any]) -> None:
    """Warn when a position constraint is tighter than the positioning can measure."""
    error = GPS_GRADE_ERROR if s["positioning"] == "px4" else 3.0 * float(s["precise_noise"])
    tubes = [float(seg.tube) for seg in compiled.task.segments
             if isinstance(seg, FollowConductor) and seg.tube is not None]
    tight = [t for t in tubes if t < error]
    if tight:
        warnings.warn(
            f"the conductor tube of {min(tight):g} m is tighter than the positioning error "
            f"(~{error:g} m with positioning={s['positioning']}): it holds on PX4's estimate "
            "only, not on the true position", IlcWarning, stacklevel=3)
