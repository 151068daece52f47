"""The one registry of QP backends: names, factories, availability, certificates, ranks.

Every backend module states its :class:`~ilc_opt.qp.backends.base.BackendEntry`
(``ENTRY``); :data:`BUILTIN` lists the built-in ones in the order
:func:`available_solvers` reports them, and :data:`BACKENDS` is the registry the solver
front end reads. Everything that depends on the set of backends is derived from it:

* :func:`make_backend` (``solver="<name>"``): the entry's factory, after its availability
  check; an unknown name lists the registered ones;
* :func:`available_solvers`: the registered backends available here (families excepted);
* :meth:`BackendRegistry.auto_order` (``solver="auto"``, the fallback chain): the ranked
  entries by rank, the stage-only ones only for a QP with stage layout, else the
  ``last_resort`` ones;
* :meth:`BackendRegistry.certifying`: the backends whose infeasibility verdict ends the
  chain.

A new built-in backend is one module (its class and its ``ENTRY``) and its entry here
(imported and placed in :data:`BUILTIN`); from outside the package it is one
:func:`register_backend` call.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from typing import Any

from ...errors import SolverError
from .base import Backend, BackendEntry, Certifies
from .clarabel import ENTRY as CLARABEL
from .hpipm import ENTRY as HPIPM
from .osqp import ENTRY as OSQP
from .piqp import ENTRY as PIQP
from .qpsolvers import ENTRY as QPSOLVERS
from .riccati_ipm import ENTRY as RICCATI_IPM

__all__ = [
    "BACKENDS",
    "BUILTIN",
    "BackendRegistry",
    "available_solvers",
    "backend_entry",
    "make_backend",
    "register_backend",
    "unregister_backend",
]

#: the entries of the built-in backends (each module's ``ENTRY``), in the order
#: :func:`available_solvers` lists them
BUILTIN: tuple[BackendEntry, ...] = (RICCATI_IPM, HPIPM, OSQP, CLARABEL, PIQP, QPSOLVERS)


class BackendRegistry:
    """Backends by name, in registration order.

    Parameters
    ----------
    entries : sequence of BackendEntry
        The initial entries, registered in this order.
    """

    def __init__(self, entries: Sequence[BackendEntry] = ()) -> None:
        self._entries: dict[str, BackendEntry] = {}
        for e in entries:
            self.register(e)

    # ------------------------------------------------------------ membership
    def register(self, entry: BackendEntry, *, replace: bool = False) -> BackendEntry:
        """Add ``entry`` (last in the listing order); a registered name is an error unless
        ``replace`` (which keeps its place). Returns ``entry``."""
        if entry.name in self._entries and not replace:
            raise SolverError(f"QP solver {entry.name!r} is already registered",
                              solver=entry.name)
        self._entries[entry.name] = entry
        return entry

    def unregister(self, name: str) -> BackendEntry:
        """Remove and return the entry ``name``."""
        try:
            return self._entries.pop(name.lower())
        except KeyError:
            raise SolverError(f"QP solver {name!r} is not registered", solver=name) from None

    @contextmanager
    def registered(self, entry: BackendEntry) -> Iterator[BackendEntry]:
        """Register ``entry`` for the ``with`` block, then remove it again."""
        self.register(entry)
        try:
            yield entry
        finally:
            self._entries.pop(entry.name, None)

    def __contains__(self, name: object) -> bool:
        return isinstance(name, str) and name.lower() in self._entries

    def __iter__(self) -> Iterator[BackendEntry]:
        return iter(tuple(self._entries.values()))

    def __len__(self) -> int:
        return len(self._entries)

    def get(self, name: str) -> BackendEntry | None:
        """The entry ``name`` (any case), or None."""
        return self._entries.get(name.lower())

    def __getitem__(self, name: str) -> BackendEntry:
        entry = self.get(name)
        if entry is None:
            raise KeyError(name)
        return entry

    def resolve(self, name: str) -> tuple[BackendEntry, str | None] | None:
        """The entry a ``solver=`` name selects and the family variant (``'qpsolvers:daqp'``
        -> the ``qpsolvers`` entry and ``'daqp'``); None for an unknown name (a family
        without a variant, a variant of a single backend)."""
        key = name.lower()
        head, sep, variant = key.partition(":")
        entry = self._entries.get(head)
        if entry is None or entry.family != bool(sep):
            return None
        return entry, (variant if sep else None)

    # ------------------------------------------------------------ derived lists
    def names(self, *, variants: bool = False) -> tuple[str, ...]:
        """The registered names in order; with ``variants`` each family is replaced by its
        installed ``'<family>:<variant>'`` names."""
        if not variants:
            return tuple(self._entries)
        out: list[str] = []
        for e in self:
            out += [e.name] if e.variants is None else [f"{e.name}:{v}" for v in e.variants()]
        return tuple(out)

    def certificate(self, name: str) -> Certifies | None:
        """What the backend a ``solver=`` name selects certifies (None: unknown name)."""
        found = self.resolve(name)
        return None if found is None else found[0].certificate(found[1])

    def available(self) -> tuple[str, ...]:
        """The single (non-family) backends available here, in registration order."""
        return tuple(e.name for e in self if not e.family and e.available)

    def unavailable(self) -> dict[str, str]:
        """Why each unavailable registered backend is unavailable."""
        return {e.name: why for e in self if (why := e.why_unavailable()) is not None}

    def certifying(self) -> frozenset[str]:
        """The backends whose primal-infeasibility verdict is a certificate."""
        return frozenset(e.name for e in self if e.certifies.infeasibility)

    def stage_only(self) -> frozenset[str]:
        """The backends that need a QP with stage layout."""
        return frozenset(e.name for e in self if e.certifies.stage_only)

    def equality_only(self) -> frozenset[str]:
        """The backends that handle equality-constrained QPs only."""
        return frozenset(e.name for e in self if not e.certifies.inequalities)

    def auto_order(self, stage: bool, installed: Sequence[str],
                   inequalities: bool = True) -> list[str]:
        """The ``solver="auto"`` order: the installed ranked backends by rank (ties in
        registration order), the stage-only ones only when ``stage`` (the QP has stage
        layout), the equality-only ones only without ``inequalities`` (rows with
        ``l < u``); when none is installed, the installed ``last_resort`` ones."""
        ranked = sorted((e for e in self if e.rank is not None
                         and (stage or not e.certifies.stage_only)
                         and (not inequalities or e.certifies.inequalities)),
                        key=lambda e: e.rank if e.rank is not None else 0)
        out = [e.name for e in ranked if e.name in installed]
        return out or [e.name for e in self if e.last_resort and e.name in installed]

    # ------------------------------------------------------------ construction
    def _unknown(self, name: str) -> SolverError:
        single = [e.name for e in self if not e.family]
        families = " or ".join(
            f"{e.name}:<name> ({', '.join(e.variants())})" for e in self
            if e.variants is not None)
        return SolverError(f"unknown QP solver {name!r}; choose from auto, {', '.join(single)}"
                           + (f" or {families}" if families else ""), solver=name)

    def make(self, name: str, *, eps_abs: float = 1e-5, eps_rel: float = 1e-5,
             **settings: Any) -> Backend:
        """The backend ``name`` (see :func:`make_backend`)."""
        found = self.resolve(name)
        if found is None:
            raise self._unknown(name)
        entry, variant = found
        if variant is not None:  # a family: its factory checks the variant
            return entry.factory(variant, **settings)
        why = entry.why_unavailable()
        if why is not None:
            raise SolverError(why, solver=name)
        if entry.tolerances:
            return entry.factory(eps_abs=eps_abs, eps_rel=eps_rel, **settings)
        return entry.factory(**settings)


#: the registry of QP backends (:data:`BUILTIN` first; :func:`register_backend` adds more)
BACKENDS = BackendRegistry(BUILTIN)


def register_backend(entry: BackendEntry, *, replace: bool = False) -> BackendEntry:
    """Add a backend to :data:`BACKENDS`: ``solver="<entry.name>"`` builds it, and its rank
    (if any) places it in ``solver="auto"``. Returns ``entry``.

    Examples
    --------
    >>> from ilc_opt.qp.backends import BACKENDS, BackendEntry, Certifies, ClarabelBackend
    >>> entry = BackendEntry("my_clarabel", ClarabelBackend,
    ...                      certifies=Certifies(tolerance=1e-7))
    >>> _ = register_backend(entry)
    >>> "my_clarabel" in BACKENDS
    True
    >>> _ = unregister_backend("my_clarabel")
    """
    return BACKENDS.register(entry, replace=replace)


def unregister_backend(name: str) -> BackendEntry:
    """Remove the backend ``name`` from :data:`BACKENDS` and return its entry."""
    return BACKENDS.unregister(name)


def backend_entry(name: str) -> BackendEntry | None:
    """The registered entry a ``solver=`` name selects (a family's for
    ``'<family>:<variant>'``), or None."""
    found = BACKENDS.resolve(name)
    return None if found is None else found[0]


def available_solvers() -> tuple[str, ...]:
    """Names of the registered backends available here (``riccati_ipm`` when it compiles
    here and compilation is not switched off, ``hpipm`` when its library loads, the
    others when their package is installed), in registration order."""
    return BACKENDS.available()


def make_backend(name: str, *, eps_abs: float = 1e-5, eps_rel: float = 1e-5,
                 **settings: Any) -> Backend:
    """Backend by name: any registered name (``'riccati_ipm'``, ``'hpipm'``, ``'osqp'``,
    ``'clarabel'``, ``'piqp'``, ...) or ``'qpsolvers:<solver>'``.

    ``eps_abs``/``eps_rel`` go to the backends whose entry takes the front end's tolerances
    (OSQP; the interior-point solvers keep their own); ``settings`` go to the backend's
    constructor.

    Raises
    ------
    SolverError
        For an unknown name (the message lists the registered ones) or an unavailable
        backend (the message is its entry's reason).
    """
    return BACKENDS.make(name, eps_abs=eps_abs, eps_rel=eps_rel, **settings)
