"""What the Riccati interior points share: the QP mapped onto stage buffers once per
pattern (:class:`~ilc_opt.qp.ocp_layout.OcpLayout`), refilled per solve, and the solution
mapped back."""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from ...errors import SolverError
from ..ocp_data import OcpBuffers
from ..ocp_layout import OcpLayout
from .base import QPData, Solution, finite_or_none

__all__ = ["StageBackend", "stationarity_scale"]


def stationarity_scale(qp: QPData) -> float:
    """``max(1, ||q||_inf, max |P_ij|)``: the stationarity residual's tolerance is the
    tolerance times this (the solvers' residuals are absolute; a fixed 1e-10 could not be
    reached on QPs with ``|q| ~ 70``)."""
    return max(1.0, float(np.abs(qp.q).max(initial=0.0)),
               float(np.abs(qp.P.data).max(initial=0.0)))


class StageBackend:
    """Base of the backends on stage buffers: ``setup`` builds the layout and the buffers
    (:meth:`_new_ocp`), ``update`` refills them for the same pattern; a subclass solves
    (:meth:`_run`) and is told of every fill (:meth:`_filled`)."""

    name = "stage"

    def __init__(self) -> None:
        self._layout: OcpLayout | None = None
        self._ocp: Any = None
        self._pattern: object = None
        self._qp: Any = None

    @property
    def is_setup(self) -> bool:
        return self._layout is not None

    def _new_ocp(self, layout: OcpLayout) -> OcpBuffers:
        return layout.new_ocp()

    def _filled(self, qp: QPData, new: bool) -> None:
        """Called after each fill (``new``: by ``setup``)."""

    def _run(self) -> tuple[int, str, int, dict[str, Any]]:
        """Solve the filled buffers: (code, status text, iterations, info); code 0 is
        solved, 1 the iteration cap (its iterate is still returned)."""
        raise NotImplementedError

    def setup(self, qp: QPData) -> float:
        t0 = time.perf_counter()
        self._layout = None
        layout = OcpLayout(qp)
        ocp = self._new_ocp(layout)
        layout.fill(ocp, qp)
        self._layout, self._ocp, self._pattern, self._qp = layout, ocp, qp.pattern, qp
        self._filled(qp, True)
        return time.perf_counter() - t0

    def update(self, qp: QPData) -> float:
        if self._layout is None or self._pattern is not qp.pattern:
            raise SolverError(f"{self.name} backend: update() needs setup() on the same "
                              "pattern first", solver=self.name)
        t0 = time.perf_counter()
        self._layout.fill(self._ocp, qp)
        self._qp = qp
        self._filled(qp, False)
        return time.perf_counter() - t0

    def solve(self) -> Solution:
        if self._layout is None:
            raise SolverError(f"{self.name} backend: solve() before setup()", solver=self.name)
        t0 = time.perf_counter()
        code, status, it, info = self._run()
        x, y = self._layout.extract(self._ocp, self._qp)
        dt = time.perf_counter() - t0
        solved = code == 0
        info["augmented_states"] = int(self._layout.nw.sum())
        return Solution(finite_or_none(x) if solved or code == 1 else None, finite_or_none(y),
                        status, it, dt, solved, False, info)
