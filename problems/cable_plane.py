"""Conductor span in its vertical plane (5.3) with a level camera platform (5.5), then docking.

The inspection flight of ``opl_inspection.py`` (same mismatch, wind, gusts and noise) with
the single-plane form of the cable constraint: over the span the vehicle must stay within
``plane_tol`` of the vertical plane that contains the flight line (the thesis' planar
constraint (5.3), corrected: height and position along the span are free), and the
orientation constraint (5.5) is imposed as a band, ``|phi|, |theta| <= attitude_tol`` and
the heading within ``attitude_tol`` of the span's (a level camera platform while it
follows the conductor; exact level flight is impossible while the vehicle accelerates).
Both bind on the first flight (the LQR alone leaves the plane by up to 2.8 cm and tilts by
up to 0.11 rad on the span) and are met within a few millimetres after a few trials.
"""

from __future__ import annotations

from dataclasses import replace

import opl_inspection

from ilc_opt import Problem
from ilc_opt.domains.quadrotor import inspection_problem
from ilc_opt.domains.quadrotor.tasks import FollowConductor
from ilc_opt.problems.problem import apply_settings

DEFAULTS = {**opl_inspection.DEFAULTS,
            "plane_tol": 0.02,     # half-width of the slab around the span's plane [m]
            "attitude_tol": 0.1}   # roll/pitch bound and heading band on the span [rad]


def build(**overrides) -> Problem:
    s = apply_settings(DEFAULTS, overrides)
    task = opl_inspection.inspection_task(s["time_scale"], s["tube"], s["space_scale"])
    task = replace(task, name="cable_plane", segments=[
        replace(g, form="plane", tube=s["plane_tol"], attitude_tol=s["attitude_tol"])
        if isinstance(g, FollowConductor) else g for g in task.segments])
    return inspection_problem(task, s, name="cable_plane")
