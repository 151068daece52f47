"""Learning laws: Riccati NOILC vs the lifted closed form, convergence on exact models,
simple laws, and argument errors."""

from __future__ import annotations

import numpy as np
import pytest

from ilc_opt.core.ltv import LTV
from ilc_opt.core.reference import Reference
from ilc_opt.core.weights import expand_weight, masked_output_weight
from ilc_opt.errors import IlcError, ShapeError, ValueRangeError
from ilc_opt.laws import (
    DType,
    Gradient,
    LiftedNormOptimal,
    Newton,
    NormOptimal,
    PDType,
    PIDType,
    PType,
    noilc_feedforward,
    noilc_lifted,
    noilc_riccati,
    riccati_gains,
)
from ilc_opt.laws._riccati_c import kernel as riccati_kernel


def random_ltv(N: int = 30, nx: int = 3, nu: int = 2, ny: int = 2, *, with_d: bool = True,
               seed: int = 0) -> LTV:
    return LTV.random(N, nx, nu, ny, with_d=with_d, seed=seed)


def lti(N: int = 25, *, with_d: bool = True) -> LTV:
    """A stable 2-input, 2-output LTI plant."""
    A = np.array([[0.9, 0.2, 0.0], [-0.1, 0.8, 0.1], [0.0, 0.05, 0.7]])
    B = np.array([[1.0, 0.0], [0.3, 0.5], [0.0, 1.0]])
    C = np.array([[1.0, 0.0, 0.5], [0.0, 1.0, 0.0]])
    D = np.array([[1.0, 0.2], [-0.1, 0.8]]) if with_d else None
    return LTV.from_lti(A, B, C, D, N)


def p2p_mask(N: int, ny: int, seed: int = 1, k: int = 6) -> np.ndarray:
    rng = np.random.default_rng(seed)
    mask = np.zeros((N, ny), dtype=bool)
    samples = rng.choice(N, size=k, replace=False)
    mask[samples, rng.integers(0, ny, size=k)] = True
    return mask


def run_trials(law, ltv: LTV, ref: Reference, trials: int) -> list[np.ndarray]:
    """Trials on the exact model y = G u (zero initial response); returns e_0..e_trials."""
    u = np.zeros((ltv.N, ltv.nu))
    errors = []
    for _ in range(trials + 1):
        e = ref.error(ltv.apply(u))
        errors.append(e)
        u = law.update(u, e, ref, ltv).u_next
    return errors


# ----------------------------------------------------------------- Riccati vs lifted
@pytest.mark.parametrize("with_d", [True, False])
@pytest.mark.parametrize("with_s", [True, False])
@pytest.mark.parametrize("p2p", [True, False])
def test_riccati_equals_lifted(with_d: bool, with_s: bool, p2p: bool) -> None:
    N, nu, ny = 30, 2, 2
    ltv = random_ltv(N, 3, nu, ny, with_d=with_d, seed=int(with_d) + 2 * int(with_s))
    rng = np.random.default_rng(5)
    e = rng.standard_normal((N, ny))
    u = rng.standard_normal((N, nu))
    # time-varying, non-diagonal weights
    L = rng.standard_normal((N, ny, ny))
    Q = np.einsum("tij,tkj->tik", L, L) + 0.1 * np.eye(ny)
    mask = p2p_mask(N, ny) if p2p else np.ones((N, ny), dtype=bool)
    Q = masked_output_weight(Q, mask)
    e = np.where(mask, e, 0.0)
    R = expand_weight("R", np.array([1e-2, 3e-2]), N, nu) * (1 + np.arange(N))[:, None, None]
    S = expand_weight("S", [[0.2, 0.05], [0.05, 0.1]], N, nu) if with_s else None
    du_r = noilc_riccati(ltv, e, u, Q, R, S)
    du_l = noilc_lifted(ltv, e, u, Q, R, S)
    assert np.linalg.norm(du_r - du_l) <= 1e-9 * max(1.0, np.linalg.norm(du_l))
    assert np.linalg.norm(du_l) > 1e-3  # a non-trivial update
    gains = riccati_gains(ltv, Q, R, S)
    du_f = noilc_feedforward(gains, e, u)
    assert np.linalg.norm(du_f - du_l) <= 1e-9 * max(1.0, np.linalg.norm(du_l))


needs_cc = pytest.mark.skipif(riccati_kernel() is None, reason="no working C compiler")


@needs_cc
@pytest.mark.parametrize("with_s", [True, False])
@pytest.mark.parametrize("p2p", [True, False])
def test_compiled_riccati_equals_numpy_and_lifted(with_s: bool, p2p: bool) -> None:
    N, nx, nu, ny = 40, 5, 3, 2  # other sizes than the quadrotor's: one library for all
    ltv = random_ltv(N, nx, nu, ny, seed=7 + int(with_s))
    rng = np.random.default_rng(11)
    L = rng.standard_normal((N, ny, ny))
    mask = p2p_mask(N, ny, k=8) if p2p else np.ones((N, ny), dtype=bool)
    Q = masked_output_weight(np.einsum("tij,tkj->tik", L, L) + 0.1 * np.eye(ny), mask)
    e = np.where(mask, rng.standard_normal((N, ny)), 0.0)
    u = rng.standard_normal((N, nu))
    R = expand_weight("R", [1e-2, 3e-2, 2e-2], N, nu) * (1 + np.arange(N))[:, None, None]
    S = expand_weight("S", 0.05, N, nu) if with_s else None
    du_c = noilc_riccati(ltv, e, u, Q, R, S, compiled=True)
    du_n = noilc_riccati(ltv, e, u, Q, R, S, compiled=False)
    du_l = noilc_lifted(ltv, e, u, Q, R, S)
    scale = np.linalg.norm(du_l)
    assert scale > 1e-3
    assert np.linalg.norm(du_c - du_n) <= 1e-12 * scale
    assert np.linalg.norm(du_c - du_l) <= 1e-10 * scale


@needs_cc
def test_compiled_riccati_names_the_sample_where_H_is_not_positive_definite() -> None:
    ltv = random_ltv(10)
    Q = expand_weight("Q", 1.0, 10, 2)
    R = expand_weight("R", 0.1, 10, 2)
    R[6] = -10.0 * np.eye(2)
    for compiled in (True, False):
        with pytest.raises(ValueRangeError, match="not positive definite at sample 6"):
            noilc_riccati(ltv, np.ones((10, 2)), np.zeros((10, 2)), Q, R, compiled=compiled)

def test_lifted_closed_form_matches_definition() -> None:
    ltv = random_ltv(12)
    rng = np.random.default_rng(3)
    e, u = rng.standard_normal((12, 2)), rng.standard_normal((12, 2))
    q, r, s = 2.0, 0.3, 0.1
    du = noilc_lifted(ltv, e, u, expand_weight("Q", q, 12, 2), expand_weight("R", r, 12, 2),
                      expand_weight("S", s, 12, 2))
    G = ltv.dense()
    n = G.shape[1]
    H = q * G.T @ G + (r + s) * np.eye(n)
    u_next = np.linalg.solve(H, (q * G.T @ G + r * np.eye(n)) @ u.ravel() + q * G.T @ e.ravel())
    np.testing.assert_allclose(u + du, u_next.reshape(12, 2), rtol=1e-10, atol=1e-12)


def test_norm_optimal_law_matches_lifted_law_p2p() -> None:
    ltv = random_ltv(20)
    mask = p2p_mask(20, 2)
    ref = Reference(np.ones((20, 2)), mask)
    rng = np.random.default_rng(2)
    u = rng.standard_normal((20, 2))
    e = ref.error(ltv.apply(u))
    kw = {"Q": [1.0, 2.0], "R": 1e-2, "S": 1e-3}
    a = NormOptimal(**kw).update(u, e, ref, ltv)
    b = LiftedNormOptimal(**kw).update(u, e, ref, ltv)
    np.testing.assert_allclose(a.u_next, b.u_next, rtol=1e-9, atol=1e-10)
    assert a.info["method"] == "riccati" and b.info["method"] == "lifted"


# ------------------------------------------------------------ convergence, exact LTI
@pytest.mark.parametrize("with_d", [True, False])
def test_noilc_contracts_mode_by_mode(with_d: bool) -> None:
    ltv = lti(20, with_d=with_d)
    r = 0.5
    ref = Reference.full(np.sin(np.linspace(0, 3, 20))[:, None] * [1.0, -0.5])
    errs = run_trials(NormOptimal(Q=1.0, R=r), ltv, ref, 3)
    U, sig, _ = np.linalg.svd(ltv.dense())
    factors = 1.0 / (1.0 + sig**2 / r)
    for e0, e1 in zip(errs[:-1], errs[1:], strict=True):
        np.testing.assert_allclose(U.T @ e1.ravel(), factors * (U.T @ e0.ravel()),
                                   rtol=1e-8, atol=1e-11)
        assert np.linalg.norm(e1) < np.linalg.norm(e0)


def test_gradient_fixed_beta_monotone_below_bound_divergent_above() -> None:
    ltv = lti(25)
    ref = Reference.full(np.cos(np.linspace(0, 4, 25))[:, None] * [1.0, 0.3])
    bound = 2.0 / np.linalg.norm(ltv.dense(), 2) ** 2
    norms = [np.linalg.norm(e) for e in run_trials(Gradient(beta=0.95 * bound), ltv, ref, 40)]
    assert all(b < a for a, b in zip(norms[:-1], norms[1:], strict=True))
    assert norms[-1] < 0.5 * norms[0]
    # above the bound the top singular mode is amplified by |1 - 1.3*2| = 1.6 per trial
    norms = [np.linalg.norm(e) for e in run_trials(Gradient(beta=1.3 * bound), ltv, ref, 40)]
    assert norms[-1] > 1e4 * norms[0]


def test_gradient_update_formula_and_info() -> None:
    ltv = random_ltv(10)
    ref = Reference.full(np.zeros((10, 2)))
    e = np.random.default_rng(0).standard_normal((10, 2))
    out = Gradient(beta=0.1, Q=2.0).update(np.zeros((10, 2)), e, ref, ltv)
    np.testing.assert_allclose(out.u_next.ravel(), 0.1 * 2.0 * ltv.dense().T @ e.ravel())
    assert out.info["beta"] == 0.1


@pytest.mark.parametrize("p2p", [False, True])
def test_gradient_optimal_beta_monotone(p2p: bool) -> None:
    ltv = lti(25, with_d=False)
    mask = p2p_mask(25, 2, k=8) if p2p else np.ones((25, 2), dtype=bool)
    ref = Reference(np.where(mask, 1.0, 0.0), mask)
    Q = np.array([[2.0, 0.5], [0.5, 1.0]])
    law = Gradient(beta="optimal", Q=Q)
    errs = run_trials(law, ltv, ref, 25)
    qn = [np.einsum("ti,ij,tj->", e, Q, e) for e in errs]  # Q-norm on tracked entries
    assert all(b < a for a, b in zip(qn[:-1], qn[1:], strict=True))
    assert qn[-1] < 0.2 * qn[0]
    # (5.60) for Q = I
    e = errs[0]
    out = Gradient(beta="optimal", zeta=1e-6).update(np.zeros((25, 2)), e, ref, ltv)
    G = ltv.dense()[np.flatnonzero(mask.ravel())]
    v = G.T @ e.ravel()[np.flatnonzero(mask.ravel())]
    assert out.info["beta"] == pytest.approx(v @ v / (np.sum((G @ v) ** 2) + 1e-6), rel=1e-10)


def test_newton_converges_in_one_trial() -> None:
    ltv = lti(30, with_d=True)  # D invertible: G invertible
    ref = Reference.full(np.sin(np.linspace(0, 5, 30))[:, None] * [1.0, 2.0])
    errs = run_trials(Newton(), ltv, ref, 1)
    assert np.linalg.norm(errs[1]) < 1e-8 * np.linalg.norm(errs[0])


def test_newton_levenberg_and_p2p() -> None:
    ltv = lti(30, with_d=False)
    mask = p2p_mask(30, 2, k=5)
    mask[0] = False  # y_0 does not depend on u when D = 0
    ref = Reference(np.where(mask, 0.7, 0.0), mask)
    errs = run_trials(Newton(), ltv, ref, 1)
    assert np.abs(errs[1]).max() < 1e-8  # tracked entries reached in one trial
    # Levenberg damping: a partial, smaller step
    e0 = errs[0]
    full = Newton().update(np.zeros((30, 2)), e0, ref, ltv).u_next
    damped = Newton(levenberg=1.0).update(np.zeros((30, 2)), e0, ref, ltv).u_next
    assert 0 < np.linalg.norm(damped) < np.linalg.norm(full)
    G = ltv.dense()[np.flatnonzero(mask.ravel())]
    want = np.linalg.solve(G.T @ G + np.eye(60), G.T @ e0.ravel()[np.flatnonzero(mask.ravel())])
    np.testing.assert_allclose(damped.ravel(), want, atol=1e-8)


def test_point_to_point_noilc_reaches_targets_only() -> None:
    N = 40
    ltv = lti(N, with_d=False)
    ref = Reference.points(N, ["y0", "y1"], [(10, "y0", 0.5), (20, "y1", -0.3), (35, "y0", 1.0),
                                             (35, "y1", 0.2)])
    errs = run_trials(NormOptimal(Q=1.0, R=1e-2), ltv, ref, 15)
    assert np.abs(errs[-1]).max() < 1e-6 * np.abs(errs[0]).max()
    # the untracked samples are free: the output there is not pinned to anything
    u = np.zeros((N, 2))
    for _ in range(15):
        u = NormOptimal(Q=1.0, R=1e-2).update(u, ref.error(ltv.apply(u)), ref, ltv).u_next
    y = ltv.apply(u)
    assert np.abs(y[~ref.mask]).max() > 0.1
    np.testing.assert_allclose(y[ref.mask], ref.values[ref.mask], atol=1e-6)


# ------------------------------------------------------------------- simple laws
def test_simple_law_formulas() -> None:
    N = 6
    ref = Reference.full(np.zeros((N, 2)))
    rng = np.random.default_rng(0)
    e, u = rng.standard_normal((N, 2)), rng.standard_normal((N, 2))
    de = np.vstack([e[1:] - e[:-1], np.zeros((1, 2))])
    np.testing.assert_allclose(PType(0.5).update(u, e, ref).u_next, u + 0.5 * e)
    np.testing.assert_allclose(DType([1.0, 2.0]).update(u, e, ref).u_next, u + de * [1.0, 2.0])
    np.testing.assert_allclose(PDType(0.5, 0.2).update(u, e, ref).u_next, u + 0.5 * e + 0.2 * de)
    pid = PIDType(0.5, 3.0, 0.2, dt=0.1).update(u, e, ref).u_next
    np.testing.assert_allclose(pid, u + 0.5 * e + 0.2 * de + 0.3 * np.cumsum(e, axis=0))
    K = np.array([[1.0, 2.0], [3.0, 4.0], [0.0, 1.0]])  # nu = 3, ny = 2
    u3 = np.zeros((N, 3))
    np.testing.assert_allclose(PType(K).update(u3, e, ref).u_next, e @ K.T)
    assert not PType(1.0).needs_model


def test_simple_law_masks_error_and_uses_ltv_dt() -> None:
    mask = np.zeros((4, 1), dtype=bool)
    mask[2] = True
    ref = Reference(np.ones((4, 1)), mask)
    out = PType(1.0).update(np.zeros((4, 1)), np.ones((4, 1)), ref).u_next
    np.testing.assert_allclose(out[:, 0], [0, 0, 1, 0])
    ltv = LTV.from_lti([[0.5]], [[1.0]], [[1.0]], None, 4, dt=0.5)
    out = PIDType(0.0, 1.0, 0.0).update(np.zeros((4, 1)), np.ones((4, 1)),
                                        Reference.full(np.ones(4)), ltv).u_next
    np.testing.assert_allclose(out[:, 0], [0.5, 1.0, 1.5, 2.0])


def test_p_type_lead_and_relative_degree() -> None:
    A, B, C = [[0.8, 0.1], [0.0, 0.5]], [[1.0], [0.5]], [[1.0, 0.0]]
    ltv = LTV.from_lti(A, B, C, [[0.0]], 30)  # D = 0: y(t) depends on u(<t) only
    ref = Reference.full(np.sin(np.linspace(0, 3, 30)))
    errs = run_trials(PType(1.0, lead=1), ltv, ref, 60)  # |1 - gamma CB| = 0
    assert np.linalg.norm(errs[-1][1:]) < 1e-9 * np.linalg.norm(errs[0])
    errs = run_trials(PType(1.0), ltv, ref, 60)  # no lead: I - GL has unit diagonal
    assert np.linalg.norm(errs[-1]) > 1e3 * np.linalg.norm(errs[0])
    ltv = LTV.from_lti(A, B, C, [[0.8]], 30)  # D != 0: no lead needed, |1 - 0.8| < 1
    errs = run_trials(PType(1.0), ltv, ref, 60)
    assert np.linalg.norm(errs[-1]) < 1e-6 * np.linalg.norm(errs[0])
    e = np.arange(4.0)[:, None]
    out = PType(2.0, lead=2).update(np.zeros((4, 1)), e, Reference.full(np.zeros(4))).u_next
    np.testing.assert_allclose(out[:, 0], [4.0, 6.0, 0.0, 0.0])


@pytest.mark.parametrize("law", [NormOptimal(Q=1.0, R=1e-4), Gradient(), Newton(levenberg=1e-6)],
                         ids=lambda law: law.name)
def test_model_based_laws_learn_the_double_integrator(double_integrator, law) -> None:
    """On the exact model every model-based law reduces the error on every trial."""
    ltv = double_integrator.ltv(40)
    ref = Reference.full(np.sin(np.linspace(0.0, np.pi, 40))[:, None])
    norms = [np.linalg.norm(e) for e in run_trials(law, ltv, ref, 8)]
    assert all(b < a for a, b in zip(norms[:-1], norms[1:], strict=True)), norms
    assert norms[-1] < 0.5 * norms[0]


# ------------------------------------------------------------------------ errors
_LTV10 = random_ltv(10)
_REF10 = Reference.full(np.zeros((10, 2)))
_U10, _E10 = np.zeros((10, 2)), np.zeros((10, 2))
_W10 = np.ones((10, 2, 2))

# (case id, call that must fail, toolkit error type, message fragment naming the item)
BAD_INPUTS = [
    ("noilc-e-shape", lambda: NormOptimal().update(_U10, np.zeros((9, 2)), _REF10, _LTV10),
     ShapeError, "e:"),
    ("gradient-u-shape",
     lambda: Gradient(beta=0.1).update(np.zeros((10, 3)), _E10, _REF10, _LTV10),
     ShapeError, "u:"),
    ("noilc-Q-shape", lambda: NormOptimal(Q=np.ones(3)).update(_U10, _E10, _REF10, _LTV10),
     ShapeError, "Q:"),
    ("noilc-R-shape",
     lambda: NormOptimal(R=np.ones((10, 3, 3))).update(_U10, _E10, _REF10, _LTV10),
     ShapeError, "R:"),
    ("noilc-R-negative", lambda: NormOptimal(R=-1.0).update(_U10, _E10, _REF10, _LTV10),
     ValueRangeError, "R"),
    ("noilc-R+S-singular",
     lambda: NormOptimal(R=0.0, S=0.0).update(_U10, _E10, _REF10, _LTV10),
     ValueRangeError, "R \\+ S"),
    ("gradient-Q-negative", lambda: Gradient(Q=-1.0).update(_U10, _E10, _REF10, _LTV10),
     ValueRangeError, "Q"),
    ("gradient-beta-zero", lambda: Gradient(beta=0.0), ValueRangeError, "beta"),
    ("gradient-beta-negative", lambda: Gradient(beta=-1.0), ValueRangeError, "beta"),
    ("gradient-beta-nan", lambda: Gradient(beta=float("nan")), ValueRangeError, "beta"),
    ("gradient-beta-name", lambda: Gradient(beta="fastest"), ValueRangeError, "beta"),
    ("gradient-zeta-zero", lambda: Gradient(zeta=0.0), ValueRangeError, "zeta"),
    ("gradient-no-ltv", lambda: Gradient().update(_U10, _E10, _REF10, None),
     ValueRangeError, "ltv"),
    ("newton-levenberg-negative", lambda: Newton(levenberg=-1.0), ValueRangeError,
     "levenberg"),
    ("newton-reference-shape",
     lambda: Newton().update(_U10, _E10, Reference.full(np.zeros((10, 3))), _LTV10),
     ShapeError, "reference"),
    ("riccati-Q-shape",
     lambda: noilc_riccati(_LTV10, _E10, _U10, np.ones((10, 3, 3)), _W10),
     ShapeError, "Q:"),
    ("riccati-e-shape", lambda: noilc_riccati(_LTV10, np.zeros(20), _U10, _W10, _W10),
     ShapeError, "e:"),
    ("ptype-gain-sizes", lambda: PType(1.0).update(np.zeros((10, 3)), _E10, _REF10),
     ShapeError, "gamma"),
    ("dtype-gain-shape", lambda: DType(np.ones((2, 3))).update(_U10, _E10, _REF10),
     ShapeError, "alpha"),
    ("pidtype-gain-ndim", lambda: PIDType(np.ones((2, 2, 2)), 0.0, 0.0), ShapeError, "kp"),
    ("pidtype-no-dt", lambda: PIDType(1.0, 1.0, 0.0).update(_U10, _E10, _REF10),
     ValueRangeError, "dt"),
    ("ptype-gain-text", lambda: PType("big"), ValueRangeError, "gamma"),
    ("ptype-lead-negative", lambda: PType(1.0, lead=-1), ValueRangeError, "lead"),
]


@pytest.mark.parametrize(("call", "error", "match"), [c[1:] for c in BAD_INPUTS],
                         ids=[c[0] for c in BAD_INPUTS])
def test_bad_input_raises_a_toolkit_error_naming_it(call, error, match) -> None:
    with pytest.raises(error, match=match) as info:
        call()
    assert isinstance(info.value, IlcError)  # catchable as the toolkit's base error


def test_expand_weight_forms_agree_and_are_symmetrised():
    N, n = 7, 3
    M = np.array([[2.0, 1.0, 0.0], [0.0, 3.0, 0.5], [0.0, 0.0, 1.0]])  # not symmetric
    sym = 0.5 * (M + M.T)
    stack = expand_weight("Q", M, N, n)
    assert stack.shape == (N, n, n) and stack.flags.c_contiguous and stack.flags.writeable
    np.testing.assert_array_equal(stack, np.broadcast_to(sym, (N, n, n)))
    np.testing.assert_array_equal(expand_weight("Q", np.broadcast_to(M, (N, n, n)), N, n), stack)
    np.testing.assert_array_equal(expand_weight("Q", 2.0, N, n)[3], 2.0 * np.eye(n))
    np.testing.assert_array_equal(expand_weight("Q", [1.0, 2.0, 3.0], N, n)[0],
                                  np.diag([1.0, 2.0, 3.0]))
    stack[0, 0, 0] = 9.0  # a copy: the caller's matrix is untouched
    assert M[0, 0] == 2.0
    with pytest.raises(ShapeError, match=r"R: expected a scalar, \(3,\), \(3, 3\) or \(7, 3, 3\)"):
        expand_weight("R", np.ones((2, 2)), N, n)
    with pytest.raises(ValueRangeError, match="Q: non-finite weight"):
        expand_weight("Q", [1.0, np.inf, 1.0], N, n)
    bad = np.ones((N, n, n))
    bad[4, 1, 2] = np.nan
    with pytest.raises(ValueRangeError, match="Q: non-finite weight"):
        expand_weight("Q", bad, N, n)
