"""The check before the first trial, from Python (issue 28, friction): ``Problem.run`` and
``run_trials`` run ``ilc-opt run``'s check -- one update of a copy of the law on the
model's own trial -- so a constraint on an unknown label or a reference of another length
than the exogenous inputs raise a clear error before the plant runs, instead of a run
whose status is ``'failed'``; a law that has run (its live QP) is copied without its
solver state and keeps learning as if never copied."""

from __future__ import annotations

import copy
from pathlib import Path

import numpy as np
import pytest

from ilc_opt import Reference, SignalBounds, run_trials
from ilc_opt.errors import ProblemFileError, ShapeError
from ilc_opt.laws.constrained import ConstrainedNormOptimal
from ilc_opt.problems.problem import build_problem, check_problem

DATA = Path(__file__).resolve().parents[1] / "data"
LTI = Path(__file__).resolve().parents[2] / "problems" / "user_lti.py"


class CountingPlant:
    """The problem's plant, counting the trials it runs."""

    def __init__(self, plant) -> None:
        self.plant, self.runs = plant, 0

    def run(self, u, trial):
        self.runs += 1
        return self.plant.run(u, trial)


def _typo_problem():
    problem = build_problem(LTI, T=1.0)
    problem.law = ConstrainedNormOptimal(
        Q=1.0, R=1e-3, constraints=[SignalBounds("speed", labels=("dq_typo",), upper=1.0)])
    problem.plant = CountingPlant(problem.plant)
    return problem


def test_problem_run_refuses_a_constraint_on_an_unknown_label_before_the_plant_runs():
    problem = _typo_problem()
    with pytest.raises(ProblemFileError) as caught:
        problem.run(2)
    assert problem.plant.runs == 0
    msg = str(caught.value)
    assert msg.startswith("the learning law 'constrained' fails on the model's own trial, "
                          "before any trial runs: group 'speed': unknown signal label "
                          "'dq_typo'")
    # the command line's check (check_problem before any file is written) says the same
    with pytest.raises(ProblemFileError) as cli_check:
        check_problem(problem, 2, dry_update=True)
    assert str(cli_check.value) == f"problem 'user_lti': {msg}"


def test_run_trials_refuses_it_too():
    problem = _typo_problem()
    with pytest.raises(ProblemFileError, match="unknown signal label 'dq_typo'"):
        run_trials(problem.model, problem.plant, problem.reference, problem.law, trials=2,
                   x0=problem.x0)
    assert problem.plant.runs == 0


def test_a_reference_of_another_length_than_the_exogenous_inputs_is_refused_first():
    problem = build_problem(DATA / "flexible_joint.py", T=1.0)
    N = problem.reference.N
    problem.reference = Reference.full(np.ones((N + 5, 1)), problem.reference.labels)
    problem.plant = CountingPlant(problem.plant)
    with pytest.raises(ShapeError, match=rf"^model_exog: w\['ref_qm'\]: expected a scalar or "
                                         rf"shape \({N + 5},\), got \({N},\) \(the reference "
                                         rf"has N = {N + 5} samples\)$"):
        problem.run(2)
    assert problem.plant.runs == 0  # before: trial 0 ran and the run ended 'failed'


def test_a_law_that_has_run_is_checked_on_a_copy_and_learns_on_unchanged():
    straight = build_problem(DATA / "flexible_joint.py")
    once = straight.run(4)
    split = build_problem(DATA / "flexible_joint.py")
    history = split.run(2)
    assert split.law.qp is not None  # live: its solver holds native workspaces
    twin = copy.deepcopy(split.law)  # what the check copies: the configuration only
    assert twin.qp is None and twin.builds == 0 and twin.constraints == split.law.constraints
    history = split.run(4, history=history)  # checked again on a copy, then continued
    assert history.status == once.status == "completed"
    for a, b in zip(history.records, once.records, strict=True):
        np.testing.assert_array_equal(a.u, b.u)
        np.testing.assert_array_equal(a.y, b.y)


def test_each_way_of_running_checks_the_first_update_once(cli, monkeypatch, tmp_path):
    """The real check, counted: ``ilc-opt run`` computes it once (before it writes
    anything, named by the problem; ``run_trials`` is told so), ``Problem.run`` and
    ``run_trials`` once each."""
    import ilc_opt.learning.runner as runner
    import ilc_opt.problems.problem as problem_module
    from ilc_opt.learning.precheck import check_first_update

    calls: list[str] = []

    def counted(*args, **kwargs):
        calls.append(kwargs.get("name", ""))
        return check_first_update(*args, **kwargs)

    for module in (runner, problem_module):
        monkeypatch.setattr(module, "check_first_update", counted)
    rc, _, err = cli("run", LTI, "--trials", "2", "--set", "T=1.0", "--out", tmp_path / "run",
                     "--no-plots", "--quiet")
    assert rc == 0, err
    assert calls == ["user_lti"]
    calls.clear()
    problem = build_problem(LTI, T=1.0)
    assert problem.run(2).status == "completed" and calls == [""]
    calls.clear()
    run_trials(problem.model, problem.plant, problem.reference, problem.law, trials=2,
               x0=problem.x0)
    assert calls == [""]
