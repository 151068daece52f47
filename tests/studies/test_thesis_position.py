"""The position-control study (problems/thesis_position.py): real runs on the plant.

Without the disturbance, G-ILC (optimal step) and NOILC decrease the measured position
error monotonically with either feedback controller (cascaded PID or LQR) and remove most
of it in 8 trials; the per-axis norms the study reports are the components of the error
norm; the force noise is non-repeating across seeds and reproducible for a seed, and
absent when switched off.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from ilc_opt.errors import ValueRangeError
from ilc_opt.io.metrics import trial_metrics
from ilc_opt.problems.problem import build_problem

PROBLEM = Path(__file__).resolve().parents[2] / "problems" / "thesis_position.py"


@pytest.mark.parametrize("feedback", ["pid", "lqr"])
@pytest.mark.parametrize("law", ["gradient_optimal", "noilc"])
def test_learning_is_monotone_without_disturbance(feedback, law):
    problem = build_problem(PROBLEM, feedback=feedback, law=law, disturbance="off")
    rows = []
    hist = problem.run(8, callback=lambda rec, h: rows.append(trial_metrics(problem, rec)))
    assert hist.status == "completed", hist.message
    e = np.array(hist.error_norms)
    assert np.all(np.diff(e) <= 1e-9), e
    assert e[-1] < 0.4 * e[0], e
    for row, norm in zip(rows, e, strict=True):
        axes = [row[f"error_norm_{c}"] for c in ("x", "y", "z")]
        assert np.linalg.norm(axes) == pytest.approx(norm, rel=1e-12)


def test_noise_is_non_repeating_across_seeds_and_off_when_switched_off():
    def first(**kw):
        return build_problem(PROBLEM, law="none", trials=1, **kw).run().error_norms[0]

    a, b, a2 = first(seed=0), first(seed=1), first(seed=0)
    assert a == a2 and abs(a - b) > 1e-3
    assert first(seed=0, disturbance="off") == first(seed=1, disturbance="off")


def test_bad_settings_are_refused():
    with pytest.raises(ValueRangeError, match="feedback"):
        build_problem(PROBLEM, feedback="mpc")
    with pytest.raises(ValueRangeError, match="disturbance"):
        build_problem(PROBLEM, disturbance="maybe")
