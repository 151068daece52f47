"""Binding rotor limit: the default inspection with the rotors capped at thrust/weight 1.3.

The inspection flight of ``opl_inspection.py`` (same mismatch, wind, gusts and noise) with
a rotor-speed limit at which the plant's four rotors together lift only 1.3 times its
weight (469 rad/s instead of 700): the climbs and the transitions need the limit, so the
rotor-limit group binds on every trial. Constraints are predicted from the measured
thrust and torques; the trust region and the back-off keep the plant's rotor speeds
within the limit once the prediction errors are learned.
"""

from __future__ import annotations

import opl_inspection

from ilc_opt import Problem
from ilc_opt.domains.quadrotor import inspection_problem
from ilc_opt.problems.problem import apply_settings

DEFAULTS = {**opl_inspection.DEFAULTS, "thrust_to_weight": 1.3, "trials": 15}


def build(**overrides) -> Problem:
    s = apply_settings(DEFAULTS, overrides)
    task = opl_inspection.inspection_task(s["time_scale"], s["tube"], s["space_scale"])
    return inspection_problem(task, s, name="binding_rotor_limit")
