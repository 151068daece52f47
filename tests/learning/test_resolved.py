"""A re-solved update carried into the next run (issue 28, friction): after
``law.set_constraint`` and ``law.resolve()``, ``problem.run(K, history=h, resolved=update)``
flies exactly the re-solved input next, and the next update is judged against what the
re-solved update predicted; an update that is not one of the last trial is refused."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from ilc_opt.core.constraints import group_violation
from ilc_opt.errors import ValueRangeError
from ilc_opt.problems.problem import build_problem

JOINT = Path(__file__).resolve().parents[1] / "data" / "flexible_joint.py"
TIGHT = 1.0  # N m: the motor torque bound tightened from 1.3


def _resolved_run():
    problem = build_problem(JOINT)
    history = problem.run(3)
    before = history[-1].u_next.copy()
    problem.law.set_constraint("torque", lower=-TIGHT, upper=TIGHT)
    update = problem.law.resolve()
    return problem, history, before, update


def test_the_next_trial_flies_the_resolved_input():
    problem, history, before, update = _resolved_run()
    assert not np.allclose(update.u_next, before)  # the tighter bound changed the update
    history = problem.run(5, history=history, resolved=update)
    assert history.status == "completed" and len(history) == 5
    np.testing.assert_array_equal(history[3].u, update.u_next)  # exactly, not recomputed
    np.testing.assert_array_equal(history[2].u_next, update.u_next)
    # what trial 2's update now predicted is the re-solved update's
    assert history[2].update is update
    assert history[2].safety.action == "re-solved"
    # with the innovation of trial 2 (measured error minus trial 1's prediction) as the
    # next flight's own deviation (trial gain 1: beta (2 - beta) = 1)
    assert problem.trial_gain == 1.0 and problem.output_filter is None
    cost = problem.law.tracking_cost
    innovation = problem.reference.error(history[2].y) - history[1].update.e_pred
    assert history[2].safety.innovation_cost == pytest.approx(
        cost(innovation, problem.reference), rel=1e-12)
    assert history[2].safety.J_pred == pytest.approx(
        cost(update.e_pred, problem.reference) + cost(innovation, problem.reference),
        rel=1e-12)
    # the re-solve predicted the tightened bound held, and the plant's torque holds it
    # (the update of trial 2 as first computed flies 0.2 N m beyond it)
    torque = next(g for g in problem.law.constraints if g.name == "torque")
    assert float(np.max(np.abs(torque.lower))) == TIGHT
    assert update.violation_pred["torque"] <= 1e-6
    rec = history[3]
    measured = {"tau": rec.signals[:, problem.model.signal_labels.index("tau")]}
    assert group_violation(torque, measured.__getitem__, problem.reference.N) < 0.01


def test_an_update_not_of_the_last_trial_is_refused():
    problem, history, _, update = _resolved_run()
    history = problem.run(4, history=history, resolved=update)
    with pytest.raises(ValueRangeError, match=r"^resolved: not an update of trial 3's input"):
        problem.run(5, history=history, resolved=update)  # trial 3 flew it: stale now
    assert len(history) == 4
