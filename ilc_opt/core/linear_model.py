"""Discrete LTI models given as matrices: ``x+ = A x + B u``, ``y = C x + D u``."""

from __future__ import annotations

from collections.abc import Sequence

import casadi as ca
import numpy as np

from .._validate import as_array
from ..errors import ModelError
from .ltv import LTV
from .model import Model

__all__ = ["LinearModel"]


class LinearModel(Model):
    """A discrete-time LTI model from plain arrays.

    Accepts the output of ``scipy.signal.cont2discrete`` (``LinearModel(*cont2discrete(
    (A, B, C, D), dt))``) or python-control's ``ssdata`` plus ``dt``. 1-D ``B``/``C`` are
    read as a single column/row. ``D`` defaults to zero.

    Parameters
    ----------
    A : (nx, nx), B : (nx, nu), C : (ny, nx), D : (ny, nu) or None
    dt : float
        Sample time [s]; required (``LinearModel(A, B, C, D, dt)`` or ``dt=...``).

    Raises
    ------
    ModelError
        If ``dt`` is not given.
        Sample time [s].

    Examples
    --------
    A sampled double integrator; its Markov parameters are D, CB, CAB, ...:

    >>> from ilc_opt import LinearModel
    >>> m = LinearModel([[1.0, 0.1], [0.0, 1.0]], [[0.005], [0.1]], [[1.0, 0.0]], dt=0.1)
    >>> m.markov(3)[:, 0, 0]
    array([0.   , 0.005, 0.015])
    >>> m.ltv(50).B.shape                             # the LTI system as an LTV stack
    (50, 2, 1)
    """

    def __init__(
        self,
        A: np.ndarray,
        B: np.ndarray,
        C: np.ndarray,
        D: np.ndarray | None = None,
        dt: float | None = None,
        *,
        state_labels: Sequence[str] | None = None,
        input_labels: Sequence[str] | None = None,
        output_labels: Sequence[str] | None = None,
        name: str = "lti",
    ) -> None:
        if dt is None:
            raise ModelError(f"LinearModel {name!r}: dt (the sample time [s]) is required")
        A = np.atleast_2d(np.asarray(A, dtype=float))
        nx = A.shape[0]
        A = as_array("A", A, (nx, nx))
        B = np.asarray(B, dtype=float)
        B = as_array("B", B[:, None] if B.ndim == 1 else B, (nx, None))
        C = np.asarray(C, dtype=float)
        C = as_array("C", C[None, :] if C.ndim == 1 else C, (None, nx))
        nu, ny = B.shape[1], C.shape[0]
        D = np.zeros((ny, nu)) if D is None else np.atleast_2d(np.asarray(D, dtype=float))
        D = as_array("D", D, (ny, nu))
        self.A, self.B, self.C, self.D = A, B, C, D
        x, u = ca.SX.sym("x", nx), ca.SX.sym("u", nu)
        super().__init__(
            x, u, ca.mtimes(ca.DM(A), x) + ca.mtimes(ca.DM(B), u),
            ca.mtimes(ca.DM(C), x) + ca.mtimes(ca.DM(D), u), dt=dt,
            state_labels=state_labels, input_labels=input_labels,
            output_labels=output_labels, name=name,
        )

    def ltv(self, N: int) -> LTV:
        """The LTI system over a horizon of N samples as an :class:`LTV`."""
        return LTV.from_lti(self.A, self.B, self.C, self.D, N, dt=self.dt,
                            state_labels=self.state_labels, input_labels=self.input_labels,
                            output_labels=self.output_labels)

    def markov(self, N: int) -> np.ndarray:
        """Markov parameters ``(N, ny, nu)``: h_0 = D, h_k = C A^{k-1} B."""
        out = np.empty((N, self.C.shape[0], self.B.shape[1]))
        out[0] = self.D
        X = self.B
        for k in range(1, N):
            out[k] = self.C @ X
            X = self.A @ X
        return out
