"""Dense (lifted) closed form of norm-optimal ILC: the small-N reference for the sweep.

    u_{j+1} = (G'QG + R + S)^{-1} ((G'QG + R) u_j + G'Q e_j),

i.e. du = u_{j+1} - u_j = (G'QG + R + S)^{-1} (G'Q e_j - S u_j), with G = ``ltv.dense()``
and Q, R, S the block-diagonal lifts of the stacked weights. Memory O(N^2), time O(N^3)
and, for integrating plants, a Hessian condition number growing like N^8 (docs/theory/laws.rst):
use it only for tests and analysis.
"""

from __future__ import annotations

import numpy as np
import scipy.linalg as sla
import scipy.sparse as sp

from .._validate import as_array
from ..core.ltv import LTV
from ..errors import ValueRangeError

__all__ = ["noilc_lifted", "block_diag_stack"]


def block_diag_stack(W: np.ndarray) -> np.ndarray:
    """Dense block-diagonal matrix ``(N*n, N*n)`` of a stacked weight ``(N, n, n)``."""
    return sp.block_diag(list(W), format="csr").toarray()


def noilc_lifted(
    ltv: LTV,
    e: np.ndarray,
    u: np.ndarray,
    Q: np.ndarray,
    R: np.ndarray,
    S: np.ndarray | None = None,
    max_size: int = 4000,
) -> np.ndarray:
    """Norm-optimal ILC input change from the dense closed form (see module docstring).

    Same arguments and result as :func:`ilc_opt.laws.riccati.noilc_riccati`:
    returns du ``(N, nu)`` = (G'QG + R + S)^{-1} (G'Q e - S u). ``max_size`` bounds
    ``N * max(nu, ny)`` (see :meth:`LTV.dense`): the dense form needs O(N^2) memory.
    """
    N, nu, ny = ltv.N, ltv.nu, ltv.ny
    e = as_array("e", e, (N, ny))
    u = as_array("u", u, (N, nu))
    Qb = block_diag_stack(as_array("Q", Q, (N, ny, ny)))
    Rb = block_diag_stack(as_array("R", R, (N, nu, nu)))
    Sb = np.zeros_like(Rb) if S is None else block_diag_stack(as_array("S", S, (N, nu, nu)))
    G = ltv.dense(max_size=max_size)
    GtQ = G.T @ Qb
    H = GtQ @ G + Rb + Sb
    rhs = GtQ @ e.ravel() - Sb @ u.ravel()
    try:
        du = sla.solve(H, rhs, assume_a="sym")
    except (np.linalg.LinAlgError, sla.LinAlgError) as exc:
        raise ValueRangeError(f"R, S: G'QG + R + S is singular ({exc})") from None
    return du.reshape(N, nu)
