"""Gradient ILC (thesis 4.19, 5.60).

Update, with G the lifted trial model and Q the masked output weight
(Q_t <- M_t Q_t M_t, M_t = diag(mask_t), i.e. G^T Phi^T Phi e for point-to-point):

    u_{j+1} = u_j + beta G^T Q e_j,        e_{j+1} = (I - beta G G^T Q) e_j (exact model).

Fixed beta: monotone in the Q-norm for 0 < beta < 2 / ||Q^{1/2} G||^2 (2/||G||^2 for
Q = I, see :func:`ilc_opt.learning.analysis.gradient_beta_bound`).

Optimal beta ("optimal", 5.60, Q-weighted form): with v = G^T Q e,

    beta_j = ||v||^2 / (||G v||_Q^2 + zeta),

the minimiser of ||e_{j+1}||_Q^2 over beta when zeta = 0. For every zeta > 0 and
G^T Q e != 0 it gives ||e_{j+1}||_Q^2 = ||e_j||_Q^2 - beta (2||v||^2 - beta ||Gv||_Q^2)
< ||e_j||_Q^2 since beta ||Gv||_Q^2 < ||v||^2. For Q = I it is exactly (5.60).
"""

from __future__ import annotations

from typing import Literal

import numpy as np

from ..core.ltv import LTV
from ..core.reference import Reference
from ..core.weights import weighted_sq_norm
from ..errors import ValueRangeError
from .base import LawUpdate, LearningLaw
from .checks import check_model_trial, check_weight, output_weight

__all__ = ["Gradient"]


class Gradient(LearningLaw):
    """Gradient ILC ``u+ = u + beta G^T Q e`` (see the module docstring).

    Parameters
    ----------
    beta : float > 0 or "optimal"
        Fixed step or the per-trial optimal step (5.60) in its Q-weighted form.
    zeta : float > 0
        Regulariser of the optimal step (5.60).
    Q : scalar, (ny,), (ny, ny) or (N, ny, ny)
        Output weight, masked with the reference's tracking mask.

    ``info`` of each update holds ``beta`` (the step used) and ``grad_norm`` = ||G^T Q e||.

    Examples
    --------
    With the optimal step every trial decreases the error on an exact model:

    >>> import numpy as np
    >>> from ilc_opt import Gradient, LinearModel, Reference
    >>> ltv = LinearModel([[1.0, 0.1], [0.0, 1.0]], [[0.005], [0.1]], [[1.0, 0.0]],
    ...                   dt=0.1).ltv(60)
    >>> ref = Reference.full(np.sin(np.linspace(0.0, np.pi, 60))[:, None])
    >>> law = Gradient(beta="optimal")
    >>> u, norms = np.zeros((60, 1)), []
    >>> for trial in range(6):
    ...     e = ref.error(ltv.apply(u))
    ...     norms.append(np.linalg.norm(e))
    ...     update = law.update(u, e, ref, ltv)
    ...     u = update.u_next
    >>> bool(np.all(np.diff(norms) < 0)), sorted(update.info)
    (True, ['beta', 'grad_norm'])
    """

    name = "gradient"
    needs_model = True

    def __init__(
        self,
        beta: float | Literal["optimal"] = "optimal",
        zeta: float = 1e-6,
        Q: object = 1.0,
    ) -> None:
        if isinstance(beta, str):
            if beta != "optimal":
                raise ValueRangeError(f"beta: expected a number > 0 or 'optimal', got {beta!r}")
            self.beta: float | str = beta
        else:
            try:
                b = float(beta)
            except (TypeError, ValueError):
                raise ValueRangeError(
                    f"beta: expected a number > 0 or 'optimal', got {beta!r}"
                ) from None
            if not (np.isfinite(b) and b > 0):
                raise ValueRangeError(f"beta: must be finite and > 0, got {beta!r}")
            self.beta = b
        try:
            z = float(zeta)
        except (TypeError, ValueError):
            raise ValueRangeError(f"zeta: expected a number > 0, got {zeta!r}") from None
        if not (np.isfinite(z) and z > 0):
            raise ValueRangeError(f"zeta: must be finite and > 0, got {zeta!r}")
        self.zeta = z
        check_weight("Q", Q)
        self.Q = Q

    def update(
        self,
        u: np.ndarray,
        e: np.ndarray,
        reference: Reference,
        ltv: LTV | None = None,
    ) -> LawUpdate:
        """Return u_{j+1} = u_j + beta G^T Q e_j."""
        u, e, ltv = check_model_trial(u, e, reference, ltv)
        Q = output_weight("Q", self.Q, reference)
        v = ltv.apply_adjoint(np.einsum("tij,tj->ti", Q, e))
        vv = float(np.vdot(v, v))
        if self.beta == "optimal":
            Gv = ltv.apply(v)
            beta = vv / (weighted_sq_norm(Q, Gv) + self.zeta)
        else:
            beta = float(self.beta)
        return LawUpdate(u + beta * v, {"beta": beta, "grad_norm": float(np.sqrt(vv))})
