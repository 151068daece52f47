"""Binding conductor tube: the default inspection with the conductor followed in a 3 cm tube.

The inspection flight of ``opl_inspection.py`` (same mismatch, wind, gusts and 1 cm
position noise) with the conductor tube tightened from 0.1 m to 0.03 m: the tube binds
along the span. The tube rows are predicted from the filtered measured position and
tightened by the learned back-off.
"""

from __future__ import annotations

import opl_inspection

from ilc_opt import Problem
from ilc_opt.domains.quadrotor import inspection_problem
from ilc_opt.problems.problem import apply_settings

DEFAULTS = {**opl_inspection.DEFAULTS, "tube": 0.03, "trials": 15}


def build(**overrides) -> Problem:
    s = apply_settings(DEFAULTS, overrides)
    task = opl_inspection.inspection_task(s["time_scale"], s["tube"], s["space_scale"])
    return inspection_problem(task, s, name="binding_tube")
