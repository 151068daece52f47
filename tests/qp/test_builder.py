"""Constrained NOILC updates as sparse QPs: builder, backends, constraint groups, diagnosis."""

from __future__ import annotations

import types

import numpy as np
import pytest
import scipy.linalg as sl
import scipy.sparse as sp

from ilc_opt.core.constraints import InputRate, LinearRows, SignalBounds, samples_in
from ilc_opt.core.ltv import LTV, Signal
from ilc_opt.core.reference import Reference
from ilc_opt.core.weights import expand_weight, masked_output_weight
from ilc_opt.domains.quadrotor import (
    cable_line,
    cable_tube,
    docking,
    rotor_speed_limits,
    waypoint_hold,
)
from ilc_opt.errors import ConstraintError, InfeasibleError, SolverError
from ilc_opt.laws.constrained import ConstrainedNormOptimal
from ilc_opt.qp import NormOptimalQP, QPSolver, available_solvers, build_condensed
from ilc_opt.qp.solvers import choose_solvers

# ------------------------------------------------------------------ models
POS = ("x", "y", "z")
VEL = ("dx", "dy", "dz")


def point_mass(N: int, dt: float = 0.05, start=(0.0, 0.0, -1.0)) -> LTV:
    """3-D double integrator, states x,y,z,dx,dy,dz, inputs ax,ay,az (deviations), outputs
    the positions px,py,pz; nominal trajectory: at rest at ``start`` with zero input."""
    I3 = np.eye(3)
    A = np.block([[I3, dt * I3], [np.zeros((3, 3)), I3]])
    B = np.vstack([0.5 * dt**2 * I3, dt * I3])
    C = np.hstack([I3, np.zeros((3, 3))])
    ltv = LTV.from_lti(A, B, C, None, N, dt=dt, state_labels=POS + VEL,
                       input_labels=("ax", "ay", "az"), output_labels=("px", "py", "pz"))
    x = np.zeros((N + 1, 6))
    x[:, :3] = start
    return LTV(ltv.A, ltv.B, ltv.C, ltv.D, dt=dt, x=x, u=np.zeros((N, 3)),
               y=x[:N, :3].copy(), state_labels=ltv.state_labels,
               input_labels=ltv.input_labels, output_labels=ltv.output_labels)


def random_ltv(N: int, nx: int, nu: int, ny: int, seed: int = 0) -> LTV:
    return LTV.random(N, nx, nu, ny, diagonal=0.0, spread=0.9 / np.sqrt(nx), seed=seed,
                      labelled=True)


def predicted_states(ltv: LTV, du: np.ndarray) -> np.ndarray:
    """x + dx from the forward recursion (independent of the QP), ``(N+1, nx)``."""
    dx = np.zeros((ltv.N + 1, ltv.nx))
    for t in range(ltv.N):
        dx[t + 1] = ltv.A[t] @ dx[t] + ltv.B[t] @ du[t]
    return ltv.x + dx


def predicted_signal(ltv: LTV, label: str, du: np.ndarray) -> np.ndarray:
    s = ltv.signal(label)
    dx = predicted_states(ltv, du) - ltv.x
    return s.value + np.einsum("ti,ti->t", s.Cx, dx[:-1]) + np.einsum("ti,ti->t", s.Du, du)


def dist_to_line(p: np.ndarray, p0, p1) -> np.ndarray:
    p0, p1 = np.asarray(p0, float), np.asarray(p1, float)
    d = (p1 - p0) / np.linalg.norm(p1 - p0)
    r = p - p0
    return np.linalg.norm(r - np.outer(r @ d, d), axis=1)


def pm_problem(N: int, target=(2.0, 1.0, -2.0), at=None):
    """Point mass asked to reach ``target`` at sample ``at`` (point-to-point)."""
    ltv = point_mass(N)
    at = N - 1 if at is None else at
    ref = Reference.points(N, ltv.output_labels,
                           [(at, c, v) for c, v in zip(ltv.output_labels, target, strict=True)])
    e = ref.error(ltv.y)
    return ltv, ref, e, np.zeros((N, 3))


def dense_noilc(ltv, e, u, Q, R, S):
    G = ltv.dense()
    Qb, Rb, Sb = sl.block_diag(*Q), sl.block_diag(*R), sl.block_diag(*S)
    rhs = G.T @ Qb @ e.ravel() - Sb @ u.ravel()
    return np.linalg.solve(G.T @ Qb @ G + Rb + Sb, rhs).reshape(ltv.N, ltv.nu)


# ------------------------------------------- unconstrained == Riccati NOILC
def _random_noilc_data(N=40, nx=5, nu=2, ny=3, seed=1):
    rng = np.random.default_rng(seed)
    ltv = random_ltv(N, nx, nu, ny, seed)
    mask = rng.random((N, ny)) < 0.25
    mask[-1] = True
    Qf = np.empty((N, ny, ny))
    for t in range(N):
        M = rng.standard_normal((ny, ny))
        Qf[t] = M @ M.T + np.eye(ny)
    Q = masked_output_weight(Qf, mask)
    R = expand_weight("R", np.array([[0.3, 0.05], [0.05, 0.2]]), N, nu)
    S = expand_weight("S", [0.1, 0.05], N, nu)
    e = np.where(mask, rng.standard_normal((N, ny)), 0.0)
    u = rng.standard_normal((N, nu))
    return ltv, mask, Q, R, S, e, u


@pytest.mark.parametrize("solver", ["osqp", "clarabel", "hpipm", "riccati_ipm"])
def test_unconstrained_qp_equals_closed_form_and_riccati(solver):
    ltv, mask, Q, R, S, e, u = _random_noilc_data()
    # a bound far away: present in the QP but inactive
    loose = SignalBounds("loose", labels=("u0", "y1"), lower=-1e3, upper=1e3)
    qp = NormOptimalQP(ltv, [loose], mask.any(axis=1))
    qp.fill(ltv, e, u, Q, R, S)
    res = QPSolver(solver, eps_abs=1e-9, eps_rel=1e-9).solve(qp)
    assert res.ok, res.record
    du = qp.split(res.x).du
    du_ref = dense_noilc(ltv, e, u, Q, R, S)
    rel = np.linalg.norm(du - du_ref) / np.linalg.norm(du_ref)
    assert rel < 1e-6
    try:
        from ilc_opt.laws.riccati import noilc_riccati
    except ImportError:  # pragma: no cover - the Riccati module is written elsewhere
        return
    du_ric = noilc_riccati(ltv, e, u, Q, R, S)
    assert np.linalg.norm(du - du_ric) / np.linalg.norm(du_ric) < 1e-6


def test_law_without_constraints_matches_riccati_at_default_tolerances():
    ltv, mask, Q, R, S, e, u = _random_noilc_data(seed=3)
    ref = Reference(np.zeros(mask.shape), mask)
    law = ConstrainedNormOptimal(Q=Q, R=R, S=S)
    out = law.update(u, e, ref, ltv)
    du_ref = dense_noilc(ltv, e, u, Q, R, S)
    rel = np.linalg.norm(out.u_next - u - du_ref) / np.linalg.norm(du_ref)
    assert rel < 1e-8
    # the automatic choice on a stage-ordered QP is a Riccati interior point (the compiled
    # one where a compiler exists), accepted on its KKT residuals
    assert out.solve.solver == choose_solvers(law.qp)[0]
    assert out.solve.solver in ("riccati_ipm", "hpipm")
    assert out.solve.status in ("solved", "success")
    assert out.solve.dual_res < 1e-8
    # OSQP stays a first-class backend when chosen explicitly
    out_osqp = ConstrainedNormOptimal(Q=Q, R=R, S=S, solver="osqp").update(u, e, ref, ltv)
    assert out_osqp.solve.solver == "osqp"
    assert out_osqp.solve.status == "solved"
    rel = np.linalg.norm(out_osqp.u_next - u - du_ref) / np.linalg.norm(du_ref)
    assert rel < 1e-6


# ------------------------------------------------------ backend agreement
def _random_constrained(seed: int):
    ltv, mask, Q, R, S, e, u = _random_noilc_data(N=30, seed=seed)
    e = 3 * e
    groups = [
        SignalBounds("ubox", labels=("u0", "u1"), lower=-0.4, upper=0.5),
        LinearRows("mix", labels=("y0", "y2"), H=[[1.0, -1.0]], lower=[-0.5], upper=[0.5],
                   samples=tuple(range(5, 25))),
        InputRate("rate", labels=("u0",), max_rate=0.3),
    ]
    return ltv, mask, Q, R, S, e, u, groups


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_osqp_and_interior_point_agree_on_constrained_instances(seed):
    ltv, mask, Q, R, S, e, u, groups = _random_constrained(seed)
    qp = NormOptimalQP(ltv, groups, mask.any(axis=1))
    qp.fill(ltv, e, u, Q, R, S)
    r_osqp = QPSolver("osqp", fallback=False).solve(qp)
    r_cl = QPSolver("clarabel", fallback=False).solve(qp)
    # PIQP is optional (not a declared dependency): compared when installed
    others = [r_osqp] + ([QPSolver("piqp", fallback=False).solve(qp)]
                         if "piqp" in available_solvers() else [])
    for r in (*others, r_cl):
        assert r.ok, r.record
        assert r.record.max_violation < 1e-4  # 10 x eps_abs of OSQP
    # some constraint is active, so the test compares constrained optima
    du_unc = dense_noilc(ltv, e, u, Q, R, S)
    assert np.abs(du_unc).max() > 0.5 or np.abs(np.diff(du_unc[:, 0])).max() > 0.3
    scale = max(1.0, abs(r_cl.record.objective))
    for r in others:
        assert abs(r.record.objective - r_cl.record.objective) < 1e-5 * scale
        assert np.abs(r.x - r_cl.x).max() < 1e-3 * max(1.0, np.abs(r_cl.x).max())


def test_osqp_update_after_refill_equals_fresh_setup():
    ltv, mask, Q, R, S, e, u, groups = _random_constrained(0)
    qp = NormOptimalQP(ltv, groups, mask.any(axis=1))
    qp.fill(ltv, e, u, Q, R, S)
    solver = QPSolver("osqp", fallback=False, eps_abs=1e-7, eps_rel=1e-7)
    solver.solve(qp)
    # new trial: different LTV values, error and input on the same structure
    ltv2, *_ = _random_noilc_data(N=30, seed=7)
    ltv2 = LTV(ltv2.A, ltv2.B, ltv2.C, ltv2.D, state_labels=ltv.state_labels,
               input_labels=ltv.input_labels, output_labels=ltv.output_labels)
    pattern = (qp.P.indices.copy(), qp.P.indptr.copy(), qp.A.indices.copy(), qp.A.indptr.copy())
    qp.fill(ltv2, 0.5 * e, u + 0.1, Q, R, S)
    assert all(np.array_equal(a, b) for a, b in zip(
        pattern, (qp.P.indices, qp.P.indptr, qp.A.indices, qp.A.indptr), strict=True))
    r_upd = solver.solve(qp)
    assert r_upd.record.setup_time == 0.0 and r_upd.record.update_time > 0.0
    fresh_qp = NormOptimalQP(ltv2, groups, mask.any(axis=1))
    fresh_qp.fill(ltv2, 0.5 * e, u + 0.1, Q, R, S)
    r_new = QPSolver("osqp", fallback=False, eps_abs=1e-7, eps_rel=1e-7).solve(fresh_qp)
    assert r_upd.ok and r_new.ok
    assert r_new.record.setup_time > 0.0
    assert np.abs(r_upd.x - r_new.x).max() < 1e-5
    # and both agree with a fresh dense-built sparse matrix of the same numbers
    assert abs(sp.linalg.norm(qp.A - fresh_qp.A)) < 1e-14
    assert abs(sp.linalg.norm(qp.P - fresh_qp.P)) < 1e-14


def test_pattern_is_canonical_with_the_dynamics_rows_of_the_ltv():
    """The dynamics rows (written in column order) are [-B_t, -A_t, I] on (du_t, dx_t,
    dx_{t+1}); A and P are canonical CSC (sorted, no duplicates), also for a group whose
    samples come in descending order, which gives the same QP up to its row order."""
    ltv, mask, Q, R, S, e, u, groups = _random_constrained(0)
    N, nx, nu = ltv.N, ltv.nx, ltv.nu
    qp = NormOptimalQP(ltv, groups, mask.any(axis=1))
    qp.fill(ltv, e, u, Q, R, S)
    for M in (qp.A, qp.P):
        fresh = sp.csc_matrix((M.data, M.indices, M.indptr), shape=M.shape)
        assert fresh.has_canonical_format
    dyn = qp.A[: N * nx].toarray()
    want = np.zeros_like(dyn)
    for t in range(N):
        rows = slice(t * nx, (t + 1) * nx)
        want[rows, qp.du_index(t) + np.arange(nu)] = -ltv.B[t]
        if t >= 1:
            want[rows, qp.dx_index(t) + np.arange(nx)] = -ltv.A[t]
        want[rows, qp.dx_index(t + 1) + np.arange(nx)] = np.eye(nx)
    assert np.array_equal(dyn, want)
    rate = groups[2]
    back = InputRate(rate.name, labels=rate.labels, max_rate=rate.max_rate,
                     samples=tuple(range(N - 2, -1, -1)))
    qp_back = NormOptimalQP(ltv, [*groups[:2], back], mask.any(axis=1))
    qp_back.fill(ltv, e, u, Q, R, S)
    r0 = qp.A.shape[0] - (N - 1)  # the rate rows, one per sample
    assert np.array_equal(qp_back.A[:r0].toarray(), qp.A[:r0].toarray())
    assert np.array_equal(qp_back.A[r0:].toarray(), qp.A[r0:].toarray()[::-1])
    assert np.array_equal(qp_back.l[r0:], qp.l[r0:][::-1])


def test_condensed_qp_matches_sparse_qp():
    ltv, mask, Q, R, S, e, u, groups = _random_constrained(1)
    groups[0] = groups[0].softened(50.0)
    qp = NormOptimalQP(ltv, groups, mask.any(axis=1))
    qp.fill(ltv, e, u, Q, R, S)
    r_sparse = QPSolver("clarabel").solve(qp)
    cq = build_condensed(qp, ltv)
    dense = types.SimpleNamespace(P=sp.csc_matrix(np.triu(cq.H)), q=cq.f,
                                  A=sp.csc_matrix(cq.G), l=cq.l, u=cq.u, pattern=object())
    r_dense = QPSolver("clarabel").solve(dense)
    assert r_sparse.ok and r_dense.ok
    du_s = qp.split(r_sparse.x).du
    assert np.abs(cq.du(r_dense.x, ltv.N, ltv.nu) - du_s).max() < 1e-6
    assert abs(r_dense.record.objective - r_sparse.record.objective) < 1e-6 * max(
        1, abs(r_sparse.record.objective))


# ---------------------------------------------------- constraint groups
def test_signal_bounds_and_input_rate_hold_in_the_predicted_trial():
    N = 80
    ltv, ref, e, u = pm_problem(N, target=(3.0, -1.0, -2.5), at=40)
    groups = [
        SignalBounds("accel", labels=("ax", "ay", "az"), lower=-4.0, upper=4.0),
        SignalBounds("speed_x", labels=("dx",), lower=-0.5, upper=1.2),
        SignalBounds("floor", labels=("z",), upper=-0.8),  # altitude >= 0.8 m (NED)
        InputRate("jerk", labels=("ax", "ay"), max_rate=0.6),
    ]
    law = ConstrainedNormOptimal(Q=1.0, R=1e-4, constraints=groups)
    out = law.update(u, e, ref, ltv)
    du = out.u_next - u
    x = predicted_states(ltv, du)
    tol = 1e-5
    assert np.all(np.abs(out.u_next) <= 4.0 + tol)
    assert np.all(x[:N, 3] <= 1.2 + tol)  # dx
    assert np.all(x[:N, 3] >= -0.5 - tol)
    assert np.all(x[:N, 2] <= -0.8 + tol)
    assert np.all(np.abs(np.diff(out.u_next[:, :2], axis=0)) <= 0.6 + tol)
    # the bounds are active (unconstrained NOILC would violate them)
    free = ConstrainedNormOptimal(Q=1.0, R=1e-4).update(u, e, ref, ltv)
    x_free = predicted_states(ltv, free.u_next - u)
    assert np.abs(free.u_next).max() > 4.5 or x_free[:N, 3].max() > 1.3
    assert max(out.violation_pred.values()) < tol
    # the prediction reported by the law matches the LTV map
    assert np.allclose(out.y_pred, ltv.y + ltv.apply(du), atol=1e-9)


@pytest.mark.parametrize("form", ["line", "tube"])
def test_cable_rows_on_a_tilted_span(form):
    N = 120
    ltv, _, _, u = pm_problem(N)
    p0, p1 = (0.5, 0.2, -1.5), (3.5, 2.4, -3.0)  # tilted in all three axes
    smp = samples_in(2.0, 4.0, ltv.dt, N)
    # reference: a point off the line in the middle of the interval, end of span at the end
    ref = Reference.points(N, ltv.output_labels,
                           [(60, "px", 2.0), (60, "py", 0.5), (60, "pz", -1.0),
                            (N - 1, "px", p1[0]), (N - 1, "py", p1[1]), (N - 1, "pz", p1[2])])
    e = ref.error(ltv.y)
    # the vehicle must first get onto the line: allow it from 1 s
    group = (cable_line(p0, p1, smp, name="cable") if form == "line"
             else cable_tube(p0, p1, 0.1, smp, name="cable"))
    law = ConstrainedNormOptimal(Q=1.0, R=1e-3, constraints=[group])
    out = law.update(u, e, ref, ltv)
    x = predicted_states(ltv, out.u_next - u)
    d = dist_to_line(x[list(smp), :3], p0, p1)
    if form == "line":
        assert d.max() < 1e-5
    else:
        assert d.max() <= 0.1 + 1e-5
        assert d.max() > 0.09  # the tube is active (the reference pulls off the line)
    # without the group the predicted path leaves the line by much more
    free = ConstrainedNormOptimal(Q=1.0, R=1e-3).update(u, e, ref, ltv)
    x_free = predicted_states(ltv, free.u_next - u)
    assert dist_to_line(x_free[list(smp), :3], p0, p1).max() > 0.3


def test_docking_gives_rest_at_the_docking_point_and_holds_are_kept():
    N = 100
    ltv, ref, e, u = pm_problem(N, target=(1.0, 1.0, -1.5), at=50)
    hold = waypoint_hold(tuple(range(20, 31)), (0.5, 0.0, -1.2), tol=0.02, name="hold")
    dock = docking(N - 1, (2.0, 0.5, -1.0), name="dock")
    law = ConstrainedNormOptimal(Q=1.0, R=1e-3, constraints=[hold, dock])
    out = law.update(u, e, ref, ltv)
    x = predicted_states(ltv, out.u_next - u)
    assert np.abs(x[N - 1, 3:]).max() < 1e-6  # zero predicted terminal velocity
    assert np.abs(x[N - 1, :3] - [2.0, 0.5, -1.0]).max() < 1e-6
    assert np.abs(x[20:31, :3] - [0.5, 0.0, -1.2]).max() <= 0.02 + 1e-6
    assert out.violation_pred["dock"] < 1e-6


@pytest.fixture(scope="module")
def quad_hover():
    """Quadrotor (ilc_opt.domains.quadrotor, euler) with an LQR in the loop, linearised along a
    hover trial; the total input U1..U4 is an auxiliary signal of the LTV."""
    from ilc_opt.core.feedback import closed_loop, lqr_hover
    from ilc_opt.domains.quadrotor import HEADING_FRAME, quadrotor

    quad = quadrotor(dt=0.02)
    x0 = quad.hover_state([0.0, 0.0, -1.0])
    fb = lqr_hover(quad, x0, quad.hover_input(), Q=[10, 10, 1, 5, 5, 5, 1, 1, 1, 2, 2, 2],
                   R=[1, 50, 50, 50], heading_frame=HEADING_FRAME)
    cl = closed_loop(quad, fb)
    N = 150
    exog = {f"ref_{lab}": np.full(N, x0[i]) for i, lab in enumerate(quad.state_labels)}
    traj = cl.simulate(x0, np.zeros((N, cl.nu)), w=exog)
    return quad, cl.linearize(traj)


def test_rotor_speed_polytope_holds_for_the_predicted_total_input(quad_hover):
    quad, ltv = quad_hover
    N = ltv.N
    # aggressive point-to-point move: 1.5 m north and 1 m up in 1 s
    ref = Reference.points(N, ltv.output_labels,
                           [(50, "x", 1.5), (50, "z", -2.0), (50, "y", 0.0), (50, "psi", 0.0)])
    e = ref.error(ltv.y)
    u = np.zeros((N, ltv.nu))
    omega_max = 0.9 * quad.omega_max
    rotor = rotor_speed_limits(quad.mixing(), omega_max, omega_min=100.0)
    law = ConstrainedNormOptimal(Q=1.0, R=1e-6, constraints=[rotor])
    out = law.update(u, e, ref, ltv)
    du = out.u_next - u
    U = np.stack([predicted_signal(ltv, f"U{i}", du) for i in range(1, 5)], axis=1)
    w2 = U @ quad.mixing_inv().T
    assert w2.max() <= omega_max**2 * (1 + 1e-6)
    assert w2.min() >= 100.0**2 * (1 - 1e-6)
    free = ConstrainedNormOptimal(Q=1.0, R=1e-6).update(u, e, ref, ltv)
    U_free = np.stack([predicted_signal(ltv, f"U{i}", free.u_next - u) for i in range(1, 5)], 1)
    assert (U_free @ quad.mixing_inv().T).max() > 1.05 * omega_max**2  # limits are active


# ---------------------------------------- long every-sample cable equality
def test_every_sample_cable_equality_at_long_horizon_is_solved_correctly():
    N = 800
    ltv, _, _, u = pm_problem(N)
    p0, p1 = (0.2, 0.1, -1.2), (6.0, 4.0, -3.0)
    smp = samples_in(4.0, 36.0, ltv.dt, N)  # 641 samples, two plane rows each
    ref = Reference.points(N, ltv.output_labels,
                           [(N - 1, c, v) for c, v in zip(ltv.output_labels, p1, strict=True)]
                           + [(400, "pz", -2.5)])
    e = ref.error(ltv.y)
    cable = cable_line(p0, p1, smp, name="cable")
    law = ConstrainedNormOptimal(Q=1.0, R=1e-2, constraints=[cable])
    out = law.update(u, e, ref, ltv)
    rec = out.solve
    direct = ConstrainedNormOptimal(Q=1.0, R=1e-2, constraints=[cable], solver="clarabel")
    ref_out = direct.update(u, e, ref, ltv)
    du, du_ip = out.u_next - u, ref_out.u_next - u
    # same optimum: objective to solver tolerance, same predicted flight path. (du itself
    # is ill-conditioned here - a double integrator over 800 samples - and agrees only to
    # a few per cent in its low-cost directions at eps = 1e-5.)
    J, J_ip = out.info["objective"], ref_out.info["objective"]
    J0 = float(np.sum(e**2))  # the cost of du = 0
    assert abs(J - J_ip) <= 1e-6 * J0, rec
    x, x_ip = predicted_states(ltv, du), predicted_states(ltv, du_ip)
    assert np.abs(x[:, :3] - x_ip[:, :3]).max() < 1e-3
    assert np.linalg.norm(du - du_ip) / np.linalg.norm(du_ip) < 0.1
    assert dist_to_line(x[list(smp), :3], p0, p1).max() < 1e-5
    # sub-sampled imposition (every 10th sample) and the tube form also solve, with OSQP
    sub = cable_line(p0, p1, samples_in(4.0, 36.0, ltv.dt, N, every=10), name="cable_sub")
    tube = cable_tube(p0, p1, 0.01, smp, name="cable_tube")
    for g in (sub, tube):
        o = ConstrainedNormOptimal(Q=1.0, R=1e-2, constraints=[g]).update(u, e, ref, ltv)
        xg = predicted_states(ltv, o.u_next - u)
        dmax = dist_to_line(xg[list(g.samples), :3], p0, p1).max()
        assert dmax < (1e-5 if g is sub else 0.01 + 1e-5)
        assert o.violation_pred[g.name] < 1e-5


def test_fallback_rescues_a_stalled_osqp_on_the_long_cable_equality():
    N = 800
    ltv, _, _, u = pm_problem(N)
    p0, p1 = (0.2, 0.1, -1.2), (6.0, 4.0, -3.0)
    smp = samples_in(4.0, 36.0, ltv.dt, N)
    ref = Reference.points(N, ltv.output_labels,
                           [(N - 1, c, v) for c, v in zip(ltv.output_labels, p1, strict=True)])
    e = ref.error(ltv.y)
    cable = cable_line(p0, p1, smp, name="cable")
    # an ADMM budget far too small for the every-sample equality: OSQP stops unsolved
    stalled = ConstrainedNormOptimal(Q=1.0, R=1e-2, constraints=[cable], solver="osqp",
                                     osqp_settings={"max_iter": 10, "polish": False})
    out = stalled.update(u, e, ref, ltv)
    rec = out.solve
    assert rec.solver in ("clarabel", "piqp")
    assert rec.attempts[0].solver == "osqp"
    assert "maximum iterations" in rec.attempts[0].status
    x = predicted_states(ltv, out.u_next - u)
    assert dist_to_line(x[list(smp), :3], p0, p1).max() < 1e-6
    # without fallback the failure is an error that says which solver failed and how
    no_fb = ConstrainedNormOptimal(Q=1.0, R=1e-2, constraints=[cable], fallback=False,
                                   solver="osqp", osqp_settings={"max_iter": 10, "polish": False})
    with pytest.raises(SolverError, match="osqp: maximum iterations"):
        no_fb.update(u, e, ref, ltv)


# ------------------------------------------------- infeasibility diagnosis
def test_truly_infeasible_hard_groups_are_named_and_soft_version_reports_violation():
    N = 60
    ltv, ref, e, u = pm_problem(N)
    dock = docking(N - 1, (1.0, 0.0, -1.0), name="dock")
    fence = SignalBounds("fence", labels=("x",), upper=0.5, samples=tuple(range(40, N)))
    accel = SignalBounds("accel", labels=("ax", "ay", "az"), lower=-50.0, upper=50.0)
    law = ConstrainedNormOptimal(Q=1.0, R=1e-3, constraints=[accel, dock, fence])
    with pytest.raises(InfeasibleError) as info:
        law.update(u, e, ref, ltv)
    err = info.value
    assert set(err.groups) == {"dock", "fence"}
    assert "dock" in str(err) and "fence" in str(err) and "accel" not in err.groups
    # soft docking: a solution comes back and the violation is reported
    soft = ConstrainedNormOptimal(Q=1.0, R=1e-3,
                                  constraints=[accel, dock.softened(1e3), fence])
    out = soft.update(u, e, ref, ltv)
    x = predicted_states(ltv, out.u_next - u)
    assert np.all(x[40:N, 0] <= 0.5 + 1e-5)
    viol = out.violation_pred
    assert viol["fence"] < 1e-5
    assert viol["dock"] == pytest.approx(0.5, abs=0.05)


def test_constraint_errors_name_the_group():
    N = 20
    ltv, ref, e, u = pm_problem(N)
    bad_label = SignalBounds("alt", labels=("altitude",), upper=0.0)
    with pytest.raises(ConstraintError, match="alt"):
        ConstrainedNormOptimal(constraints=[bad_label]).update(u, e, ref, ltv)
    late = SignalBounds("late", labels=("x",), upper=1.0, samples=(N + 5,))
    with pytest.raises(ConstraintError, match="late"):
        ConstrainedNormOptimal(constraints=[late]).update(u, e, ref, ltv)
    with pytest.raises(ConstraintError, match="rows"):
        LinearRows("rows", labels=("x", "y"), H=np.ones((2, 3)), lower=0, upper=1)
    bad_bounds = LinearRows("plane", labels=("x", "y"), H=[[1.0, 1.0]], lower=[0.0],
                            upper=[1.0], samples=(1, 2, 3))
    object.__setattr__(bad_bounds, "lower", np.zeros((2, 1)))  # wrong per-sample shape
    with pytest.raises(ConstraintError, match="plane"):
        ConstrainedNormOptimal(constraints=[bad_bounds]).update(u, e, ref, ltv)


def test_law_keeps_qp_alive_and_rebuilds_only_on_structure_change():
    N = 50
    ltv, ref, e, u = pm_problem(N)
    law = ConstrainedNormOptimal(Q=1.0, R=1e-3, constraints=[
        SignalBounds("accel", labels=("ax", "ay", "az"), lower=-3.0, upper=3.0)])
    out1 = law.update(u, e, ref, ltv)
    # next trial: a different linearisation (slightly different dt) on the same structure
    ltv2 = point_mass(N, dt=0.052)
    out2 = law.update(out1.u_next, 0.3 * e, ref, ltv2)
    assert law.builds == 1 and out1.info["rebuilt"] and not out2.info["rebuilt"]
    assert out2.solve.setup_time == 0.0
    direct = ConstrainedNormOptimal(Q=1.0, R=1e-3, constraints=law.constraints,
                                    solver="clarabel").update(out1.u_next, 0.3 * e, ref, ltv2)
    assert np.abs(out2.u_next - direct.u_next).max() < 1e-4
    # new values of the same structure (a moved docking point) are refilled, not rebuilt
    law.constraints = (*law.constraints, docking(N - 1, (1.0, 0.0, -1.0), name="dock"))
    law.update(u, e, ref, ltv)
    assert law.builds == 2
    law.constraints = (*law.constraints[:1], docking(N - 1, (0.5, 0.2, -1.1), name="dock"))
    out_d = law.update(u, e, ref, ltv)
    assert law.builds == 2 and not out_d.info["rebuilt"]
    x = predicted_states(ltv, out_d.u_next - u)
    assert np.abs(x[N - 1, :3] - [0.5, 0.2, -1.1]).max() < 1e-6
    ref2 = Reference.points(N, ltv.output_labels, [(20, "px", 1.0)])
    out3 = law.update(u, ref2.error(ltv.y), ref2, ltv)
    assert law.builds == 3 and out3.info["rebuilt"]


def _pinned_signal_problem(N: int = 60):
    """The point mass with a signal ``thrust = az`` that samples 20-29 hold at 1.2 (as a
    saturated allocator holds a motor at its clip: the derivative is rounding, 1e-17),
    above the limit 1: rows the update cannot move, violated."""
    ltv, ref, e, u = pm_problem(N)
    rng = np.random.default_rng(0)
    value, Cx, Du = np.zeros(N), np.zeros((N, 6)), np.zeros((N, 3))
    Du[:, 2] = 1.0
    pinned = np.arange(20, 30)
    value[pinned] = 1.2
    Cx[pinned] = 1e-17 * rng.standard_normal((pinned.size, 6))
    Du[pinned] = 1e-17 * rng.standard_normal((pinned.size, 3))
    ltv = LTV(ltv.A, ltv.B, ltv.C, ltv.D, dt=ltv.dt, x=ltv.x, u=ltv.u, y=ltv.y,
              state_labels=ltv.state_labels, input_labels=ltv.input_labels,
              output_labels=ltv.output_labels, signals={"thrust": Signal(value, Cx, Du)})
    return ltv, ref, e, u, pinned


def test_rows_the_update_cannot_move_keep_their_bounds_and_the_primary_solves():
    """Normalised by their own largest coefficient, the rounding of the pinned rows became
    unit directions with bounds -(1.2 - 1) / 1e-17 ~ 1.5e16: every solver failed on the
    soft QP (riccati_ipm and HPIPM at their minimum step after one iteration, PIQP
    rejected, Clarabel "infeasible": three rejected attempts) and the hard one went
    through all four. Left as they are, the soft QP is solved by the first solver of the
    chain and the hard one is certified infeasible there."""
    N = 60
    ltv, ref, e, u, pinned = _pinned_signal_problem(N)
    Qm = masked_output_weight(expand_weight("Q", 1.0, N, 3), ref.mask)
    limit = SignalBounds("thrust_limit", labels=("thrust",), upper=1.0)
    for group, feasible in ((limit.softened(), True), (limit, False)):
        qp = NormOptimalQP(ltv, [group])
        qp.fill(ltv, e, u, Qm, 1e-3)
        res = QPSolver().solve(qp)
        rec = res.record
        assert len(rec.attempts) == 0 and rec.solver == rec.chain[0]
        assert res.ok == feasible and res.infeasible != feasible
        if rec.solver == "riccati_ipm" and feasible:
            assert rec.iterations <= 10
        bounds = np.abs(np.concatenate([qp.l, qp.u]))
        assert bounds[np.isfinite(bounds)].max() <= 1.0 + 1e-12
    # the law: the pinned rows keep their violation as slack, the others are met
    out = ConstrainedNormOptimal(Q=1.0, R=1e-3, constraints=[limit.softened()]).update(
        u, e, ref, ltv)
    assert out.violation_pred["thrust_limit"] == pytest.approx(0.2, abs=1e-6)
    thrust = predicted_signal(ltv, "thrust", out.u_next - u)
    assert thrust[np.setdiff1d(np.arange(N), pinned)].max() <= 1.0 + 1e-6
