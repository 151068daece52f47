"""Scaled KKT residuals of a QP solution, the test every returned solution must pass.

For ``min 1/2 z'Pz + q'z, l <= Az <= u`` with multipliers ``y`` in OSQP's convention
(``P z + q + A'y = 0``, ``y_i > 0`` at the upper bound, ``y_i < 0`` at the lower one) the
optimality conditions are primal feasibility, stationarity and complementarity. They are
measured scale-free:

* ``primal = max_i viol_i / (1 + |b_i|)`` with ``viol_i = max(0, l_i - a_i'z, a_i'z - u_i)``
  and ``b_i`` the row's finite bound of largest magnitude;
* ``dual = ||Pz + q + A'y||_inf / max(||Pz||_inf, ||q||_inf, ||A'y||_inf)``;
* ``complementarity = max_i |y_i| d_i / (||y||_inf (1 + |b_i|))`` with ``d_i`` the distance
  of ``a_i'z`` to the bound that the sign of ``y_i`` says is active (``d_i = 1 + |b_i|`` when
  that bound is infinite: a multiplier of the wrong sign).

A solution is accepted when each is at most its tolerance (:func:`accept`).

Multipliers can also prove that no solution exists (Farkas' lemma): for every feasible
``z``, ``y'Az <= s(y) = sum_{y_i > 0} y_i u_i + sum_{y_i < 0} y_i l_i`` and
``|y'Az| <= ||A'y||_1 ||z||_inf``, so when ``s(y) < 0`` no ``z`` with ``||z||_inf`` below
``R = -s(y) / ||A'y||_1`` meets the rows (:func:`infeasibility_radius`); an interior
point's multipliers on an infeasible QP grow without bound along such a ``y``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from .._vec import dot

__all__ = ["KKTResiduals", "accept", "infeasibility_radius", "kkt_residuals", "objective",
           "upper_matvec"]


@dataclass(frozen=True)
class KKTResiduals:
    """Scaled residuals (see the module docstring), the unscaled primal violation and the
    objective ``1/2 z'Pz + q'z`` (NaN when ``y`` is missing)."""

    primal: float
    dual: float
    complementarity: float
    max_violation: float
    objective: float = float("nan")


def upper_matvec(P: sp.spmatrix, z: np.ndarray) -> np.ndarray:
    """``P_full z`` for the symmetric matrix whose upper triangle ``P`` is."""
    return P @ z + P.T @ z - P.diagonal() * z


def objective(P: sp.spmatrix, q: np.ndarray, z: np.ndarray, Pz: np.ndarray | None = None
              ) -> float:
    """``1/2 z'Pz + q'z`` (``P`` upper triangular; ``Pz`` if already formed).

    The inner products do not use BLAS (:mod:`ilc_opt._vec`)."""
    Pz = upper_matvec(P, z) if Pz is None else Pz
    return 0.5 * dot(z, Pz) + dot(q, z)


def _bound_scale(l: np.ndarray, u: np.ndarray) -> np.ndarray:
    return 1.0 + np.maximum(np.where(np.isfinite(l), np.abs(l), 0.0),
                            np.where(np.isfinite(u), np.abs(u), 0.0))


def kkt_residuals(
    P: sp.spmatrix, q: np.ndarray, A: sp.spmatrix, l: np.ndarray, u: np.ndarray,
    z: np.ndarray, y: np.ndarray | None,
) -> KKTResiduals:
    """Scaled primal, dual and complementarity residuals of ``(z, y)``; ``P`` upper
    triangular. Without ``y`` the dual and complementarity residuals are ``inf``."""
    z = np.asarray(z, float)
    Az = A @ z if A.shape[0] else np.zeros(0)
    scale = _bound_scale(l, u)
    if Az.size:
        viol = np.maximum(0.0, np.maximum(l - Az, Az - u))
        max_viol = float(viol.max())
        primal = float((viol / scale).max())
    else:
        max_viol = primal = 0.0
    if y is None:
        return KKTResiduals(primal, float("inf"), float("inf"), max_viol)
    y = np.asarray(y, float)
    Pz = upper_matvec(P, z)
    Aty = A.T @ y if A.shape[0] else np.zeros_like(z)
    r = Pz + q + Aty
    den = max(np.abs(Pz).max(initial=0.0), np.abs(q).max(initial=0.0),
              np.abs(Aty).max(initial=0.0))
    rmax = float(np.abs(r).max(initial=0.0))
    dual = 0.0 if rmax == 0.0 else (rmax / den if den > 0 else float("inf"))
    ymax = float(np.abs(y).max(initial=0.0))
    if ymax == 0.0 or not Az.size:
        compl = 0.0
    else:
        up = y > 0
        d = np.zeros_like(y)
        with np.errstate(invalid="ignore"):
            d_up = np.where(np.isfinite(u), np.abs(u - Az), scale)
            d_lo = np.where(np.isfinite(l), np.abs(Az - l), scale)
        d = np.where(up, d_up, np.where(y < 0, d_lo, 0.0))
        compl = float((np.abs(y) * d / scale).max() / ymax)
    return KKTResiduals(primal, float(dual), compl, max_viol, objective(P, q, z, Pz))


def accept(res: KKTResiduals, primal_tol: float, dual_tol: float,
           compl_tol: float) -> str:
    """Empty string when ``res`` is within the tolerances, else the reason."""
    out = []
    if not res.primal <= primal_tol:
        out.append(f"primal residual {res.primal:.1e} > {primal_tol:.0e}")
    if not res.dual <= dual_tol:
        out.append(f"dual residual {res.dual:.1e} > {dual_tol:.0e}")
    if not res.complementarity <= compl_tol:
        out.append(f"complementarity {res.complementarity:.1e} > {compl_tol:.0e}")
    return "; ".join(out)


def infeasibility_radius(A: sp.spmatrix, l: np.ndarray, u: np.ndarray, y: np.ndarray) -> float:
    """The radius ``R = -s(y) / ||A'y||_1`` within which the multipliers ``y`` prove that
    no ``z`` meets ``l <= Az <= u`` (the module docstring), or 0 when they prove nothing:
    ``s(y) >= 0``, a side with ``y_i != 0`` whose bound is infinite, ``y = 0`` or a
    non-finite ``y``.

    ``||A'y||_1`` is taken no smaller than the rounding of its computation,
    ``m eps || |A|'|y| ||_1`` with ``m`` the most entries of a column, so a computed
    ``A'y`` of zero does not pass for an exact one. On a feasible QP ``R`` is at most the
    infinity norm of its smallest feasible point (``-s(y) <= -y'Az <= ||A'y||_1 ||z||_inf``
    for every feasible ``z``), whatever ``y`` is."""
    y = np.asarray(y, float)
    top = float(np.abs(y).max(initial=0.0))
    if not 0.0 < top < np.inf:
        return 0.0
    y = y / top  # R does not depend on the scale of y; diverging multipliers reach 1e46
    up, lo = y > 0, y < 0
    if np.any(up & ~np.isfinite(u)) or np.any(lo & ~np.isfinite(l)):
        return 0.0
    s = dot(y[up], u[up]) + dot(y[lo], l[lo])
    if not s < 0.0:
        return 0.0
    A = sp.csc_matrix(A)
    per_column = int(np.diff(A.indptr).max(initial=0))
    rounding = per_column * np.finfo(float).eps * float((abs(A).T @ np.abs(y)).sum())
    return -s / max(float(np.abs(A.T @ y).sum()), rounding, np.finfo(float).tiny)
