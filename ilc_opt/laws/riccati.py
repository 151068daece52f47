"""Riccati sweep for norm-optimal ILC (Amann-Owens-Rogers feedback + feed-forward form).

For the LTV trial model of :mod:`ilc_opt.core.ltv` (outputs y_0..y_{N-1},
dy_t = C_t dx_t + D_t du_t, dx_{t+1} = A_t dx_t + B_t du_t, dx_0 = 0) the change
du = u_{j+1} - u_j of norm-optimal ILC minimises

    J(du) = sum_t ||e_t - dy_t||_{Q_t}^2 + ||du_t||_R_t^2 + ||u_t + du_t||_S_t^2,

whose lifted solution is du = (G'QG + R + S)^{-1} (G'Q e - S u) (docs/theory/riccati.rst). The
sweep computes it in O(N n^3): with P_N = 0, s_N = 0 and for t = N-1 .. 0

    H_t = D_t'Q_tD_t + R_t + S_t + B_t'P_{t+1}B_t
    G_t = D_t'Q_tC_t + B_t'P_{t+1}A_t
    g_t = D_t'Q_t e_t - S_t u_t + B_t's_{t+1}
    K_t = H_t^{-1} G_t,   k_t = H_t^{-1} g_t
    s_t = C_t'Q_t e_t + A_t's_{t+1} - G_t'k_t
    P_t = C_t'Q_tC_t + A_t'P_{t+1}A_t - G_t'K_t

then forward du_t = k_t - K_t dx_t, dx_{t+1} = A_t dx_t + B_t du_t.

Implementation: the sweep is run on the augmented vector z = [dx; 1; du] so that one
step is two small matrix products, one Cholesky solve (LAPACK ``dposv``) of H_t with the
stacked right-hand side [G_t, g_t] and one rank update; all stage terms (C'QC, D'QC,
D'QD, C'Qe, D'Qe - Su) are formed for every t at once with ``einsum`` before the loop.
From 1000 samples on (the setting of :func:`ilc_opt._codegen.use_codegen`) the same
recursion runs as compiled C instead (:mod:`ilc_opt.laws._riccati_c`, an order of
magnitude faster at N = 8000), where a C compiler works.

The gains K_t and H_t depend only on the model and the weights, not on e or u;
:func:`riccati_gains` computes them once and :func:`noilc_feedforward` reuses them for a
new error (one matrix-vector product per sample), e.g. for an LTI model that does not
change between trials.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.linalg import lapack

from .._codegen import use_codegen
from .._validate import as_array
from ..core.ltv import LTV
from ..errors import ShapeError, ValueRangeError
from ._riccati_c import kernel, riccati_c

__all__ = ["noilc_riccati", "riccati_gains", "noilc_feedforward", "RiccatiGains"]


def _check_weights(
    ltv: LTV, Q: np.ndarray, R: np.ndarray, S: np.ndarray | None
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    N, nu, ny = ltv.N, ltv.nu, ltv.ny
    Q = as_array("Q", Q, (N, ny, ny))
    R = as_array("R", R, (N, nu, nu))
    S = np.zeros((N, nu, nu)) if S is None else as_array("S", S, (N, nu, nu))
    return Q, R, S


def _stage_matrix(ltv: LTV, Q: np.ndarray, R: np.ndarray, S: np.ndarray) -> np.ndarray:
    """Stage Hessians in the ordering [x (nx), 1, u (nu)]: ``(N, nx+1+nu, nx+1+nu)``.

    The row/column of the constant 1 is left zero here; :func:`_add_linear_terms`
    fills it with the error-dependent terms.
    """
    N, nx, nu = ltv.N, ltv.nx, ltv.nu
    C, D = ltv.C, ltv.D
    Ct, Dt = np.swapaxes(C, 1, 2), np.swapaxes(D, 1, 2)
    QC = Q @ C
    W = np.zeros((N, nx + 1 + nu, nx + 1 + nu))
    W[:, :nx, :nx] = Ct @ QC
    DQC = Dt @ QC
    W[:, nx + 1:, :nx] = DQC
    W[:, :nx, nx + 1:] = np.swapaxes(DQC, 1, 2)
    W[:, nx + 1:, nx + 1:] = Dt @ (Q @ D) + R + S
    return W


def _linear_terms(
    ltv: LTV, e: np.ndarray, u: np.ndarray, Q: np.ndarray, S: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Return (C_t'Q_t e_t, D_t'Q_t e_t - S_t u_t) for all t."""
    Qe = np.einsum("tij,tj->ti", Q, e)
    cx = np.einsum("tji,tj->ti", ltv.C, Qe)
    cu = np.einsum("tji,tj->ti", ltv.D, Qe) - np.einsum("tij,tj->ti", S, u)
    return cx, cu


def _not_pd(t: int) -> ValueRangeError:
    return ValueRangeError(
        f"R, S: H_t = D'QD + R + S + B'PB is not positive definite at sample {t}; "
        "R + S must be positive definite"
    )


def noilc_riccati(
    ltv: LTV,
    e: np.ndarray,
    u: np.ndarray,
    Q: np.ndarray,
    R: np.ndarray,
    S: np.ndarray | None = None,
    *,
    compiled: bool | None = None,
) -> np.ndarray:
    """Norm-optimal ILC input change by the Riccati sweep (see the module docstring).

    Parameters
    ----------
    ltv : LTV
        Trial model (linearisation along trial j).
    e : (N, ny) array
        Measured error e_j = r - y_j (zero on untracked entries).
    u : (N, nu) array
        Current input u_j (only used by the S term).
    Q : (N, ny, ny) array
        Output weights, already masked (Q_t = 0 on untracked samples/channels).
    R, S : (N, nu, nu) arrays
        Input-change and input-energy weights; R + S must be positive definite.
        ``S=None`` means S = 0 (the thesis' NOILC).
    compiled : bool, optional
        Run the sweep in compiled C (:mod:`ilc_opt.laws._riccati_c`; one library per
        machine, cached on disk) instead of NumPy. None follows ``ILC_OPT_CODEGEN``
        (:func:`ilc_opt._codegen.use_codegen`: by default from 1000 samples on); without a
        working C compiler the NumPy sweep runs. Both give the same du to rounding.

    Returns
    -------
    du : (N, nu) array
        u_{j+1} - u_j = (G'QG + R + S)^{-1} (G'Q e - S u).

    Examples
    --------
    The sweep equals the dense lifted closed form on a random LTV system:

    >>> import numpy as np
    >>> from ilc_opt import LTV
    >>> from ilc_opt.laws import noilc_lifted, noilc_riccati
    >>> ltv = LTV.random(N=20, nx=3, nu=2, ny=2, seed=3)
    >>> rng = np.random.default_rng(0)
    >>> e, u = rng.standard_normal((20, 2)), rng.standard_normal((20, 2))
    >>> Q = np.broadcast_to(np.eye(2), (20, 2, 2))
    >>> R, S = 0.1 * Q, 0.01 * Q
    >>> du = noilc_riccati(ltv, e, u, Q, R, S)
    >>> du.shape, bool(np.allclose(du, noilc_lifted(ltv, e, u, Q, R, S)))
    ((20, 2), True)
    """
    N, nx, nu, ny = ltv.N, ltv.nx, ltv.nu, ltv.ny
    e = as_array("e", e, (N, ny))
    u = as_array("u", u, (N, nu))
    no_S = S is None
    Q, R, S = _check_weights(ltv, Q, R, S)
    fun = kernel(ltv.nx, ltv.nu, ltv.ny) if use_codegen(N, compiled) else None
    if fun is not None:
        du, t_bad = riccati_c(fun, ltv.A, ltv.B, ltv.C, ltv.D, Q, R, None if no_S else S,
                              e, u)
        if t_bad >= 0:
            raise _not_pd(t_bad)
        return du

    W = _stage_matrix(ltv, Q, R, S)
    cx, cu = _linear_terms(ltv, e, u, Q, S)
    W[:, :nx, nx] = cx
    W[:, nx, :nx] = cx
    W[:, nx + 1:, nx] = cu
    W[:, nx, nx + 1:] = cu

    # augmented transition z_{t+1}[:nx+1] = M_t z_t, z = [dx; 1; du]
    M = np.zeros((N, nx + 1, nx + 1 + nu))
    M[:, :nx, :nx] = ltv.A
    M[:, :nx, nx + 1:] = ltv.B
    M[:, nx, nx] = 1.0

    X = np.empty((N, nu, nx + 1))  # [K_t, k_t]
    Paug = np.zeros((nx + 1, nx + 1))  # [[P, s], [s', c]]
    dposv = lapack.dposv
    a = nx + 1
    for t in range(N - 1, -1, -1):
        Mt = M[t]
        Z = Mt.T @ (Paug @ Mt)
        Z += W[t]
        rhs = Z[a:, :a]  # [G_t, g_t]
        _, sol, info = dposv(Z[a:, a:], rhs)
        if info != 0:
            raise _not_pd(t)
        X[t] = sol
        Paug = Z[:a, :a] - rhs.T @ sol
    return _forward(ltv, X[:, :, :nx], X[:, :, nx])


def _forward(ltv: LTV, K: np.ndarray, k: np.ndarray) -> np.ndarray:
    """Forward pass du_t = k_t - K_t dx_t with the closed loop dx+ = (A - BK) dx + B k."""
    Acl = ltv.A - ltv.B @ K
    bk = (ltv.B @ k[:, :, None])[:, :, 0]
    dx = np.zeros((ltv.N, ltv.nx))
    x = np.zeros(ltv.nx)
    for t in range(ltv.N - 1):
        x = Acl[t] @ x + bk[t]
        dx[t + 1] = x
    return k - (K @ dx[:, :, None])[:, :, 0]


@dataclass(frozen=True)
class RiccatiGains:
    """Error-independent part of the Riccati sweep for one model and set of weights.

    ``K`` ``(N, nu, nx)`` feedback gains, ``Hinv_Bt`` ``(N, nu, nx)`` = H_t^{-1} B_t',
    ``Hinv_DtQ`` ``(N, nu, ny)`` = H_t^{-1} D_t'Q_t, ``Hinv_S`` ``(N, nu, nu)`` =
    H_t^{-1} S_t, ``Acl`` ``(N, nx, nx)`` = A_t - B_t K_t, plus the model and weights.
    """

    ltv: LTV
    Q: np.ndarray
    S: np.ndarray
    K: np.ndarray
    Hinv_Bt: np.ndarray
    Hinv_DtQ: np.ndarray
    Hinv_S: np.ndarray
    Acl: np.ndarray


def riccati_gains(
    ltv: LTV, Q: np.ndarray, R: np.ndarray, S: np.ndarray | None = None
) -> RiccatiGains:
    """Backward sweep of P_t, H_t and K_t only (no error); see :func:`noilc_riccati`."""
    N, nx, nu = ltv.N, ltv.nx, ltv.nu
    Q, R, S = _check_weights(ltv, Q, R, S)
    W = _stage_matrix(ltv, Q, R, S)
    W = np.delete(W, nx, axis=1)
    W = np.delete(W, nx, axis=2)  # ordering [x, u]
    AB = np.concatenate([ltv.A, ltv.B], axis=2)
    K = np.empty((N, nu, nx))
    Hs = np.empty((N, nu, nu))
    P = np.zeros((nx, nx))
    dposv = lapack.dposv
    for t in range(N - 1, -1, -1):
        Mt = AB[t]
        Z = Mt.T @ (P @ Mt)
        Z += W[t]
        rhs = Z[nx:, :nx]
        H = Z[nx:, nx:]
        _, sol, info = dposv(H, rhs)
        if info != 0:
            raise _not_pd(t)
        K[t] = sol
        Hs[t] = H
        P = Z[:nx, :nx] - rhs.T @ sol
    Hinv = np.linalg.inv(Hs)
    Hinv_Bt = np.einsum("tij,tkj->tik", Hinv, ltv.B)
    DtQ = np.einsum("tji,tjk->tik", ltv.D, Q)
    Hinv_DtQ = np.einsum("tij,tjk->tik", Hinv, DtQ)
    Hinv_S = np.einsum("tij,tjk->tik", Hinv, S)
    Acl = ltv.A - np.einsum("tij,tjk->tik", ltv.B, K)
    return RiccatiGains(ltv, Q, S, K, Hinv_Bt, Hinv_DtQ, Hinv_S, Acl)


def noilc_feedforward(gains: RiccatiGains, e: np.ndarray, u: np.ndarray) -> np.ndarray:
    """NOILC input change for a new error, reusing precomputed :class:`RiccatiGains`.

    With kbar_t = H_t^{-1}(D_t'Q_t e_t - S_t u_t) the feed-forward recursion is
    s_t = C_t'Q_t e_t - K_t'(D_t'Q_t e_t - S_t u_t) + (A_t - B_t K_t)' s_{t+1}, s_N = 0,
    and k_t = kbar_t + H_t^{-1} B_t' s_{t+1}. Equal to :func:`noilc_riccati`.
    """
    ltv = gains.ltv
    N, nx, nu, ny = ltv.N, ltv.nx, ltv.nu, ltv.ny
    e = as_array("e", e, (N, ny))
    u = as_array("u", u, (N, nu))
    if gains.K.shape[0] != N:
        raise ShapeError(f"gains: computed for N={gains.K.shape[0]}, got N={N}")
    cx, cu = _linear_terms(ltv, e, u, gains.Q, gains.S)
    c = cx - np.einsum("tji,tj->ti", gains.K, cu)
    s_next = np.zeros((N, nx))  # s_{t+1} for each t
    s = np.zeros(nx)
    AclT = np.swapaxes(gains.Acl, 1, 2)
    for t in range(N - 1, 0, -1):
        s = c[t] + AclT[t] @ s
        s_next[t - 1] = s
    kbar = np.einsum("tij,tj->ti", gains.Hinv_DtQ, e) - np.einsum("tij,tj->ti", gains.Hinv_S, u)
    k = kbar + np.einsum("tij,tj->ti", gains.Hinv_Bt, s_next)
    return _forward(ltv, gains.K, k)
