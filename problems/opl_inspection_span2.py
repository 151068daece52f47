"""Power-line inspection of a second span: other insulators, a longer, lower span, another charger.

The same vehicle, controller, law and settings as ``opl_inspection`` on a new task: for
measuring how well what was learnt about the vehicle on the first span carries over. Fly
``opl_inspection`` with ``--set estimate=params``, then this problem with ``--set
model_from=DIR`` (DIR: the first run's result directory): the model starts from the
corrected mass and inertias instead of the nominal airframe. With ``--set drag=on`` on both
runs the correction includes the rotor drag (on RotorPy it is what carries over), with
``--set force=on`` the steady external force (on the toolkit's plant its steady wind, which
carries over because this span is flown in the same wind).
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
}

# geometry (NED, metres): a pylon 5 m tall, a conductor span down to the next one's top
PYLON_1 = np.array([2.0, 1.0, -5.0])
PYLON_2 = np.array([-10.0, 12.0, -4.5])
CHARGER = np.array([-12.0, 9.0, -0.8])
START = np.array([4.0, -2.0, -1.0])


def inspection_task(time_scale: float = 1.0, tube: float = 0.1) -> Task:
    """The second span's flight; times in seconds are multiplied by ``time_scale``."""
    s = time_scale
    task = Task(
        name="opl_inspection_span2",
        T=38.0 * s,
        start_position=START,
        start_yaw=0.0,
        segments=[
            Hold("insulator_a", position=[3.2, 0.0, -5.2], yaw=np.pi / 4,
                 start=6.0 * s, duration=2.5 * s),
            Hold("insulator_b", position=[1.5, 2.2, -5.2], yaw=np.pi / 4,
                 start=10.5 * s, duration=2.5 * s),
            Transition("junction", position=PYLON_1 + [0.0, 0.0, -1.0], time=16.0 * s),
            FollowConductor("span_2", start_point=PYLON_1, end_point=PYLON_2,
                            start_time=17.0 * s, end_time=29.0 * s, standoff=1.0,
                            subsample=10),
            Dock("charger", position=CHARGER, time=36.0 * s),
        ],
    )
    return with_tube(task, tube)


def build(**overrides) -> Problem:
    s = apply_settings(DEFAULTS, overrides)
    return inspection_problem(inspection_task(s["time_scale"], s["tube"]), s,
                              name="opl_inspection_span2")
