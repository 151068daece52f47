"""The learning-law interface.

A learning law computes the next trial's input from the current input ``u`` ``(N, nu)``,
the measured tracking error ``e = r - y`` ``(N, ny)`` (zero on untracked entries), the
reference (its mask is the point-to-point selection) and, for model-based laws, the LTV
linearisation of the trial (``ltv``). Laws are small objects with one job; they keep no
state between trials unless documented (e.g. the PID-type sum).
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .._html import html_table
from ..core.ltv import LTV
from ..core.reference import Reference
from ..qp.introspect import QPIntrospection
from ..qp.solvers import SolveRecord

__all__ = ["LearningLaw", "LawUpdate"]


@dataclass
class LawUpdate:
    """Result of one learning update.

    Attributes
    ----------
    u_next : (N, nu) array
        The input of the next trial.
    info : dict
        Law-specific diagnostics (e.g. the gradient law's ``beta``): numbers, strings,
        lists or numeric arrays (the result store keeps them as such).
    solve : SolveRecord or None
        The QP solve that produced the update (constrained laws).
    e_pred : (N, ny) array or None
        Predicted error of the next trial, ``e - (C dx + D du)`` (model-based laws).
    y_pred : (N, ny) array or None
        Predicted output of the next trial, ``y + C dx + D du``.
    signals_pred : dict of label to (N,) array
        Predicted next-trial trajectory of every signal a constraint group uses.
    violation_pred : dict of group name to float
        Predicted violation of each constraint group on the next trial, in the group's
        own units (rad/s for rotor-speed limits).
    active_rows : dict of group name to int
        Number of rows of each group at a bound in the solution.
    relaxed : tuple of str
        Hard groups that could not be met from the current trial and were relaxed to exact
        penalties for this update (a recovery step).
    introspection : QPIntrospection or None
        The solution of a QP update in full: ``du``, the predicted ``dx``, the slacks, per
        group the active rows (sample indices) and multipliers, the KKT residuals
        (:mod:`ilc_opt.qp.introspect`).
    warnings : list of str
        What looks wrong with this update (one line each; see
        :mod:`ilc_opt.qp.introspect` for the rules).
    """

    u_next: np.ndarray
    info: dict[str, Any] = field(default_factory=dict)
    solve: SolveRecord | None = None
    e_pred: np.ndarray | None = None
    y_pred: np.ndarray | None = None
    signals_pred: dict[str, np.ndarray] = field(default_factory=dict)
    violation_pred: dict[str, float] = field(default_factory=dict)
    active_rows: dict[str, int] = field(default_factory=dict)
    relaxed: tuple[str, ...] = ()
    introspection: QPIntrospection | None = None
    warnings: list[str] = field(default_factory=list)

    def __repr__(self) -> str:
        N, nu = np.shape(self.u_next)
        parts = [f"u_next ({N}, {nu})"]
        if self.solve is not None:
            parts.append(f"{self.solve.solver} {self.solve.status} "
                         f"{self.solve.iterations} it")
        if self.active_rows:
            parts.append("active " + ", ".join(f"{k} {v}" for k, v in self.active_rows.items()))
        if self.relaxed:
            parts.append(f"relaxed {list(self.relaxed)}")
        if self.warnings:
            parts.append(f"{len(self.warnings)} warning(s)")
        return f"LawUpdate({'; '.join(parts)})"

    def _repr_html_(self) -> str:
        """The short repr over a table of the constraint groups: active rows and the
        predicted violation of the next trial (group units), relaxed or not (notebook
        display)."""
        groups = list(dict.fromkeys([*self.active_rows, *self.violation_pred]))
        rows = [{"group": g, "active rows": self.active_rows.get(g),
                 "predicted violation": self.violation_pred.get(g),
                 "relaxed": "yes" if g in self.relaxed else ""} for g in groups]
        return html_table(rows, repr(self),
                          columns=("group", "active rows", "predicted violation", "relaxed"))


class LearningLaw(ABC):
    """Base class of all learning laws."""

    #: short name used in tables and result files
    name: str = "law"
    #: whether the runner must linearise the model along the trial before ``update``
    needs_model: bool = True
    #: whether ``update`` takes ``guard=`` (trust region and back-off, :mod:`ilc_opt.core.safety`)
    accepts_guard: bool = False

    @abstractmethod
    def update(
        self,
        u: np.ndarray,
        e: np.ndarray,
        reference: Reference,
        ltv: LTV | None = None,
    ) -> LawUpdate:
        """Return the input for the next trial."""

    def reset(self) -> None:  # noqa: B027 - optional hook
        """Forget any state carried between trials (default: none)."""
