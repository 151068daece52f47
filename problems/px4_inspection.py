"""Power-line inspection flown by PX4: learn the offboard setpoints through PX4's controllers.

The default inspection (two insulator holds, a conductor span in a tube, docking at rest on
the charger) lifted 2 m clear of the ground and flown by PX4 SITL with its built-in
quadrotor simulator (SIH: 1 kg, four 5 N rotors). PX4's own estimator, position, attitude
and rate controllers fly every trial; the toolkit learns the setpoints (position, velocity,
acceleration feed-forward, yaw) PX4 receives, with a model of PX4's cascade, from each
flight's ULog. Trial 0 is PX4 flying the plain reference with its own feed-forward.

Settings (``--set key=value``; ``ilc_opt.domains.quadrotor.px4.PX4_DEFAULTS`` lists all):

* ``variant=full|short`` -- the 39 s inspection, or a 17 s one (a hold, a 6 m span, the
  dock) for tests and sweeps;
* ``positioning=px4|precise`` -- PX4's own GPS-grade estimate (about 0.5 m off, mostly a
  bias that changes between boots), or a precise external position (SITL's truth with
  ``precise_noise`` = 1 cm of noise fed to EKF2, like RTK or motion capture);
* ``plant=sitl|model`` -- PX4 SITL (``px4_sitl=PATH`` or ``ILC_OPT_PX4_SITL`` names its
  ``run-sitl``), or the model of PX4's cascade itself (no SITL needed);
* ``t_max=N`` -- thrust per rotor (SIH_T_MAX) of a weaker vehicle (see
  ``px4_binding_motors.py``);
* ``tube=R`` -- the conductor tube's radius [m]; by default 0.3 m with precise positioning
  and 1.0 m with PX4's own (:data:`TUBE`).
"""

from __future__ import annotations

import numpy as np

from ilc_opt import Problem
from ilc_opt.domains.quadrotor import with_tube
from ilc_opt.domains.quadrotor.px4 import PX4_DEFAULTS, px4_problem
from ilc_opt.domains.quadrotor.tasks import Dock, FollowConductor, Hold, Task, Transition
from ilc_opt.problems.problem import apply_settings

DEFAULTS = {
    **PX4_DEFAULTS,
    "variant": "full",   # "full" (39 s) or "short" (17 s)
    "tube": 0.0,         # conductor tube radius [m]; 0: by positioning (TUBE)
}

LIFT = np.array([0.0, 0.0, -2.0])  # the default inspection's geometry, 2 m higher (NED)
PYLON_1 = np.array([0.0, 0.0, -6.0]) + LIFT
PYLON_2 = np.array([14.0, 4.0, -6.5]) + LIFT
CHARGER = np.array([15.0, 2.0, -1.0]) + LIFT
START = np.array([-3.0, -3.0, -1.0]) + LIFT


#: the conductor tube's default radius [m] per positioning: with PX4's own GPS-grade estimate
#: (about 0.5 m off, wandering) a 0.3 m tube is not met even on the estimate, so every
#: update is a recovery and the learner does not learn (one run: error norm 5.86 -> 6.14
#: in 9 trials at 0.3 m, 5.85 -> 1.92 at 1.0 m)
TUBE = {"precise": 0.3, "px4": 1.0}


def tube_radius(s: dict) -> float:
    """The tube radius of the settings ``s``: ``tube``, or :data:`TUBE` by positioning."""
    return float(s["tube"]) or TUBE.get(s["positioning"], 0.3)


def inspection_task(time_scale: float = 1.0, tube: float = 0.3) -> Task:
    """The full inspection flight (39 s times ``time_scale``): the default inspection's
    holds and span, the descent to the charger slowed to PX4's ``MPC_Z_VEL_MAX_DN``."""
    s = time_scale
    task = Task(
        name="px4_inspection", T=39.0 * s, start_position=START, start_yaw=0.0,
        segments=[
            Hold("insulator_1", position=np.array([-0.8, -1.5, -6.0]) + LIFT, yaw=np.pi / 2,
                 start=6.0 * s, duration=3.0 * s),
            Hold("insulator_2", position=np.array([0.8, -1.5, -6.0]) + LIFT, yaw=np.pi / 2,
                 start=11.0 * s, duration=3.0 * s),
            Transition("junction", position=PYLON_1 + [0.0, 0.0, -1.0], time=17.0 * s),
            FollowConductor("span_1", start_point=PYLON_1, end_point=PYLON_2,
                            start_time=18.0 * s, end_time=28.0 * s, standoff=1.0,
                            subsample=10),
            Dock("charger", position=CHARGER, time=37.0 * s),
        ],
    )
    return with_tube(task, tube)


def short_task(time_scale: float = 1.0, tube: float = 0.3) -> Task:
    """A 17 s inspection: climb to an insulator, hold, follow 6 m of the span, dock."""
    s = time_scale
    end = PYLON_1 + (PYLON_2 - PYLON_1) * 6.0 / np.linalg.norm(PYLON_2 - PYLON_1)
    task = Task(
        name="px4_inspection_short", T=17.0 * s, start_position=START, start_yaw=0.0,
        segments=[
            Hold("insulator_1", position=np.array([-0.8, -1.5, -6.0]) + LIFT, yaw=np.pi / 2,
                 start=4.0 * s, duration=2.0 * s),
            FollowConductor("span_1", start_point=PYLON_1, end_point=end,
                            start_time=8.5 * s, end_time=12.0 * s, standoff=1.0,
                            subsample=10),
            Dock("charger", position=end + np.array([1.0, -1.0, 2.0]), time=16.0 * s),
        ],
    )
    return with_tube(task, tube)


def build(**overrides) -> Problem:
    s = apply_settings(DEFAULTS, overrides)
    if s["variant"] not in ("full", "short"):
        from ilc_opt.errors import ValueRangeError

        raise ValueRangeError(f"--set variant={s['variant']}: expected 'full' or 'short'")
    make = inspection_task if s["variant"] == "full" else short_task
    return px4_problem(make(s["time_scale"], tube_radius(s)), s, name="px4_inspection")
