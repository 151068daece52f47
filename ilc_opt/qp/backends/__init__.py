"""QP solver backends, one module each, behind one interface (:class:`Backend`,
:class:`Solution`): the compiled Riccati interior point, HPIPM, OSQP, Clarabel, PIQP and any
solver of ``qpsolvers``."""

from __future__ import annotations

import importlib.util
from typing import Any

from ...errors import SolverError
from .base import Backend, QPData, Solution, split_rows
from .clarabel import ClarabelBackend
from .hpipm import HPIPMBackend
from .osqp import OSQPBackend
from .piqp import PIQPBackend
from .qpsolvers import QpsolversBackend, qpsolvers_installed
from .riccati_ipm import RiccatiIpmBackend

__all__ = [
    "Backend",
    "ClarabelBackend",
    "HPIPMBackend",
    "OSQPBackend",
    "PIQPBackend",
    "QPData",
    "QpsolversBackend",
    "RiccatiIpmBackend",
    "Solution",
    "available_solvers",
    "make_backend",
    "qpsolvers_installed",
    "split_rows",
]

_NATIVE = ("riccati_ipm", "hpipm", "osqp", "clarabel", "piqp")


def available_solvers() -> tuple[str, ...]:
    """Names of the installed native backends (``riccati_ipm`` when it compiles here and
    compilation is not switched off, ``hpipm`` when its library loads)."""
    from ..hpipm_lib import hpipm_available
    from ..riccati_ipm import ripm_available

    out = ["riccati_ipm"] if ripm_available() else []
    out += ["hpipm"] if hpipm_available() else []
    out += [n for n in ("osqp", "clarabel", "piqp") if importlib.util.find_spec(n) is not None]
    return tuple(out)


def make_backend(name: str, *, eps_abs: float = 1e-5, eps_rel: float = 1e-5,
                 **settings: Any) -> Backend:
    """Backend by name: 'riccati_ipm', 'hpipm', 'osqp', 'clarabel', 'piqp' or
    'qpsolvers:<solver>'.

    ``eps_abs``/``eps_rel`` are OSQP's tolerances (the interior-point solvers keep their
    own); ``settings`` go to the backend's constructor."""
    key = name.lower()
    if key.startswith("qpsolvers:"):
        return QpsolversBackend(key.split(":", 1)[1], **settings)
    if key not in _NATIVE:
        raise SolverError(f"unknown QP solver {name!r}; choose from auto, {', '.join(_NATIVE)} "
                          f"or qpsolvers:<name> ({', '.join(qpsolvers_installed())})",
                          solver=name)
    if key == "riccati_ipm":
        from ..riccati_ipm import ripm_available

        if not ripm_available():
            raise SolverError("QP solver 'riccati_ipm' needs a C compiler (and "
                              "ILC_OPT_CODEGEN not 0)", solver=name)
        return RiccatiIpmBackend(**settings)
    if key == "hpipm":
        from ..hpipm_lib import load

        load()  # a clear error now if the library is missing
        return HPIPMBackend(**settings)
    if importlib.util.find_spec(key) is None:
        raise SolverError(f"QP solver {name!r} is not installed", solver=name)
    if key == "osqp":
        return OSQPBackend(eps_abs=eps_abs, eps_rel=eps_rel, **settings)
    if key == "clarabel":
        return ClarabelBackend(**settings)
    return PIQPBackend(**settings)
