"""A learned input that collapses at the end of the trial is warned about (issue 28,
friction): the gains are the columns of the lifted map, the flexible joint's learned torque
drops over its last 0.12 s (where it hardly acts on the link angle) and ``Problem.run``
warns once with the remedy; the remedy (a terminal hold) removes it."""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
import pytest

from ilc_opt import LTV, InputRate, LinearModel
from ilc_opt.errors import IlcWarning
from ilc_opt.learning.tail import collapsed_inputs, input_gains
from ilc_opt.problems.problem import build_problem

JOINT = Path(__file__).resolve().parents[1] / "data" / "flexible_joint.py"


def test_gains_are_the_column_norms_of_the_lifted_map_on_the_tracked_entries():
    ltv = LTV.random(N=30, nx=3, nu=2, ny=2, seed=3)
    mask = np.random.default_rng(1).random((30, 2)) > 0.4
    G = ltv.dense()  # rows (t, output), columns (t, input), time-major
    expected = np.linalg.norm(G * mask.reshape(-1, 1), axis=0).reshape(30, 2)
    np.testing.assert_allclose(input_gains(ltv, mask), expected, rtol=1e-10, atol=1e-14)


def _run(problem):
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        history = problem.run()
    return history, [str(w.message) for w in caught if issubclass(w.category, IlcWarning)]


def test_the_flexible_joint_torque_collapses_at_the_end_and_problem_run_says_so_once():
    problem = build_problem(JOINT)
    history, notes = _run(problem)
    u = history[-1].u_next[:, 0]
    N = len(u)
    assert len(notes) == 1, notes
    assert notes[0].startswith(
        "the learned input collapses at the end of the trial, where it no longer affects "
        "the tracked outputs (outputs lag inputs), so the law leaves it free: input "
        "'v_tau': over samples 144..149 (0.12 s), the end of the tracked trial, it acts "
        "on the tracked outputs with at most 7% of its largest gain, and the learned input "
        "moves there by 0.945 (51% of its range; elsewhere it changes by at most 0.62 over "
        "6 samples)")
    assert notes[0].endswith("Hold it there: with a constrained law, an InputRate group on "
                             "the input over samples 143..148 with max_rate=0 (a terminal "
                             "hold) or a small max_rate (smoothness); with any law, a trial "
                             "longer than the motion that matters")
    assert u[-1] < 0.6 * u[N - 7]  # the torque the link needs drops by half at the end


def test_the_terminal_hold_the_warning_names_removes_the_collapse():
    problem = build_problem(JOINT)
    N = problem.reference.N
    hold = InputRate("terminal_hold", labels=("v_tau",), max_rate=0.0,
                     samples=tuple(range(143, N - 1)))
    problem.law.constraints = (*problem.law.constraints, hold)
    history, notes = _run(problem)
    assert notes == [] and history.status == "completed"
    u = history[-1].u_next[:, 0]
    np.testing.assert_allclose(u[143:], u[143], atol=1e-6)
    assert history.error_norms[-1] < 0.003  # tracking as good as without the hold


def _lag2(N: int) -> LTV:
    """Two first-order lags in series, D = 0: the last two inputs act on no output of the
    trial, the third last with 58 % of the largest gain."""
    return LinearModel([[0.5, 0.0], [1.0, 0.5]], [[1.0], [0.0]], [[0.0, 1.0]],
                       dt=0.1).ltv(N)


def test_a_long_weak_tail_is_a_sparse_reference_not_a_lag_and_is_not_judged():
    integrator = LinearModel([[1.0, 0.1], [0.0, 1.0]], [[0.005], [0.1]], [[1.0, 0.0]],
                             dt=0.1).ltv(50)  # gains below 10 % over the last 11 samples
    u = np.linspace(0.0, 1.0, 50)[:, None]
    u[-5:] = 0.0
    mask = np.ones((50, 1), dtype=bool)
    assert collapsed_inputs(integrator, mask, u) == []
    assert len(collapsed_inputs(integrator, mask, u, max_share=0.25)) == 1


def test_inputs_after_the_last_tracked_sample_are_not_judged():
    ltv, mask = _lag2(40), np.ones((40, 1), dtype=bool)
    u = np.linspace(0.0, 1.0, 40)[:, None]
    u[38:] = -5.0
    assert [t.start for t in collapsed_inputs(ltv, mask, u)] == [38]  # the zero gains
    mask[30:] = False  # the reference stops tracking at sample 29: free by design
    assert collapsed_inputs(ltv, mask, u) == []


@pytest.mark.parametrize("share", [0.0, 0.25])
def test_a_tail_that_moves_no_faster_than_the_task_is_not_reported(share):
    ltv, mask = _lag2(40), np.ones((40, 1), dtype=bool)
    u = 1.0 + 0.5 * np.sin(np.linspace(0.0, 6.0, 40))[:, None]  # follows the task
    assert collapsed_inputs(ltv, mask, u, departure_share=share) == []
    u[-2:] = 0.0
    assert len(collapsed_inputs(ltv, mask, u, departure_share=share)) == 1
