"""Chance constraints (issue 27 item 4): a group that states the probability with which a
trial may violate it is backed off by the Student quantile times the non-repeating
standard deviation of its rows, estimated from the innovations (measured rows minus the
rows the previous update predicted), and the runner reports the measured violation rate
beside the stated one.

Mathematics: the quantiles and the binomial interval against independent formulas; the
noise estimate is the forgetting-weighted mean square of the innovations with Kish's
degrees of freedom. On a plant (a static one, ``y = u + n``, whose cap the reference lies
beyond, so the chance row is planned at its tightened bound every trial): the margin is
the quantile times the estimate, recomputed here from the recorded trials; the measured
rate of violated trials lies within the binomial 95 % interval of the stated probability
(slow); a band too narrow for the noise says so, and a measured rate outside the interval
is reported.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from ilc_opt import Reference, SignalBounds, run_trials
from ilc_opt.core.linear_model import LinearModel
from ilc_opt.core.plants import SimulatedPlant
from ilc_opt.core.safety import BackOff, ChanceRate, KeepBest, TrustRegion, chance_quantile
from ilc_opt.errors import ConstraintError, ValueRangeError
from ilc_opt.laws.constrained import ConstrainedNormOptimal

SIGMA = 0.1  # the plant's measurement noise (the non-repeating part of its row)


def test_quantiles_are_the_normal_and_student_ones():
    from scipy.stats import norm, t

    for p in (0.2, 0.05, 0.01, 1e-4):
        assert chance_quantile(p) == pytest.approx(norm.isf(p), rel=1e-9)
        for dof in (1.0, 2.5, 9.0, 1e6):
            assert chance_quantile(p, dof) == pytest.approx(t.isf(p, dof), rel=1e-9)
    assert chance_quantile(0.01, 1e8) == pytest.approx(chance_quantile(0.01), rel=1e-6)
    for bad in (0.0, 0.5, 0.7, -0.1):
        with pytest.raises(ValueRangeError, match="violation probability p"):
            chance_quantile(bad)


def test_the_binomial_interval_holds_95_percent_of_the_counts_the_probability_gives():
    def cdf(k: int, n: int, p: float) -> float:
        return sum(math.comb(n, i) * p**i * (1 - p) ** (n - i) for i in range(k + 1))

    for n, p in ((1, 0.01), (20, 0.01), (200, 0.01), (400, 0.05), (13, 0.3)):
        lo, hi = ChanceRate(p, 0, n).interval()
        k_lo, k_hi = round(lo * n), round(hi * n)
        # the smallest counts whose cumulative probability reaches 2.5 % and 97.5 %
        assert cdf(k_hi, n, p) >= 0.975 and (k_hi == 0 or cdf(k_hi - 1, n, p) < 0.975)
        assert cdf(k_lo, n, p) >= 0.025 and (k_lo == 0 or cdf(k_lo - 1, n, p) < 0.025)
        assert cdf(k_hi, n, p) - (cdf(k_lo - 1, n, p) if k_lo else 0.0) >= 0.95
    rate = ChanceRate(p=0.01, violated=6, trials=200)
    assert rate.rate == 0.03 and rate.interval() == (0.0, 0.025) and rate.outside()
    assert not ChanceRate(p=0.01, violated=5, trials=200).outside()
    assert ChanceRate(p=0.05, violated=0, trials=400).outside()  # conservative: below it
    assert ChanceRate(p=0.05, violated=0, trials=0).rate == 0.0


def test_the_noise_estimate_is_the_forgetting_weighted_mean_square_with_kish_dof():
    lam = 0.8
    bo = BackOff(forgetting=lam)
    rng = np.random.default_rng(0)
    ms = rng.uniform(0.5, 2.0, (30, 3))
    est = None
    for j in range(len(ms)):
        est = bo.noise(est, ms[j])
        w = lam ** np.arange(j, -1, -1.0)
        np.testing.assert_allclose(est.var, w @ ms[: j + 1] / w.sum(), rtol=1e-12)
        assert est.dof == pytest.approx(w.sum() ** 2 / (w**2).sum(), rel=1e-12)
    assert est.dof == pytest.approx((1 + lam) / (1 - lam), rel=0.01)  # 30 trials: 8.98
    np.testing.assert_allclose(est.std, np.sqrt(est.var))


def test_a_stated_probability_is_checked_by_name():
    for bad in (0.5, 0.0, -0.1, True, "0.1"):
        with pytest.raises(ConstraintError, match="group 'cap': probability must be"):
            SignalBounds("cap", labels=("y0",), upper=1.0, probability=bad).rows(5)
    with pytest.raises(ConstraintError, match="group 'dock': a target .* cannot state"):
        SignalBounds("dock", labels=("y0",), lower=1.0, upper=1.0, probability=0.1).rows(5)
    assert SignalBounds("cap", labels=("y0",), upper=1.0, probability=0.1).rows(5).k == 1


def _static_run(p: float, trials: int, *, lower: float = -np.inf, seed: int = 1,
                gain: float = 0.5, **law):
    """The static plant ``y = u + n`` (n ~ N(0, SIGMA^2) per trial) learning towards 2
    under the chance cap ``y <= 1`` (no trust region and no best-trial rule unless given:
    every trial plans the row at its tightened bound)."""
    model = LinearModel([[0.0]], [[0.0]], [[0.0]], [[1.0]], dt=0.1)
    plant = SimulatedPlant(model, x0=[0.0], measurement_noise=SIGMA, seed=seed)
    cap = SignalBounds("cap", labels=("y0",), lower=lower, upper=1.0, probability=p)
    law = ConstrainedNormOptimal(Q=1.0, R=1e-6, constraints=[cap],
                                 **{"trust_region": None, "keep_best": None, **law})
    return run_trials(model, plant, Reference.full(np.full((1, 1), 2.0)), law,
                      trials=trials, x0=[0.0], trial_gain=gain)


def test_the_margin_is_the_student_quantile_times_the_innovations_rms():
    """Recomputed from the records: the innovation of trial j is its measured row minus the
    row the update of trial j - 1 predicted; the estimate their forgetting-weighted mean
    square; the next update plans the row at ``1 - t_{1-p, dof} sigma_hat``."""
    p, lam = 0.05, BackOff().forgetting
    hist = _static_run(p, 12)
    assert hist.status == "completed", hist.message
    rec0 = hist.records[0].safety
    assert rec0.noise_std == {} and rec0.chance["cap"].trials == 0  # nothing measured yet
    num = den = den2 = 0.0
    for j in range(1, len(hist)):
        nu = hist[j].y[0, 0] - hist[j - 1].update.signals_pred["y0"][0]
        num, den, den2 = lam * num + nu**2, lam * den + 1.0, lam**2 * den2 + 1.0
        saf = hist[j].safety
        assert saf.noise_std["cap"][0] == pytest.approx(math.sqrt(num / den), rel=1e-9)
        assert saf.noise_dof["cap"] == pytest.approx(den**2 / den2, rel=1e-9)
        margin = chance_quantile(p, den**2 / den2) * math.sqrt(num / den)
        assert saf.margins["cap"] == pytest.approx(margin, rel=1e-9)
        # planned at the tightened bound (the reference lies beyond the cap)
        assert hist[j].update.signals_pred["y0"][0] == pytest.approx(1.0 - margin, abs=1e-5)
        # trials 2.. were flown under the chance margin (the update of trial 1 had one)
        assert saf.chance["cap"].trials == j - 1
    flown = [r.y[0, 0] > 1.0 for r in hist.records[2:]]
    assert hist[-1].safety.chance["cap"].violated == sum(flown)
    row = hist[-1].row()["chance"]["cap"]
    assert row == {"p": p, "violated": sum(flown), "trials": len(flown),
                   "rate": sum(flown) / len(flown)}


def test_a_band_too_narrow_for_its_probability_and_a_rate_outside_its_interval_are_said():
    """The band [0.95, 1] is 0.05 wide against noise of std 0.1: the margin the
    probability needs exceeds the cap (half the half-width), and the trials leave the band
    far more often than 1 %."""
    hist = _static_run(0.01, 12, lower=0.95)
    warnings = [w for r in hist.records for w in r.update.warnings]
    assert any("group 'cap': its stated probability 0.01 needs a back-off" in w
               and "on row y0" in w and "too narrow for the noise" in w for w in warnings)
    last = hist[-1].safety.chance["cap"]
    assert last.outside() and last.rate > 0.1
    assert any(w.startswith(f"group 'cap': violated on {last.violated} of the last "
                            f"{last.trials} trials") and "stated probability 0.01" in w
               for w in hist[-1].update.warnings)


@pytest.mark.slow
def test_a_binding_chance_constraint_is_violated_at_its_stated_rate():
    """400 trials with the row at its tightened bound every trial: the rate of violated
    trials lies within the binomial 95 % interval of the stated 5 % (5.3 %; seeds 2 and 3:
    4.8 %, 4.3 %), and the estimated variance is the innovations' ``2 sigma^2 / (2 -
    beta)``."""
    p, gain = 0.05, 0.5
    hist = _static_run(p, 400, gain=gain)
    assert hist.status == "completed", hist.message
    flown = np.array([r.y[0, 0] > 1.0 for r in hist.records[2:]])
    rate = ChanceRate(p, int(flown.sum()), flown.size)
    assert not rate.outside(), (rate.rate, rate.interval())
    std = np.array([r.safety.noise_std["cap"][0] for r in hist.records[20:]])
    assert np.mean(std**2) == pytest.approx(2 / (2 - gain) * SIGMA**2, rel=0.15)


def test_a_chance_group_within_its_noise_band_is_met_for_the_safeguards():
    """The chance cap ``y <= 1`` (p = 0.3) under a trust region and the best-trial rule
    on the exact model: a flight beyond the cap but within it widened by this update's
    chance margin (what the noise explains) counts as met (no missed limit, so the trust
    region does not shrink for it, only for its cost); a flight beyond the widened cap
    counts as measured, and the region shrinks (a missed limit). The seed flies all three
    kinds."""
    model = LinearModel([[0.0]], [[0.0]], [[0.0]], [[1.0]], dt=0.1)
    plant = SimulatedPlant(model, x0=[0.0], measurement_noise=SIGMA, seed=3)
    cap = SignalBounds("cap", labels=("y0",), upper=1.0, probability=0.3)
    law = ConstrainedNormOptimal(Q=1.0, R=1e-6, constraints=[cap],
                                 trust_region=TrustRegion(radius=2.0), keep_best=KeepBest())
    hist = run_trials(model, plant, Reference.full(np.full((1, 1), 2.0)), law, trials=12,
                      x0=[0.0], trial_gain=0.5)
    assert hist.status == "completed", hist.message
    kinds = []
    for rec in hist.records[2:]:
        saf, y = rec.safety, rec.y[0, 0]
        measured = saf.measured_violation["cap"]
        assert measured == pytest.approx(max(y - 1.0, 0.0), abs=1e-12)
        if y > 1.0 + saf.margins["cap"]:
            kinds.append("beyond the band")
            assert saf.limit_violation["cap"] == measured > 0
            assert saf.radius_action == "shrink"
        else:
            kinds.append("in the band, over the cap" if y > 1.0 else "under the cap")
            assert saf.limit_violation["cap"] == 0.0
            # a shrink then comes from the cost (rho, or a rise beyond the prediction),
            # not from a missed limit
            prev = hist[rec.trial - 1].safety
            assert (saf.radius_action != "shrink" or saf.rho is not None and saf.rho < 0.25
                    or saf.J > max(prev.J, prev.J_pred))
    assert set(kinds) == {"beyond the band", "in the band, over the cap", "under the cap"}
