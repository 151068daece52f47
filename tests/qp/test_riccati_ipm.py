"""The compiled Riccati interior point (``riccati_ipm``): its own failure modes, its
specialised library against the generic one, and the switch that turns compiling off.
Its agreement with Riccati NOILC, HPIPM, Clarabel and PIQP is in
``test_riccati_ipm_agreement.py``."""

from __future__ import annotations

import numpy as np
import pytest
from test_builder import _random_constrained, _random_noilc_data, pm_problem
from test_riccati_ipm_agreement import CLARABEL_TIGHT, _constrained_variants, _solve

from ilc_opt.core.constraints import SignalBounds
from ilc_opt.core.weights import expand_weight, masked_output_weight
from ilc_opt.domains.quadrotor import docking
from ilc_opt.laws.riccati import noilc_riccati
from ilc_opt.qp import NormOptimalQP, QPSolver
from ilc_opt.qp.backends import RiccatiIpmBackend
from ilc_opt.qp.kkt import kkt_residuals
from ilc_opt.qp.ocp_layout import OcpLayout
from ilc_opt.qp.riccati_ipm import RiccatiIpm, common_stage, ripm_available
from ilc_opt.qp.solvers import choose_solvers

pytestmark = pytest.mark.skipif(not ripm_available(), reason="no C compiler")

TOLS = {"tol_stat": 1e-10, "tol_eq": 1e-10, "tol_ineq": 1e-10, "tol_comp": 1e-14}
EQP_TOLS = {k: v for k, v in TOLS.items() if k != "tol_comp"}


def _qp(seed=0):
    ltv, mask, Q, R, S, e, u, groups = _random_constrained(seed)
    qp = NormOptimalQP(ltv, groups, mask.any(axis=1))
    qp.fill(ltv, e, u, Q, R, S)
    return qp


def _solve_buffers(qp, specialise):
    layout = OcpLayout(qp)
    ocp = layout.new_ocp()
    layout.fill(ocp, qp)
    code, it, info = RiccatiIpm(ocp, specialise=specialise).solve(**TOLS)
    return code, it, layout.extract(ocp, qp)


@pytest.mark.parametrize("seed", [0, 1])
def test_specialised_library_equals_the_generic_one(seed):
    """The stage kernels compiled for fixed (nx, nu) reach the run-time sized ones'
    answer: the same cost to 1e-12 and the same solution to 1e-9 (only the rounding order
    differs). The rounding order can move the stopping test across its tolerance: on an
    AVX-512 host (AMD EPYC, 2026-12-24) the specialised build took 22 and 18 iterations
    where the generic one took 20 and 16, for solutions 1.4e-12 and 5.4e-13 apart; on an
    AVX2 host both took the same. So the counts may differ by a couple of iterations."""
    qp = _qp(seed)
    c1, it1, (z1, y1) = _solve_buffers(qp, True)
    c2, it2, (z2, y2) = _solve_buffers(qp, False)
    assert c1 == c2 == 0 and abs(it1 - it2) <= 2
    J1, J2 = qp.objective(z1), qp.objective(z2)
    assert abs(J1 - J2) <= 1e-12 * max(1.0, abs(J2))
    assert np.linalg.norm(z1 - z2) <= 1e-9 * np.linalg.norm(z2)


def test_common_stage_is_the_most_frequent_size():
    nx = np.array([0, 12, 12, 16, 16, 16, 12])
    nu = np.array([4, 4, 4, 4, 4, 4, 0])
    assert common_stage(nx, nu) == (16, 4)
    assert common_stage(np.array([0, 3]), np.array([2, 0])) == (0, 0)


def test_a_non_convex_input_block_fails_with_its_stage_and_falls_back():
    """A large negative input weight at one sample: the factorisation reports the stage, the
    chain records that status and PIQP (which checks convexity itself) is asked next."""
    qp = _qp(0)
    k = qp.N // 2
    layout = OcpLayout(qp)
    ocp = layout.new_ocp()
    layout.fill(ocp, qp)
    ocp.R[ocp.off["R"][k]] = -1e6
    code, _, info = RiccatiIpm(ocp).solve(**TOLS)
    assert code == 4 and info["stage"] == k
    # through the backend and the solver chain, on a QP whose P says the same
    bad = _qp(0)
    col = k * bad.n_stage  # du_k[0]
    j = bad.P.indptr[col + 1] - 1
    assert bad.P.indices[j] == col
    bad.P.data[j] = -1e6
    res = QPSolver(RiccatiIpmBackend(), fallback=["piqp"]).solve(bad)
    first = res.record.attempts[0]
    assert first.solver == "riccati_ipm" and first.status == "factorisation_failed"


def test_compiling_switched_off_leaves_auto_at_hpipm(monkeypatch):
    qp = _qp(0)
    assert choose_solvers(qp)[0] == "riccati_ipm"
    monkeypatch.setenv("ILC_OPT_CODEGEN", "0")
    assert not ripm_available()
    assert "riccati_ipm" not in choose_solvers(qp)
    with pytest.raises(Exception, match="C compiler"):
        QPSolver("riccati_ipm")


def _buffers(ltv, groups, mask, Q, R, S, e, u):
    """The QP of the groups, its stage layout and filled buffers."""
    qp = NormOptimalQP(ltv, groups, mask.any(axis=1))
    qp.fill(ltv, e, u, Q, R, S)
    layout = OcpLayout(qp)
    ocp = layout.new_ocp()
    layout.fill(ocp, qp)
    return qp, layout, ocp


def _all_kinds(seed):
    """The all-kinds QP of the seed solved by the interior point: the QP, layout, buffers,
    solver, its primal and dual solution and its active set."""
    *_, (name, ltv, mask, Q, R, S, e, u, groups) = _constrained_variants(seed)
    assert name == "all_kinds"
    qp, layout, ocp = _buffers(ltv, groups, mask, Q, R, S, e, u)
    ipm = RiccatiIpm(ocp)
    assert ipm.solve(**TOLS)[0] == 0
    z, y = layout.extract(ocp, qp)
    return qp, layout, ocp, ipm, z, y, ipm.active_set()


def test_the_interior_points_active_set_reproduces_its_optimum():
    """Solved on the active set of the interior point's solution (boxes, rate rows, held and
    free slacks of soft rows, softened equality targets met and missed), the
    equality-constrained QP is the same optimum: primal and multipliers to 1e-9, in at
    most 3 substitutions, and the KKT conditions hold."""
    kinds = set()
    for seed in (0, 1, 2):
        qp, layout, ocp, ipm, z1, y1, act = _all_kinds(seed)
        kinds |= set(np.unique(act).tolist())
        code, it, _ = ipm.solve_on(act, **EQP_TOLS)
        assert code == 0 and it <= 3
        z2, y2 = layout.extract(ocp, qp)
        assert np.linalg.norm(z2 - z1) <= 1e-9 * np.linalg.norm(z1)
        assert np.linalg.norm(y2 - y1) <= 1e-9 * np.linalg.norm(y1)
        res = kkt_residuals(qp.P, qp.q, qp.A, qp.l, qp.u, z2, y2)
        assert max(res.primal, res.dual, res.complementarity) < 1e-10
    # every role occurred: sides held (-1, 1) and sides with a free slack (-3, 3)
    assert kinds == {-3, -1, 0, 1, 3}


def test_a_right_guess_whose_steps_gain_slowly_is_still_accepted():
    """The guessed-set solve repeats its Newton step with one factor until the residuals
    meet their tolerances; where the factor is coarse the steps gain only a factor ~10
    each (here from a regularisation delta = 0.05 of the docking equalities; on the PX4
    closed loop's unconstrained QP from the rounding of its factor, 11 steps). Within the
    default cap the right guess (no inequality active) is accepted; the former cap of 5
    stopped it at the iteration cap and the interior point took over (it stalled there
    for 60 iterations)."""
    N = 60
    ltv, ref, e, u = pm_problem(N)
    qp = NormOptimalQP(ltv, [docking(N - 1, (1.0, 0.0, -1.0), name="dock")])
    qp.fill(ltv, e, u, masked_output_weight(expand_weight("Q", 1.0, N, 3), ref.mask), 1e-3)
    layout = OcpLayout(qp)
    ocp = layout.new_ocp()
    layout.fill(ocp, qp)
    ipm = RiccatiIpm(ocp)
    code, it, info = ipm.solve_on(np.zeros(ipm.n_rows, dtype=np.int8), delta=0.05, **EQP_TOLS)
    assert code == 0 and 5 < it <= 12, (code, it, info)
    exact = QPSolver("clarabel", fallback=False, backend_settings={"clarabel": CLARABEL_TIGHT})
    ref_x = exact.solve(qp).x
    z, _ = layout.extract(ocp, qp)
    assert np.abs(z - ref_x).max() <= 1e-7 * (1.0 + np.abs(ref_x).max())


def test_a_wrong_active_set_is_refused():
    """No active rows on a QP whose rows bind: left-out rows are violated (status 5, the
    rows that fail counted). One input bound 1 away from the optimum and nothing else: held
    at either side, its multiplier has the wrong sign (exactly that row fails); left out,
    the optimum is the Riccati NOILC update."""
    *_, ipm, _, _, act = _all_kinds(0)
    code, _, info = ipm.solve_on(np.zeros_like(act), **EQP_TOLS)
    assert code == 5 and info["rows"] > 0
    qp, layout, ocp = _one_row_qp(1.0)
    ltv, _, Q, R, S, e, u = _random_noilc_data()
    k = ltv.N // 2
    du = noilc_riccati(ltv, e, u, Q, R, S)
    ipm = RiccatiIpm(ocp)
    assert ipm.n_rows == 1
    for side in (-1, 1):
        code, _, info = ipm.solve_on(np.array([side], np.int8), **EQP_TOLS)
        assert code == 5 and info["rows"] == 1 and info["stage"] == k
    assert ipm.solve_on(np.zeros(1, np.int8), **EQP_TOLS)[0] == 0
    assert np.abs(qp.split(layout.extract(ocp, qp)[0]).du - du).max() < 1e-9


def test_the_backend_tries_the_last_active_set_first():
    """First solve of a pattern: the guess (no active rows) is refused and the interior
    point solves it; the same QP again: solved on its active set; new data whose active set
    differs: whichever path, the optimum of tight Clarabel. guess=False: always the
    interior point."""
    qp = _all_kinds(1)[0]
    solver = QPSolver(RiccatiIpmBackend(), fallback=False)
    r1 = solver.solve(qp)
    assert r1.ok and r1.record.extra["path"] == "interior_point"
    assert r1.record.extra["guess_status"] == "guess_not_optimal"
    r2 = solver.solve(qp)
    assert r2.ok and r2.record.extra["path"] == "active_set"
    assert r2.record.iterations <= 3
    assert np.linalg.norm(r2.x - r1.x) <= 1e-9 * np.linalg.norm(r1.x)
    ltv, mask, Q, R, S, e, u, _ = _random_constrained(1)
    qp.fill(ltv, 0.6 * e, u + 0.05, Q, R, S)
    r3 = solver.solve(qp)
    ref = _solve(qp, "clarabel", **CLARABEL_TIGHT)
    assert r3.ok and ref.ok
    assert np.linalg.norm(r3.x - ref.x) <= 1e-6 * np.linalg.norm(ref.x)
    plain = QPSolver(RiccatiIpmBackend(guess=False), fallback=False)
    for _ in range(2):
        r = plain.solve(qp)
        assert r.ok and r.record.extra["path"] == "interior_point"
        assert "guess_status" not in r.record.extra


def _one_row_qp(upper_gap):
    """The NOILC QP with one box on u0 at the middle sample, its upper bound ``upper_gap``
    from the unconstrained optimum (negative: the bound binds), the lower one 1 below."""
    ltv, mask, Q, R, S, e, u = _random_noilc_data()
    k = ltv.N // 2
    at = u[k, 0] + noilc_riccati(ltv, e, u, Q, R, S)[k, 0]
    one = SignalBounds("one", labels=("u0",), lower=at - 1.0, upper=at + upper_gap,
                       samples=(k,))
    return _buffers(ltv, [one], mask, Q, R, S, e, u)


def test_a_refused_guess_is_corrected_by_active_set_steps():
    """One box binding at its upper side: guessed inactive, the violated side is made
    active (one correction); guessed at the wrong side, the wrong-signed side is left out,
    then the violated one made active (two). Every accepted answer is the interior point's
    optimum."""
    qp, layout, ocp = _one_row_qp(-0.5)
    ipm = RiccatiIpm(ocp)
    assert ipm.solve(**TOLS)[0] == 0
    z1, _ = layout.extract(ocp, qp)
    assert ipm.active_set().tolist() == [1]
    for start, needed in ((0, 1), (-1, 2)):
        guess = np.array([start], np.int8)
        assert ipm.solve_on(guess, rounds=needed - 1, **EQP_TOLS)[0] == 5
        code, _, info = ipm.solve_on(guess, rounds=needed, **EQP_TOLS)
        assert code == 0 and info["corrections"] == needed
        assert ipm.last_guess.tolist() == [1]
        z2, _ = layout.extract(ocp, qp)
        assert np.linalg.norm(z2 - z1) <= 1e-9 * np.linalg.norm(z1)


def test_corrected_guesses_are_accepted_only_at_the_optimum():
    """Active sets of every row kind with one binding side dropped, one side added, or
    both, corrected up to four times: whatever is accepted is the interior point's
    optimum (the corrections change all failing rows at once and need not converge on
    such QPs; they are a shortcut, the check is what decides)."""
    accepted = 0
    for seed in (0, 1, 2):
        qp, layout, ocp, ipm, z1, _, act = _all_kinds(seed)
        held = np.flatnonzero(np.isin(act, (-1, 1)))
        idle = np.flatnonzero(act == 0)
        for change in ([(held[0], 0)], [(idle[-1], -1)], [(held[0], 0), (idle[-1], -1)]):
            wrong = act.copy()
            for i, v in change:
                wrong[i] = v
            for rounds in (0, 2, 4):
                code, _, _ = ipm.solve_on(wrong, rounds=rounds, **EQP_TOLS)
                assert code in (0, 5)
                if code == 0:
                    accepted += 1
                    z2, _ = layout.extract(ocp, qp)
                    assert np.linalg.norm(z2 - z1) <= 1e-9 * np.linalg.norm(z1)
    assert accepted >= 1


def _large_stage_qp(nx, nu):
    """A QP of 12 stages of ``nx`` states and ``nu`` inputs whose input boxes and rate rows
    bind, and tight Clarabel's solution of it."""
    from ilc_opt import LTV
    from ilc_opt.core.constraints import InputRate
    from ilc_opt.core.weights import expand_weight

    N, ny = 12, 3
    rng = np.random.default_rng(nx)
    ltv = LTV.random(N, nx, nu, ny, spread=0.02, seed=nx, labelled=True)
    Q = expand_weight("Q", 1.0, N, ny)
    R = expand_weight("R", 1e-3, N, nu)
    e, u = 3.0 * rng.standard_normal((N, ny)), np.zeros((N, nu))
    groups = [SignalBounds("box", labels=("u0", "u1"), lower=-0.05, upper=0.05),
              InputRate("rate", labels=("u2",), max_rate=0.02)]
    qp = NormOptimalQP(ltv, groups)
    qp.fill(ltv, e, u, Q, R)
    ref = _solve(qp, "clarabel", **CLARABEL_TIGHT)
    assert np.count_nonzero(np.abs(ref.y[N * nx:]) > 1e-6) >= 4  # rows bind
    return qp, ref


def _reaches(qp, ref, x, name):
    J = qp.objective(ref.x)
    assert abs(qp.objective(x) - J) <= 1e-8 * abs(J), name
    du, du_ref = qp.split(x).du, qp.split(ref.x).du
    assert np.linalg.norm(du - du_ref) <= 1e-6 * np.linalg.norm(du_ref), name


@pytest.mark.parametrize("nx, nu", [(31, 5), (66, 3)])
def test_large_stages_take_the_plain_loop_paths_and_reach_clarabels_optimum(nx, nu):
    """Stages of 36 and 69 variables: beyond the vector-register paths of the factorisation
    (up to 32) and of the masked Cholesky (up to 64), on a QP whose input boxes and rate
    rows bind. The interior point alone and the default path (guess, then interior point)
    reach Clarabel's optimum."""
    qp, ref = _large_stage_qp(nx, nu)
    for name in ("riccati_ipm/ipm", "riccati_ipm"):
        _reaches(qp, ref, _solve(qp, name).x, name)


@pytest.mark.parametrize("nx, nu", [(31, 5), (66, 3)])
def test_the_generic_library_takes_the_large_stage_paths_too(nx, nu):
    """The same QPs in the library compiled for no stage size: the stage size is a
    run-time argument there, so the same branches (beyond 32 and 64 variables) are taken
    and reach Clarabel's optimum. (The sanitizer run checks these branches here, in the
    library it builds anyway, instead of building the two large specialised ones.)"""
    qp, ref = _large_stage_qp(nx, nu)
    layout = OcpLayout(qp)
    ocp = layout.new_ocp()
    layout.fill(ocp, qp)
    code, _, _ = RiccatiIpm(ocp, specialise=False).solve(**TOLS)
    assert code == 0
    _reaches(qp, ref, layout.extract(ocp, qp)[0], "generic")
