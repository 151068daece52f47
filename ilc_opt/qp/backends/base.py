"""What every QP backend shares: the problem it reads, the solution it returns, row splits.

All backends solve the OSQP-form problem

    minimise 1/2 z'Pz + q'z   subject to   l <= A z <= u,

with ``P`` the upper triangle (CSC), and return a :class:`Solution` whose dual ``y`` follows
OSQP's convention: ``P z + q + A'y = 0`` at the optimum, ``y_i >= 0`` when row i is at its
upper bound, ``y_i <= 0`` at its lower bound, ``y_i = 0`` when inactive (equality rows any
sign). Backends whose solver uses another form convert their multipliers to this one.

Each backend module also states what the registry (:mod:`ilc_opt.qp.backends.registry`)
needs to know about it in a :class:`BackendEntry`: its name, how to build it, when it is
unavailable and why, what its answers certify (:class:`Certifies`) and its rank in
``solver="auto"``.
"""

from __future__ import annotations

import importlib.util
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any, Literal, Protocol

import numpy as np
import scipy.sparse as sp

from ...errors import ValueRangeError

__all__ = [
    "Backend",
    "BackendEntry",
    "Certifies",
    "QPData",
    "Solution",
    "always_available",
    "finite_or_none",
    "needs_module",
    "split_rows",
]


class QPData(Protocol):
    """What a backend needs: P (upper CSC), q, A (CSC), l, u and a pattern token.

    A stage-ordered QP (:class:`~ilc_opt.qp.builder.NormOptimalQP`) also has ``N``, ``nx``
    and ``nu``, which the HPIPM backend uses to map it onto stages."""

    P: sp.csc_matrix
    q: np.ndarray
    A: sp.csc_matrix
    l: np.ndarray
    u: np.ndarray
    pattern: object


@dataclass
class Solution:
    """What a backend's :meth:`Backend.solve` returns.

    Attributes
    ----------
    x : ndarray or None
        Primal solution (None when the solver produced none or a non-finite one).
    y : ndarray or None
        Row multipliers in OSQP's sign convention (see the module docstring).
    status : str
        The solver's own status text.
    iterations : int
    solve_time : float
        Wall-clock seconds of the solve call(s), measured here.
    solved : bool
        The solver claims success (the caller still checks the KKT residuals).
    infeasible : bool
        The solver claims primal infeasibility.
    info : dict
        Backend-specific details (e.g. OSQP's polish status, HPIPM's own residuals).
    """

    x: np.ndarray | None
    y: np.ndarray | None
    status: str
    iterations: int = 0
    solve_time: float = 0.0
    solved: bool = False
    infeasible: bool = False
    info: dict[str, Any] = field(default_factory=dict)


class Backend(Protocol):
    """Common interface of the solver backends.

    ``setup`` prepares a new pattern, ``update`` refills the values of the same pattern
    (backends without a persistent state simply set up again); both return seconds."""

    name: str

    def setup(self, qp: QPData) -> float: ...

    def update(self, qp: QPData) -> float: ...

    def solve(self) -> Solution: ...


def split_rows(l: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Row indices of ``l <= Az <= u`` that are equalities, finite upper bounds (non-equality)
    and finite lower bounds (non-equality); a two-sided row is in both of the last two."""
    fl, fu = np.isfinite(l), np.isfinite(u)
    eq_m = fl & fu & (l == u)
    return np.flatnonzero(eq_m), np.flatnonzero(fu & ~eq_m), np.flatnonzero(fl & ~eq_m)


def finite_or_none(x: object) -> np.ndarray | None:
    """``x`` as a float array, or None if missing or not finite."""
    if x is None:
        return None
    a = np.array(x, dtype=float)
    return a if a.size == 0 or np.all(np.isfinite(a)) else None


@dataclass(frozen=True)
class Certifies:
    """What a backend's answers certify; the conformance suite
    (``tests/qp/backends/test_backends_conformance.py``) holds every registered backend to it.

    Every answer is in any case accepted only after :class:`~ilc_opt.qp.solvers.QPSolver`
    has checked its scaled KKT residuals (:mod:`ilc_opt.qp.kkt`), whatever status the
    backend reported; this record says what else the backend's word is worth.

    Attributes
    ----------
    structure : {'general', 'stage'}
        ``'general'``: any QP of the OSQP form; ``'stage'``: only a QP with stage layout
        (``N``, ``nx``, ``nu``, :func:`~ilc_opt.qp.solvers.has_stage_layout`) whose rows
        :class:`~ilc_opt.qp.ocp_layout.OcpLayout` maps onto stages (the stage-structured
        OCP form). A ``'stage'`` backend is not in the ``solver="auto"`` order of a QP
        without that layout.
    inequalities : bool
        Handles inequality rows (boxes and general rows); False: equality-constrained QPs
        only (not in the ``solver="auto"`` order of a QP with inequality rows).
    infeasibility : bool
        A reported primal infeasibility is a certificate: the fallback chain stops there
        and the QP is declared infeasible (the interior points with a certificate).
    accepted : bool
        Its answers at default settings pass the front end's KKT acceptance (which needs
        the multipliers ``y``) on small well-conditioned QPs. False for a backend whose
        "solved" is coarser (qpsolvers' OSQP at its own 1e-3 tolerances): it is then
        rejected with the reason in the record and the chain falls back.
    tolerance : float
        Accuracy at default settings on a small well-conditioned QP:
        ``||x - x*||_inf <= tolerance * (1 + ||x*||_inf)``.
    """

    structure: Literal["general", "stage"] = "general"
    inequalities: bool = True
    infeasibility: bool = False
    accepted: bool = True
    tolerance: float = 1e-6

    @property
    def stage_only(self) -> bool:
        """Whether only QPs with stage layout are handled."""
        return self.structure == "stage"


def always_available() -> str | None:
    """The availability check of a backend that needs nothing installed: None."""
    return None


def needs_module(module: str, name: str | None = None) -> Callable[[], str | None]:
    """An availability check: None when ``module`` is importable, else the reason
    ``"QP solver '<name>' is not installed"`` (``name`` defaults to ``module``)."""

    def check() -> str | None:
        if importlib.util.find_spec(module) is not None:
            return None
        return f"QP solver {name or module!r} is not installed"

    check.__doc__ = f"None when {module!r} is importable, else why not."
    return check


@dataclass(frozen=True)
class BackendEntry:
    """A backend as the registry knows it.

    Attributes
    ----------
    name : str
        The ``solver=`` name (lower case, no ``':'``); for a family (``variants``) the
        prefix of ``'<name>:<variant>'``.
    factory : callable
        Builds the backend: ``factory(**settings)``; with ``tolerances`` also
        ``eps_abs=``, ``eps_rel=`` (the front end's); for a family
        ``factory(variant, **settings)``.
    unavailable : callable
        ``unavailable()`` is None when the backend can be built here, else the reason it
        cannot (the message of the :class:`~ilc_opt.errors.SolverError` that
        ``make_backend`` raises); never raises.
    certifies : Certifies
        What its answers certify (problem structure, inequality rows, infeasibility
        certificate, tolerance).
    rank : int or None
        Position in ``solver="auto"`` (lower first; ties in registration order); None:
        only when named.
    last_resort : bool
        In ``solver="auto"`` only when no ranked backend is available.
    tolerances : bool
        The factory takes the front end's ``eps_abs``/``eps_rel`` (OSQP).
    variants : callable or None
        For a family of backends reached as ``'<name>:<variant>'`` (the ``qpsolvers``
        solvers): ``variants()`` lists the installed variants. A family is not in
        :func:`~ilc_opt.qp.backends.available_solvers` nor in ``solver="auto"``.
    variant_certifies : mapping
        A family's certificates of particular variants (the others have ``certifies``).
    """

    name: str
    factory: Callable[..., Backend]
    unavailable: Callable[[], str | None] = always_available
    certifies: Certifies = field(default_factory=Certifies)
    rank: int | None = None
    last_resort: bool = False
    tolerances: bool = False
    variants: Callable[[], tuple[str, ...]] | None = None
    variant_certifies: Mapping[str, Certifies] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if not self.name or self.name != self.name.lower() or ":" in self.name:
            raise ValueRangeError(f"backend name {self.name!r}: lower case, non-empty, no ':'")

    @property
    def family(self) -> bool:
        """Whether the entry is a family ``'<name>:<variant>'``."""
        return self.variants is not None

    def certificate(self, variant: str | None = None) -> Certifies:
        """What the backend (a family's ``variant``) certifies."""
        if variant is None:
            return self.certifies
        return self.variant_certifies.get(variant.lower(), self.certifies)

    def why_unavailable(self) -> str | None:
        """None when available, else the reason (the ``unavailable`` check)."""
        return self.unavailable()

    @property
    def available(self) -> bool:
        """Whether the backend can be built here."""
        return self.unavailable() is None
