"""Declarative constraint groups for constrained ILC updates (docs/theory/qp.rst).

These classes only *describe* constraints on the predicted next trial; the QP builder
(:mod:`ilc_opt.qp.builder`) turns them into sparse rows. Every group has a ``name`` (used
in error messages and diagnostics), may be ``soft`` (each row gets a slack variable whose
use is penalised by ``weight`` in the QP cost, so a conflicting task still returns the best
compromise and the violation is reported) and refers to
quantities by *label*: any input, state or output label of the model, or an auxiliary
signal of the linearisation (e.g. the total plant input ``U1``..``U4`` with feedback in the
loop). Samples are integer indices 0..N-1; ``None`` means every sample. A group's
``unit`` names the unit of its rows (and so of its violation), e.g. ``"N m"``.

Prediction of a labelled signal s on the next trial is affine in the QP variables
(``LTV.signal``): ``s_t + Cs_t dx_t + Ds_t du_t``.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from .errors import ConstraintError

__all__ = [
    "ConstraintGroup",
    "SignalBounds",
    "LinearRows",
    "InputRate",
    "samples_in",
    "group_violation",
]


def samples_in(t0: float, t1: float, dt: float, N: int, every: int = 1) -> tuple[int, ...]:
    """Sample indices with t0 <= t*dt <= t1 (clipped to 0..N-1), every ``every``-th one."""
    a = max(0, int(np.ceil(t0 / dt - 1e-9)))
    b = min(N - 1, int(np.floor(t1 / dt + 1e-9)))
    idx = list(range(a, b + 1, max(1, int(every))))
    if idx and idx[-1] != b:
        idx.append(b)
    return tuple(idx)


@dataclass(frozen=True)
class ConstraintGroup:
    """Common fields: a unique ``name``, soft/hard, the slack weight and the ``unit`` of the
    group's rows (free text, used to label its violation in summaries and reports)."""

    name: str
    soft: bool = False
    weight: float = 1e4
    unit: str = ""

    if TYPE_CHECKING:
        # every concrete group declares the signal labels its rows act on as a field

        @property
        def labels(self) -> tuple[str, ...]: ...

    def sample_indices(self, N: int) -> np.ndarray:
        """The constrained samples as an integer array (every sample when ``None``)."""
        samples = getattr(self, "samples", None)
        return np.asarray(list(range(N) if samples is None else samples), dtype=int)

    def violation(self, S: np.ndarray, idx: np.ndarray) -> float:
        """Largest violation (0 when met) of the group by the signal trajectories ``S``
        ``(N, len(labels))`` at the samples ``idx``, in the group's unit."""
        raise ConstraintError(
            f"group {self.name!r}: {type(self).__name__} does not define its violation")

    def softened(self, weight: float | None = None) -> ConstraintGroup:
        """A copy of this group with ``soft=True``."""
        from dataclasses import replace

        return replace(self, soft=True, weight=self.weight if weight is None else weight)

    def to_group_units(self, rows: np.ndarray) -> np.ndarray:
        """Row values (as the QP sees them) in the group's own units; identity here.

        A group whose rows are a monotone transform of the quantity it limits (rotor
        speeds through squared speeds) overrides this and :meth:`from_group_units`, so
        that margins and violations are measured in the limited quantity's unit.
        """
        return np.asarray(rows, dtype=float)

    def from_group_units(self, values: np.ndarray) -> np.ndarray:
        """Inverse of :meth:`to_group_units`."""
        return np.asarray(values, dtype=float)


@dataclass(frozen=True)
class SignalBounds(ConstraintGroup):
    """``lower <= s <= upper`` elementwise for the signals ``labels`` at ``samples``.

    ``lower``/``upper`` are scalars or one value per label; use ``-inf``/``inf`` for none.
    """

    labels: tuple[str, ...] = ()
    lower: object = -np.inf
    upper: object = np.inf
    samples: tuple[int, ...] | None = None

    def __post_init__(self) -> None:
        if not self.labels:
            raise ConstraintError(f"group {self.name!r}: no labels given")
        object.__setattr__(self, "labels", tuple(self.labels))
        n = len(self.labels)
        for which in ("lower", "upper"):
            v = np.asarray(getattr(self, which), dtype=float)
            if v.shape not in ((), (n,)):
                raise ConstraintError(
                    f"group {self.name!r}: {which} must be a scalar or {n} values, "
                    f"got shape {v.shape}"
                )
            object.__setattr__(self, which, np.broadcast_to(v, (n,)).copy())
        if np.any(np.asarray(self.lower) > np.asarray(self.upper)):
            raise ConstraintError(f"group {self.name!r}: lower > upper for some label")

    def violation(self, S: np.ndarray, idx: np.ndarray) -> float:
        """``max(0, max_t (s_t - upper), max_t (lower - s_t))`` over ``idx``."""
        v = S[idx]
        return float(max(0.0, np.max(v - self.upper), np.max(self.lower - v)))


@dataclass(frozen=True)
class LinearRows(ConstraintGroup):
    """``lower <= H @ s_t <= upper`` at ``samples`` for the signal vector s = ``labels``.

    ``H`` is ``(k, len(labels))``; ``lower``/``upper`` are ``(k,)`` (equality when equal) or
    ``(len(samples), k)`` for sample-dependent bounds.
    """

    labels: tuple[str, ...] = ()
    H: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))
    lower: np.ndarray = field(default_factory=lambda: np.zeros(0))
    upper: np.ndarray = field(default_factory=lambda: np.zeros(0))
    samples: tuple[int, ...] | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "labels", tuple(self.labels))
        H = np.atleast_2d(np.asarray(self.H, dtype=float))
        if H.shape[1] != len(self.labels):
            raise ConstraintError(
                f"group {self.name!r}: H has shape {H.shape}, expected (k, {len(self.labels)})"
            )
        k = H.shape[0]
        ns = None if self.samples is None else len(self.samples)
        bounds = []
        for which in ("lower", "upper"):
            v = np.asarray(getattr(self, which), dtype=float)
            if v.shape == () or v.shape == (k,):
                v = np.broadcast_to(v, (k,)).copy()
            elif ns is None or v.shape != (ns, k):
                raise ConstraintError(
                    f"group {self.name!r}: {which} has shape {v.shape}, expected ({k},)"
                    + (f" or ({ns}, {k})" if ns is not None else "")
                )
            bounds.append(v)
        if np.any(bounds[0] > bounds[1] + 1e-12):
            raise ConstraintError(f"group {self.name!r}: lower > upper in some row")
        object.__setattr__(self, "H", H)
        object.__setattr__(self, "lower", bounds[0])
        object.__setattr__(self, "upper", bounds[1])
        if self.samples is not None:
            object.__setattr__(self, "samples", tuple(int(s) for s in self.samples))

    def bounds_at(self, i: int) -> tuple[np.ndarray, np.ndarray]:
        """Bounds for the i-th imposed sample."""
        lo = self.lower if self.lower.ndim == 1 else self.lower[i]
        hi = self.upper if self.upper.ndim == 1 else self.upper[i]
        return lo, hi

    def violation(self, S: np.ndarray, idx: np.ndarray) -> float:
        """``max(0, max_t (H s_t - upper_t), max_t (lower_t - H s_t))`` over ``idx``."""
        v = S[idx] @ self.H.T
        lo = np.broadcast_to(self.lower, v.shape)
        hi = np.broadcast_to(self.upper, v.shape)
        return float(max(0.0, np.max(v - hi), np.max(lo - v)))


@dataclass(frozen=True)
class InputRate(ConstraintGroup):
    """``|s_{t+1} - s_t| <= max_rate`` (per sample, not per second) for signals ``labels``."""

    labels: tuple[str, ...] = ()
    max_rate: object = np.inf
    samples: tuple[int, ...] | None = None  # t such that the pair (t, t+1) is constrained

    def __post_init__(self) -> None:
        object.__setattr__(self, "labels", tuple(self.labels))
        r = np.broadcast_to(np.asarray(self.max_rate, dtype=float), (len(self.labels),)).copy()
        if np.any(r < 0):
            raise ConstraintError(f"group {self.name!r}: max_rate must be >= 0")
        object.__setattr__(self, "max_rate", r)

    def violation(self, S: np.ndarray, idx: np.ndarray) -> float:
        """``max(0, max_t |s_{t+1} - s_t| - max_rate)`` over the pairs starting in ``idx``."""
        idx = idx[idx < S.shape[0] - 1]
        if idx.size == 0:
            return 0.0
        rate = np.abs(S[idx + 1] - S[idx])
        return float(max(0.0, np.max(rate - self.max_rate)))


def group_violation(
    group: ConstraintGroup,
    values: Callable[[str], np.ndarray],
    N: int,
) -> float:
    """Largest violation of ``group`` by a trajectory (0 when it is met), in the group's
    ``unit`` (see each group's ``violation``).

    ``values(label)`` returns the ``(N,)`` trajectory of a labelled signal (measured or
    predicted). Used to report the plant's actual constraint violations per trial.
    """
    idx = group.sample_indices(N)
    if idx.size == 0:
        return 0.0
    S = np.stack([np.asarray(values(lab), dtype=float) for lab in group.labels], axis=1)
    return group.violation(S, idx)
