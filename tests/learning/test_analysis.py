"""Convergence analysis against brute-force dense linear algebra."""

from __future__ import annotations

import numpy as np
import pytest

from ilc_opt.core.ltv import LTV
from ilc_opt.core.reference import Reference
from ilc_opt.errors import ShapeError, ValueRangeError
from ilc_opt.laws import DType, Gradient, Newton, NormOptimal, PType
from ilc_opt.learning.analysis import (
    error_transition,
    gradient_beta_bound,
    induced_norm,
    learning_matrix,
    noilc_contraction_factors,
    operator_norm,
    spectral_radius,
)


def random_ltv(N: int = 15) -> LTV:
    return LTV.random(N, 3, 2, 2)


def p2p_reference(N: int, ny: int, k: int = 5, seed: int = 1) -> Reference:
    rng = np.random.default_rng(seed)
    mask = np.zeros((N, ny), dtype=bool)
    mask[rng.choice(N, size=k, replace=False), rng.integers(0, ny, size=k)] = True
    return Reference(np.where(mask, 1.0, 0.0), mask)


@pytest.mark.parametrize("p2p", [False, True])
def test_learning_matrices_of_linear_laws(p2p: bool) -> None:
    ltv = random_ltv()
    N, nu, ny = ltv.N, ltv.nu, ltv.ny
    ref = p2p_reference(N, ny) if p2p else Reference.full(np.zeros((N, ny)))
    P = np.diag(ref.mask.ravel().astype(float))  # Phi^T Phi
    G = ltv.dense()
    np.testing.assert_allclose(learning_matrix(PType(0.3), ltv, ref), 0.3 * P, atol=1e-14)
    np.testing.assert_allclose(learning_matrix(Gradient(beta=0.2), ltv, ref), 0.2 * G.T @ P,
                               atol=1e-12)
    r = 0.1
    L = learning_matrix(NormOptimal(Q=1.0, R=r), ltv, ref)
    want = np.linalg.solve(G.T @ P @ G + r * np.eye(N * nu), G.T @ P)
    np.testing.assert_allclose(L, want, atol=1e-9)
    assert L.shape == (N * nu, N * ny)


def test_spectral_radius_and_norm_brute_force() -> None:
    ltv = random_ltv()
    ref = Reference.full(np.zeros((ltv.N, ltv.ny)))
    G = ltv.dense()
    for law in (PType(0.2), DType(0.1), Gradient(beta=0.05), NormOptimal(R=0.3)):
        L = learning_matrix(law, ltv, ref)
        T = np.eye(G.shape[0]) - G @ L
        assert spectral_radius(ltv, L) == pytest.approx(np.abs(np.linalg.eigvals(T)).max())
        assert induced_norm(G, L) == pytest.approx(np.linalg.svd(T, compute_uv=False)[0])
        np.testing.assert_allclose(error_transition(ltv, L), T)


def test_p_type_spectral_radius_is_arimoto_condition() -> None:
    # D = 0 with a one-sample lead: rho(I - G L) = max(1 (y_0 unreachable), |1 - gamma CB|)
    # and for D != 0 without lead: |1 - gamma D| (thesis 4.12 in this toolkit's lifting)
    A, B, C = [[0.7, 0.2], [0.0, 0.4]], [[1.0], [0.5]], [[1.0, 1.0]]
    cb = 1.5
    ltv = LTV.from_lti(A, B, C, None, 12)
    ref = Reference.full(np.zeros(12))
    L = learning_matrix(PType(0.4, lead=1), ltv, ref)
    T = error_transition(ltv, L)[1:, 1:]  # drop the unreachable first sample
    assert np.abs(np.linalg.eigvals(T)).max() == pytest.approx(abs(1 - 0.4 * cb))
    ltv = LTV.from_lti(A, B, C, [[2.0]], 12)
    L = learning_matrix(PType(0.4), ltv, ref)
    assert spectral_radius(ltv, L) == pytest.approx(abs(1 - 0.4 * 2.0))


@pytest.mark.parametrize("p2p", [False, True])
def test_gradient_beta_bound(p2p: bool) -> None:
    ltv = random_ltv(20)
    ref = p2p_reference(20, 2, k=7) if p2p else None
    G = ltv.dense()
    Gp = G[np.flatnonzero(ref.mask.ravel())] if p2p else G
    exact = 2.0 / np.linalg.norm(Gp, 2) ** 2
    assert gradient_beta_bound(G, ref) == pytest.approx(exact, rel=1e-12)
    assert gradient_beta_bound(ltv, ref) == pytest.approx(exact, rel=1e-6)
    assert operator_norm(ltv, ref) == pytest.approx(np.linalg.norm(Gp, 2), rel=1e-6)
    # the bound is where the induced norm of I - beta Phi G G^T Phi^T crosses 1: its
    # singular values are |1 - beta sigma_i^2|, so below the bound they are <= 1 (G's
    # smallest singular value, 8e-10, gives 1 - 4e-21: 1 to rounding, on either side of
    # it by machine) and above it the largest is |1 - 1.01 * 2| = 1.02
    rref = ref if p2p else Reference.full(np.zeros((20, 2)))
    below = learning_matrix(Gradient(beta=0.99 * exact), ltv, rref)
    above = learning_matrix(Gradient(beta=1.01 * exact), ltv, rref)
    assert induced_norm(ltv, below, ref) <= 1.0 + 1e-12
    assert induced_norm(ltv, above, ref) == pytest.approx(1.02, rel=1e-9)


@pytest.mark.parametrize("p2p", [False, True])
def test_noilc_contraction_factors_are_eigenvalues(p2p: bool) -> None:
    ltv = random_ltv(15)
    ref = p2p_reference(15, 2, k=6) if p2p else Reference.full(np.zeros((15, 2)))
    r, q = 0.2, 3.0
    L = learning_matrix(NormOptimal(Q=q, R=r), ltv, ref)
    mask = ref if p2p else None
    eig = np.sort(np.linalg.eigvals(error_transition(ltv, L, mask)).real)
    f = noilc_contraction_factors(ltv, r, q, mask)
    assert f.shape == (ref.mask.sum(),)
    np.testing.assert_allclose(np.sort(f), eig, atol=1e-9)
    assert np.all((f > 0) & (f <= 1))


def test_newton_learning_matrix_inverts_an_invertible_g() -> None:
    ltv = random_ltv(8)
    L = learning_matrix(Newton(), ltv, Reference.full(np.zeros((8, 2))))  # D invertible
    assert spectral_radius(ltv, L) < 1e-6  # L = G^{-1}


_LTV8 = random_ltv(8)
_REF8 = Reference.full(np.zeros((8, 2)))

# (case id, call that must fail, error type, message fragment)
BAD_INPUTS = [
    ("nonlinear-law", lambda: learning_matrix(Gradient(beta="optimal"), _LTV8, _REF8),
     ValueRangeError, "not linear"),
    ("L-shape", lambda: spectral_radius(_LTV8, np.zeros((3, 3))), ShapeError, "L:"),
    ("mask-shape",
     lambda: induced_norm(_LTV8, np.zeros((16, 16)), np.ones((8, 3), dtype=bool)),
     ShapeError, "mask"),
    ("reference-shape",
     lambda: learning_matrix(PType(1.0), _LTV8, Reference.full(np.zeros((8, 3)))),
     ShapeError, "reference"),
    ("noilc-r-zero", lambda: noilc_contraction_factors(_LTV8, 0.0), ValueRangeError, "r:"),
    ("beta-bound-system", lambda: gradient_beta_bound(np.zeros(3)), ShapeError, "system"),
]


@pytest.mark.parametrize(("call", "error", "match"), [c[1:] for c in BAD_INPUTS],
                         ids=[c[0] for c in BAD_INPUTS])
def test_bad_analysis_input_raises_a_toolkit_error(call, error, match) -> None:
    with pytest.raises(error, match=match):
        call()
