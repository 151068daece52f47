"""Introspection of constrained updates on the 2-link arm (torque and torque-rate limits):
active rows, multipliers, warnings, and re-solving with changed limits."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from ilc_opt.io.metrics import trial_metrics
from ilc_opt.io.results import ResultStore
from ilc_opt.problems.problem import build_problem
from ilc_opt.qp.introspect import ACTIVE_TOL, update_warnings

ARM = Path(__file__).resolve().parents[1] / "data" / "two_link_arm.py"


def _arm(**kw):
    return build_problem(ARM, **kw)


@pytest.fixture(scope="module")
def arm_run():
    """Two trials of the arm; the update of trial 1 has active torque and rate rows (with
    the unbounded first step: the protected default keeps trial 1 off the torque limit)."""
    problem = _arm(protect_first=False)
    history = problem.run(2)
    return problem, history


def test_active_counts_match_the_stored_next_input(arm_run, tmp_path):
    problem, history = arm_run
    store = ResultStore(tmp_path)
    for rec in history.records:
        store.save_trial(rec, trial_metrics(problem, rec))
    rec = store.load_record(1)
    counts = rec.update.active_rows
    assert counts["torque"] > 0 and counts["torque_rate"] > 0
    s = problem.settings
    # the rows act on the inputs, whose prediction is exact: no back-off on them
    assert rec.safety.margins["torque"] == 0.0
    assert rec.safety.margins["torque_rate"] == 0.0
    u = rec.u_next
    tol = lambda b: ACTIVE_TOL * (1.0 + abs(b))  # noqa: E731
    n_torque = int(np.count_nonzero(np.abs(u) >= s["tau_max"] - tol(s["tau_max"])))
    n_rate = int(np.count_nonzero(np.abs(np.diff(u, axis=0))
                                  >= s["rate_max"] - tol(s["rate_max"])))
    assert (counts["torque"], counts["torque_rate"]) == (n_torque, n_rate)
    row = store.summary()["trials"][1]
    assert (row["active_torque"], row["active_torque_rate"]) == (n_torque, n_rate)
    # the stored active samples are those where some row is at its bound
    at = np.flatnonzero(np.any(np.abs(u) >= s["tau_max"] - tol(s["tau_max"]), axis=1))
    assert rec.update.introspection.groups["torque"].active_samples.tolist() == at.tolist()


def test_multipliers_are_nonzero_exactly_on_active_rows_and_are_sensitivities(arm_run):
    problem, _ = arm_run
    law = problem.law
    upd = law.resolve()  # the update of the last trial again, same data and guard
    intro = upd.introspection
    big = max(np.abs(g.dual).max() for g in intro.groups.values())
    for name, g in intro.groups.items():
        binding = np.abs(g.dual) > 1e-6 * big
        assert np.array_equal(binding, g.active), name
        at_hi = g.active & (np.abs(g.rows - g.upper) < np.abs(g.rows - g.lower))
        assert np.all(g.dual[at_hi] > 0) and np.all(g.dual[g.active & ~at_hi] < 0), name
    assert intro.groups["torque"].n_active > 0 and intro.groups["torque_rate"].n_active > 0
    assert intro.kkt.primal < 1e-8 and intro.kkt.dual < 1e-6
    # -dJ/db: relaxing the upper torque bound by d lowers the optimal cost by d * sum(dual)
    g = intro.groups["torque"]
    at_hi = g.active & (g.rows > 0)
    predicted = -1e-4 * g.dual[at_hi].sum()
    tau = problem.settings["tau_max"]
    law.set_constraint("torque", upper=tau + 1e-4)
    try:
        J1 = law.resolve().info["objective"]
    finally:
        law.set_constraint("torque", upper=tau)
    assert J1 - upd.info["objective"] == pytest.approx(predicted, rel=0.02)


def test_set_constraint_keeps_the_qp_alive(arm_run):
    problem, _ = arm_run
    law = problem.law
    builds = law.builds
    law.set_constraint("torque_rate", max_rate=0.1)
    try:
        upd = law.resolve()
    finally:
        law.set_constraint("torque_rate", max_rate=problem.settings["rate_max"])
    assert law.builds == builds and upd.info["rebuilt"] is False
    assert np.abs(np.diff(upd.u_next, axis=0)).max() <= 0.1 + 1e-6
    with pytest.raises(Exception, match="no group 'nope'"):
        law.set_constraint("nope", upper=1.0)


def test_zero_rate_limit_warns_naming_the_group():
    history = _arm(rate_max=0.0, protect_first=False).run(2)
    for rec in history.records:
        assert any("group 'torque_rate': max_rate = 0" in w for w in rec.update.warnings)
    # the frozen input reaches the torque limit at every sample of the first update
    assert any("'torque' is active at every" in w for w in history[0].update.warnings)


def test_zero_rate_limit_warning_on_the_console(tmp_path, capsys):
    from ilc_opt.commands.cli import main

    code = main(["run", str(ARM), "--trials", "3", "--out", str(tmp_path / "r"),
                 "--set", "rate_max=0", "--no-plots"])
    err = capsys.readouterr().err
    assert code == 0
    lines = [ln for ln in err.splitlines() if "max_rate = 0" in ln]
    assert len(lines) == 1 and "'torque_rate'" in lines[0]  # once, not every trial


def test_a_torque_limit_below_the_reference_needs_is_named():
    blocked = _arm(tau_max=1.0).run(3)
    msgs = [w for rec in blocked.records for w in rec.update.warnings]
    assert any("reference needs more" in w and "torque by" in w for w in msgs)
    free = _arm().run(6)
    assert not any("reference needs more" in w for rec in free.records
                   for w in rec.update.warnings)


def test_iteration_and_growth_warnings(arm_run):
    problem, _ = arm_run
    intro = problem.law.resolve().introspection
    assert update_warnings(intro, 1.0, 0.5, typical_iterations=intro.iterations) == []
    slow = dataclasses.replace(intro, iterations=100 * max(intro.iterations, 1))
    out = update_warnings(slow, 1.0, 2.0, typical_iterations=intro.iterations)
    assert any("iterations" in w for w in out) and any("grow" in w for w in out)


def test_soft_group_multipliers_and_slacks_on_a_double_integrator():
    """A soft box met exactly (exact penalty): the summed multipliers of its two row
    copies are non-zero exactly on the active rows and are the sensitivity -dJ/db; its
    slacks are zero."""
    from ilc_opt import LinearModel, Reference
    from ilc_opt.core.constraints import SignalBounds
    from ilc_opt.laws.constrained import ConstrainedNormOptimal

    ltv = LinearModel([[1.0, 0.1], [0.0, 1.0]], [[0.005], [0.1]], [[1.0, 0.0]],
                      dt=0.1).ltv(60)
    ref = Reference.full(np.sin(np.linspace(0.0, np.pi, 60))[:, None])
    box = SignalBounds("u_box", labels=("u0",), lower=-0.5, upper=0.5, soft=True,
                       weight=1e3)
    law = ConstrainedNormOptimal(Q=1.0, R=1e-4, constraints=[box])
    u = np.zeros((60, 1))
    upd = law.update(u, ref.error(ltv.apply(u)), ref, ltv)
    g = upd.introspection.groups["u_box"]
    assert g.n_active > 0 and g.slack is not None and g.slack.shape == g.rows.shape
    assert np.abs(g.slack).max() < 1e-6  # met exactly
    big = np.abs(g.dual).max()
    assert np.array_equal(np.abs(g.dual) > 1e-6 * big, g.active)
    d = 1e-4
    predicted = -d * g.dual[g.active & (g.rows > 0)].sum()
    law.set_constraint("u_box", upper=0.5 + d)
    J1 = law.resolve().info["objective"]
    assert J1 - upd.info["objective"] == pytest.approx(predicted, rel=0.02)
