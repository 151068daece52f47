"""The thesis studies as problem files: real runs reproduce the thesis' qualitative claims.

Attitude rig (thesis 5.7-5.9, ``problems/attitude_sine_step.py``): NOILC and gradient ILC
converge monotonically without noise and beat the PID baseline; P-type with the thesis'
gains and no lead diverges; the optimal gradient step is monotone where a fixed step above
2/||G||^2 is not. Point-to-point (thesis 6.2-6.3, ``problems/p2p_six_points.py``): the
point-to-point laws reach a much lower error at the six targets than the standard laws.
(Every problem file builds and runs two trials: ``tests/problems/test_problem_files.py``.)
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from ilc_opt import PType
from ilc_opt.errors import ValueRangeError
from ilc_opt.learning.analysis import error_transition, gradient_beta_bound, learning_matrix
from ilc_opt.problems.problem import build_problem, load_problem_module

REPO = Path(__file__).resolve().parents[2]
ATTITUDE = REPO / "problems" / "attitude_sine_step.py"
P2P = REPO / "problems" / "p2p_six_points.py"


def run(path: Path, **settings):
    """Build ``path`` with ``settings`` and run its trials; (problem, history)."""
    p = build_problem(path, **settings)
    h = p.run()
    return p, h


def nominal_ltv(p):
    """Linearisation of the problem's model along the zero-ILC-input nominal trial."""
    N = p.reference.N
    traj = p.model.simulate(p.x0, np.zeros((N, p.model.nu)),
                            w=p.model.exog(p.model_exog, N))
    return p.model.linearize(traj)


# ------------------------------------------------------------------ attitude rig
@pytest.fixture(scope="module")
def attitude_runs():
    laws = ("none", "noilc", "gradient", "gradient_optimal")
    return {law: run(ATTITUDE, law=law, trials=8, disturbance="off")[1] for law in laws}


def test_attitude_noilc_and_gradient_monotone_and_beat_pid(attitude_runs):
    pid = attitude_runs["none"].error_norms
    assert np.allclose(pid, pid[0])  # no learning: the baseline repeats
    for law in ("noilc", "gradient", "gradient_optimal"):
        e = attitude_runs[law].error_norms
        assert attitude_runs[law].status == "completed"
        assert np.all(np.diff(e) < 0), (law, e)          # monotone (no noise)
        assert np.all(e[2:] < 0.5 * pid[0]), (law, e)    # well below PID after 2 trials
    # NOILC is the best of them (thesis tables 5.5-5.7)
    assert attitude_runs["noilc"].error_norms[-1] < attitude_runs["gradient"].error_norms[-1]


@pytest.mark.slow
def test_ptype_with_thesis_gains_diverges():
    # real run, thesis gain 0.2 without lead: the error falls at first, then grows
    _, h = run(ATTITUDE, law="ptype", gamma=0.2)
    e = h.error_norms
    assert e[-1] > 1.3 * e.min() and np.all(np.diff(e[-6:]) > 0), e
    # lifted analysis on a coarser grid: for every thesis gain 0.01..0.2, I - gamma G is
    # unit lower triangular (no convergence, rho = 1) and not a contraction
    p = build_problem(ATTITUDE, law="ptype", dt=0.05)
    ltv = nominal_ltv(p)
    for gamma in (0.01, 0.05, 0.2):
        T = error_transition(ltv, learning_matrix(PType(gamma), ltv, p.reference),
                             p.reference)
        assert np.allclose(np.diag(T), 1.0) and np.allclose(np.triu(T, 1), 0.0)
        assert np.linalg.norm(T, 2) > 1.0


@pytest.mark.slow
def test_optimal_beta_monotone_where_too_large_fixed_beta_is_not():
    p = build_problem(ATTITUDE, disturbance="off")
    bound = gradient_beta_bound(nominal_ltv(p))
    assert 0.3 < bound < 3.0
    with np.errstate(over="ignore", invalid="ignore"):
        _, big = run(ATTITUDE, law="gradient", beta=1.5 * bound, trials=6, disturbance="off")
    assert np.any(np.diff(big.error_norms) > 0) and big.error_norms[-1] > big.error_norms[0]
    _, opt = run(ATTITUDE, law="gradient_optimal", trials=6, disturbance="off")
    assert np.all(np.diff(opt.error_norms) < 0)
    # a fixed step safely below the bound is monotone too
    _, ok = run(ATTITUDE, law="gradient", beta=0.5 * bound, trials=6, disturbance="off")
    assert np.all(np.diff(ok.error_norms) < 0)


def test_disturbance_switch():
    on = build_problem(ATTITUDE, law="none", trials=1)
    off = build_problem(ATTITUDE, law="none", trials=1, disturbance="off")  # --set form
    w_on = on.plant.exogenous(on.reference.N, 0)
    w_off = off.plant.exogenous(off.reference.N, 0)
    tau = on.plant.model.exog_index(["tau_d_phi", "tau_d_theta", "tau_d_psi"])
    assert np.abs(w_on[:, tau]).max() > 0.05 and np.all(w_off[:, tau] == 0)
    assert not np.allclose(run(ATTITUDE, law="none", trials=1)[1].error_norms,
                           run(ATTITUDE, law="none", trials=1,
                               disturbance="off")[1].error_norms)
    with pytest.raises(ValueRangeError, match="disturbance"):
        build_problem(ATTITUDE, disturbance="maybe")
    with pytest.raises(ValueRangeError, match="law"):
        build_problem(ATTITUDE, law="nonsense")


# ------------------------------------------------------------------ point to point
def test_point_to_point_beats_standard_at_the_points():
    mod = load_problem_module(P2P)

    def final_point_error(law, points):
        p, h = run(P2P, law=law, points=points, feedback="none", noise=0.05, trials=5)
        assert h.status == "completed", h.message
        return float(np.linalg.norm(mod.point_errors(h.records[-1].y, p.dt)))

    first = float(np.linalg.norm(mod.TARGETS))
    noilc, p2p_noilc = final_point_error("noilc", False), final_point_error("noilc", True)
    grad, p2p_grad = final_point_error("gradient", False), final_point_error("gradient", True)
    assert p2p_noilc < 0.5 * noilc < first, (p2p_noilc, noilc)
    assert p2p_grad < 0.6 * grad < first, (p2p_grad, grad)


def test_point_to_point_problem_with_lqr_reaches_the_targets():
    mod = load_problem_module(P2P)
    p, h = run(P2P, law="noilc", points=True, trials=6, noise=0.0)
    assert p.reference.is_point_to_point and int(p.reference.mask.sum()) == 6
    errs = [np.linalg.norm(mod.point_errors(r.y, p.dt)) for r in h.records]
    assert np.all(np.diff(errs) < 0) and errs[-1] < 0.05 * errs[0]  # ~0.45 per trial
    with pytest.raises(ValueRangeError, match="feedback"):
        build_problem(P2P, feedback="pid")
