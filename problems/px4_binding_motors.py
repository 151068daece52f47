"""PX4 inspection with a weaker vehicle: the motor limit binds.

The short PX4 inspection (``px4_inspection.py``, ``variant=short``) on an SIH vehicle
whose rotors give 3.4 N each instead of 5 N (``SIH_T_MAX``; thrust/weight 1.39, hover at
72 % of full thrust): PX4 flying the plain reference saturates its motors in the first
climb (the task's check lets its path ask all the acceleration the thrust leaves beyond
hover, ``accel_margin=1``, where the other problems keep half). The learner plans the
setpoints so that the motor commands the allocator is asked for (``md1..md4``) stay within
``[motor_margin, 1 - motor_margin]``; saturation is judged on the motor outputs PX4 logs
(its allocator desaturates and clips them, so saturation shows as outputs at 1). At
3.2 N (thrust/weight 1.3) the same task asks more than a 5 % margin leaves: the update
warns that without the limits it would exceed ``px4:motors``, and its recovery QPs take
minutes.
"""

from __future__ import annotations

import px4_inspection

from ilc_opt import Problem
from ilc_opt.domains.quadrotor.px4 import px4_problem
from ilc_opt.problems.problem import apply_settings

DEFAULTS = {**px4_inspection.DEFAULTS, "variant": "short", "t_max": 3.4,
            "positioning": "precise", "accel_margin": 1.0}


def build(**overrides) -> Problem:
    s = apply_settings(DEFAULTS, overrides)
    make = (px4_inspection.inspection_task if s["variant"] == "full"
            else px4_inspection.short_task)
    return px4_problem(make(s["time_scale"], px4_inspection.tube_radius(s)), s,
                       name="px4_binding_motors")
