"""Constraint groups of quadrotor flights: rotor-speed limits, conductor line, plane and tube,
docking at rest and waypoint holds, built from the generic groups of
:mod:`ilc_opt.core.constraints` on the quadrotor's labels (NED position ``x, y, z`` [m],
velocity ``dx, dy, dz`` [m/s], attitude ``phi, theta, psi`` [rad], total wrench
``U1..U4``)."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from ...core.constraints import LinearRows
from ...errors import ConstraintError
from .vehicle import QuadrotorParams

__all__ = [
    "RotorSpeedLimits",
    "rotor_speed_limits",
    "cable_line",
    "cable_tube",
    "cable_plane",
    "docking",
    "waypoint_hold",
]


@dataclass(frozen=True)
class RotorSpeedLimits(LinearRows):
    """Rotor-speed limits as linear rows on squared speeds (see :func:`rotor_speed_limits`);
    violations of a trajectory are reported in rad/s (:meth:`violation`)."""

    omega_min: float = 0.0
    omega_max: float = np.inf

    def violation(self, S: np.ndarray, idx: np.ndarray) -> float:
        """Largest rotor-speed excess [rad/s]: the speeds ``sign(q) sqrt|q|`` of the squared
        speeds ``q = H U_t`` against ``[omega_min, omega_max]``."""
        speed = self.to_group_units(S[idx] @ self.H.T)
        return float(max(0.0, np.max(speed - self.omega_max), np.max(self.omega_min - speed)))

    def to_group_units(self, rows: np.ndarray) -> np.ndarray:
        """Squared rotor speeds -> signed rotor speeds [rad/s]."""
        rows = np.asarray(rows, dtype=float)
        return np.sign(rows) * np.sqrt(np.abs(rows))

    def from_group_units(self, values: np.ndarray) -> np.ndarray:
        """Signed rotor speeds [rad/s] -> squared speeds."""
        values = np.asarray(values, dtype=float)
        return np.sign(values) * values**2


def rotor_speed_limits(
    mixing: np.ndarray | QuadrotorParams,
    omega_max: float | None = None,
    labels: Sequence[str] = ("U1", "U2", "U3", "U4"),
    omega_min: float | None = None,
    name: str = "rotor_limits",
    samples: tuple[int, ...] | None = None,
    **kw: Any,
) -> LinearRows:
    """Rotor speed limits ``omega_min <= Om_i <= omega_max`` as
    ``omega_min^2 <= M^{-1} U <= omega_max^2`` on the signals ``labels`` (thrust, torques).

    ``mixing`` is the allocation ``U = M Om^2`` of any rotor geometry (the rows are
    ``M^{-1}``, one per rotor in the vehicle's numbering), or a :class:`QuadrotorParams`
    whose :meth:`~QuadrotorParams.mixing` ('+', 'x' or its own allocation) and rotor limits
    are used (``omega_max``, ``omega_min`` then default to the vehicle's).
    """
    if isinstance(mixing, QuadrotorParams):
        omega_max = mixing.omega_max if omega_max is None else omega_max
        omega_min = mixing.omega_min if omega_min is None else omega_min
        mixing = mixing.mixing()
    if omega_max is None:
        raise ConstraintError(f"group {name!r}: give omega_max with a mixing matrix")
    omega_min = 0.0 if omega_min is None else omega_min
    M = np.asarray(mixing, dtype=float)
    if M.shape != (4, 4) or len(labels) != 4:
        raise ConstraintError(f"group {name!r}: expected a (4, 4) mixing matrix on four "
                              f"labels, got {M.shape} on {tuple(labels)}")
    Minv = np.linalg.inv(M)
    return RotorSpeedLimits(
        name=name, labels=tuple(labels), H=Minv,
        lower=np.full(4, omega_min**2), upper=np.full(4, omega_max**2), samples=samples,
        omega_min=float(omega_min), omega_max=float(omega_max), unit="rad/s", **kw,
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
    p0: Sequence[float] | np.ndarray,
    p1: Sequence[float] | np.ndarray,
    samples: tuple[int, ...],
    labels: Sequence[str] = ("x", "y", "z"),
    name: str = "cable",
    **kw: Any,
) -> LinearRows:
    """Position on the straight line through ``p0`` and ``p1`` (5.3, 5.4, corrected):
    two plane rows ``n_k . (p - p0) = 0`` with n_1, n_2 orthonormal and orthogonal to the span."""
    p0 = np.asarray(p0, dtype=float)
    _, Nrm = _line_basis(p0, np.asarray(p1, dtype=float), name)
    b = Nrm @ p0
    return LinearRows(name=name, labels=tuple(labels), H=Nrm, lower=b, upper=b,
                      samples=samples, unit="m", **kw)


def cable_tube(
    p0: Sequence[float] | np.ndarray,
    p1: Sequence[float] | np.ndarray,
    tol: float,
    samples: tuple[int, ...],
    labels: Sequence[str] = ("x", "y", "z"),
    facets: int = 8,
    name: str = "cable_tube",
    **kw: Any,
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
                      samples=samples, unit="m", **kw)


def cable_plane(
    p0: Sequence[float] | np.ndarray,
    p1: Sequence[float] | np.ndarray,
    tol: float,
    samples: tuple[int, ...],
    labels: Sequence[str] = ("x", "y", "z"),
    normal: Sequence[float] | np.ndarray | None = None,
    name: str = "cable_plane",
    **kw: Any,
) -> LinearRows:
    """Position within ``tol`` of a plane that contains the line p0 -> p1 (5.3, corrected):
    one row ``|n . (p - p0)| <= tol``, so the row value minus ``n . p0`` is the signed
    distance to the plane. ``normal`` (orthogonal to the span) picks the plane; by default
    the vertical plane through the line, ``n = (-d_y, d_x, 0) / |(d_x, d_y)|`` for the span
    direction ``d`` (NED; undefined for a vertical span). ``tol = 0``: on the plane."""
    p0 = np.asarray(p0, dtype=float)
    d, _ = _line_basis(p0, np.asarray(p1, dtype=float), name)
    if tol < 0 or not np.isfinite(tol):
        raise ConstraintError(f"group {name!r}: plane tolerance must be finite and >= 0, "
                              f"got {tol}")
    if normal is None:
        h = np.hypot(d[0], d[1])
        if h < 1e-9:
            raise ConstraintError(f"group {name!r}: a vertical span has no vertical plane; "
                                  "give the plane's normal")
        n = np.array([-d[1], d[0], 0.0]) / h
    else:
        n = np.asarray(normal, dtype=float)
        if n.shape != (3,) or not np.all(np.isfinite(n)) or np.linalg.norm(n) < 1e-9:
            raise ConstraintError(f"group {name!r}: normal must be a non-zero 3-vector")
        n = n / np.linalg.norm(n)
        if abs(n @ d) > 1e-9:
            raise ConstraintError(f"group {name!r}: normal {n.tolist()} is not orthogonal to "
                                  "the span (the plane must contain the line)")
    c = float(n @ p0)
    return LinearRows(name=name, labels=tuple(labels), H=n[None, :], lower=np.array([c - tol]),
                      upper=np.array([c + tol]), samples=samples, unit="m", **kw)


def docking(
    sample: int,
    position: Sequence[float] | np.ndarray,
    attitude: Sequence[float] | np.ndarray | None = None,
    position_labels: Sequence[str] = ("x", "y", "z"),
    velocity_labels: Sequence[str] = ("dx", "dy", "dz"),
    attitude_labels: Sequence[str] = ("phi", "theta", "psi"),
    name: str = "docking",
    **kw: Any,
) -> LinearRows:
    """Docking at rest (5.6): position = ``position``, velocity = 0 and, if given,
    attitude = ``attitude`` at one sample."""
    labels = [*position_labels, *velocity_labels]
    target: list[float] | np.ndarray
    target = [*np.asarray(position, dtype=float), *np.zeros(len(velocity_labels))]
    if attitude is not None:
        labels += list(attitude_labels)
        target += list(np.asarray(attitude, dtype=float))
    target = np.asarray(target)
    unit = _units(labels)
    return LinearRows(name=name, labels=tuple(labels), H=np.eye(len(labels)),
                      lower=target, upper=target, samples=(int(sample),), unit=unit, **kw)


def waypoint_hold(
    samples: tuple[int, ...],
    position: Sequence[float] | np.ndarray,
    attitude: Sequence[float] | np.ndarray | None = None,
    tol: float = 0.0,
    position_labels: Sequence[str] = ("x", "y", "z"),
    attitude_labels: Sequence[str] = ("phi", "theta", "psi"),
    name: str = "hold",
    **kw: Any,
) -> LinearRows:
    """Waypoint hold (5.1, 5.2): position (and attitude) within ``tol`` of the targets
    over the given samples (``tol = 0``: equality)."""
    labels = list(position_labels)
    target: list[float] | np.ndarray = list(np.asarray(position, dtype=float))
    if attitude is not None:
        labels += list(attitude_labels)
        target += list(np.asarray(attitude, dtype=float))
    target = np.asarray(target)
    unit = _units(labels)
    return LinearRows(name=name, labels=tuple(labels), H=np.eye(len(labels)),
                      lower=target - tol, upper=target + tol, samples=tuple(samples),
                      unit=unit, **kw)


_UNITS = {"x": "m", "y": "m", "z": "m", "dx": "m/s", "dy": "m/s", "dz": "m/s",
          "phi": "rad", "theta": "rad", "psi": "rad"}


def _units(labels: Sequence[str]) -> str:
    """The distinct units of quadrotor state labels, in order (``"m, rad"``)."""
    return ", ".join(dict.fromkeys(_UNITS.get(lab, "?") for lab in labels))


