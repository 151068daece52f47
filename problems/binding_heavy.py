"""Binding heavy and fast: the default inspection with 20 % more mass, flown in 70 % of the time.

The inspection flight of ``opl_inspection.py`` with the plant's mass at 1.2 times the
model's (instead of 1.1) and every task time scaled by 0.7: the faster climbs and the
heavier vehicle push the commanded rotor speeds towards both ends of [0, 700] rad/s.
"""

from __future__ import annotations

import opl_inspection

from ilc_opt import Problem
from ilc_opt.domains.quadrotor import inspection_problem
from ilc_opt.problems.problem import apply_settings

DEFAULTS = {**opl_inspection.DEFAULTS, "mass_scale": 1.2, "time_scale": 0.7, "trials": 15}


def build(**overrides) -> Problem:
    s = apply_settings(DEFAULTS, overrides)
    task = opl_inspection.inspection_task(s["time_scale"], s["tube"], s["space_scale"])
    return inspection_problem(task, s, name="binding_heavy")
