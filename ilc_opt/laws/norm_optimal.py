"""Norm-optimal ILC (thesis 4.22; input-energy variant with S > 0).

Each trial minimises

    ||e_{j+1}||_Q^2 + ||u_{j+1} - u_j||_R^2 + ||u_{j+1}||_S^2

over u_{j+1} for the linearised trial model, with Q masked by the reference (Q_t = 0 at
untracked samples/channels: point-to-point tracking). The minimiser is

    u_{j+1} = (G'QG + R + S)^{-1} ((G'QG + R) u_j + G'Q e_j),

computed by the O(N) Riccati sweep (:class:`NormOptimal`) or by the dense closed form
(:class:`LiftedNormOptimal`, small N only). With S = 0, R = r I, Q = q I and an exact
model the error obeys e_{j+1} = (I + (q/r) G G^T)^{-1} e_j: every singular mode contracts by
1/(1 + q sigma_i^2 / r) (monotone for every plant, 4.27).

Weights are a scalar (w I), a per-channel vector, a matrix or a time-varying stack
``(N, n, n)``; Q, R, S must be positive semidefinite and R + S positive definite.
"""

from __future__ import annotations

import numpy as np

from .._vec import norm as vec_norm
from ..core.ltv import LTV
from ..core.reference import Reference
from ..errors import ShapeError, ValueRangeError
from .base import LawUpdate, LearningLaw
from .checks import check_model_trial, check_weight, input_weight, output_weight
from .lifted import noilc_lifted
from .riccati import noilc_riccati

__all__ = ["NormOptimal", "LiftedNormOptimal"]


def check_weights(Q: object, R: object, S: object) -> None:
    """Construction-time check of norm-optimal weights: Q, R, S positive semidefinite and,
    when both are scalars or vectors, ``R + S`` positive definite (the update is unique)."""
    check_weight("Q", Q)
    check_weight("R", R)
    check_weight("S", S)
    r, s = np.asarray(R, dtype=float), np.asarray(S, dtype=float)
    if r.ndim <= 1 and s.ndim <= 1:
        if r.ndim == s.ndim == 1 and r.shape != s.shape:
            raise ShapeError(f"R, S: per-input weights of different sizes {r.shape}, {s.shape}")
        if np.any(r + s <= 0):
            raise ValueRangeError("R + S: must be positive definite (R + S > 0)")


class NormOptimal(LearningLaw):
    """Norm-optimal ILC by the Riccati sweep (see the module docstring).

    Parameters
    ----------
    Q : scalar, (ny,), (ny, ny) or (N, ny, ny)
        Output (tracking) weight; masked with the reference's tracking mask.
    R : scalar, (nu,), (nu, nu) or (N, nu, nu)
        Weight on the input change u_{j+1} - u_j.
    S : scalar, (nu,), (nu, nu) or (N, nu, nu)
        Weight on the input u_{j+1} itself (0: the thesis' NOILC).

    Examples
    --------
    Trials on an exact LTI model (a sampled double integrator tracking a half sine): the
    error falls monotonically, and the Riccati sweep equals the dense closed form.

    >>> import numpy as np
    >>> from ilc_opt import LiftedNormOptimal, LinearModel, NormOptimal, Reference
    >>> ltv = LinearModel([[1.0, 0.1], [0.0, 1.0]], [[0.005], [0.1]], [[1.0, 0.0]],
    ...                   dt=0.1).ltv(60)
    >>> ref = Reference.full(np.sin(np.linspace(0.0, np.pi, 60))[:, None])
    >>> law = NormOptimal(Q=1.0, R=1e-4)
    >>> u, norms = np.zeros((60, 1)), []
    >>> for trial in range(6):
    ...     e = ref.error(ltv.apply(u))          # exact model: y = G u
    ...     norms.append(np.linalg.norm(e))
    ...     u = law.update(u, e, ref, ltv).u_next
    >>> print(" ".join(f"{n:.2f}" for n in norms))
    5.43 0.03 0.02 0.02 0.02 0.02
    >>> bool(np.all(np.diff(norms) < 0))
    True
    >>> e0 = ref.error(np.zeros((60, 1)))
    >>> a = law.update(np.zeros((60, 1)), e0, ref, ltv).u_next
    >>> b = LiftedNormOptimal(Q=1.0, R=1e-4).update(np.zeros((60, 1)), e0, ref, ltv).u_next
    >>> bool(np.allclose(a, b, atol=1e-8))
    True
    """

    name = "noilc"
    needs_model = True
    _method = "riccati"

    def __init__(self, Q: object = 1.0, R: object = 1e-3, S: object = 0.0) -> None:
        check_weights(Q, R, S)
        self.Q, self.R, self.S = Q, R, S

    @staticmethod
    def _solve(ltv: LTV, e: np.ndarray, u: np.ndarray, Q: np.ndarray, R: np.ndarray,
               S: np.ndarray | None) -> np.ndarray:
        return noilc_riccati(ltv, e, u, Q, R, S)

    def weights(self, reference: Reference, nu: int) -> tuple[np.ndarray, ...]:
        """Expanded ``(Q_masked, R, S)`` stacks for a reference and input size."""
        N = reference.N
        Q = output_weight("Q", self.Q, reference)
        R = input_weight("R", self.R, N, nu, strict=False)
        S = input_weight("S", self.S, N, nu, strict=False)
        input_weight("R + S", R + S, N, nu, strict=True)
        return Q, R, S

    def update(
        self,
        u: np.ndarray,
        e: np.ndarray,
        reference: Reference,
        ltv: LTV | None = None,
    ) -> LawUpdate:
        """Return the norm-optimal u_{j+1}."""
        u, e, ltv = check_model_trial(u, e, reference, ltv)
        Q, R, S = self.weights(reference, ltv.nu)
        du = self._solve(ltv, e, u, Q, R, S if np.any(S) else None)
        return LawUpdate(u + du, {"method": self._method, "du_norm": vec_norm(du)})


class LiftedNormOptimal(NormOptimal):
    """Norm-optimal ILC from the dense lifted closed form (small-N reference).

    Same parameters and result as :class:`NormOptimal`; O(N^2) memory, O(N^3) time.
    """

    name = "noilc_lifted"
    _method = "lifted"

    @staticmethod
    def _solve(ltv: LTV, e: np.ndarray, u: np.ndarray, Q: np.ndarray, R: np.ndarray,
               S: np.ndarray | None) -> np.ndarray:
        return noilc_lifted(ltv, e, u, Q, R, S)
