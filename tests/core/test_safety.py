"""Safeguards of constrained updates: trust region, back-off, recovery, measured signals,
and the one learning step shared by ``ilc-opt run`` and ``ilc-opt update``."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
import pytest

from ilc_opt.core.constraints import SignalBounds
from ilc_opt.core.ltv import LTV
from ilc_opt.core.plants import CallablePlant, Measurement
from ilc_opt.core.reference import Reference
from ilc_opt.core.safety import (
    BackOff,
    Guard,
    TrustMemory,
    TrustRegion,
    TrustStep,
    apply_margin,
    reduction_ratio,
)
from ilc_opt.errors import ConstraintError, ValueRangeError
from ilc_opt.laws.constrained import ConstrainedNormOptimal
from ilc_opt.learning.learn import check_measured_signals
from ilc_opt.learning.runner import run_trials
from ilc_opt.problems.problem import Problem, build_problem

REPO = Path(__file__).resolve().parents[2]
INSPECTION = REPO / "problems" / "opl_inspection.py"


# ------------------------------------------------------------- the rules
def test_trust_region_radius_rule():
    tr = TrustRegion(radius=[1.0, 2.0], min_fraction=0.25, max_fraction=2.0)
    r0 = tr.initial(2)
    np.testing.assert_array_equal(r0, [1.0, 2.0])
    assert tr.adapt(r0, 0.1, True, r0)[1] == "shrink"
    assert tr.adapt(r0, 0.5, True, r0)[1] == "keep"
    assert tr.adapt(r0, 0.9, False, r0)[1] == "keep"  # good but not active: no growth
    grown, act = tr.adapt(r0, 0.9, True, r0)
    np.testing.assert_array_equal(grown, [2.0, 4.0]) and act == "grow"
    np.testing.assert_array_equal(tr.adapt(grown, 0.9, True, r0)[0], [2.0, 4.0])  # clipped
    small = r0
    for _ in range(5):
        small = tr.adapt(small, -1.0, True, r0)[0]
    np.testing.assert_array_equal(small, [0.25, 0.5])  # floor min_fraction * r0
    assert tr.adapt(r0, None, True, r0)[1] == "keep"
    # without a radius the first step sets it; an unmoved channel gets the largest
    first = TrustRegion().initial(3, first_step=np.array([[0.5, 0.0, -2.0], [0.1, 0.0, 1.0]]))
    np.testing.assert_array_equal(first, [0.5, 2.0, 2.0])


def test_trust_region_policy_one_decision_at_a_time():
    """begin / bound / after_rejection / accepted / after_fallback: the whole radius rule."""
    tr = TrustRegion(radius=None, shrink=0.5, grow=2.0, min_fraction=0.1, noise_floor=0.05)
    first = tr.begin(2, None, 10.0)
    assert first == TrustStep(action="initial") and first.bound() is None  # unbounded
    # an unbounded rejected candidate sets Delta_0 from its step, then shrinks by shrink^2
    step = np.array([[0.4, 0.0], [-1.0, 0.2]])
    retry = tr.after_rejection(first, 2, step)
    np.testing.assert_array_equal(retry.radius0, [1.0, 0.2])
    np.testing.assert_array_equal(retry.radius, [0.25, 0.05])
    assert tr.after_rejection(first, 2, None) is None  # nothing to shrink: no re-solve
    floor = tr.after_rejection(tr.after_rejection(retry, 2, None), 2, None)
    np.testing.assert_array_equal(floor.radius, 0.1 * retry.radius0)  # min_fraction Delta_0
    # accepted unbounded: Delta_0 from the step, which then reaches the bound
    acc = tr.accepted(first, 2, step)
    assert acc.action == "initial" and acc.active
    np.testing.assert_array_equal(acc.radius, [1.0, 0.2])
    assert not tr.accepted(acc, 2, 0.5 * step).active
    # the next update: rho from the previous prediction, below the noise floor not used
    r = np.array([1.0, 0.2])
    good = TrustMemory.of(r, r, True, 10.0, 4.0)
    nxt = tr.begin(2, good, 4.5)
    assert nxt.action == "grow" and nxt.rho == pytest.approx(11 / 12)
    missed = tr.begin(2, good, 4.5, missed=True)  # a limit the prediction missed
    assert missed.action == "shrink" and missed.rho == pytest.approx(11 / 12)
    assert tr.begin(2, TrustMemory.of(r, r, True, 10.0, 9.8), 1.0).action == "keep"
    # a step too small to judge whose cost rose beyond the noise floor (5 %) above both
    # the cost it started from and its prediction failed all the same
    small = TrustMemory.of(r, r, True, 10.0, 9.8)
    assert tr.begin(2, small, 10.4).action == "keep"  # within 5 % of 10
    worse = tr.begin(2, small, 10.6)
    assert worse.action == "shrink" and worse.rho is None
    np.testing.assert_array_equal(worse.radius, 0.5 * r)
    rise = TrustMemory.of(r, r, True, 10.0, 14.0)  # a recovery predicting a rise
    assert tr.begin(2, rise, 14.5).action == "keep"
    assert tr.begin(2, rise, 14.8).action == "shrink"
    assert tr.begin(2, TrustMemory.of(r, r, True, 10.0, None), 1.0).rho is None
    # a recovery's bound admits the step back to the last safe input
    wide = TrustStep(radius=r, radius0=r, reach=np.array([0.5, 0.1]))
    np.testing.assert_array_equal(wide.bound(), [1.0, 0.2])
    np.testing.assert_array_equal(TrustStep(radius=r, reach=np.array([2.0, 0.0])).bound(),
                                  [2.0, 0.2])
    # every candidate rejected: shrink once from the previous radius
    kept = tr.after_fallback(floor, good)
    np.testing.assert_array_equal(kept.radius, [0.5, 0.1])
    assert not kept.active
    assert tr.after_fallback(first, good).radius is None  # still unbounded
    assert tr.attempts == 1 + tr.retries


def test_a_first_radius_derived_from_the_problem_grows_no_further_than_its_ceiling():
    """``begin(first=, ceiling=)`` on the first update of a region given no radius: the
    derived ``Delta_0`` and its ceiling (the step predicted to move a limit row by its
    half-width); growth stops there, the memory of a trial carries it, and a region with
    its own radius ignores both (its clip is ``max_fraction Delta_0`` alone)."""
    tr = TrustRegion(grow=2.0, max_fraction=10.0)
    assert tr.protect_first and not TrustRegion(protect_first=False).protect_first
    first = tr.begin(2, None, 10.0, first=np.array([0.5, 1.0]), ceiling=np.array([1.0, 2.0]))
    np.testing.assert_array_equal(first.radius, [0.5, 1.0])
    np.testing.assert_array_equal(first.ceiling, [1.0, 2.0])
    good = TrustMemory.of(first.radius, first.radius0, True, 10.0, 4.0, first.ceiling)
    once = tr.begin(2, good, 4.5)
    np.testing.assert_array_equal(once.radius, [1.0, 2.0])  # 2x: at the ceiling
    again = tr.begin(2, TrustMemory.of(once.radius, once.radius0, True, 10.0, 4.0,
                                       once.ceiling), 4.5)
    np.testing.assert_array_equal(again.radius, [1.0, 2.0])  # no further
    own = TrustRegion(radius=0.5, grow=2.0).begin(2, None, 10.0, first=np.array([9.0, 9.0]),
                                                  ceiling=np.array([9.0, 9.0]))
    np.testing.assert_array_equal(own.radius, [0.5, 0.5])
    assert own.ceiling is None


@pytest.mark.parametrize("kw", [dict(shrink=1.0), dict(grow=0.9), dict(eta_low=0.8,
                                eta_high=0.5), dict(radius=-1.0), dict(retries=-1)])
def test_trust_region_refuses_bad_parameters(kw):
    with pytest.raises(ValueRangeError, match="TrustRegion"):
        TrustRegion(**kw)


def test_reduction_ratio_and_backoff_and_margins():
    assert reduction_ratio(10.0, 4.0, 7.0) == pytest.approx(0.5)
    assert reduction_ratio(10.0, 10.0, 7.0) is None  # no predicted reduction
    bo = BackOff(forgetting=0.5, max_fraction=0.5)
    assert bo.update(0.2, 0.05) == pytest.approx(0.1)  # forgets
    assert bo.update(0.2, 0.3) == pytest.approx(0.3)  # a worse prediction raises it
    lo, hi = apply_margin(np.array([0.0, 1.0, -np.inf]), np.array([1.0, 1.0, 2.0]), 0.4, 0.5)
    np.testing.assert_allclose(lo, [0.25, 1.0, -np.inf])  # capped at half the half-width
    np.testing.assert_allclose(hi, [0.75, 1.0, 1.6])  # equality untouched, one-sided full
    with pytest.raises(ValueRangeError, match="BackOff.forgetting"):
        BackOff(forgetting=1.0)
    with pytest.raises(ValueRangeError, match="BackOff.relative"):
        BackOff(relative=1.0)
    # one margin per row; a predicted reduction under the noise floor tells nothing
    lo, hi = apply_margin(np.zeros(3), np.ones(3), np.array([0.0, 0.1, 0.9]), 0.5)
    np.testing.assert_allclose(lo, [0.0, 0.1, 0.25])
    np.testing.assert_allclose(hi, [1.0, 0.9, 0.75])
    assert reduction_ratio(10.0, 9.5, 7.0, floor=0.1) is None
    assert reduction_ratio(10.0, 8.5, 7.0, floor=0.1) == pytest.approx(2.0)
    with pytest.raises(ValueRangeError, match="TrustRegion.noise_floor"):
        TrustRegion(noise_floor=1.5)


# ------------------------------------------------------ the constrained law
def _lti(N: int = 40) -> tuple[LTV, Reference]:
    """A double integrator dx = v, dv = u (dt = 0.1) with output position."""
    A = np.tile(np.array([[1.0, 0.1], [0.0, 1.0]]), (N, 1, 1))
    B = np.tile(np.array([[0.005], [0.1]]), (N, 1, 1))
    C = np.tile(np.array([[1.0, 0.0]]), (N, 1, 1))
    D = np.zeros((N, 1, 1))
    ltv = LTV(A, B, C, D, dt=0.1, x=np.zeros((N + 1, 2)), u=np.zeros((N, 1)),
              y=np.zeros((N, 1)), state_labels=("p", "v"), input_labels=("f",),
              output_labels=("y",))
    ref = Reference.full(np.ones((N, 1)), ("y",))
    return ltv, ref


def test_step_bound_limits_every_sample_and_reports_active_rows():
    ltv, ref = _lti()
    law = ConstrainedNormOptimal(Q=1.0, R=1e-6)
    u, e = np.zeros((40, 1)), ref.error(np.zeros((40, 1)))
    free = law.update(u, e, ref, ltv, guard=Guard(radius=None))
    assert np.abs(free.u_next).max() > 3.0
    bounded = law.update(u, e, ref, ltv, guard=Guard(radius=np.array([0.5])))
    assert np.abs(bounded.u_next).max() <= 0.5 + 1e-6
    assert bounded.active_rows["trust_region"] > 0
    # the cost the bound leaves is the exact box-constrained optimum: no better step within
    J = law.tracking_cost(bounded.e_pred, ref)
    assert J < law.tracking_cost(e, ref) and J > law.tracking_cost(free.e_pred, ref)


def test_margin_tightens_the_bound_and_relaxes_when_the_trial_violates():
    ltv, ref = _lti()
    cap = SignalBounds("speed", labels=("v",), upper=0.2, samples=tuple(range(5, 40)))
    law = ConstrainedNormOptimal(Q=1.0, R=1e-6, constraints=[cap])
    u, e = np.zeros((40, 1)), ref.error(np.zeros((40, 1)))
    out = law.update(u, e, ref, ltv, guard=Guard(margins={"speed": 0.05}))
    v = out.signals_pred["v"][5:]  # the samples the group bounds
    assert v.max() == pytest.approx(0.15, abs=1e-5)  # held at the tightened bound
    assert out.violation_pred["speed"] == 0.0 and out.active_rows["speed"] > 0
    # a trial already at v = 0.5 cannot be brought below 0.2 within a step of 0.01:
    # hard rows are infeasible, the guarded update relaxes them and reduces the violation
    lin = LTV(ltv.A, ltv.B, ltv.C, ltv.D, dt=0.1, x=np.c_[np.zeros(41), np.full(41, 0.5)],
              u=u, y=np.zeros((40, 1)), state_labels=("p", "v"), input_labels=("f",),
              output_labels=("y",))
    rec = law.update(u, e, ref, lin, guard=Guard(radius=np.array([1e-2])))
    assert rec.relaxed == ("speed",)
    # lower than the measured 0.3: at sample 5 the step can take off 5 dt 0.01 = 5e-3
    assert 0.3 - 5.5e-3 < rec.violation_pred["speed"] < 0.3 - 4e-3


def _integrator_run(gain: float, kappa: float, trials: int = 2):
    """Learn a unit step of a double integrator under a speed cap ``v <= 0.2``, on a plant
    whose input gain is ``gain`` times the model's (the model underpredicts every change)."""
    from ilc_opt.core.linear_model import LinearModel
    from ilc_opt.core.plants import SimulatedPlant

    A, B = [[1.0, 0.1], [0.0, 1.0]], np.array([[0.005], [0.1]])
    kw = dict(state_labels=("p", "v"), input_labels=("f",), output_labels=("y",))
    model = LinearModel(A, B, [[1.0, 0.0]], dt=0.1, **kw)
    plant = SimulatedPlant(LinearModel(A, gain * B, [[1.0, 0.0]], dt=0.1, **kw),
                           x0=np.zeros(2))
    N = 40
    ref = Reference.full(np.ones((N, 1)), ("y",))
    cap = SignalBounds("speed", labels=("v",), upper=0.2, samples=tuple(range(1, N)))
    law = ConstrainedNormOptimal(Q=1.0, R=1e-6, constraints=[cap],
                                 trust_region=TrustRegion(radius=10.0),
                                 backoff=BackOff(relative=kappa))
    return run_trials(model, plant, ref, law, trials=trials, x0=np.zeros(2))


def test_first_binding_update_keeps_a_fraction_of_its_predicted_change_as_margin():
    """Before any prediction error is known, the plant (25 % more input gain than the
    model) is kept within the cap only by the row-wise margin kappa |predicted change|:
    the first update predicts v = 0.2 exactly without it and the plant reaches 0.25."""
    v_max = {}
    for kappa in (0.0, 0.3):
        hist = _integrator_run(1.25, kappa)
        assert hist.status == "completed"
        v_max[kappa] = hist[1].x[1:, 1].max()  # the plant's true speed on trial 1
    assert v_max[0.0] == pytest.approx(0.25, rel=0.02)
    assert 0.15 < v_max[0.3] <= 0.2 + 1e-6


def test_a_recovery_with_no_trial_within_the_limits_keeps_to_the_trust_region():
    """A plant whose output sits 1.5 above the model's, under a cap y <= 1 and a fixed
    step bound of 0.1: every trial violates, and every recovery step stays within the
    bound. (A recovery may step back further only to an input that met the limits; the
    first trial's, which did not, is no such input: stepping back to it let the allowed
    step grow with the drift from it, and a dock-at-rest study under a 90 % back-off cap
    flew away.)"""
    from ilc_opt.core.linear_model import LinearModel

    N = 20
    model = LinearModel([[0.0]], [[0.0]], [[0.0]], [[1.0]], dt=0.1)
    plant = CallablePlant(lambda u: Measurement(y=np.asarray(u, float) + 1.5))
    ref = Reference.full(2.0 * np.ones((N, 1)))
    cap = SignalBounds("cap", labels=("y0",), upper=1.0)
    law = ConstrainedNormOptimal(
        Q=1.0, R=1e-6, constraints=[cap], backoff=None,
        trust_region=TrustRegion(radius=0.1, min_fraction=1.0, max_fraction=1.0))
    hist = run_trials(model, plant, ref, law, trials=6, x0=[0.0])
    assert hist.status == "completed", hist.message
    steps = [np.abs(b.u - a.u).max() for a, b in zip(hist.records[:-1], hist.records[1:],
                                                      strict=True)]
    assert all(r.safety.recovery for r in hist.records[:-1])
    assert max(steps) <= 0.1 * (1 + 1e-6), steps
    assert steps[-1] == pytest.approx(0.1, rel=1e-6)  # it does move towards the cap


def test_a_backoff_the_trial_cannot_meet_stays_a_penalty_and_the_limit_stays_hard():
    """A trial at v = 0.19 under a cap of 0.2 with a back-off of 0.05 and a step bound too
    small to reach 0.15: the tightening becomes an exact penalty, the cap itself stays
    hard, even for a group whose own penalty weight is too small to hold it."""
    ltv, ref = _lti()
    N = 40
    lin = LTV(ltv.A, ltv.B, ltv.C, ltv.D, dt=0.1, x=np.c_[np.zeros(N + 1), np.full(N + 1, 0.19)],
              u=np.zeros((N, 1)), y=np.zeros((N, 1)), state_labels=("p", "v"),
              input_labels=("f",), output_labels=("y",))
    u, e = np.zeros((N, 1)), ref.error(np.zeros((N, 1)))  # the reference pulls v up
    v_min = {}
    for weight in (1e-3, 1e4):
        cap = SignalBounds("speed", labels=("v",), upper=0.2, weight=weight)
        law = ConstrainedNormOptimal(Q=1.0, R=1e-6, constraints=[cap],
                                     trust_region=TrustRegion(radius=1e-3), backoff=BackOff())
        out = law.update(u, e, ref, lin, guard=Guard(radius=np.array([0.05]),
                                                     margins={"speed": 0.05},
                                                     relax=("speed",)))
        v = out.signals_pred["v"][1:]
        assert v.max() <= 0.2 + 1e-6, weight  # the cap holds
        assert out.violation_pred["speed"] <= 1e-6 and out.relaxed == ()
        v_min[weight] = v.min()
    # a penalty weighted like an exact one pulls the speed down towards 0.15
    assert v_min[1e4] < 0.19 - 0.01 < v_min[1e-3]


# ------------------------------------------------------- measured signals
def test_a_plant_that_does_not_report_a_needed_signal_is_refused_naming_it():
    problem = build_problem(INSPECTION, trials=1)
    with pytest.raises(ConstraintError, match=r"group 'rotor_limits'.*signal 'U1'"):
        Problem(name="p", model=problem.model, reference=problem.reference, law=problem.law,
                plant=CallablePlant(lambda u: problem.plant.run(u, 0), measures=("x",)))
    # a plant that only reports at run time is refused on its first measurement
    sim = problem.plant

    def states_only(u):
        m = sim.run(u, 0)
        return Measurement(y=m.y, x=m.x)

    hist = run_trials(problem.model, CallablePlant(states_only), problem.reference,
                      problem.law, trials=2, x0=problem.x0, model_exog=problem.model_exog)
    assert hist.status == "failed" and len(hist) == 1
    assert "rotor_limits" in hist.message and "'U1'" in hist.message
    # the explicit opt-in takes U1..U4 from the model along the measured states
    check_measured_signals(problem.model, problem.law.constraints,
                           meas=Measurement(y=np.zeros((1, 4)), x=np.zeros((2, 12))),
                           signal_source="model")


# ------------------------------------------------------------ one learn step
def test_update_from_a_logged_default_trial_equals_the_runs_next_input(tmp_path):
    """``ilc-opt update`` on the default inspection study's trial (output filter and the
    safeguards included) gives the input ``ilc-opt run`` computed after that trial."""
    from ilc_opt.commands.cli import main

    # without position noise the logged position is the plant's state, as in the run
    problem = build_problem(INSPECTION, trials=1, position_noise=0.0)
    hist = problem.run(1)
    rec = hist[0]
    m = problem.model
    N = problem.reference.N
    cols = {"time": problem.dt * np.arange(N)}
    cols |= {lab: rec.u[:, i] for i, lab in enumerate(m.input_labels)}
    cols |= {lab: rec.y[:, i] for i, lab in enumerate(m.output_labels)}
    cols |= {lab: rec.x[:N, i] for i, lab in enumerate(m.state_labels)
             if lab not in m.output_labels}
    cols |= {lab: rec.signals[:, i] for i, lab in enumerate(m.signal_labels)}
    log = tmp_path / "trial.csv"
    with log.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(list(cols))
        for t in range(N):
            w.writerow([repr(float(v[t])) for v in cols.values()])
    out = tmp_path / "next.csv"
    assert main(["update", str(INSPECTION), "--trial", str(log), "--out", str(out),
                 "--set", "trials=1", "--set", "position_noise=0"]) == 0
    from ilc_opt.io.logs.export import read_export

    nxt = read_export(out)
    assert nxt.input_labels == m.input_labels
    # the file carries 17 significant digits: the run's own next input, bit for bit
    np.testing.assert_array_equal(nxt.u_next, rec.u_next)


# ----------------------------------------------------------------- the A/B
@pytest.mark.slow
def test_safeguards_keep_a_binding_rotor_limit_on_the_plant_without_slowing_learning():
    """Thrust/weight 1.2 (the rotors capped at 450 rad/s) on the default study flown in
    130 % of its time: without the safeguards the plant's commanded rotor speeds exceed
    the limit on some trials; with them (measured-signal prediction is on in both) no
    trial exceeds it, and the error falls as far."""
    from ilc_opt.io.metrics import trial_metrics

    def run(safety: str) -> tuple[np.ndarray, np.ndarray, float]:
        problem = build_problem(INSPECTION, thrust_to_weight=1.2, time_scale=1.3, trials=8,
                                safety=safety)
        rows: list[dict] = []
        hist = problem.run(callback=lambda rec, h: rows.append(trial_metrics(problem, rec)))
        assert hist.status == "completed", hist.message
        viol = np.array([r["violation_rotor_limits"] for r in rows])
        return viol, hist.error_norms, problem.domain.vehicle.omega_max

    viol_off, err_off, omega_max = run("off")
    viol_on, err_on, _ = run("on")
    assert viol_off.max() > 0.01 * omega_max, viol_off  # more than 1 % over the limit
    assert viol_on.max() <= 1e-6 * omega_max, viol_on
    assert err_on[-1] <= 1.05 * err_off[-1] and err_on[-1] < 0.3 * err_on[0]


# ------------------------------------------------------- the learned error
def test_repeating_error_moves_a_fraction_beta_from_the_prediction_to_the_measurement():
    from ilc_opt.laws.base import LawUpdate
    from ilc_opt.learning.learn import repeating_error

    e, e_hat = np.array([[1.0], [3.0]]), np.array([[0.0], [1.0]])
    predicted = LawUpdate(np.zeros((2, 1)), e_pred=e_hat)
    np.testing.assert_allclose(repeating_error(e, predicted, 0.25), [[0.25], [1.5]])
    assert repeating_error(e, predicted, 1.0) is e
    # no prediction (first trial, other laws)
    assert repeating_error(e, LawUpdate(np.zeros((2, 1))), 0.25) is e
    with pytest.raises(ValueRangeError, match="trial_gain"):
        repeating_error(e, None, 0.0)


def test_binding_rows_start_from_their_cross_trial_estimate_and_keep_the_measured_one():
    """A static plant y = u + noise asked for y = 2 under a hard cap y <= 1: every update
    plans the row at the cap. Predicted from the measured row (beta = 1) the next trial
    errs by two noise realisations (variance 2 s^2), and the true output scatters about
    the cap: over it in half the trials, by s / sqrt(2 pi) on average. From the rows'
    cross-trial estimate (beta = 0.3) the prediction errs by 2 s^2 / (2 - beta), and with
    the limit kept for the measured baseline as well (the margin grows by the gap between
    the two) the true output crosses the cap in under a quarter of the trials, by a
    fifth as much."""
    from ilc_opt.core.linear_model import LinearModel
    from ilc_opt.core.plants import SimulatedPlant

    N, s = 40, 0.05
    model = LinearModel([[0.0]], [[0.0]], [[0.0]], [[1.0]], dt=0.1)
    plant = SimulatedPlant(model, x0=[0.0], measurement_noise=s, seed=11)
    ref = Reference.full(2.0 * np.ones((N, 1)))
    cap = SignalBounds("cap", labels=("y0",), upper=1.0)
    pred_var, over, excess = {}, {}, {}
    for beta in (1.0, 0.3):
        law = ConstrainedNormOptimal(Q=1.0, R=1e-6, constraints=[cap], trust_region=None,
                                     backoff=None)
        hist = run_trials(model, plant, ref, law, trials=150, x0=[0.0], trial_gain=beta)
        assert hist.status == "completed", hist.message
        recs = hist.records[30:]
        for r in recs[:-1]:  # every update planned the row at its (tightened) cap
            assert r.update.active_rows["cap"] == N
        pe = [r.y[:, 0] - p.update.signals_pred["y0"]
              for p, r in zip(recs[:-1], recs[1:], strict=True)]
        pred_var[beta] = float(np.mean(np.square(pe)))
        true_y = np.array([r.u[:, 0] for r in recs])  # the plant's output before noise
        over[beta] = float(np.mean(true_y > 1.0 + 1e-9))
        excess[beta] = float(np.mean(np.maximum(true_y - 1.0, 0.0)))
    assert pred_var[1.0] == pytest.approx(2 * s**2, rel=0.1)
    assert pred_var[0.3] == pytest.approx(2 / 1.7 * s**2, rel=0.1)
    assert over[1.0] == pytest.approx(0.5, abs=0.05)
    assert excess[1.0] == pytest.approx(s / np.sqrt(2 * np.pi), rel=0.1)
    assert over[0.3] < 0.25
    assert excess[0.3] < 0.2 * excess[1.0]


def test_cross_trial_estimate_cuts_the_noise_fed_back_by_beta_over_two_minus_beta():
    """A static plant y = u + noise learnt by (nearly) inverting NOILC: learning from the
    measurement feeds each trial's noise back in full (true error variance s^2); the
    cross-trial estimate with gain beta leaves beta / (2 - beta) s^2 (the observer's
    stationary variance), so beta = 0.3 removes 82 % of it."""
    from ilc_opt.core.linear_model import LinearModel
    from ilc_opt.core.plants import SimulatedPlant

    N, s = 50, 0.1
    model = LinearModel([[0.0]], [[0.0]], [[0.0]], [[1.0]], dt=0.1)
    plant = SimulatedPlant(model, x0=[0.0], measurement_noise=s, seed=7)
    ref = Reference.full(np.ones((N, 1)))
    var = {}
    for beta in (1.0, 0.3):
        law = ConstrainedNormOptimal(Q=1.0, R=1e-9, trust_region=None, backoff=None)
        hist = run_trials(model, plant, ref, law, trials=160, x0=[0.0], trial_gain=beta)
        assert hist.status == "completed"
        true_e = np.array([r.true_error_norm for r in hist.records[40:]])
        var[beta] = float(np.mean(true_e**2)) / N
    assert var[1.0] == pytest.approx(s**2, rel=0.1)
    assert var[0.3] == pytest.approx(0.3 / 1.7 * s**2, rel=0.15)


def test_a_decaying_trial_gain_averages_the_trials_so_far():
    """The same static plant with its output offset by a repeating 0.5 learnt from u = 0:
    with the gain ``max(beta, 1 / (j + 1))`` the input after trial j cancels the mean of
    the j + 1 noise realisations so far, so trial j + 1's true error has variance
    ``s^2 / (j + 1)`` down to the floor 0.2; at the constant beta = 0.5 it settles at
    ``s^2 / 3``. Measured over 120 runs of 6 trials."""
    from ilc_opt.core.linear_model import LinearModel
    from ilc_opt.core.plants import SimulatedPlant
    from ilc_opt.learning.learn import trial_gain_at

    assert [trial_gain_at(0.2, j, decay=True) for j in range(6)] == [1, 0.5, 1 / 3, 0.25,
                                                                     0.2, 0.2]
    assert trial_gain_at(0.2, 3) == 0.2
    N, s, runs = 50, 0.1, 120
    model = LinearModel([[0.0]], [[0.0]], [[0.0]], [[1.0]], dt=0.1)
    ref = Reference.full(-0.5 * np.ones((N, 1)))  # the plant's output is u (+ noise)
    var: dict[bool, np.ndarray] = {}
    for decay in (True, False):
        errs = []
        for seed in range(runs):
            plant = SimulatedPlant(model, x0=[0.0], measurement_noise=s, seed=seed)
            law = ConstrainedNormOptimal(Q=1.0, R=1e-9, trust_region=None, backoff=None)
            hist = run_trials(model, plant, ref, law, trials=6, x0=[0.0],
                              trial_gain=0.2 if decay else 0.5, trial_gain_decay=decay)
            assert hist.status == "completed"
            errs.append([r.true_error_norm for r in hist.records])
        var[decay] = np.mean(np.square(errs), axis=0) / N / s**2
    # t_{j+1} = (1 - beta_j) t_j + beta_j n_j: the mean of n_0 .. n_j while 1/(j+1) >= beta
    np.testing.assert_allclose(var[True][1:], [1, 1 / 2, 1 / 3, 1 / 4, 1 / 5], rtol=0.08)
    # the constant gain: 1, 1/2, 3/8, 11/32, 43/128 -> 1/3
    np.testing.assert_allclose(var[False][1:], [1, 1 / 2, 3 / 8, 11 / 32, 43 / 128], rtol=0.08)


def test_the_predicted_cost_carries_the_next_flights_noise():
    """The static plant of the test above at its floor (the repeating 0.5 learnt away):
    the mean of the next trial's measured cost equals the mean predicted cost, for the
    gains 0.2 and 1, within 6 % over 60 runs (the predictions made after trials 3-6); without the
    innovation term (the prediction ``J(e_meas - (e - e_pred))`` alone) it is low by
    ``1 - (1 - beta)^2 2 / (2 - beta)``, 29 % at 0.2, all of it at 1."""
    from ilc_opt.core.linear_model import LinearModel
    from ilc_opt.core.plants import SimulatedPlant

    N, s, runs = 50, 0.1, 60
    model = LinearModel([[0.0]], [[0.0]], [[0.0]], [[1.0]], dt=0.1)
    ref = Reference.full(-0.5 * np.ones((N, 1)))
    for gain in (0.2, 1.0):
        nxt, pred, plain = [], [], []
        for seed in range(runs):
            plant = SimulatedPlant(model, x0=[0.0], measurement_noise=s, seed=seed)
            law = ConstrainedNormOptimal(Q=1.0, R=1e-9, trust_region=None, backoff=None)
            hist = run_trials(model, plant, ref, law, trials=8, x0=[0.0], trial_gain=gain)
            assert hist.status == "completed"
            for j in range(3, 7):
                nu = ref.error(hist[j].y) - hist[j - 1].update.e_pred
                extra = gain * (2.0 - gain) * law.tracking_cost(nu, ref)
                pred.append(hist[j].safety.J_pred)
                plain.append(hist[j].safety.J_pred - extra)
                nxt.append(hist[j + 1].safety.J)
        assert np.mean(pred) == pytest.approx(np.mean(nxt), rel=0.06), gain
        low = 1.0 - (1.0 - gain) ** 2 * 2.0 / (2.0 - gain)
        assert np.mean(plain) / np.mean(nxt) == pytest.approx(1.0 - low, abs=0.06), gain


def test_constraint_filter_smooths_the_rows_nominal_but_not_the_learned_error():
    from ilc_opt.core.linear_model import LinearModel
    from ilc_opt.learning.learn import learn_step

    model = LinearModel([[1.0, 0.1], [0.0, 1.0]], [[0.005], [0.1]], [[1.0, 0.0]], dt=0.1,
                        state_labels=("p", "v"), input_labels=("f",), output_labels=("y",))
    N = 30
    ref = Reference.full(np.ones((N, 1)), ("y",))
    u = np.zeros((N, 1))
    y = 0.05 * np.random.default_rng(0).standard_normal((N, 1))  # a noisy measurement
    meas = Measurement(y=y)
    group = SignalBounds("y_cap", labels=("y",), upper=100.0)  # never active

    def step(cf):
        law = ConstrainedNormOptimal(Q=1.0, R=1e-3, constraints=[group],
                                     trust_region=None, backoff=None)
        return learn_step(law, ref, u, meas, model=model, x0=np.zeros(2),
                          constraint_filter=cf)

    raw, smooth = step(None), step(lambda yy: np.zeros_like(yy))
    np.testing.assert_allclose(smooth.update.u_next, raw.update.u_next, atol=1e-9)
    assert smooth.learned_error_norm == raw.learned_error_norm  # learned from raw y
    # the rows start from the smoothed output: the prediction differs by the measurement
    np.testing.assert_allclose(raw.update.signals_pred["y"] - smooth.update.signals_pred["y"],
                               y[:, 0], atol=1e-9)


@pytest.mark.slow
def test_default_learning_signal_beats_the_former_1hz_output_filter_over_seeds_0_to_4():
    """The default study's learning signal (the noise-matched output filter and the
    cross-trial estimate, beta = 0.3) against the 1 Hz output filter with the same estimate
    and against the former default (the 1 Hz-filtered error itself, beta = 1), seeds 0-4,
    10 trials: no run diverges or ends above its first error; the final measured and
    true errors are lower than with the 1 Hz filter on average, and the estimate cuts the
    true error by at least 10 % against beta = 1."""
    configs = {"new": {}, "1hz": dict(output_filter="lowpass", filter_hz=1.0),
               "old": dict(output_filter="lowpass", filter_hz=1.0, trial_gain=1.0)}
    final: dict[str, list[tuple[float, float]]] = {name: [] for name in configs}
    for seed in range(5):
        for name, kw in configs.items():
            hist = build_problem(INSPECTION, seed=seed, **kw).run()
            assert hist.status == "completed", (name, seed, hist.message)
            err = hist.error_norms
            assert err.max() <= err[0], (name, seed)
            final[name].append((err[-1], hist[-1].true_error_norm))
    new, hz1, old = (np.array(final[k]) for k in ("new", "1hz", "old"))
    assert new[:, 0].mean() < hz1[:, 0].mean()
    assert new[:, 1].mean() < hz1[:, 1].mean()
    assert hz1[:, 1].mean() < 0.9 * old[:, 1].mean()
