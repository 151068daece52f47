"""QP solver backends, one module each, behind one interface (:class:`Backend`,
:class:`Solution`) and in one registry (:data:`BACKENDS`, :mod:`.registry`): the compiled
Riccati interior point (the default), HPIPM, OSQP, Clarabel, PIQP and any solver of
``qpsolvers``.

Each backend module states its :class:`BackendEntry` (name, factory, availability check,
:class:`Certifies`, rank in ``solver="auto"``); the solver front end
(:mod:`ilc_opt.qp.solvers`) derives its orders and fallbacks from the registry.
"""

from __future__ import annotations

from .base import (
    Backend,
    BackendEntry,
    Certifies,
    QPData,
    Solution,
    always_available,
    needs_module,
    split_rows,
)
from .clarabel import ClarabelBackend
from .hpipm import HPIPMBackend
from .osqp import OSQPBackend
from .piqp import PIQPBackend
from .qpsolvers import QpsolversBackend, qpsolvers_installed
from .registry import (
    BACKENDS,
    BUILTIN,
    BackendRegistry,
    available_solvers,
    backend_entry,
    make_backend,
    register_backend,
    unregister_backend,
)
from .riccati_ipm import RiccatiIpmBackend

__all__ = [
    "BACKENDS",
    "BUILTIN",
    "Backend",
    "BackendEntry",
    "BackendRegistry",
    "Certifies",
    "ClarabelBackend",
    "HPIPMBackend",
    "OSQPBackend",
    "PIQPBackend",
    "QPData",
    "QpsolversBackend",
    "RiccatiIpmBackend",
    "Solution",
    "always_available",
    "available_solvers",
    "backend_entry",
    "make_backend",
    "needs_module",
    "qpsolvers_installed",
    "register_backend",
    "split_rows",
    "unregister_backend",
]
