"""The default study: the inspection flight meets its acceptance figures (issue "Inspection
tasks, problem files, ..."), measured on the plant's true states over 10 trials."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from ilc_opt.io.metrics import trial_metrics
from ilc_opt.problems.problem import build_problem

PROBLEM = Path(__file__).resolve().parents[2] / "problems" / "opl_inspection.py"


@pytest.mark.slow
def test_opl_inspection_learns_the_flight_within_its_tolerances():
    problem = build_problem(PROBLEM)
    rows: list[dict] = []
    hist = problem.run(10, callback=lambda rec, h: rows.append(trial_metrics(problem, rec)))
    assert hist.status == "completed", hist.message
    wp = np.array([r["waypoint_error_max"] for r in rows])
    assert wp[-1] < 0.05 and wp[0] / wp[-1] >= 10.0, wp
    # conductor followed inside the 0.1 m tube on the final trials
    assert max(r["cable_deviation_max"] for r in rows[-3:]) < 0.1
    assert rows[-1]["dock_speed"] < 0.05 and rows[-1]["dock_position_error"] < 0.05
    omega_max = problem.domain.vehicle.omega_max
    for r in rows:  # commanded rotor speeds inside their limits on every trial
        assert 0.0 <= r["rotor_speed_min"] and r["rotor_speed_max"] <= omega_max
    assert all(r["solver"] in ("riccati_ipm", "hpipm", "osqp", "clarabel", "piqp") for r in rows)
