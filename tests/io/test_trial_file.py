"""The trial file keeps the typed record: a constrained update (solve record, predictions,
the QP's introspection) and the safeguards' report read back field for field, and a run
resumed from disk learns exactly what the uninterrupted run learned."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from ilc_opt.io.metrics import trial_metrics
from ilc_opt.io.results import ResultsError, ResultStore
from ilc_opt.io.trial_file import record_arrays, record_from_arrays
from ilc_opt.problems.problem import build_problem

ARM = Path(__file__).resolve().parents[1] / "data" / "two_link_arm.py"


def _same(a, b, where: str) -> None:
    """Deep equality of stored values: arrays bit for bit (NaN equal to NaN)."""
    if dataclasses.is_dataclass(a):
        assert type(a) is type(b), where
        for f in dataclasses.fields(a):
            _same(getattr(a, f.name), getattr(b, f.name), f"{where}.{f.name}")
    elif isinstance(a, dict):
        assert list(a) == list(b), where
        for k in a:
            _same(a[k], b[k], f"{where}[{k!r}]")
    elif isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        np.testing.assert_array_equal(np.asarray(b), np.asarray(a), err_msg=where)
        assert np.asarray(b).dtype.kind == np.asarray(a).dtype.kind, where
    elif isinstance(a, float) and np.isnan(a):
        assert isinstance(b, float) and np.isnan(b), where
    else:
        assert a == b, f"{where}: {a!r} != {b!r}"


@pytest.fixture(scope="module")
def arm_run():
    problem = build_problem(ARM)
    return problem, problem.run(3)


def test_a_constrained_update_and_its_safeguards_read_back_field_for_field(arm_run, tmp_path):
    problem, history = arm_run
    store = ResultStore(tmp_path)
    for rec in history.records:
        store.save_trial(rec, trial_metrics(problem, rec))
    for rec in history.records[:-1]:
        back = store.load_record(rec.trial)
        assert rec.update is not None and rec.update.introspection is not None
        assert rec.safety is not None and back.update is not None
        # the QP's account in full: groups, active rows and samples, multipliers, slacks
        _same(rec.update.introspection, back.update.introspection, "introspection")
        _same(rec.update.solve, back.update.solve, "solve")
        _same(rec.safety, back.safety, "safety")
        for name in ("e_pred", "y_pred", "signals_pred", "violation_pred", "active_rows",
                     "relaxed", "warnings", "info"):
            _same(getattr(rec.update, name), getattr(back.update, name), name)
        assert back.row() == rec.row()


def test_a_run_resumed_from_disk_learns_what_one_resumed_from_memory_learns(arm_run, tmp_path):
    """Everything the next update reads of the earlier trials (the predictions, the
    safeguards' state) comes back from the files: resumed from disk or from the records in
    memory (each with a fresh law), trial 2 and its update are the same bit for bit."""
    from ilc_opt.learning.runner import TrialHistory

    _, history = arm_run
    store = ResultStore(tmp_path)
    for rec in history.records[:2]:
        store.save_trial(rec)
    from_disk = build_problem(ARM).run(3, history=store.load_history())
    from_memory = build_problem(ARM).run(3, history=TrialHistory(list(history.records[:2])))
    np.testing.assert_array_equal(from_disk[2].u, history[2].u)
    np.testing.assert_array_equal(from_disk[2].u_next, from_memory[2].u_next)
    _same(from_memory[2].safety, from_disk[2].safety, "safety")
    _same(from_memory[2].update.introspection, from_disk[2].update.introspection, "qp")


def test_a_trial_file_of_the_earlier_layout_is_refused_by_name(arm_run, tmp_path):
    _, history = arm_run
    data = record_arrays(history[0], history[0].row())
    data["info_json"] = np.array("{}")
    with pytest.raises(ResultsError, match=r"trial_000\.npz: written by an earlier ilc_opt"):
        record_from_arrays(tmp_path / "trial_000.npz", data, 0)


def test_a_chance_groups_report_reads_back_and_resumes_the_same(tmp_path):
    """A group stating a violation probability: its noise estimate and measured rate
    (a :class:`~ilc_opt.core.safety.ChanceRate`) come back from the file, and a run resumed
    from disk plans the same margin from them."""
    from ilc_opt.core.safety import ChanceRate

    def arm():
        problem = build_problem(ARM)
        problem.law.set_constraint("torque", probability=0.05)
        return problem

    problem = arm()
    history = problem.run(4)
    store = ResultStore(tmp_path)
    for rec in history.records[:3]:
        store.save_trial(rec, trial_metrics(problem, rec))
    back = store.load_record(2)
    assert isinstance(back.safety.chance["torque"], ChanceRate)
    assert back.safety.noise_std["torque"] and back.safety.chance["torque"].trials == 1
    _same(history[2].safety, back.safety, "safety")
    assert back.row() == history[2].row() and "chance" in back.row()
    resumed = arm().run(4, history=store.load_history())
    np.testing.assert_array_equal(resumed[3].u_next, history[3].u_next)
    _same(history[3].safety, resumed[3].safety, "safety")
