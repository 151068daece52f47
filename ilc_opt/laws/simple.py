"""Model-free "simple structure" learning laws (thesis 4.10-4.17).

With e_j the error of trial j (masked: zero on untracked entries) and gains Gamma
``(nu, ny)`` matrices applied sample by sample:

- P-type (4.10):  u_{j+1}(t) = u_j(t) + Gamma e_j(t)
- D-type (4.13):  u_{j+1}(t) = u_j(t) + Alpha (e_j(t+1) - e_j(t)),  with e_j(N) := e_j(N-1)
- PD-type (4.16): the sum of both
- PID-type (4.17): u_{j+1}(t) = u_j(t) + Kp e_j(t) + Kd (e_j(t+1) - e_j(t))
  + Ki dt sum_{s=0}^{t} e_j(s)

Relative degree: with D_t = 0 the output y(t) does not depend on u(t) (no shift is applied
by the lifted model, docs/theory/conventions.rst), so the plain P-type update has a lifted
I - G L with unit diagonal and does not converge. The thesis' condition ``|1 - gamma CB| < 1``
(4.12) assumes the one-sample lead u_{j+1}(t) = u_j(t) + Gamma e_j(t+1); pass ``lead=1``
to get it (e_j(t + lead) := 0 beyond the horizon). ``lead`` shifts the proportional term
of P, PD and PID-type; the forward difference already leads by one sample.

The derivative is the *forward* sample difference e(t+1) - e(t) (not divided by dt), so
that for a relative-degree-one plant the update anticipates the input's effect; the
thesis' matrix (4.14) writes a backward difference. The integral of (4.17) is over time
*within* the trial (rectangle rule, inclusive of sample t, times the sample time dt); it
is recomputed from e_j each trial, so no state is kept between trials.

A gain is a scalar (g I), a per-channel vector ``(n,)`` (a diagonal), both requiring
``nu == ny``, or an explicit ``(nu, ny)`` matrix (any sizes).
"""

from __future__ import annotations

import numpy as np

from .._validate import as_array
from ..core.ltv import LTV
from ..core.reference import Reference
from ..errors import ShapeError, ValueRangeError
from .base import LawUpdate, LearningLaw

__all__ = ["PType", "DType", "PDType", "PIDType", "NoLearning", "forward_difference",
           "lead_error"]

GainLike = float | np.ndarray


def _check_gain(name: str, gain: object) -> np.ndarray:
    try:
        arr = np.asarray(gain, dtype=float)
    except (TypeError, ValueError):
        raise ValueRangeError(f"{name}: expected a number or array, got {gain!r}") from None
    if arr.ndim > 2:
        raise ShapeError(f"{name}: expected a scalar, (n,) or (nu, ny) gain, got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueRangeError(f"{name}: non-finite gain")
    return arr


def _gain_matrix(name: str, gain: np.ndarray, nu: int, ny: int) -> np.ndarray:
    """Return ``gain`` as a ``(nu, ny)`` matrix; see the module docstring."""
    if gain.ndim == 2:
        if gain.shape != (nu, ny):
            raise ShapeError(f"{name}: expected a ({nu}, {ny}) gain matrix, got {gain.shape}")
        return gain
    if nu != ny:
        raise ShapeError(
            f"{name}: a scalar or vector gain needs nu == ny, got nu={nu}, ny={ny}; "
            f"pass an explicit ({nu}, {ny}) gain matrix"
        )
    if gain.ndim == 0:
        return float(gain) * np.eye(nu)
    if gain.shape != (nu,):
        raise ShapeError(f"{name}: expected a ({nu},) per-channel gain, got {gain.shape}")
    return np.diag(gain)


def _trial(u: np.ndarray, e: np.ndarray, reference: Reference) -> tuple[np.ndarray, np.ndarray]:
    """Validate u ``(N, nu)`` and e ``(N, ny)`` against the reference; mask e."""
    e = as_array("e", e, reference.mask.shape)
    u = as_array("u", u, (reference.N, None))
    return u, np.where(reference.mask, e, 0.0)


def forward_difference(e: np.ndarray) -> np.ndarray:
    """e(t+1) - e(t) for t = 0..N-1 with e(N) := e(N-1) (the last difference is 0)."""
    de = np.zeros_like(e)
    de[:-1] = e[1:] - e[:-1]
    return de


def lead_error(e: np.ndarray, lead: int) -> np.ndarray:
    """e(t + lead) for t = 0..N-1, zero beyond the horizon."""
    if lead == 0:
        return e
    out = np.zeros_like(e)
    if lead < e.shape[0]:
        out[: e.shape[0] - lead] = e[lead:]
    return out


def _check_lead(lead: object) -> int:
    if isinstance(lead, bool) or not isinstance(lead, int | np.integer) or lead < 0:
        raise ValueRangeError(f"lead: expected an integer >= 0 (samples), got {lead!r}")
    return int(lead)


def _apply(K: np.ndarray, v: np.ndarray) -> np.ndarray:
    return v @ K.T


class _LinearSimpleLaw(LearningLaw):
    """u+ = u + sum_k K_k F_k(e) for fixed sample-wise gains K_k and signal maps F_k."""

    needs_model = False

    def _terms(
        self, e: np.ndarray, ltv: LTV | None
    ) -> list[tuple[str, np.ndarray, np.ndarray]]:  # pragma: no cover - abstract
        raise NotImplementedError

    def update(
        self,
        u: np.ndarray,
        e: np.ndarray,
        reference: Reference,
        ltv: LTV | None = None,
    ) -> LawUpdate:
        """Return u_{j+1}; see the module docstring for the update formula."""
        u, e = _trial(u, e, reference)
        nu, ny = u.shape[1], e.shape[1]
        du = np.zeros_like(u)
        for name, gain, signal in self._terms(e, ltv):
            du += _apply(_gain_matrix(name, gain, nu, ny), signal)
        return LawUpdate(u + du, {})


class PType(_LinearSimpleLaw):
    """P-type ILC (4.10): ``u+ = u + gamma e``.

    Parameters
    ----------
    gamma : float, (n,) or (nu, ny) array
        Learning gain.
    lead : int >= 0
        Use e(t + lead) (see the module docstring); with D = 0 and ``lead=1`` the law
        converges iff rho(I - gamma CB) < 1 (4.12), with ``lead=0`` iff rho(I - gamma D) < 1.
    """

    name = "ptype"

    def __init__(self, gamma: GainLike, lead: int = 0) -> None:
        self.gamma = _check_gain("gamma", gamma)
        self.lead = _check_lead(lead)

    def _terms(self, e: np.ndarray, ltv: LTV | None) -> list[tuple[str, np.ndarray, np.ndarray]]:
        return [("gamma", self.gamma, lead_error(e, self.lead))]


class DType(_LinearSimpleLaw):
    """D-type ILC (4.13): ``u+(t) = u(t) + alpha (e(t+1) - e(t))``, e(N) := e(N-1).

    Parameters
    ----------
    alpha : float, (n,) or (nu, ny) array
        Learning gain on the forward sample difference of the error.
    """

    name = "dtype"

    def __init__(self, alpha: GainLike) -> None:
        self.alpha = _check_gain("alpha", alpha)

    def _terms(self, e: np.ndarray, ltv: LTV | None) -> list[tuple[str, np.ndarray, np.ndarray]]:
        return [("alpha", self.alpha, forward_difference(e))]


class PDType(_LinearSimpleLaw):
    """PD-type ILC (4.16): ``u+(t) = u(t) + gamma e(t + lead) + alpha (e(t+1) - e(t))``."""

    name = "pdtype"

    def __init__(self, gamma: GainLike, alpha: GainLike, lead: int = 0) -> None:
        self.gamma = _check_gain("gamma", gamma)
        self.alpha = _check_gain("alpha", alpha)
        self.lead = _check_lead(lead)

    def _terms(self, e: np.ndarray, ltv: LTV | None) -> list[tuple[str, np.ndarray, np.ndarray]]:
        return [
            ("gamma", self.gamma, lead_error(e, self.lead)),
            ("alpha", self.alpha, forward_difference(e)),
        ]


class PIDType(_LinearSimpleLaw):
    """PID-type ILC (4.17).

    ``u+(t) = u(t) + kp e(t + lead) + kd (e(t+1) - e(t)) + ki dt sum_{s<=t} e(s)``.

    Parameters
    ----------
    kp, ki, kd : float, (n,) or (nu, ny) array
        Proportional, integral (per second) and derivative (per sample difference) gains.
    dt : float, optional
        Sample time [s] of the integral. If omitted, ``ltv.dt`` is used, so the runner
        must then pass the model; a missing dt raises ValueRangeError.
    lead : int >= 0
        Lead of the proportional term (see the module docstring).
    """

    name = "pidtype"

    def __init__(
        self,
        kp: GainLike,
        ki: GainLike,
        kd: GainLike,
        dt: float | None = None,
        lead: int = 0,
    ) -> None:
        self.kp = _check_gain("kp", kp)
        self.ki = _check_gain("ki", ki)
        self.kd = _check_gain("kd", kd)
        if dt is not None and not (np.isfinite(dt) and dt > 0):
            raise ValueRangeError(f"dt: must be finite and > 0, got {dt!r}")
        self.dt = None if dt is None else float(dt)
        self.lead = _check_lead(lead)

    def _terms(self, e: np.ndarray, ltv: LTV | None) -> list[tuple[str, np.ndarray, np.ndarray]]:
        dt = self.dt if self.dt is not None else (ltv.dt if ltv is not None else None)
        if dt is None:
            raise ValueRangeError(
                "dt: PIDType needs the sample time; pass dt=... or an ltv with dt"
            )
        return [
            ("kp", self.kp, lead_error(e, self.lead)),
            ("ki", self.ki, dt * np.cumsum(e, axis=0)),
            ("kd", self.kd, forward_difference(e)),
        ]


class NoLearning(_LinearSimpleLaw):
    """No learning: ``u+ = u`` (the feedback-only baseline of a study)."""

    name = "none"

    def _terms(self, e: np.ndarray, ltv: LTV | None) -> list[tuple[str, np.ndarray, np.ndarray]]:
        return []
