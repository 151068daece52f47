"""Conductor span with free timing: only its end points are tracked, the tube binds between.

The inspection flight of ``opl_inspection.py`` (same mismatch, wind, gusts and noise) in
which the timing along the conductor is left free, as the thesis asks ("the timing
t_{n+2} of this movement is arbitrary"): the point-to-point reference tracks the span's
start and end points only (``track_points=False``), not the nominal position every
``subsample`` samples, so between them the learning law may fly the span at any pace as
long as the vehicle stays inside the ``tube`` around the flight line. The feedback
controller still follows the nominal min-jerk timing; the ILC input is free to change it.
"""

from __future__ import annotations

from dataclasses import replace

import opl_inspection

from ilc_opt import Problem
from ilc_opt.domains.quadrotor import inspection_problem
from ilc_opt.domains.quadrotor.tasks import FollowConductor
from ilc_opt.problems.problem import apply_settings

DEFAULTS = dict(opl_inspection.DEFAULTS)


def build(**overrides) -> Problem:
    s = apply_settings(DEFAULTS, overrides)
    task = opl_inspection.inspection_task(s["time_scale"], s["tube"], s["space_scale"])
    task = replace(task, name="cable_free_timing", segments=[
        replace(g, track_points=False) if isinstance(g, FollowConductor) else g
        for g in task.segments])
    return inspection_problem(task, s, name="cable_free_timing")
