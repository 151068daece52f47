"""The best-trial rule, measured saturation and the first trust radius (issue 27)."""

from __future__ import annotations

import dataclasses
import sys
from pathlib import Path

import numpy as np
import pytest

from ilc_opt import Reference, SignalBounds, run_trials
from ilc_opt.core.linear_model import LinearModel
from ilc_opt.core.plants import CallablePlant, Measurement
from ilc_opt.core.safety import KeepBest, TrustRegion
from ilc_opt.core.saturation import Saturation, saturated_share, saturation_violation
from ilc_opt.laws.constrained import ConstrainedNormOptimal

sys.path.insert(0, str(Path(__file__).parents[1] / "data"))


def _static(N: int = 10) -> LinearModel:
    return LinearModel([[0.0]], [[0.0]], [[0.0]], [[1.0]], dt=0.1)


def test_a_plant_that_answers_a_recovery_the_wrong_way_is_held_at_its_best_trial():
    """The model says y = u, the plant y = 1.5 - u, under a cap y <= 1 with the reference
    at 0: every recovery step raises y, so its trial is worse than trial 0 in cost and
    violation alike; trial 1's is undone (trial 0's input flown again, the region
    shrunk), and after the second (trial 3) the law holds trial 0's input and says so."""
    N = 10
    plant = CallablePlant(lambda u: Measurement(y=1.5 - np.asarray(u, float)))
    law = ConstrainedNormOptimal(
        Q=1.0, R=1e-6, constraints=[SignalBounds("cap", labels=("y0",), upper=1.0)],
        backoff=None, trust_region=TrustRegion(radius=1.0))
    hist = run_trials(_static(), plant, Reference.full(np.zeros((N, 1))), law, trials=7,
                      x0=[0.0])
    e = hist.error_norms
    assert hist.status == "held", hist.message
    assert "trial 0" in hist.message and "'cap' violated" in hist.message
    assert e[1] > 1.2 * e[0] and e[3] > 1.1 * e[0]  # the two trials worse than the best
    np.testing.assert_allclose(e[[2, 4, 5, 6]], e[0])  # the best input flown again
    assert hist[1].safety.action.startswith("undone")
    assert hist[3].safety.held and not hist[2].safety.held
    # the innovation of trial 1 (against trial 0's prediction) is carried over trial 2,
    # whose input was kept (no prediction of it): its predicted cost keeps the noise term
    ref = Reference.full(np.zeros((N, 1)))
    nu = ref.error(hist[1].y) - hist[0].update.e_pred
    assert hist[1].safety.innovation_cost == pytest.approx(law.tracking_cost(nu, ref))
    assert hist[1].update.e_pred is None
    assert hist[2].safety.innovation_cost == hist[1].safety.innovation_cost
    assert hist[0].safety.innovation_cost is None


def test_what_the_plant_clipped_counts_as_a_violation_of_its_group():
    """The model's rows see no violation (the model knows no clipping), the plant clips
    its command at 1 and reports it: the group's measured violation is the excess."""
    N = 10
    plant = CallablePlant(lambda u: Measurement(y=np.minimum(np.asarray(u, float), 1.0),
                                                extras={"cmd": np.asarray(u, float)[:, 0]}))
    sat = Saturation("actuator", ("cmd",), upper=1.0)
    law = ConstrainedNormOptimal(
        Q=1.0, R=1e-6, constraints=[SignalBounds("actuator", labels=("u0",), upper=10.0)])
    hist = run_trials(_static(), plant, Reference.full(np.full((N, 1), 2.0)), law, trials=3,
                      x0=[0.0], saturation=(sat,))
    u1 = hist[1].u[:, 0]
    assert u1.max() > 1.0
    assert hist[1].safety.measured_violation["actuator"] == pytest.approx(
        u1.max() - 1.0)
    assert saturation_violation((sat,), hist[1].extras)["actuator"] == pytest.approx(
        u1.max() - 1.0)
    assert saturated_share((sat,), hist[1].extras, "actuator") == 1.0
    assert hist[0].safety.measured_violation["actuator"] == 0.0
    with pytest.raises(Exception, match="no extras"):
        sat.excess({})
    import timed_move

    with pytest.raises(Exception, match="saturation of group 'forse': no such constraint"):
        dataclasses.replace(timed_move.build(), saturation=(Saturation("forse", ("f_cmd",)),))


def test_tracking_bought_by_clipping_at_more_samples_is_undone_and_the_best_input_held():
    """A plant that clips its command at 1 (the model knows no limit: its bound is 10),
    and adds a command of its own that it clips at every trial (samples 0-3: trial 0 is
    outside the limit, at a clipped share of 20 %); the reference rises from 0.9 to 1.1,
    so learning reaches the clip sample by sample. Ranked by cost alone (the old rule)
    every trial was accepted while the clipped share grew 0.2 -> 0.6 (cost 4.01 -> 0.174).
    Now an input clipped at more samples than the best one counts as a larger violation of
    the group: trial 4 (35 %) is undone, trial 6 too, and the law holds trial 3's input,
    whose share is trial 0's; no trial after the best is worse than 1.2x it."""
    N = 20
    own = np.zeros(N)
    own[:4] = 1.5
    ref = np.r_[np.ones(4), np.linspace(0.9, 1.1, N - 4)]

    def fly(u):
        cmd = np.asarray(u, float)[:, 0] + own
        return Measurement(y=np.minimum(cmd, 1.0)[:, None], extras={"cmd": cmd})

    sat = Saturation("actuator", ("cmd",), upper=1.0)
    law = ConstrainedNormOptimal(
        Q=1.0, R=1.0, constraints=[SignalBounds("actuator", labels=("u0",), upper=10.0)])
    hist = run_trials(_static(), CallablePlant(fly), Reference.full(ref[:, None]), law,
                      trials=10, x0=[0.0], saturation=(sat,))
    share = [saturated_share((sat,), rec.extras, "actuator") for rec in hist.records]
    assert share[0] == 0.2 and share[4] > share[3] == share[0]
    assert hist[4].safety.action.startswith("undone") and hist[4].safety.best_trial == 3
    assert hist.status == "held" and hist[-1].safety.best_trial == 3
    assert share[-1] <= share[0] and max(share[7:]) == share[0]
    e = hist.error_norms
    assert e[4] < e[3]  # cheaper, but clipped at more samples
    assert max(e[3:]) <= 1.2 * e[3] and e[-1] < 0.2 * e[0]
    assert [rec.safety.saturated_share["actuator"] for rec in hist.records] == share


def test_flexible_joint_at_its_hardware_limits_never_breaks_them():
    """Motor and link through a spring, gravity on the link; the plant's spring 15 %
    stiffer and its link 10 % heavier. With the torque and torque-rate bounds at their
    hardware values (no margin) and the law's default safeguards, whose trust region
    derives its first radius from the bounds and the model's gain: no trial breaks either
    bound, measured on the plant. The opt-out, an unbounded first step, breaks the rate
    bound on its first update (0.213 over 0.2 N m per sample)."""
    import flexible_joint as fj

    def torques(problem):
        hist = problem.run()
        assert hist.status == "completed", hist.message
        i = problem.model.signal_labels.index("tau")
        return hist, [rec.signals[:, i] for rec in hist.records]

    problem = fj.build(trials=10)
    assert problem.law.trust_region.protect_first  # the default, not set by the problem
    hist, taus = torques(problem)
    for trial, tau in enumerate(taus):
        assert np.abs(tau).max() <= fj.TAU_MAX + 1e-9, trial
        assert np.abs(np.diff(tau)).max() <= fj.RATE_MAX + 1e-9, trial
    assert hist.error_norms[-1] < 1e-3 * hist.error_norms[0]
    unbounded = fj.build(trials=2)
    unbounded.law.trust_region = TrustRegion(protect_first=False)
    assert np.abs(np.diff(torques(unbounded)[1][1])).max() > fj.RATE_MAX + 0.01


def test_the_time_scale_at_which_the_model_meets_a_force_limit_is_the_analytic_one():
    """A minimum-jerk move of 1 m in 0.6 T s needs a peak force 5.77 m / (0.6 T s)^2,
    4.0 N at s = 1: under the law's 3 N bound alone the model meets it from s = sqrt(4 / 3)
    = 1.155; with the plant's declared clip at 2 N (its saturation of the group) counted,
    from s = sqrt(4 / 2) = 1.414, where the plant flies it."""
    import timed_move

    from ilc_opt.problems.feasibility import feasible_time_scale, model_violation

    def own_bound(**kw):
        return dataclasses.replace(timed_move.build(**kw), saturation=())

    assert model_violation(own_bound(), ["force"])["force"] == pytest.approx(1.0, abs=0.05)
    s = feasible_time_scale(lambda s: own_bound(time_scale=s), ["force"], stop=2.0)
    assert s == pytest.approx(np.sqrt(4.0 / 3.0), abs=0.02)
    assert model_violation(own_bound(time_scale=s), ["force"])["force"] == 0.0
    assert model_violation(timed_move.build(), ["force"])["force"] == pytest.approx(2.0,
                                                                                   abs=0.05)
    s = feasible_time_scale(lambda s: timed_move.build(time_scale=s), ["force"], stop=2.0)
    assert s == pytest.approx(np.sqrt(2.0), abs=0.02)
    assert model_violation(timed_move.build(time_scale=s), ["force"])["force"] == 0.0
    assert feasible_time_scale(lambda s: timed_move.build(time_scale=s, f_max=0.1),
                               ["force"], stop=2.0) is None


def test_run_of_a_task_the_plant_cannot_fly_holds_its_best_trial_and_says_what_would_do(
        tmp_path):
    """The plant clips the force at 2 N, a limit the law (3 N) does not know: the trials
    that lean on the clipped force are undone, the law holds the best trial, and the run's
    summary names the group and the time scale at which the model meets its limit and the
    plant's declared clip (sqrt(2) = 1.414, to the bisection's 0.01)."""
    import json
    import os
    import subprocess

    out = tmp_path / "run"
    problem = str(Path(__file__).parents[1] / "data" / "timed_move.py")
    proc = subprocess.run(
        [sys.executable, "-m", "ilc_opt.commands.cli", "run", problem, "--out", str(out),
         "--no-plots", "--quiet", "--trials", "5"], capture_output=True, text=True, timeout=300,
        env={**os.environ, "MPLBACKEND": "Agg"}, cwd=Path(__file__).parents[2])
    summ = json.loads((out / "summary.json").read_text())
    assert summ["status"] == "held", (proc.stdout, proc.stderr)
    assert "'force' violated" in summ["message"]
    assert "time_scale >= 1.42" in summ["message"]
    assert "time_scale >= 1.42" in proc.stderr


def test_learning_slow_then_faster_stops_at_the_fastest_scale_the_plant_flies_within():
    """The plant clips at 2 N, so the move is feasible on it from s = sqrt(4 / 2) = 1.414:
    from s = 1.6 by the factor 0.9 the stages are 1.6, 1.44 (within the limits, the input
    carried time-warped) and 1.296 (clipped): the fastest is 1.44."""
    import timed_move

    from ilc_opt.problems.time_scaling import run_time_scaled, warp_input

    run = run_time_scaled(lambda s: timed_move.build(time_scale=s), 1.6, 1.0, factor=0.9,
                          trials_per_scale=3)
    assert [round(st.time_scale, 3) for st in run.stages] == [1.6, 1.44, 1.296]
    assert [st.within_limits for st in run.stages] == [True, True, False]
    assert run.fastest == pytest.approx(1.44)
    # the carried input starts the second stage far closer than zeros did the first
    assert run.stages[1].history.error_norms[0] < 0.3 * run.stages[0].history.error_norms[0]
    np.testing.assert_allclose(warp_input(np.arange(4.0)[:, None], 8)[:, 0],
                               [0, 0.5, 1, 1.5, 2, 2.5, 3, 3])


def test_a_held_input_that_does_not_repeat_its_cost_is_released():
    """The wrong-way plant of the first test with a lucky first flight: trial 0 meets
    the cap by an offset the plant never shows again (y = 0.5 - u, then 1.5 - u). With
    patience 1 trial 1 (worse, outside the cap) holds trial 0's input; trial 2 flies it
    again at 9x its first cost, so its first flight was luck, not a better input: the
    hold is released with a warning saying why, inputs are ranked by the mean cost of
    their flights and the law learns again (trial 3 flies a new input)."""
    N, flights = 10, []

    def fly(u):
        offset = -1.0 if not flights else 0.0
        flights.append(np.array(u, copy=True))
        return Measurement(y=1.5 + offset - np.asarray(u, float))

    law = ConstrainedNormOptimal(
        Q=1.0, R=1e-6, constraints=[SignalBounds("cap", labels=("y0",), upper=1.0)],
        backoff=None, trust_region=TrustRegion(radius=1.0), keep_best=KeepBest(patience=1))
    hist = run_trials(_static(), CallablePlant(fly), Reference.full(np.zeros((N, 1))), law,
                      trials=4, x0=[0.0])
    assert hist[1].safety.held and hist[1].safety.best_trial == 0
    np.testing.assert_array_equal(hist[2].u, hist[0].u)  # the held input flown again
    assert not hist[2].safety.held
    released = [w for w in hist[2].update.warnings if w.startswith("released the hold")]
    assert len(released) == 1 and "trial 0" in released[0] and "9x" in released[0]
    assert not np.array_equal(hist[3].u, hist[0].u)  # learning resumed


def test_a_limit_broken_by_the_plants_scatter_is_not_called_infeasible():
    """The model says y = u, the plant y = u + n_j with fresh noise n_j (std 0.2) on every
    trial, under a cap y <= 1.1 with the reference at 1: every update plans the cap met
    (predicted violation 0), the noise breaks it at some samples on every trial. The
    warning for the group that stays violated says the plan met it and the plant did not
    do what the model predicted, not that the task cannot be flown within the limit."""
    N = 20
    rng = np.random.default_rng(3)
    plant = CallablePlant(lambda u: Measurement(
        y=np.asarray(u, float) + 0.2 * rng.standard_normal((N, 1))))
    law = ConstrainedNormOptimal(
        Q=1.0, R=1e-3, constraints=[SignalBounds("cap", labels=("y0",), upper=1.1)],
        backoff=None)
    # the protected first steps (half the distance to the cap, then growing) reach it
    # from trial 3 on: the third violated trial in a row is trial 5
    hist = run_trials(_static(), plant, Reference.full(np.ones((N, 1))), law, trials=6,
                      x0=[0.0])
    # every update a trial flew planned the cap met (the last one is flown by no trial)
    assert all(r.update.violation_pred["cap"] == 0.0 for r in hist.records[:-1]
               if r.update is not None and r.update.violation_pred)
    told = [w for r in hist if r.update is not None for w in r.update.warnings]
    said = [w for w in told if "'cap' violated on" in w]
    assert said, told
    assert all("planned it met" in s and "cannot be flown" not in s for s in said), said
