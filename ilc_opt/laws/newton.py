"""Newton-method ILC (thesis 4.33, 4.37), matrix-free.

Each trial solves the linearised tracking equation g'(u_j) eps = e_j in the least-squares
sense on the tracked entries, optionally Levenberg-regularised:

    eps_j = argmin_eps ||Phi (G eps - e_j)||^2 + lambda ||eps||^2,    u_{j+1} = u_j + s eps_j,

with G = g'(u_j) the lifted linearisation along trial j (the trial's LTV) and Phi the
point-to-point selection. It is solved by LSMR on a ``LinearOperator`` built from
``ltv.apply``/``ltv.apply_adjoint`` (O(N) per iteration, G never formed), started from
eps = 0, so an underdetermined system (point-to-point, D = 0 relative degree) gets the
minimum-norm solution. With an exact LTI model and invertible G, lambda = 0 and tight
tolerances, e_{j+1} = e_j - G eps_j ~ 0: convergence in one trial.

Damping: lambda > 0 (Levenberg) shrinks the step most along the directions where G is
small (a singular mode sigma_i is inverted as sigma_i / (sigma_i^2 + lambda) instead of
1 / sigma_i), and the step length 0 < s <= 1 scales the whole step (e_{j+1} = (1 - s) e_j
on an exact model). Undamped (lambda = 0, s = 1) the step inverts every mode, so the
error of a mismatched or saturating plant along the weakly controllable modes is
amplified by 1 / sigma_min.
"""

from __future__ import annotations

import numpy as np
from scipy.sparse.linalg import LinearOperator, lsmr

from .._validate import check_positive
from ..core.ltv import LTV
from ..core.reference import Reference
from ..errors import ValueRangeError
from .base import LawUpdate, LearningLaw
from .checks import check_model_trial

__all__ = ["Newton"]


class Newton(LearningLaw):
    """Newton-method ILC ``u+ = u + s argmin ||Phi(G eps - e)||^2 + lambda ||eps||^2``.

    Parameters
    ----------
    levenberg : float >= 0
        Levenberg regularisation lambda (0: plain least squares / minimum norm).
    atol, btol : float > 0
        LSMR stopping tolerances: stop when the relative residual ||A eps - b|| / ||b||
        is below ``btol`` (consistent systems) or the relative normal-equation residual
        ||A^T r|| / (||A|| ||r||) is below ``atol`` (least squares). Default 1e-12.
    maxiter : int, optional
        LSMR iteration limit (default: 4 * number of unknowns).
    step : float in (0, 1]
        Step length s (1: the full Newton step).

    ``info`` holds ``iterations``, ``istop`` (LSMR's reason, 7 = iteration limit),
    ``residual_norm`` (LSMR's estimate of the predicted residual ||Phi(e - G eps)||),
    ``levenberg`` and ``step``.

    Examples
    --------
    On an exact LTI model with invertible G (here D != 0) one update removes the error:

    >>> import numpy as np
    >>> from ilc_opt import LTV, Newton, Reference
    >>> ltv = LTV.from_lti([[0.9]], [[1.0]], [[1.0]], [[0.5]], N=30)
    >>> ref = Reference.full(np.ones((30, 1)))
    >>> u = np.zeros((30, 1))
    >>> u_next = Newton().update(u, ref.error(ltv.apply(u)), ref, ltv).u_next
    >>> bool(np.linalg.norm(ref.error(ltv.apply(u_next))) < 1e-8)
    True
    """

    name = "newton"
    needs_model = True

    def __init__(
        self,
        levenberg: float = 0.0,
        atol: float = 1e-12,
        btol: float = 1e-12,
        maxiter: int | None = None,
        step: float = 1.0,
    ) -> None:
        self.levenberg = check_positive("levenberg", levenberg, allow_zero=True)
        self.atol = check_positive("atol", atol)
        self.btol = check_positive("btol", btol)
        if maxiter is not None:
            maxiter = int(check_positive("maxiter", maxiter))
        self.maxiter = maxiter
        if not (np.isfinite(step) and 0.0 < step <= 1.0):
            raise ValueRangeError(f"step: expected 0 < step <= 1, got {step!r}")
        self.step = float(step)

    def update(
        self,
        u: np.ndarray,
        e: np.ndarray,
        reference: Reference,
        ltv: LTV | None = None,
    ) -> LawUpdate:
        """Return u_{j+1} = u_j + eps_j (see the class docstring)."""
        u, e, ltv = check_model_trial(u, e, reference, ltv)
        N, nu, ny = ltv.N, ltv.nu, ltv.ny
        mask = reference.mask
        idx = np.flatnonzero(mask.ravel())
        if idx.size == 0:
            return LawUpdate(u.copy(), {"iterations": 0, "istop": 0, "residual_norm": 0.0,
                                        "levenberg": self.levenberg, "step": self.step})

        def matvec(v: np.ndarray) -> np.ndarray:
            return ltv.apply(np.reshape(v, (N, nu))).ravel()[idx]

        def rmatvec(w: np.ndarray) -> np.ndarray:
            full = np.zeros(N * ny)
            full[idx] = np.ravel(w)
            return ltv.apply_adjoint(full.reshape(N, ny)).ravel()

        op = LinearOperator((idx.size, N * nu), matvec=matvec, rmatvec=rmatvec, dtype=float)
        maxiter = self.maxiter if self.maxiter is not None else 4 * N * nu
        res = lsmr(op, e.ravel()[idx], damp=float(np.sqrt(self.levenberg)),
                   atol=self.atol, btol=self.btol, maxiter=maxiter)
        eps, istop, itn, normr = res[0], int(res[1]), int(res[2]), float(res[3])
        info = {"iterations": itn, "istop": istop, "residual_norm": normr,
                "levenberg": self.levenberg, "step": self.step}
        return LawUpdate(u + self.step * eps.reshape(N, nu), info)
