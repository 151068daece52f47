"""Views of a run: short reprs, the history table, declared units, the constraint plots."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from ilc_opt import LTV
from ilc_opt.io.metrics import signal_lookup, trial_metrics
from ilc_opt.io.results import ResultStore
from ilc_opt.learning.runner import HistoryTable
from ilc_opt.plots.constraints import plot_constraints
from ilc_opt.plots.report import draw_plots
from ilc_opt.problems.problem import build_problem

REPO = Path(__file__).resolve().parents[2]
ARM = REPO / "tests" / "data" / "two_link_arm.py"


@pytest.fixture(scope="module")
def arm():
    # the unbounded first step: trial 1's update reaches both limits (the protected
    # default keeps it off the torque limit)
    problem = build_problem(ARM, protect_first=False)
    return problem, problem.run(3)


def test_reprs_are_short_and_carry_shapes_and_status(arm):
    problem, history = arm
    ltv = LTV.random(N=400, nx=3, nu=2, ny=2, seed=0)
    texts = {"ltv": repr(ltv), "record": repr(history[1]), "history": repr(history),
             "problem": repr(problem), "update": repr(problem.law.resolve()),
             "introspection": repr(problem.law.resolve().introspection)}
    for name, text in texts.items():
        assert len(text) < 300 and "array(" not in text and "\n" not in text, name
    assert texts["ltv"] == "LTV(N=400, nx=3, nu=2, ny=2)"
    assert "trial 1" in texts["record"] and "u (150, 2)" in texts["record"]
    assert "active torque" in texts["record"]
    assert texts["history"].startswith("TrialHistory(3 trial(s), completed, error norm")
    assert "nx=4 nu=2 ny=2" in texts["problem"] and "[torque, torque_rate]" in texts["problem"]


def test_history_table(arm):
    _, history = arm
    table = history.table()
    pd = pytest.importorskip("pandas")
    assert isinstance(table, pd.DataFrame)
    assert list(table.index) == [0, 1, 2]
    assert table.loc[1, "active_torque"] == history[1].update.active_rows["torque"]
    np.testing.assert_allclose(table["error_norm"], history.error_norms)
    plain = str(HistoryTable([r.row() for r in history.records]))
    lines = plain.splitlines()
    assert len(lines) == 4 and "active_torque_rate" in lines[0]


def test_declared_units_label_summary_plots_and_csv(tmp_path):
    from ilc_opt.commands.cli import main

    out = tmp_path / "lti"
    assert main(["run", str(REPO / "problems" / "user_lti.py"), "--trials", "2", "--out",
                 str(out), "--quiet"]) == 0
    units = json.loads((out / "summary.json").read_text())["units"]
    assert units == {"q": "m", "dq": "m/s", "f": "N"}
    problem = build_problem(REPO / "problems" / "user_lti.py")
    assert problem.missing_units() == []
    assert build_problem(ARM).missing_units() == []


def test_constraint_plots_of_the_arm(arm, tmp_path):
    problem, history = arm
    store = ResultStore(tmp_path)
    store.write_meta(problem.name, problem.settings, reference=problem.reference,
                     dt=problem.dt, units=problem.signal_units())
    for rec in history.records:
        store.save_trial(rec, trial_metrics(problem, rec))
    written = {p.name for p in draw_plots(tmp_path, problem=problem, history=history)}
    assert {"constraints.png", "activity.png"} <= written
    fig = plot_constraints(history, problem.constraints,
                           lambda rec: signal_lookup(problem, rec), problem.dt,
                           input_labels=problem.model.input_labels)
    titles = [ax.get_title() for ax in fig.axes if ax.get_visible()]
    # the torque box bounds both inputs: drawn in its panel, not as separate inputs
    assert titles == ["torque", "torque_rate"]
    ax = fig.axes[0]
    bounds = sorted({ln.get_ydata()[0] for ln in ax.get_lines() if ln.get_linestyle() == "--"})
    assert bounds == [-3.0, 3.0]


def test_sweep_report_of_the_arm_shows_its_own_columns(tmp_path):
    from ilc_opt.io.metrics import metric_registry
    from ilc_opt.sweep.report import write_report
    from ilc_opt.sweep.run import run_variant

    source = ARM.read_text()
    rows = []
    for tau in (1.5, 3.0):
        row = run_variant(str(ARM), source, {"tau_max": tau}, trials=3)
        assert row["status"] == "completed"
        rows.append({"id": f"t{tau}", "variant": f"tau_max={tau}", "seed": 0,
                     "tau_max": tau, **row})
    registry = metric_registry(build_problem(ARM))
    written = {p.name for p in write_report(tmp_path, rows, registry)}
    assert "sweep_convergence.png" in written
    md = (tmp_path / "report.md").read_text()
    tracking, constraints = md.split("## Constraint groups")
    assert "tip max [m] med" in tracking and "violation" not in tracking
    assert "torque violation [N m] med" in constraints
    assert "torque_rate violation [N m/sample] worst" in constraints
    assert "torque active [rows] med" in constraints
    assert "rotor" not in md and "waypoint" not in md  # nothing of another domain
    assert not any("backoff" in n or "active" in n for n in written)


def test_progress_line_shows_violations_active_rows_and_the_trust_radius(arm):
    from ilc_opt.commands.cli import _new_warnings, _progress
    from ilc_opt.io.metrics import metric_registry

    problem, history = arm
    registry = metric_registry(problem)
    row = trial_metrics(problem, history[1])
    line = _progress(row, 3, registry)
    counts = history[1].update.active_rows
    assert line.startswith("trial   1 [2/3]")
    assert f"active torque {counts['torque']}, torque_rate {counts['torque_rate']}" in line
    assert "trust 2x" in line and ("riccati_ipm" in line or "hpipm" in line)
    row["violation_torque"] = 0.25
    assert "viol torque 0.25 N m" in _progress(row, 3, registry)
    seen: set[str] = set()
    first = _new_warnings({"trial": 0, "warnings": ["group 'a' took 812 iterations"]}, seen)
    again = _new_warnings({"trial": 1, "warnings": ["group 'a' took 95 iterations"]}, seen)
    assert first == ["ilc-opt: warning: trial 0: group 'a' took 812 iterations"]
    assert again == []
