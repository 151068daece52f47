"""Convergence analysis of linear learning laws in lifted form (thesis 4.9, 4.21, 4.27).

A linear law u_{j+1} = u_j + L e_j on the exact lifted model y = G u + d gives
e_{j+1} = (I - G L) e_j. For point-to-point tracking only the selected entries
e^p = Phi e are tracked (the law sees e = Phi^T Phi e), so the tracked error evolves with

    e^p_{j+1} = (I_M - Phi G L Phi^T) e^p_j.

- asymptotic convergence iff rho(I - Phi G L Phi^T) < 1 (4.9): :func:`spectral_radius`;
- monotone convergence in the 2-norm if ||I - Phi G L Phi^T|| < 1: :func:`induced_norm`;
- gradient ILC (L = beta G^T Phi^T Phi) is monotone for 0 < beta < 2/||Phi G||^2:
  :func:`gradient_beta_bound`;
- NOILC with Q = q Phi^T Phi, R = r I, S = 0 contracts the tracked error mode by mode,
  e^p_{j+1} = (I + (q/r) Phi G G^T Phi^T)^{-1} e^p_j, i.e. by 1/(1 + q sigma_i^2/r) along
  the left singular vectors of Phi G: :func:`noilc_contraction_factors`.

Everything here forms dense matrices: small N only (tests, studies of short trials),
except :func:`gradient_beta_bound` on an LTV, which uses power iteration.
"""

from __future__ import annotations

import numpy as np

from ..core.ltv import LTV
from ..core.reference import Reference
from ..errors import ShapeError, ValueRangeError
from ..laws.base import LearningLaw

__all__ = [
    "lifted_matrix",
    "error_transition",
    "spectral_radius",
    "induced_norm",
    "operator_norm",
    "gradient_beta_bound",
    "noilc_contraction_factors",
    "learning_matrix",
]

MaskLike = np.ndarray | Reference | None


def lifted_matrix(system: LTV | np.ndarray) -> np.ndarray:
    """Dense lifted G ``(N*ny, N*nu)`` of an LTV (or a dense G passed through)."""
    if isinstance(system, LTV):
        return system.dense()
    G = np.asarray(system, dtype=float)
    if G.ndim != 2:
        raise ShapeError(f"system: expected an LTV or a 2-D lifted matrix G, got {G.shape}")
    return G


def _selection(mask: MaskLike, rows: int) -> np.ndarray | None:
    """Flat indices of the tracked output entries (None: all ``rows``)."""
    if mask is None:
        return None
    m = mask.mask if isinstance(mask, Reference) else np.asarray(mask, dtype=bool)
    if m.size != rows:
        raise ShapeError(f"mask: expected {rows} entries (N*ny), got shape {m.shape}")
    return np.flatnonzero(m.ravel())


def _tracked_G(system: LTV | np.ndarray, mask: MaskLike) -> np.ndarray:
    G = lifted_matrix(system)
    idx = _selection(mask, G.shape[0])
    return G if idx is None else G[idx]


def error_transition(system: LTV | np.ndarray, L: np.ndarray, mask: MaskLike = None) -> np.ndarray:
    """Dense tracked-error transition ``I_M - Phi G L Phi^T`` (Phi = I without a mask).

    Parameters
    ----------
    system : LTV or (N*ny, N*nu) array
        The lifted plant G.
    L : (N*nu, N*ny) array
        Lifted learning matrix (u_{j+1} = u_j + L e_j), e.g. from :func:`learning_matrix`.
    mask : (N, ny) bool array or Reference, optional
        Tracked entries (point-to-point selection Phi).
    """
    G = lifted_matrix(system)
    L = np.asarray(L, dtype=float)
    if L.shape != (G.shape[1], G.shape[0]):
        raise ShapeError(f"L: expected shape {(G.shape[1], G.shape[0])}, got {L.shape}")
    idx = _selection(mask, G.shape[0])
    if idx is None:
        return np.eye(G.shape[0]) - G @ L
    return np.eye(idx.size) - G[idx] @ L[:, idx]


def spectral_radius(system: LTV | np.ndarray, L: np.ndarray, mask: MaskLike = None) -> float:
    """rho(I - Phi G L Phi^T): the law converges (exact model) iff this is < 1 (4.9)."""
    T = error_transition(system, L, mask)
    return float(np.max(np.abs(np.linalg.eigvals(T)))) if T.size else 0.0


def induced_norm(system: LTV | np.ndarray, L: np.ndarray, mask: MaskLike = None) -> float:
    """||I - Phi G L Phi^T||_2: the error norm decreases monotonically if this is < 1."""
    T = error_transition(system, L, mask)
    return float(np.linalg.norm(T, 2)) if T.size else 0.0


def operator_norm(
    ltv: LTV, mask: MaskLike = None, iterations: int = 500, tol: float = 1e-12, seed: int = 0
) -> float:
    """||Phi G||_2 by power iteration on G^T Phi^T Phi G (O(N) per iteration), via
    :meth:`LTV.norm_estimate`; ``mask`` is a boolean ``(N, ny)`` array or a Reference."""
    idx = _selection(mask, ltv.N * ltv.ny)
    sel = None
    if idx is not None:
        flat = np.zeros(ltv.N * ltv.ny, dtype=bool)
        flat[idx] = True
        sel = flat.reshape(ltv.N, ltv.ny)
    return ltv.norm_estimate(iterations, tol, seed, output_mask=sel)


def gradient_beta_bound(system: LTV | np.ndarray, mask: MaskLike = None) -> float:
    """Monotonicity bound 2/||Phi G||^2 of fixed-step gradient ILC with Q = Phi^T Phi (4.21).

    For a dense G the norm is exact (SVD); for an LTV it is estimated by power iteration
    (:func:`operator_norm`), which slightly underestimates ||G|| and hence slightly
    overestimates the bound: stay a margin below it.
    """
    if isinstance(system, LTV):
        nrm = operator_norm(system, mask)
    else:
        Gp = _tracked_G(system, mask)
        nrm = float(np.linalg.norm(Gp, 2)) if Gp.size else 0.0
    if nrm == 0.0:
        raise ValueRangeError("system: Phi G is zero, so every beta > 0 is admissible")
    return 2.0 / nrm**2


def noilc_contraction_factors(
    system: LTV | np.ndarray, r: float, q: float = 1.0, mask: MaskLike = None
) -> np.ndarray:
    """Per-mode NOILC error contraction factors 1/(1 + q sigma_i^2 / r), ``(M,)``.

    sigma_i are the singular values of Phi G in descending order (so the factors are
    ascending), padded with sigma = 0 (factor 1: unreachable modes) up to the M tracked
    entries. Mode i is the i-th left singular vector of Phi G. Valid for Q = q Phi^T Phi,
    R = r I, S = 0 and an exact model.
    """
    if not (np.isfinite(r) and r > 0):
        raise ValueRangeError(f"r: must be finite and > 0, got {r!r}")
    if not (np.isfinite(q) and q >= 0):
        raise ValueRangeError(f"q: must be finite and >= 0, got {q!r}")
    Gp = _tracked_G(system, mask)
    sig = np.zeros(Gp.shape[0])
    if Gp.size:
        s = np.linalg.svd(Gp, compute_uv=False)
        sig[: s.size] = s
    return 1.0 / (1.0 + q * sig**2 / r)


def learning_matrix(
    law: LearningLaw,
    ltv: LTV,
    reference: Reference,
    u: np.ndarray | None = None,
    *,
    check_linear: bool = True,
) -> np.ndarray:
    """Dense lifted learning matrix L ``(N*nu, N*ny)`` of a linear law (small N only).

    Column k is update(u, E_k) - update(u, 0) for the unit error E_k on the k-th
    (stage-ordered) output entry, evaluated at input ``u`` (default 0, which makes the
    S-term of norm-optimal ILC vanish). Columns of untracked entries are zero (the law
    only ever sees e = 0 there). With ``check_linear`` the law is tested for linearity on
    a random error (e.g. the optimal-step gradient law is not linear) and ValueRangeError
    is raised if it fails.
    """
    N, nu, ny = ltv.N, ltv.nu, ltv.ny
    if reference.mask.shape != (N, ny):
        raise ShapeError(
            f"reference: mask shape {reference.mask.shape} does not match (N, ny) = ({N}, {ny})"
        )
    u0 = np.zeros((N, nu)) if u is None else np.asarray(u, dtype=float)
    if u0.shape != (N, nu):
        raise ShapeError(f"u: expected shape ({N}, {nu}), got {u0.shape}")

    def step(e: np.ndarray) -> np.ndarray:
        return law.update(u0, e, reference, ltv).u_next.ravel()

    base = step(np.zeros((N, ny)))
    idx = np.flatnonzero(reference.mask.ravel())
    L = np.zeros((N * nu, N * ny))
    for k in idx:
        E = np.zeros(N * ny)
        E[k] = 1.0
        L[:, k] = step(E.reshape(N, ny)) - base
    if check_linear and idx.size:
        rng = np.random.default_rng(0)
        e = np.zeros(N * ny)
        e[idx] = rng.standard_normal(idx.size)
        got = step(e.reshape(N, ny)) - base
        want = L @ e
        if np.linalg.norm(got - want) > 1e-6 * max(1.0, float(np.linalg.norm(want))):
            raise ValueRangeError(
                f"law: {type(law).__name__} is not linear in the error; "
                "no lifted learning matrix exists"
            )
    return L
