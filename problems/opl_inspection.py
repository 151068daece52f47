"""Power-line inspection: two insulator holds, a conductor span in a 0.1 m tube, docking at rest.

The default study of ilc_opt (thesis ch. 5–6, SPEC 7). A Hummingbird quadrotor with an LQR
about hover flies a full 3-D inspection task; the plant has model mismatch (mass +10 %,
inertia +15 %, thrust coefficient -5 %), a steady wind plus seeded gusts, 1 cm position
measurement noise, gyroscopic effects and rotor-speed saturation. The learning law is
constrained point-to-point norm-optimal ILC solved as a sparse QP (OSQP, interior-point
fallback) with the rotor-speed limits on the total commanded input, the conductor tube and
the docking-at-rest constraint. Change the waypoints in ``inspection_task`` and run again.
"""

from __future__ import annotations

import numpy as np

from ilc_opt import GustModel, NormOptimal, Problem, SimulatedPlant, closed_loop, lqr_hover
from ilc_opt.constraints import rotor_speed_limits
from ilc_opt.filters import ZeroPhaseLowpass
from ilc_opt.laws.constrained import ConstrainedNormOptimal
from ilc_opt.problem import apply_settings
from ilc_opt.quadrotor import QuadrotorParams, quadrotor
from ilc_opt.tasks import Dock, FollowConductor, Hold, Task, Transition, compile_task

DEFAULTS = {
    "trials": 10,
    "dt": 0.02,
    "law": "constrained",        # "constrained" (QP) or "noilc" (Riccati, no constraints)
    "solver": "osqp",
    "mass_scale": 1.10,          # plant mass / model mass
    "inertia_scale": 1.15,       # plant inertia / model inertia
    "thrust_scale": 0.95,        # plant thrust coefficient / model thrust coefficient
    "wind_north": 0.15,          # steady wind force [N]
    "wind_east": -0.10,
    "gust_sigma": 0.03,          # gust force std [N]
    "gust_tau": 2.0,             # gust correlation time [s]
    "position_noise": 0.01,      # position measurement noise std [m]
    "filter_hz": 1.0,            # zero-phase low-pass of the measured outputs (0: off)
    "tube": 0.1,                 # conductor tube radius [m]
    "q_position": 1.0,           # NOILC weight on position errors at the targets
    "q_yaw": 0.1,                # NOILC weight on yaw errors at the targets
    "r_input": 1e-3,             # NOILC weight on the change of the ILC input
    "lqr_position": 300.0,       # LQR state weight on position errors
    "lqr_velocity": 8.0,         # LQR state weight on velocity errors
    "time_scale": 1.0,           # stretch all task times (and T)
    "seed": 0,
}

# geometry (NED, metres): two pylons 6 m tall, a conductor span between their tops
PYLON_1 = np.array([0.0, 0.0, -6.0])
PYLON_2 = np.array([14.0, 4.0, -6.5])
CHARGER = np.array([15.0, 2.0, -1.0])
START = np.array([-3.0, -3.0, -1.0])


def inspection_task(time_scale: float = 1.0) -> Task:
    """The inspection flight; times in seconds are multiplied by ``time_scale``."""
    s = time_scale
    return Task(
        name="opl_inspection",
        T=36.0 * s,
        start_position=START,
        start_yaw=0.0,
        segments=[
            Hold("insulator_1", position=[-0.8, -1.5, -6.0], yaw=np.pi / 2,
                 start=6.0 * s, duration=3.0 * s),
            Hold("insulator_2", position=[0.8, -1.5, -6.0], yaw=np.pi / 2,
                 start=11.0 * s, duration=3.0 * s),
            Transition("junction", position=PYLON_1 + [0.0, 0.0, -1.0], time=17.0 * s),
            FollowConductor("span_1", start_point=PYLON_1, end_point=PYLON_2,
                            start_time=18.0 * s, end_time=28.0 * s, standoff=1.0,
                            tube=0.1, subsample=10),
            Dock("charger", position=CHARGER, time=34.0 * s),
        ],
    )


def build(**overrides) -> Problem:
    s = apply_settings(DEFAULTS, overrides)
    dt = s["dt"]
    params = QuadrotorParams()
    task = inspection_task(s["time_scale"])
    if s["tube"] != 0.1:
        from dataclasses import replace

        task = replace(task, segments=[
            replace(g, tube=s["tube"]) if isinstance(g, FollowConductor) else g
            for g in task.segments])
    compiled = compile_task(task, dt, limits=params)
    model_quad = quadrotor("euler", params, dt=dt)
    plant_quad = quadrotor("euler", params, dt=dt, saturate=True, gyroscopic=True)
    x0 = model_quad.hover_state(START, yaw=0.0)
    lqr = lqr_hover(model_quad, x0, model_quad.hover_input(),
                    Q=[20, 20, 5, *[s["lqr_position"]] * 3, 1, 1, 1, *[s["lqr_velocity"]] * 3],
                    R=[1.0, 40.0, 40.0, 40.0])
    model = closed_loop(model_quad, lqr)
    plant_model = closed_loop(plant_quad, lqr)
    ref_exog = {f"ref_{lab}": compiled.nominal_states[:, i]
                for i, lab in enumerate(model_quad.state_labels)}
    plant = SimulatedPlant(
        plant_model, x0=x0,
        params={"m": params.m * s["mass_scale"], "Ixx": params.Ixx * s["inertia_scale"],
                "Iyy": params.Iyy * s["inertia_scale"], "Izz": params.Izz * s["inertia_scale"],
                "thrust_scale": s["thrust_scale"]},
        exog={**ref_exog, "F_wind_x": s["wind_north"], "F_wind_y": s["wind_east"]},
        gusts=GustModel(sigma=s["gust_sigma"], tau=s["gust_tau"]) if s["gust_sigma"] > 0
        else None,
        measurement_noise=np.array([s["position_noise"]] * 3 + [0.0]),
        seed=s["seed"],
    )
    Q = np.array([s["q_position"]] * 3 + [s["q_yaw"]])
    if s["law"] == "constrained":
        groups = [rotor_speed_limits(params.mixing(), params.omega_max, name="rotor_limits"),
                  *compiled.constraints]
        law = ConstrainedNormOptimal(Q=Q, R=s["r_input"], constraints=groups,
                                     solver=s["solver"])
    elif s["law"] == "noilc":
        law = NormOptimal(Q=Q, R=s["r_input"])
    else:
        from ilc_opt.errors import ValueRangeError

        raise ValueRangeError(f"--set law={s['law']}: expected 'constrained' or 'noilc'")
    return Problem(
        name="opl_inspection", model=model, plant=plant, reference=compiled.reference,
        law=law, trials=s["trials"], dt=dt, x0=x0, model_exog=ref_exog, task=compiled,
        vehicle=plant_quad, settings=s,
        output_filter=ZeroPhaseLowpass(s["filter_hz"], dt) if s["filter_hz"] > 0 else None,
    )
