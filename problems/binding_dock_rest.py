"""Binding dock at rest: the default inspection, then at rest on the charger for 1.5 s.

The inspection flight of ``opl_inspection.py`` (same mismatch, wind, gusts and noise) whose
docking is held over an interval instead of one sample: after the dock time the vehicle
must stay within ``rest_tol`` of the charger in position and in each velocity component
for ``rest`` seconds (a ``Recharge`` segment with a tolerance), so the rest group binds.
Gusts alone carry a converged flight over that band now and then, so "never" cannot be
promised: ``dock_rest_p`` states the probability with which a trial may leave it instead (a
chance constraint; 0: never), its back-off then the quantile times the non-repeating
standard deviation of the rest rows, and the run reports the measured rate beside it.
"""

from __future__ import annotations

import opl_inspection

from ilc_opt import Problem
from ilc_opt.domains.quadrotor import inspection_problem
from ilc_opt.domains.quadrotor.tasks import Recharge
from ilc_opt.problems.problem import apply_settings

DEFAULTS = {**opl_inspection.DEFAULTS, "trials": 15,
            "rest": 1.5,        # time at rest on the charger after docking [s]
            "rest_tol": 0.02,   # position [m] and velocity-component [m/s] tolerance
            "dock_rest_p": 0.0}  # stated probability of a trial leaving the rest band (0: never)


def build(**overrides) -> Problem:
    s = apply_settings(DEFAULTS, overrides)
    task = opl_inspection.inspection_task(s["time_scale"], s["tube"], s["space_scale"])
    dock = [g for g in task.segments if g.name == "charger"][0]
    rest = Recharge("charger_rest", start=dock.time, duration=s["rest"] * s["time_scale"],
                    tol=s["rest_tol"], subsample=5, probability=s["dock_rest_p"] or None)
    task = type(task)(name="binding_dock_rest", T=task.T, start_position=task.start_position,
                      start_yaw=task.start_yaw, segments=[*task.segments, rest])
    return inspection_problem(task, s, name="binding_dock_rest")
