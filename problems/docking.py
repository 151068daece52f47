"""Short approach-and-dock: take off, pass above the charger, dock at rest on it (T = 10 s).

A quick companion of ``opl_inspection.py`` (thesis 5.3, docking constraint (5.6)): the same
Hummingbird quadrotor with an LQR about hover in the loop, the same mismatched plant
(mass +10 %, inertia +15 %, thrust coefficient -5 %, steady wind, seeded gusts, 1 cm
position noise, gyroscopic effects, rotor saturation) and the same constrained
point-to-point norm-optimal ILC (rotor-speed limits + docking at rest), on a 10 s task:
climb from just above the take-off pad to a short hover, fly to a point 1.5 m above the
charger and descend onto it, arriving at rest at t = 8 s and staying there to the end.
Dock errors fall below 5 cm and 5 cm/s within a few trials. ``time_scale`` must stay
>= 0.85 (shorter, the approach needs more acceleration than the vehicle has).
"""

from __future__ import annotations

import numpy as np

from ilc_opt import Problem
from ilc_opt.domains.quadrotor import QUADROTOR_DEFAULTS, inspection_problem
from ilc_opt.domains.quadrotor.tasks import Dock, Hold, Task, Transition
from ilc_opt.problems.problem import apply_settings

DEFAULTS = {
    **QUADROTOR_DEFAULTS,
    "trials": 8,
    "climb": 1.5,                # take-off climb from the start [m]
    "approach_height": 1.5,      # height of the transition point above the charger [m]
}

# NED metres (z down): take-off pad and charger
START = np.array([0.0, 0.0, -0.5])
CHARGER = np.array([4.0, 3.0, -1.0])


def docking_task(time_scale: float = 1.0, climb: float = 1.5,
                 approach_height: float = 1.5) -> Task:
    """The approach-and-dock flight; times in seconds are multiplied by ``time_scale``."""
    s = time_scale
    return Task(
        name="docking",
        T=10.0 * s,
        start_position=START,
        start_yaw=0.0,
        segments=[
            Hold("takeoff", position=START + [0.0, 0.0, -climb], yaw=0.0,
                 start=2.0 * s, duration=1.0 * s),
            Transition("above_charger", position=CHARGER + [0.0, 0.0, -approach_height],
                       time=6.0 * s),
            Dock("charger", position=CHARGER, yaw=0.0, time=8.0 * s),
        ],
    )


def build(**overrides) -> Problem:
    s = apply_settings(DEFAULTS, overrides)
    task = docking_task(s["time_scale"], s["climb"], s["approach_height"])
    return inspection_problem(task, s, name="docking")
