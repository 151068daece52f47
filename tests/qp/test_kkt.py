"""Trusted solutions: scaled KKT residuals, the multipliers' sign convention of every
backend, rejection of a "solved" answer that is not optimal, every qpsolvers solver."""

from __future__ import annotations

import types

import numpy as np
import pytest
import scipy.sparse as sp
from test_builder import _random_constrained, cable_line, pm_problem, samples_in

from ilc_opt.core.constraints import SignalBounds
from ilc_opt.core.reference import Reference
from ilc_opt.core.weights import expand_weight, masked_output_weight
from ilc_opt.domains.quadrotor import docking
from ilc_opt.qp import NormOptimalQP, QPSolver, available_solvers, build_condensed, kkt_residuals
from ilc_opt.qp.backends import (
    HPIPMBackend,
    QpsolversBackend,
    Solution,
    make_backend,
    qpsolvers_installed,
)
from ilc_opt.qp.hpipm_lib import hpipm_available
from ilc_opt.qp.kkt import infeasibility_radius
from ilc_opt.qp.solvers import CERTIFIED_RADIUS

# qpsolvers passes OSQP's loose defaults (its answers here fail the KKT test, rightly)
TIGHT = {"osqp": {"eps_abs": 1e-9, "eps_rel": 1e-9, "polishing": True}}


def _qpsolvers(s):
    return QpsolversBackend(s, **TIGHT.get(s, {}))


def _qp(P, q, A, l, u):
    return types.SimpleNamespace(P=sp.csc_matrix(np.triu(P)), q=np.asarray(q, float),
                                 A=sp.csc_matrix(A), l=np.asarray(l, float),
                                 u=np.asarray(u, float), pattern=object())


def test_kkt_residuals_of_a_known_solution_and_of_wrong_ones():
    # min 1/2 (x1^2 + x2^2) - x1 - x2  s.t.  x1 <= 0.5,  x1 + x2 = 1.2,  x2 >= -5
    P = np.eye(2)
    q = [-1.0, -1.0]
    A = np.array([[1.0, 0.0], [1.0, 1.0], [0.0, 1.0]])
    l, u = [-np.inf, 1.2, -5.0], [0.5, 1.2, np.inf]
    # optimum x = (0.5, 0.7): stationarity x - 1 + A'y = 0 -> y_eq = 0.3, y_box = 0.2
    x, y = np.array([0.5, 0.7]), np.array([0.2, 0.3, 0.0])
    r = kkt_residuals(sp.csc_matrix(P), np.array(q), sp.csc_matrix(A), np.array(l),
                      np.array(u), x, y)
    assert max(r.primal, r.dual, r.complementarity) < 1e-15
    # a multiplier of the wrong sign on the one-sided row is a complementarity error
    r = kkt_residuals(sp.csc_matrix(P), np.array(q), sp.csc_matrix(A), np.array(l),
                      np.array(u), x, np.array([-0.2, 0.3, 0.0]))
    assert r.complementarity > 0.1 and r.dual > 0.1
    # a multiplier on a row that is not active: complementarity error
    r = kkt_residuals(sp.csc_matrix(P), np.array(q), sp.csc_matrix(A), np.array(l),
                      np.array(u), x, np.array([0.2, 0.3, -0.1]))
    assert r.complementarity > 0.1
    # every backend returns these multipliers in the same convention
    qp = _qp(P, q, A, l, u)
    names = ["osqp", "clarabel", "piqp", *(_qpsolvers(s) for s in qpsolvers_installed())]
    for name in names:
        res = QPSolver(name, fallback=False).solve(qp)
        assert res.ok, (name, res.record)
        assert np.allclose(res.x, x, atol=1e-6), name
        if res.y is not None:
            assert np.allclose(res.y, y, atol=1e-5), (name, res.y)


@pytest.mark.parametrize("seed", [0, 1])
def test_every_backend_returns_duals_that_satisfy_stationarity(seed):
    ltv, mask, Q, R, S, e, u, groups = _random_constrained(seed)
    groups = [*groups, SignalBounds("soft_y", labels=("y1",), lower=-0.2, upper=0.2,
                                    ).softened(4.0)]
    qp = NormOptimalQP(ltv, groups, mask.any(axis=1))
    qp.fill(ltv, e, u, Q, R, S)
    names = ["osqp", "clarabel", "piqp"] + [n for n in ("hpipm", "riccati_ipm")
                                            if n in available_solvers()]
    for name in names:
        res = QPSolver(name, fallback=False).solve(qp)
        assert res.ok, res.record
        k = kkt_residuals(qp.P, qp.q, qp.A, qp.l, qp.u, res.x, res.y)
        assert k.dual < 1e-6 and k.complementarity < 1e-5, (name, k)
        assert res.record.dual_res == k.dual


class _PerturbedHPIPM(HPIPMBackend):
    """The real HPIPM, whose answer is moved by 1e-3 (relative) while it still reports
    success: what a solver that claims convergence on a wrong point looks like."""

    name = "hpipm_perturbed"

    def solve(self) -> Solution:
        sol = super().solve()
        rng = np.random.default_rng(0)
        sol.x = sol.x * (1.0 + 1e-3 * rng.standard_normal(sol.x.size))
        return sol


@pytest.mark.skipif(not hpipm_available(), reason="libhpipm not found in casadi")
def test_a_solved_status_with_large_residuals_is_not_accepted():
    ltv, mask, Q, R, S, e, u, groups = _random_constrained(0)
    qp = NormOptimalQP(ltv, groups, mask.any(axis=1))
    qp.fill(ltv, e, u, Q, R, S)
    res = QPSolver(_PerturbedHPIPM(), fallback=["piqp", "clarabel"]).solve(qp)
    assert res.ok and res.record.solver == "piqp"
    first = res.record.attempts[0]
    assert first.solver == "hpipm_perturbed" and first.status == "success"
    assert "reported 'success' but" in first.reason and first.dual_res > 1e-4
    assert res.record.chain == ["hpipm_perturbed", "piqp", "clarabel"]
    alone = QPSolver(_PerturbedHPIPM(), fallback=False).solve(qp)
    assert not alone.ok and alone.x is None


@pytest.mark.skipif(not hpipm_available(), reason="libhpipm not found in casadi")
def test_a_real_false_success_is_caught():
    """HPIPM in SPEED_ABS mode reports success on the long every-sample cable equality with
    a point 16 % above the optimal cost; the dual residual rejects it."""
    N = 800
    ltv, _, _, u = pm_problem(N)
    p0, p1 = (0.2, 0.1, -1.2), (6.0, 4.0, -3.0)
    ref = Reference.points(N, ltv.output_labels,
                           [(N - 1, c, v) for c, v in zip(ltv.output_labels, p1, strict=True)])
    e = ref.error(ltv.y)
    cable = cable_line(p0, p1, samples_in(4.0, 36.0, ltv.dt, N), name="cable")
    Qm = masked_output_weight(expand_weight("Q", 1.0, N, 3), ref.mask)
    qp = NormOptimalQP(ltv, [cable], ref.mask.any(axis=1))
    qp.fill(ltv, e, u, Qm, 1e-2, None)
    fast = HPIPMBackend(mode="speed_abs", tol_comp=1e-10, mu0=None)
    res = QPSolver(fast, fallback=["clarabel"]).solve(qp)
    first = res.record.attempts[0]
    assert first.status == "success" and not first.accepted
    assert first.dual_res > 1e-2
    assert res.ok and res.record.solver == "clarabel"
    assert first.objective > res.record.objective + 1.0


def test_every_installed_qpsolvers_solver_agrees_on_small_qps():
    ltv, mask, Q, R, S, e, u, groups = _random_constrained(2)
    qp = NormOptimalQP(ltv, groups, mask.any(axis=1))
    qp.fill(ltv, e, u, Q, R, S)
    cq = build_condensed(qp, ltv)  # dense, positive definite: every solver's form
    dense = _qp(cq.H, cq.f, cq.G, cq.l, cq.u)
    ref = QPSolver(make_backend("clarabel", tol_gap_abs=1e-12, tol_gap_rel=1e-12,
                                tol_feas=1e-12), fallback=False).solve(dense)
    assert ref.ok
    solvers = qpsolvers_installed()
    assert {"osqp", "clarabel", "piqp"} <= set(solvers)
    for s in solvers:
        res = QPSolver(_qpsolvers(s), fallback=False).solve(dense)
        assert res.ok, (s, res.record)
        assert res.record.solver == f"qpsolvers:{s}"
        J, J_ref = res.record.objective, ref.record.objective
        assert abs(J - J_ref) < 1e-5 * max(1.0, abs(J_ref)), s
        assert np.abs(res.x - ref.x).max() < 1e-3, s
    # the sparse stage-ordered QP through the sparse qpsolvers solvers, same optimum
    for s in ("clarabel", "piqp"):
        res = QPSolver(f"qpsolvers:{s}", fallback=False).solve(qp)
        assert res.ok
        du = qp.split(res.x).du
        assert np.abs(du - cq.du(ref.x, ltv.N, ltv.nu)).max() < 1e-4, s


def test_unknown_and_missing_solvers_are_clear_errors():
    from ilc_opt.errors import SolverError

    with pytest.raises(SolverError, match="unknown QP solver 'gurobi'"):
        QPSolver("gurobi")
    with pytest.raises(SolverError, match="qpsolvers solver 'nonexistent' is not installed"):
        QPSolver("qpsolvers:nonexistent")


def test_objective_and_vector_norms_without_blas_equal_the_dense_forms():
    from ilc_opt._vec import dot, norm
    from ilc_opt.qp.kkt import objective, upper_matvec

    rng = np.random.default_rng(7)
    n = 40
    M = sp.random(n, n, density=0.2, random_state=3, format="csc")
    Pfull = (M + M.T).toarray() + n * np.eye(n)
    P = sp.triu(sp.csc_matrix(Pfull), format="csc")  # the upper triangle, as the QPs store it
    z, q = rng.standard_normal(n), rng.standard_normal(n)
    np.testing.assert_allclose(upper_matvec(P, z), Pfull @ z, rtol=1e-14)
    assert objective(P, q, z) == pytest.approx(0.5 * z @ Pfull @ z + q @ z, rel=1e-14)
    X = rng.standard_normal((30, 4))
    assert norm(X) == pytest.approx(np.linalg.norm(X), rel=1e-14)
    assert dot(X, 2 * X) == pytest.approx(2 * np.sum(X * X), rel=1e-14)
    assert np.isnan(norm(np.array([1.0, np.nan])))


# ------------------------------------------------ infeasibility read from multipliers
def test_a_farkas_direction_gives_the_radius_it_proves_and_nothing_else_does():
    # x <= 0.5 and x >= 1: y = (1, -1) has A'y = 0 and s(y) = 0.5 - 1 < 0 (exactly
    # infeasible: the radius is only limited by the rounding floor of A'y)
    A = sp.csc_matrix(np.array([[1.0], [1.0]]))
    l, u = np.array([-np.inf, 1.0]), np.array([0.5, np.inf])
    assert infeasibility_radius(A, l, u, np.array([3.0, -3.0])) > 1e14
    # a multiplier on a side without a bound, a non-negative s(y), y = 0, NaN: no proof
    assert infeasibility_radius(A, l, u, np.array([-1.0, 1.0])) == 0.0
    assert infeasibility_radius(A, l, u, np.array([1.0, 0.0])) == 0.0
    assert infeasibility_radius(A, l, u, np.zeros(2)) == 0.0
    assert infeasibility_radius(A, l, u, np.array([np.nan, -1.0])) == 0.0
    # on a feasible QP no y proves more than the norm of its smallest feasible point
    rng = np.random.default_rng(3)
    A = sp.csc_matrix(rng.standard_normal((6, 3)))
    z0 = np.array([4.0, -2.0, 1.0])  # feasible: the rows hold at z0 within +-1
    Az0 = A @ z0
    l, u = Az0 - 1.0, Az0 + 1.0
    for _ in range(200):
        y = rng.standard_normal(6)
        assert infeasibility_radius(A, l, u, y) <= np.abs(z0).max()


def test_an_interior_point_that_stalls_on_an_infeasible_qp_ends_the_chain_with_a_proof():
    """Docking at x = 1 and a fence x <= 0.5 at the same samples cannot both hold: the
    stage interior points (no infeasibility detection) stop at their minimum step, and
    HPIPM's multipliers have grown along a Farkas direction, which the front end reads as
    the certificate (riccati_ipm's stop short of one here: complementarity converged with
    the primal residual left; on the PX4 binding study's updates they prove it). Before,
    the chain went on to PIQP's certificate, two rejected attempts."""
    N = 60
    ltv, ref, e, u = pm_problem(N)
    groups = [docking(N - 1, (1.0, 0.0, -1.0), name="dock"),
              SignalBounds("fence", labels=("x",), upper=0.5, samples=tuple(range(40, N)))]
    Qm = masked_output_weight(expand_weight("Q", 1.0, N, 3), ref.mask)
    qp = NormOptimalQP(ltv, groups)
    qp.fill(ltv, e, u, Qm, 1e-3)
    res = QPSolver().solve(qp)
    rec = res.record
    assert not res.ok and res.infeasible and res.x is None
    assert rec.solver in ("riccati_ipm", "hpipm") and len(rec.attempts) <= 1
    assert rec.certificate >= CERTIFIED_RADIUS and "certify primal infeasibility" in rec.reason
    # a feasible QP's failed attempt proves nothing: the fence moved out of the way
    groups[1] = SignalBounds("fence", labels=("x",), upper=1.5, samples=tuple(range(40, N)))
    qp.fill(ltv, e, u, Qm, 1e-3, groups=groups)
    ok = QPSolver().solve(qp)
    assert ok.ok and not ok.infeasible and ok.record.certificate == 0.0
