"""Declarative constraint groups for constrained ILC updates (docs/theory/qp.rst).

These classes only *describe* constraints on the predicted next trial; the QP builder
(:mod:`ilc_opt.qp.builder`) turns them into sparse rows. Every group has a ``name`` (used
in error messages and diagnostics), may be ``soft`` (each row gets a slack variable whose
use is penalised by ``weight`` in the QP cost, so a conflicting task still returns the best
compromise and the violation is reported) and refers to
quantities by *label*: any input, state or output label of the model, or an auxiliary
signal of the linearisation (e.g. the total plant input ``U1``..``U4`` with feedback in the
loop). Samples are integer indices 0..N-1; ``None`` means every sample.

Prediction of a labelled signal s on the next trial is affine in the QP variables
(``LTV.signal``): ``s_t + Cs_t dx_t + Ds_t du_t``.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from .errors import ConstraintError

__all__ = [
    "ConstraintGroup",
    "SignalBounds",
    "LinearRows",
    "RotorSpeedLimits",
    "InputRate",
    "samples_in",
    "rotor_speed_limits",
    "cable_line",
    "cable_tube",
    "docking",
    "waypoint_hold",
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
    """Common fields: a unique ``name``, soft/hard and the slack weight."""

    name: str
    soft: bool = False
    weight: float = 1e4

    def softened(self, weight: float | None = None) -> ConstraintGroup:
        """A copy of this group with ``soft=True``."""
        from dataclasses import replace

        return replace(self, soft=True, weight=self.weight if weight is None else weight)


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


@dataclass(frozen=True)
class RotorSpeedLimits(LinearRows):
    """Rotor-speed limits as linear rows on squared speeds (see :func:`rotor_speed_limits`);
    violations of a trajectory are reported in rad/s (:func:`group_violation`)."""

    omega_min: float = 0.0
    omega_max: float = np.inf


# ----------------------------------------------------------------- helpers
def rotor_speed_limits(
    mixing: np.ndarray,
    omega_max: float,
    labels: Sequence[str] = ("U1", "U2", "U3", "U4"),
    omega_min: float = 0.0,
    name: str = "rotor_limits",
    samples: tuple[int, ...] | None = None,
    **kw: object,
) -> LinearRows:
    """Rotor speed limits ``omega_min <= Om_i <= omega_max`` as
    ``omega_min^2 <= M^{-1} U <= omega_max^2`` on the signals ``labels`` (thrust, torques)."""
    Minv = np.linalg.inv(np.asarray(mixing, dtype=float))
    return RotorSpeedLimits(
        name=name, labels=tuple(labels), H=Minv,
        lower=np.full(4, omega_min**2), upper=np.full(4, omega_max**2), samples=samples,
        omega_min=float(omega_min), omega_max=float(omega_max), **kw,
    )


def _line_basis(p0: np.ndarray, p1: np.ndarray, name: str) -> tuple[np.ndarray, np.ndarray]:
    d = np.asarray(p1, dtype=float) - np.asarray(p0, dtype=float)
    L = np.linalg.norm(d)
    if not np.isfinite(L) or L < 1e-9:
        raise ConstraintError(f"group {name!r}: zero-length span from {p0} to {p1}")
    d = d / L
    # two unit normals spanning the plane orthogonal to d
    a = np.eye(3)[int(np.argmin(np.abs(d)))]
    n1 = np.cross(d, a)
    n1 /= np.linalg.norm(n1)
    n2 = np.cross(d, n1)
    return d, np.vstack([n1, n2])


def cable_line(
    p0: Sequence[float],
    p1: Sequence[float],
    samples: tuple[int, ...],
    labels: Sequence[str] = ("x", "y", "z"),
    name: str = "cable",
    **kw: object,
) -> LinearRows:
    """Position on the straight line through ``p0`` and ``p1`` (5.3, 5.4, corrected):
    two plane rows ``n_k . (p - p0) = 0`` with n_1, n_2 orthonormal and orthogonal to the span."""
    p0 = np.asarray(p0, dtype=float)
    _, Nrm = _line_basis(p0, np.asarray(p1, dtype=float), name)
    b = Nrm @ p0
    return LinearRows(name=name, labels=tuple(labels), H=Nrm, lower=b, upper=b,
                      samples=samples, **kw)


def cable_tube(
    p0: Sequence[float],
    p1: Sequence[float],
    tol: float,
    samples: tuple[int, ...],
    labels: Sequence[str] = ("x", "y", "z"),
    facets: int = 8,
    name: str = "cable_tube",
    **kw: object,
) -> LinearRows:
    """Position inside a tube of radius ``tol`` around the line p0 -> p1.

    The round tube is replaced by the inscribed regular polygon with ``facets`` sides
    (``facets/2`` pairs of parallel planes at distance ``tol*cos(pi/facets)``), so every
    point satisfying the rows is inside the true tube.
    """
    if tol <= 0:
        raise ConstraintError(f"group {name!r}: tube tolerance must be > 0, got {tol}")
    if facets < 4 or facets % 2:
        raise ConstraintError(f"group {name!r}: facets must be an even number >= 4")
    p0 = np.asarray(p0, dtype=float)
    _, Nrm = _line_basis(p0, np.asarray(p1, dtype=float), name)
    k = facets // 2
    ang = np.pi * np.arange(k) / k
    H = np.cos(ang)[:, None] * Nrm[0] + np.sin(ang)[:, None] * Nrm[1]
    half = tol * np.cos(np.pi / facets)
    c = H @ p0
    return LinearRows(name=name, labels=tuple(labels), H=H, lower=c - half, upper=c + half,
                      samples=samples, **kw)


def docking(
    sample: int,
    position: Sequence[float],
    attitude: Sequence[float] | None = None,
    position_labels: Sequence[str] = ("x", "y", "z"),
    velocity_labels: Sequence[str] = ("dx", "dy", "dz"),
    attitude_labels: Sequence[str] = ("phi", "theta", "psi"),
    name: str = "docking",
    **kw: object,
) -> LinearRows:
    """Docking at rest (5.6): position = ``position``, velocity = 0 and, if given,
    attitude = ``attitude`` at one sample."""
    labels = [*position_labels, *velocity_labels]
    target = [*np.asarray(position, dtype=float), *np.zeros(len(velocity_labels))]
    if attitude is not None:
        labels += list(attitude_labels)
        target += list(np.asarray(attitude, dtype=float))
    target = np.asarray(target)
    return LinearRows(name=name, labels=tuple(labels), H=np.eye(len(labels)),
                      lower=target, upper=target, samples=(int(sample),), **kw)


def waypoint_hold(
    samples: tuple[int, ...],
    position: Sequence[float],
    attitude: Sequence[float] | None = None,
    tol: float = 0.0,
    position_labels: Sequence[str] = ("x", "y", "z"),
    attitude_labels: Sequence[str] = ("phi", "theta", "psi"),
    name: str = "hold",
    **kw: object,
) -> LinearRows:
    """Waypoint hold (5.1, 5.2): position (and attitude) within ``tol`` of the targets
    over the given samples (``tol = 0``: equality)."""
    labels = list(position_labels)
    target = list(np.asarray(position, dtype=float))
    if attitude is not None:
        labels += list(attitude_labels)
        target += list(np.asarray(attitude, dtype=float))
    target = np.asarray(target)
    return LinearRows(name=name, labels=tuple(labels), H=np.eye(len(labels)),
                      lower=target - tol, upper=target + tol, samples=tuple(samples), **kw)


def group_violation(
    group: ConstraintGroup,
    values: Callable[[str], np.ndarray],
    N: int,
) -> float:
    """Largest violation of ``group`` by a trajectory (0 when it is met), in the units of
    the group's rows (rad/s for :class:`RotorSpeedLimits`).

    ``values(label)`` returns the ``(N,)`` trajectory of a labelled signal (measured or
    predicted). Used to report the plant's actual constraint violations per trial.
    """
    samples = range(N) if group.samples is None else group.samples
    idx = np.asarray(list(samples), dtype=int)
    if idx.size == 0:
        return 0.0
    S = np.stack([np.asarray(values(lab), dtype=float) for lab in group.labels], axis=1)
    if isinstance(group, SignalBounds):
        v = S[idx]
        return float(max(0.0, np.max(v - group.upper), np.max(group.lower - v)))
    if isinstance(group, RotorSpeedLimits):
        sq = S[idx] @ group.H.T
        speed = np.sign(sq) * np.sqrt(np.abs(sq))
        return float(max(0.0, np.max(speed - group.omega_max),
                         np.max(group.omega_min - speed)))
    if isinstance(group, LinearRows):
        v = S[idx] @ group.H.T
        lo = np.broadcast_to(group.lower, v.shape)
        hi = np.broadcast_to(group.upper, v.shape)
        return float(max(0.0, np.max(v - hi), np.max(lo - v)))
    if isinstance(group, InputRate):
        idx = idx[idx < N - 1]
        if idx.size == 0:
            return 0.0
        rate = np.abs(S[idx + 1] - S[idx])
        return float(max(0.0, np.max(rate - group.max_rate)))
    raise ConstraintError(f"group {group.name!r}: unknown constraint type {type(group).__name__}")
