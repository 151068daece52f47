"""The thesis' attitude and point-to-point tables in the thesis' setting, on real runs.

``problems/thesis_p2p.py`` (table 6.1): without feedback and noise, after 1000 trials
the p2p gradient law's error at its points is below the standard gradient law's
whole-trajectory error by at least the thesis' factor 0.4928 / 0.00805.
``problems/thesis_attitude.py`` (tables 5.4-5.7): the thesis' PID gains make an unstable
sampled loop on the rig; backstepping tracks the sine better than the PID but is
deflected more by the disturbance; undamped Newton ILC does not converge on the step,
the Levenberg-damped form does; the Newton step length scales the error exactly.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from ilc_opt import LTV, Newton, Reference
from ilc_opt.errors import ValueRangeError
from ilc_opt.problems.problem import build_problem

REPO = Path(__file__).resolve().parents[2]
P2P = REPO / "problems" / "thesis_p2p.py"
ATT = REPO / "problems" / "thesis_attitude.py"
THESIS_FACTOR = 0.4928 / 0.00805


def _phi_norms(**settings):
    h = build_problem(P2P, **settings).run()
    assert h.status == "completed", h.message
    return np.array([r.channel_norms[0] for r in h.records])


@pytest.mark.slow
def test_table_6_1_no_feedback_column_p2p_lead_at_1000_trials():
    kw = {"feedback": "none", "noise": 0.0, "dt": 0.04, "trials": 1000}
    std, p2p = _phi_norms(points=False, **kw), _phi_norms(points=True, **kw)
    assert std[-1] < 0.5 * std[0]                      # the standard law does learn
    assert std[-1] / p2p[-1] >= THESIS_FACTOR, (std[-1], p2p[-1])


def test_p2p_reference_tracks_six_points_on_three_channels():
    p = build_problem(P2P, trials=1)
    assert p.reference.mask.sum() == 18
    times = np.flatnonzero(p.reference.mask.any(axis=1)) * p.dt
    np.testing.assert_allclose(times, [1.5, 2.0, 3.0, 4.0, 5.0, 6.0])
    s = build_problem(P2P, trials=1, points=False)
    assert s.reference.mask.all()
    np.testing.assert_allclose(s.reference.values[:, 0], s.reference.values[:, 1])


def _radius(**settings):
    p = build_problem(ATT, trials=1, **settings)
    w = p.model.exog(p.model_exog, p.reference.N)[:3]
    tr = p.model.simulate(p.x0, np.zeros((3, p.model.nu)), w=w)
    return float(np.abs(np.linalg.eigvals(p.model.linearize(tr).A[0])).max())


def test_thesis_pid_gains_are_unstable_on_the_sampled_rig():
    for kp in (5.3, 9.2):
        assert _radius(feedback="pid_thesis", thesis_kp=kp) > 1.0
    assert _radius(feedback="pid") < 1.0 and _radius(feedback="bct") < 1.0


def _baseline(feedback, disturbance):
    h = build_problem(ATT, trials=1, law="none", feedback=feedback,
                      disturbance=disturbance).run()
    return h.records[0].channel_norms


def test_backstepping_vs_pid_baselines():
    """Tables 5.4/5.7: BCT below PID on the sine; with the disturbance, above it."""
    assert np.all(_baseline("bct", "off")[:2] < 0.2 * _baseline("pid", "off")[:2])
    assert np.all(_baseline("bct", "on")[:2] > _baseline("pid", "on")[:2])


@pytest.mark.slow
def test_newton_undamped_stalls_on_the_step_damped_converges():
    kw = {"law": "newton", "reference": "step", "trials": 3, "newton_maxiter": 150}
    with np.errstate(over="ignore", invalid="ignore"):
        und = build_problem(ATT, levenberg=0.0, **kw).run()
        dmp = build_problem(ATT, levenberg=0.1, **kw).run()
    u_und = [np.abs(r.u).max() for r in und.records]
    u_dmp = [np.abs(r.u).max() for r in dmp.records]
    # undamped: the input grows far past the rotors' ~0.45 N m authority
    assert u_und[-1] > 10.0 and u_und[-1] > 1.5 * u_und[-2]
    assert u_dmp[-1] < 1.0
    assert dmp.error_norms[-1] < 0.6 * und.error_norms[-1]


def test_newton_step_length_scales_the_error():
    ltv = LTV.from_lti([[0.9]], [[1.0]], [[1.0]], [[0.5]], N=30)
    ref = Reference.full(np.ones((30, 1)))
    u = np.zeros((30, 1))
    e = ref.error(ltv.apply(u))
    u1 = Newton(step=0.25).update(u, e, ref, ltv).u_next
    np.testing.assert_allclose(ref.error(ltv.apply(u1)), 0.75 * e, atol=1e-8)
    with pytest.raises(ValueRangeError, match="step"):
        Newton(step=1.5)
