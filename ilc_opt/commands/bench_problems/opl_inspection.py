"""Power-line inspection: two insulator holds, a conductor span in a 0.1 m tube, docking at rest.

The default study of ilc_opt (thesis ch. 5–6; docs/theory/tasks.rst). A Hummingbird
quadrotor with an LQR about hover flies a full 3-D inspection task; the plant has model
mismatch (mass +10 %, inertia +15 %, thrust coefficient -5 %), a steady wind plus seeded
gusts, 1 cm position measurement noise, gyroscopic effects and rotor-speed saturation. The
learning law is constrained point-to-point norm-optimal ILC solved as a sparse QP (HPIPM,
interior-point fallback) with the rotor-speed limits on the total commanded input, the
conductor tube and the docking-at-rest constraint, under a trust region and back-off
margins learned from the prediction errors. Change the waypoints in ``inspection_task``
and run again; the ``binding_*`` problems tighten one limit each.
"""

from __future__ import annotations

import numpy as np

from ilc_opt import Problem
from ilc_opt.domains.quadrotor import QUADROTOR_DEFAULTS, inspection_problem, with_tube
from ilc_opt.domains.quadrotor.tasks import Dock, FollowConductor, Hold, Task, Transition
from ilc_opt.problems.problem import apply_settings

DEFAULTS = {
    **QUADROTOR_DEFAULTS,
    "tube": 0.1,                 # conductor tube radius [m]
    "space_scale": 1.0,          # shrink the geometry about the start (short horizons)
}

# geometry (NED, metres): two pylons 6 m tall, a conductor span between their tops
PYLON_1 = np.array([0.0, 0.0, -6.0])
PYLON_2 = np.array([14.0, 4.0, -6.5])
CHARGER = np.array([15.0, 2.0, -1.0])
START = np.array([-3.0, -3.0, -1.0])


def inspection_task(time_scale: float = 1.0, tube: float = 0.1,
                    space_scale: float = 1.0) -> Task:
    """The inspection flight; times in seconds are multiplied by ``time_scale`` and
    positions relative to the start by ``space_scale`` (the standoff too)."""
    s, g = time_scale, space_scale

    def at(p) -> np.ndarray:
        return START + g * (np.asarray(p, dtype=float) - START)

    task = Task(
        name="opl_inspection",
        T=36.0 * s,
        start_position=START,
        start_yaw=0.0,
        segments=[
            Hold("insulator_1", position=at([-0.8, -1.5, -6.0]), yaw=np.pi / 2,
                 start=6.0 * s, duration=3.0 * s),
            Hold("insulator_2", position=at([0.8, -1.5, -6.0]), yaw=np.pi / 2,
                 start=11.0 * s, duration=3.0 * s),
            Transition("junction", position=at(PYLON_1 + [0.0, 0.0, -1.0]), time=17.0 * s),
            FollowConductor("span_1", start_point=at(PYLON_1), end_point=at(PYLON_2),
                            start_time=18.0 * s, end_time=28.0 * s, standoff=1.0 * g,
                            subsample=10),
            Dock("charger", position=at(CHARGER), time=34.0 * s),
        ],
    )
    return with_tube(task, tube)


def build(**overrides) -> Problem:
    s = apply_settings(DEFAULTS, overrides)
    return inspection_problem(inspection_task(s["time_scale"], s["tube"], s["space_scale"]), s,
                              name="opl_inspection")
