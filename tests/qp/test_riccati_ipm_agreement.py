"""The Riccati interior points (the compiled ``riccati_ipm`` and HPIPM): the stage-ordered
QP agrees with the Riccati NOILC sweep and with Clarabel/PIQP, on every kind of row the
builder emits."""

from __future__ import annotations

import numpy as np
import pytest
from test_builder import (
    _random_constrained,
    _random_noilc_data,
    dense_noilc,
    pm_problem,
    predicted_states,
)

from ilc_opt.core.constraints import InputRate, LinearRows, SignalBounds
from ilc_opt.core.reference import Reference
from ilc_opt.core.weights import expand_weight, masked_output_weight
from ilc_opt.domains.quadrotor.constraints import docking
from ilc_opt.errors import SolverError
from ilc_opt.laws.constrained import ConstrainedNormOptimal
from ilc_opt.laws.riccati import noilc_riccati
from ilc_opt.qp import NormOptimalQP, QPSolver, build_condensed
from ilc_opt.qp.backends import RiccatiIpmBackend
from ilc_opt.qp.hpipm_lib import hpipm_available
from ilc_opt.qp.ocp_layout import OcpLayout
from ilc_opt.qp.riccati_ipm import ripm_available
from ilc_opt.qp.solvers import choose_solvers

needs_hpipm = pytest.mark.skipif(not hpipm_available(), reason="libhpipm not found in casadi")
STAGE_SOLVERS = [
    pytest.param("riccati_ipm", marks=pytest.mark.skipif(not ripm_available(),
                                                          reason="no C compiler")),
    pytest.param("hpipm", marks=needs_hpipm),
]
# riccati_ipm without its first guess (the active set of the last solve): the interior
# point alone, whatever the guess would have solved
IPM_ONLY = pytest.param("riccati_ipm/ipm", marks=pytest.mark.skipif(not ripm_available(),
                                                                     reason="no C compiler"))

# reference interior-point solvers at tight tolerances
CLARABEL_TIGHT = {"tol_gap_abs": 1e-12, "tol_gap_rel": 1e-12, "tol_feas": 1e-12,
                  "tol_ktratio": 1e-10}
PIQP_TIGHT = {"eps_abs": 1e-11, "eps_rel": 1e-12}


def _solve(qp, name, **kw):
    from ilc_opt.qp.backends import make_backend

    if name == "riccati_ipm/ipm":
        name, kw = "riccati_ipm", {**kw, "guess": False}
    backend = make_backend(name, **kw)
    res = QPSolver(backend, fallback=False).solve(qp)
    assert res.ok, res.record
    return res


def _rel(a, b):
    return np.linalg.norm(a - b) / np.linalg.norm(b)


@pytest.mark.parametrize("solver", STAGE_SOLVERS)
def test_stage_ipm_equals_riccati_noilc_without_active_rows(solver):
    ltv, mask, Q, R, S, e, u = _random_noilc_data()
    loose = SignalBounds("loose", labels=("u0", "y1"), lower=-1e3, upper=1e3)
    for groups in ([], [loose]):
        qp = NormOptimalQP(ltv, groups, mask.any(axis=1))
        qp.fill(ltv, e, u, Q, R, S)
        res = _solve(qp, solver)
        du = qp.split(res.x).du
        assert _rel(du, noilc_riccati(ltv, e, u, Q, R, S)) < 1e-8
        assert _rel(du, dense_noilc(ltv, e, u, Q, R, S)) < 1e-8


@pytest.mark.parametrize("solver", ["auto", *STAGE_SOLVERS, IPM_ONLY])
def test_ill_conditioned_case_at_default_settings_equals_noilc(solver):
    """Double integrator, N = 472, R + S = 1.1e-4: the default law (solver='auto', and
    each Riccati interior point chosen explicitly, riccati_ipm also without its guess) is
    the Riccati update to 1e-8 (OSQP at its default tolerances is ~3e-4 away here)."""
    N = 472
    ltv, _, _, u = pm_problem(N)
    ref = Reference.points(N, ltv.output_labels,
                           [(t, c, v) for t in (150, 300, N - 1)
                            for c, v in zip(ltv.output_labels, (2.0, 1.0, -2.0), strict=True)])
    e = ref.error(ltv.y)
    R, S = 1e-4, 1e-5
    Qm = masked_output_weight(expand_weight("Q", 1.0, N, 3), ref.mask)
    du_ric = noilc_riccati(ltv, e, u, Qm, expand_weight("R", R, N, 3),
                           expand_weight("S", S, N, 3))
    ipm_only = solver == "riccati_ipm/ipm"
    name = "riccati_ipm" if ipm_only else solver

    def law_of(groups):
        law = ConstrainedNormOptimal(Q=1.0, R=R, S=S, constraints=groups, solver=name)
        if ipm_only:
            law.solver = QPSolver(RiccatiIpmBackend(guess=False), fallback=True)
        return law

    law0 = law_of([])
    out = law0.update(u, e, ref, ltv)
    used = choose_solvers(law0.qp)[0] if solver == "auto" else name
    if ipm_only:
        assert out.solve.extra["path"] == "interior_point"
    assert out.solve.solver == used
    assert _rel(out.u_next - u, du_ric) < 1e-8
    # with an active input box the answer is the box-constrained optimum: no higher cost
    # than tight Clarabel's, and the same du to the accuracy this conditioning allows
    # (tight Clarabel and tight PIQP differ by 5e-5 here)
    box = SignalBounds("box", labels=ltv.input_labels, lower=-0.1, upper=0.1)
    assert np.abs(du_ric).max() > 0.12
    law = law_of([box])
    out_b = law.update(u, e, ref, ltv)
    assert out_b.solve.solver == used
    res_cl = _solve(law.qp, "clarabel", **CLARABEL_TIGHT)
    du_cl = law.qp.split(res_cl.x).du
    J, J_cl = out_b.info["objective"], law.qp.objective(res_cl.x)
    assert J <= J_cl + 1e-8 * abs(J_cl)
    assert _rel(out_b.u_next - u, du_cl) < 1e-5
    assert np.abs(out_b.u_next).max() <= 0.1 + 1e-9


def _constrained_variants(seed):
    ltv, mask, Q, R, S, e, u, groups = _random_constrained(seed)
    N = ltv.N
    yield "box_rows_rate", ltv, mask, Q, R, S, e, u, groups
    # one-sided bounds (masked in HPIPM: a general row and a state box), a state bound
    # including t = 0 (an empty row),
    # a second box on an already boxed input (a general row), an output rate (a row
    # coupling two stages through states), soft rows (HPIPM slacks), a soft one-sided
    # state bound at t = 0 (soft row without stage entries)
    extra = [
        SignalBounds("y0_upper", labels=("y0",), upper=0.6),
        SignalBounds("x1_band", labels=("s1",), lower=-2.0, upper=2.0),
        SignalBounds("x2_lower", labels=("s2",), lower=-0.8),
        SignalBounds("u0_again", labels=("u0",), lower=-0.45, upper=0.45),
        InputRate("y1_rate", labels=("y1",), max_rate=0.4),
        SignalBounds("y2_soft", labels=("y2",), lower=-0.3, upper=0.3).softened(5.0),
        SignalBounds("x0_soft", labels=("s0",), upper=0.5).softened(2.0),
        LinearRows("mix_soft", labels=("y0", "y1"), H=[[1.0, 1.0]], lower=[-0.4],
                   upper=[0.4], samples=tuple(range(N // 2, N))).softened(20.0),
        # soft equality rows (targets as exact penalties): met exactly at one sample
        # (sigma = 0, where HPIPM returns both multipliers of the row), missed at another
        SignalBounds("s3_target_soft", labels=("s3",), lower=0.05, upper=0.05,
                     samples=(N // 3,)).softened(1e3),
        SignalBounds("y2_target_soft", labels=("y2",), lower=50.0, upper=50.0,
                     samples=(N - 1,)).softened(1.0),
    ]
    yield "all_kinds", ltv, mask, Q, R, S, e, u, groups + extra


@pytest.mark.parametrize("solver", [*STAGE_SOLVERS, IPM_ONLY])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_stage_ipm_matches_clarabel_and_piqp_on_constrained_cases(seed, solver):
    for name, ltv, mask, Q, R, S, e, u, groups in _constrained_variants(seed):
        qp = NormOptimalQP(ltv, groups, mask.any(axis=1))
        qp.fill(ltv, e, u, Q, R, S)
        res = _solve(qp, solver)
        ref_cl = _solve(qp, "clarabel", **CLARABEL_TIGHT)
        ref_pq = _solve(qp, "piqp", **PIQP_TIGHT)
        J = qp.objective(res.x)
        nz = qp.N * qp.n_stage
        # the predicted next trial (du and dx) agrees to 1e-6 with tight Clarabel; PIQP's
        # iterate stays inside active bounds even at eps 1e-11 (5e-6 relative, 8e-5 on the
        # weakly penalised soft rows in normalised units), so 1e-4 there; the objective
        # agrees to 1e-8 with both
        for r, tol in ((ref_cl, 1e-6), (ref_pq, 1e-4)):
            assert abs(J - qp.objective(r.x)) <= 1e-8 * max(1.0, abs(J)), name
            assert _rel(res.x[:nz], r.x[:nz]) < tol, name
        assert res.record.dual_res < 1e-8 and res.record.rel_violation < 1e-9
        viol = qp.group_violations(res.x)
        hard = [g.name for g in groups if not g.soft]
        assert max(viol[n] for n in hard) < 1e-8
        if name == "all_kinds":
            # the rate rows coupled stages: the previous stage was carried in the state
            assert res.record.extra["augmented_states"] > 0
            assert any(v > 1e-3 for n, v in viol.items() if n.endswith("soft"))


@pytest.mark.parametrize("name", STAGE_SOLVERS)
def test_stage_ipm_update_refills_the_same_layout(name):
    ltv, mask, Q, R, S, e, u, groups = _random_constrained(0)
    qp = NormOptimalQP(ltv, groups, mask.any(axis=1))
    qp.fill(ltv, e, u, Q, R, S)
    solver = QPSolver(name, fallback=False)
    r1 = solver.solve(qp)
    qp.fill(ltv, 0.5 * e, u + 0.1, Q, R, S)
    r2 = solver.solve(qp)
    assert r1.record.setup_time > 0 and r2.record.setup_time == 0.0
    assert r2.record.update_time > 0
    fresh = _solve(qp, "clarabel", **CLARABEL_TIGHT)
    assert r2.ok and _rel(r2.x, fresh.x) < 1e-6


@pytest.mark.parametrize("solver", STAGE_SOLVERS)
def test_docking_equalities_and_point_mass_law(solver):
    N = 100
    ltv, ref, e, u = pm_problem(N, target=(1.0, 1.0, -1.5), at=50)
    dock = docking(N - 1, (2.0, 0.5, -1.0), name="dock")
    law = ConstrainedNormOptimal(Q=1.0, R=1e-3, constraints=[dock], solver=solver,
                                 fallback=False)
    out = law.update(u, e, ref, ltv)
    x = predicted_states(ltv, out.u_next - u)
    assert np.abs(x[N - 1, :3] - [2.0, 0.5, -1.0]).max() < 1e-8
    assert np.abs(x[N - 1, 3:]).max() < 1e-8


def _with_dynamics(qp, data, keep=None):
    """``qp`` with the values ``data`` of A, only the entries ``keep`` stored."""
    import types

    import scipy.sparse as sp

    A = sp.csc_matrix((data, qp.A.indices, qp.A.indptr), shape=qp.A.shape)
    if keep is not None:
        coo = A.tocoo()
        A = sp.csc_matrix((coo.data[keep], (coo.row[keep], coo.col[keep])), shape=A.shape)
    return types.SimpleNamespace(N=qp.N, nx=qp.nx, nu=qp.nu, P=qp.P, q=qp.q, A=A, l=qp.l,
                                 u=qp.u, pattern=object())


@pytest.mark.parametrize("solver", STAGE_SOLVERS)
@pytest.mark.parametrize("rate", [False, True])
def test_sparse_dynamics_blocks_are_classified_entry_by_entry(solver, rate):
    """Without the builder's dense A_t, B_t (zeros not stored) the layout classifies every
    entry and solves the same QP as with the zeros stored (with and without augmented
    states); a dynamics row without its unit entry is refused."""
    ltv, mask, Q, R, S, e, u, groups = _random_constrained(0)
    qp = NormOptimalQP(ltv, groups if rate else groups[:2], mask.any(axis=1))
    qp.fill(ltv, e, u, Q, R, S)
    ndyn = qp.N * qp.nx
    rows = qp.A.tocoo().row
    zero = (rows < ndyn) & (np.abs(qp.A.data) < 0.3) & (qp.A.data != 1.0)
    assert 0 < np.count_nonzero(zero) < np.count_nonzero(rows < ndyn) // 2
    data = np.where(zero, 0.0, qp.A.data)
    stored, sparse = _with_dynamics(qp, data), _with_dynamics(qp, data, ~zero)
    assert isinstance(OcpLayout(stored).dynA_dst, slice) != rate
    assert not isinstance(OcpLayout(sparse).dynA_dst, slice)
    r_stored, r_sparse = _solve(stored, solver), _solve(sparse, solver)
    assert np.abs(r_sparse.x - r_stored.x).max() < 1e-9 * max(1.0, np.abs(r_stored.x).max())
    unit = np.flatnonzero((rows < ndyn) & (qp.A.data == 1.0))[:1]
    no_unit = np.ones(rows.size, bool)
    no_unit[unit] = False
    with pytest.raises(SolverError, match="without its dx_"):
        OcpLayout(_with_dynamics(qp, qp.A.data, no_unit))


@needs_hpipm
def test_qp_without_stage_layout_is_refused_and_falls_back():
    ltv, mask, Q, R, S, e, u, groups = _random_constrained(1)
    qp = NormOptimalQP(ltv, groups, mask.any(axis=1))
    qp.fill(ltv, e, u, Q, R, S)
    cq = build_condensed(qp, ltv)
    import types

    import scipy.sparse as sp

    dense = types.SimpleNamespace(P=sp.csc_matrix(np.triu(cq.H)), q=cq.f,
                                  A=sp.csc_matrix(cq.G), l=cq.l, u=cq.u, pattern=object())
    with pytest.raises(SolverError, match="stage layout"):
        OcpLayout(dense)
    res = QPSolver("hpipm", fallback=["clarabel"]).solve(dense)
    assert res.ok and res.record.solver == "clarabel"
    assert res.record.attempts[0].solver == "hpipm"
    assert "stage layout" in res.record.attempts[0].status


@needs_hpipm
def test_a_pattern_the_primary_cannot_solve_goes_to_the_fallback_first_afterwards():
    """HPIPM capped at 2 iterations fails, PIQP solves; the next solve of the same
    pattern starts at PIQP, a new pattern at HPIPM again."""
    from ilc_opt.qp.backends import HPIPMBackend

    ltv, mask, Q, R, S, e, u, groups = _random_constrained(0)
    qp = NormOptimalQP(ltv, groups, mask.any(axis=1))
    qp.fill(ltv, e, u, Q, R, S)
    solver = QPSolver(HPIPMBackend(iter_max=2), fallback=["piqp"])
    r1 = solver.solve(qp)
    assert r1.ok and r1.record.solver == "piqp"
    assert r1.record.attempts[0].status == "max_iter"
    qp.fill(ltv, 0.9 * e, u, Q, R, S)
    r2 = solver.solve(qp)
    assert r2.ok and r2.record.chain == ["piqp", "hpipm"] and not r2.record.attempts
    qp2 = NormOptimalQP(ltv, groups, mask.any(axis=1))
    qp2.fill(ltv, e, u, Q, R, S)
    assert solver.solve(qp2).record.chain == ["hpipm", "piqp"]
