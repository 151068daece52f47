"""Prediction residuals of a model along measured trials, with their exact parameter
sensitivities (CasADi forward mode).

With measured states the trial is cut into segments of ``K`` samples starting at the
measured states ``x_s``, ``s = 0, K, 2K, ...``; each is simulated with the applied inputs,
``x^_{s} = x_s``, ``x^_{t+1} = F(x^_t, u_t, w_t, p)``, and the residuals are::

    r_t = [ x^_{t+1} - x_{t+1} ;  s(x^_t, u_t, w_t, p) - s_t ],     t = s .. s + K - 1,

(``s``: the measured auxiliary signals). Without measured states the whole trial is one
segment from the model's initial state and the residuals are the outputs' and signals',
``r_t = [h(x^_t, u_t, w_t, p) - y_t ; s(x^_t, ...) - s_t]``. ``K = 1`` is the one-step
(equation-error) residual, ``K = N`` the output (simulation) error. The Jacobian
``dr/dp`` is CasADi's forward-mode sensitivity of the segment map, one call per trial
(O(N) work per parameter, no finite differences), compiled to C like the model's own trial
functions (:func:`ilc_opt._codegen.use_codegen`).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import casadi as ca
import numpy as np

from .._codegen import compiled, use_codegen
from .._validate import as_array
from ..core.model import Model
from ..errors import ShapeError

__all__ = ["FitTrial", "fit_trial", "TrialResiduals", "ResidualModel"]


@dataclass(frozen=True)
class FitTrial:
    """One flown trial as a fit sees it: the applied input ``u`` (N, nu), the model's
    exogenous input ``w`` (N, nw), its initial state ``x0``, the measured outputs ``y``,
    states ``x`` (N+1, nx) when measured, and the measured auxiliary signals ``signals``
    (N, ns) with the labels of their measured columns ``measured_signals``."""

    u: np.ndarray
    w: np.ndarray
    x0: np.ndarray
    y: np.ndarray
    x: np.ndarray | None = None
    signals: np.ndarray | None = None
    measured_signals: tuple[str, ...] = ()


def fit_trial(model: Model, u: np.ndarray, y: np.ndarray, *, x0: np.ndarray,
              w: np.ndarray | None = None, x: np.ndarray | None = None,
              signals: np.ndarray | None = None,
              measured_signals: Sequence[str] = ()) -> FitTrial:
    """A checked :class:`FitTrial`: the applied input ``u`` (N, nu), measured outputs
    ``y`` (N, ny), the model's initial state ``x0``; ``w`` is the *model's* exogenous input
    (what the learner knows, e.g. the controller reference), never the plant's own
    disturbances (a real vehicle does not report its gusts); measured states ``x``
    (N+1, nx) or (N, nx) and auxiliary ``signals`` (N, ns) with the labels of the measured
    columns, when there are any."""
    U = as_array("fit trial: u", u, (None, model.nu))
    N = U.shape[0]
    X = None
    if x is not None:
        X = np.asarray(x, dtype=float)
        if X.shape == (N, model.nx):  # x_N not reported: the last sample has no residual
            X = np.vstack([X, np.full((1, model.nx), np.nan)])
        if X.shape != (N + 1, model.nx):
            raise ShapeError(f"fit trial: states have shape {X.shape}, expected "
                             f"({N + 1}, {model.nx})")
    sig, names = None, tuple(measured_signals)
    if names:
        unknown = [s for s in names if s not in model.signal_labels]
        if unknown:
            raise ShapeError(f"fit trial: measured signals {unknown} are not the model's "
                             f"{list(model.signal_labels)}")
        sig = as_array("fit trial: signals", signals, (N, len(model.signal_labels)),
                       finite=False)
    return FitTrial(u=U, w=model.exog(w, N), x0=as_array("fit trial: x0", x0, (model.nx,)),
                    y=as_array("fit trial: y", y, (N, model.ny), finite=False),
                    x=X, signals=sig, measured_signals=names)


@dataclass(frozen=True)
class TrialResiduals:
    """Residuals ``r`` (T, nc) of one trial's ``T`` residual samples in ``nc`` channels
    (NaN where the measurement is missing) and their sensitivities ``J`` (T, nc, np)."""

    r: np.ndarray
    J: np.ndarray


class ResidualModel:
    """The residual map of :mod:`ilc_opt.estimation.residuals` for one model, segment
    length and channel set; evaluates residuals and sensitivities of trials."""

    def __init__(self, model: Model, *, states: bool, signals: Sequence[str], segment: int):
        self.model = model
        self.states = bool(states)
        self.segment = int(segment)
        self.signal_idx = [model.signal_labels.index(s) for s in signals]
        first = model.state_labels if states else model.output_labels
        self.channels: tuple[str, ...] = (*first, *(model.signal_labels[i]
                                                    for i in self.signal_idx))
        self._funs: dict[int, ca.Function] = {}
        self._maps: dict[tuple[int, int], ca.Function] = {}

    def _segment_function(self, K: int) -> ca.Function:
        """``(x_s, U (nu, K), W (nw, K), p) -> (pred (nc, K), d vec(pred) / dp)`` (cached)."""
        if K not in self._funs:
            self._funs[K] = self._one_step() if K == 1 else self._shooting(K)
        return self._funs[K]

    def _one_step(self) -> ca.Function:
        """The one-step segment from the model's own SX expressions."""
        m = self.model
        step = [m.x_next if self.states else m.y]
        if self.signal_idx:
            step.append(m.signal_expr[self.signal_idx])
        pred = ca.vertcat(*step)
        return ca.Function("residual_segment_1", [m.x, m.u, m.w, m.p],
                           [pred, ca.densify(ca.jacobian(pred, m.p))])

    def _shooting(self, K: int) -> ca.Function:
        """A segment of ``K`` steps simulated from its first state (MX, mapaccum)."""
        m = self.model
        x0 = ca.MX.sym("x0", m.nx)
        U, W = ca.MX.sym("U", m.nu, K), ca.MX.sym("W", m.nw, K)
        p = ca.MX.sym("p", m.npar)
        P = ca.repmat(p, 1, K)
        X_next = m.F.mapaccum(K)(x0, U, W, P)          # x^_{s+1} .. x^_{s+K}
        X = ca.horzcat(x0, X_next[:, :K - 1])          # x^_s .. x^_{s+K-1}
        Y, S = m.h.map(K)(X, U, W, P)
        rows = [X_next if self.states else Y]
        if self.signal_idx:
            rows.append(S[self.signal_idx, :])
        pred = ca.vertcat(*rows)
        return ca.Function(f"residual_segment_{K}", [x0, U, W, p],
                           [pred, ca.densify(ca.jacobian(ca.vec(pred), p))])

    def _mapped(self, k: int, n: int) -> ca.Function:
        """The segment function of length ``k`` mapped over ``n`` segments (cached)."""
        key = (k, n)
        if key not in self._maps:
            fun = self._segment_function(k)
            if use_codegen(n * k, self.model.codegen):  # as the model's own trial functions
                self._maps[key] = compiled(fun.map(n))
            else:
                self._maps[key] = fun.map(n, "thread", 2) if n >= 64 else fun.map(n)
        return self._maps[key]

    def measured(self, trial: FitTrial) -> np.ndarray:
        """The measured values ``(T, nc)`` the predictions are compared with."""
        N = trial.u.shape[0]
        first = trial.x[1:N + 1] if self.states else trial.y  # type: ignore[index]
        cols = [first]
        if self.signal_idx:
            sig = trial.signals if trial.signals is not None else np.full(
                (N, len(self.model.signal_labels)), np.nan)
            cols.append(sig[:, self.signal_idx])
        return np.hstack(cols)

    def evaluate(self, trial: FitTrial, p: np.ndarray) -> TrialResiduals:
        """Residuals and sensitivities of one trial at parameters ``p``."""
        m, N = self.model, trial.u.shape[0]
        K = self.segment if self.states else N
        starts = list(range(0, N, K))
        nc, npar = len(self.channels), m.npar
        pred = np.empty((N, nc))
        jac = np.empty((N, nc, npar))
        groups: dict[int, list[int]] = {}
        for s in starts:
            groups.setdefault(min(K, N - s), []).append(s)
        for k, ss in groups.items():
            n = len(ss)
            x0 = (trial.x[ss].T if self.states  # type: ignore[index]
                  else trial.x0[:, None])
            U = np.hstack([trial.u[s:s + k].T for s in ss])
            W = np.hstack([trial.w[s:s + k].T for s in ss])
            P = np.tile(p[:, None], (1, n))
            out, dj = self._mapped(k, n)(x0, U, W, P)
            out, dj = np.asarray(out), np.asarray(dj)
            rows = (np.asarray(ss)[:, None] + np.arange(k)[None, :]).ravel()
            pred[rows] = out.T  # columns: segment-major, then time within the segment
            # d vec(pred) / dp of segment i: rows c + nc * t, columns i * npar + parameter
            jac[rows] = dj.reshape(k, nc, n, npar).transpose(2, 0, 1, 3).reshape(n * k, nc,
                                                                                 npar)
        return TrialResiduals(r=pred - self.measured(trial), J=jac)
