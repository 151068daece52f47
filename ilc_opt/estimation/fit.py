"""Regularised least-squares fit of a model's parameters to measured trials.

In the prior's scales, ``theta_i = (p_i - prior_i) / scale_i``, the fit minimises::

    J(theta) = sum_j lambda^(age_j) sum_c sum_t r_jct(theta)^2 / sigma_c^2 + |theta|^2

over the identified parameters within their bounds: the residuals ``r`` of
:mod:`ilc_opt.estimation.residuals` (channel ``c`` of trial ``j``), each channel weighted
by its residual variance ``sigma_c^2`` (maximum likelihood with an unknown noise level per
channel: ``sigma_c`` is re-estimated from the fitted residuals, three rounds), and the
Gaussian prior. Each round is Levenberg-Marquardt on the Gauss-Newton model
``H = J' W J + I``, ``g = J' W r + theta``, steps ``(H + mu diag H) d = -g`` projected on
the bounds.

**Identifiability** is decided from the data's information matrix ``H_d = J' W J`` (in
prior scales) after a first fit of all parameters (the prior keeps it well posed; at the
prior itself the model error would inflate the noise levels ``sigma_c``): while
``cond(H_d) > max_condition`` over the parameters the data touch at all, the
lowest-priority parameter of the least-informed eigenvector is not separable from the
others of that direction; then a parameter whose information alone cannot shrink its prior
standard deviation by ``min_shrink`` (``1 + H_d,ii < min_shrink^2``) is not informed by
the trials; both kinds are named and kept at their prior.

**Uncertainty**: the posterior covariance ``scale H^{-1} scale`` at the estimate, with
each channel's weight divided by ``(1 + rho_c) / (1 - rho_c)``, ``rho_c`` the lag-one
autocorrelation of its fitted residuals (the effective sample size of AR(1) residuals):
unmodelled dynamics make residuals coloured, and white-noise standard deviations would then
be far too small. It remains a local, model-conditional figure: a bias from dynamics the
model lacks is not in it.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ..core.model import Model
from ..errors import ShapeError
from .residuals import FitTrial, ResidualModel, TrialResiduals
from .spec import Estimation

__all__ = ["ParameterFit", "Unidentified", "fit_parameters"]

_ROUNDS = 3


@dataclass(frozen=True)
class Unidentified:
    """A declared parameter the trials do not identify, kept at its prior, and why."""

    label: str
    reason: str


@dataclass(frozen=True)
class ParameterFit:
    """The outcome of :func:`fit_parameters`.

    Attributes
    ----------
    labels : the declared parameters, in priority order.
    values, std : estimates and their posterior standard deviations (the prior's for a
        parameter kept at its prior).
    prior, prior_std : the prior means and standard deviations.
    identified : labels of the parameters the fit moved.
    unidentified : the others, each with the reason.
    condition : condition number of the data's information matrix over ``identified``
        (in prior scales); 1 when none.
    channels : residual channels used; ``rms_prior``/``rms_fit``: each channel's residual
        RMS with the prior and with the estimate (over the trials of the fit).
    cost_prior, cost : the weighted cost at the prior and at the estimate.
    iterations : Levenberg-Marquardt iterations in total; ``trials``: trials in the fit.
    """

    labels: tuple[str, ...]
    values: np.ndarray
    std: np.ndarray
    prior: np.ndarray
    prior_std: np.ndarray
    identified: tuple[str, ...]
    unidentified: tuple[Unidentified, ...]
    condition: float
    channels: tuple[str, ...]
    rms_prior: np.ndarray
    rms_fit: np.ndarray
    cost_prior: float
    cost: float
    iterations: int
    trials: int

    def value(self, label: str) -> float:
        """The estimate of one parameter."""
        return float(self.values[self.labels.index(label)])

    def as_dict(self) -> dict[str, float]:
        """``{label: estimate}`` of every declared parameter (for ``model.params``)."""
        return {lab: float(v) for lab, v in zip(self.labels, self.values, strict=True)}

    def summary(self) -> str:
        """One line: each estimate with its standard deviation; unidentified in brackets."""
        kept = {u.label for u in self.unidentified}
        parts = [f"{lab}={v:.4g}" + (" [prior]" if lab in kept else f"±{s:.2g}")
                 for lab, v, s in zip(self.labels, self.values, self.std, strict=True)]
        return ", ".join(parts)


@dataclass
class _Data:
    """Stacked residuals of all trials with their trial weights."""

    r: np.ndarray       # (M, nc) NaN where unmeasured
    J: np.ndarray       # (M, nc, k) on the declared parameters, in prior scales
    weight: np.ndarray  # (M,) forgetting weight of each residual sample


def _stack(parts: Sequence[TrialResiduals], weights: Sequence[float], cols: list[int],
           scale: np.ndarray) -> _Data:
    r = np.vstack([p.r for p in parts])
    J = np.concatenate([p.J[:, :, cols] for p in parts]) * scale
    w = np.concatenate([np.full(p.r.shape[0], wt) for p, wt in zip(parts, weights,
                                                                    strict=True)])
    bad = ~np.isfinite(r) | ~np.all(np.isfinite(J), axis=2)
    r = np.where(bad, 0.0, r)
    J = np.where(bad[:, :, None], 0.0, J)
    return _Data(r=r, J=J, weight=np.where(np.all(bad, axis=1), 0.0, w))


def _sigma(data: _Data, live: np.ndarray) -> np.ndarray:
    """Per-channel residual RMS (trial-weighted), floored so an exact channel stays finite."""
    wsum = max(float(data.weight.sum()), 1e-300)
    ms = (data.weight[:, None] * data.r**2).sum(axis=0) / wsum
    floor = 1e-9 * max(float(np.sqrt(ms[live].max())) if live.any() else 1.0, 1e-12)
    return np.maximum(np.sqrt(ms), floor)


def _colour(data: _Data) -> np.ndarray:
    """Variance inflation ``(1 + rho) / (1 - rho)`` per channel from the lag-one
    autocorrelation ``rho`` of the residuals (within trials; clipped to [1, 1000])."""
    r = data.r
    num = (r[1:] * r[:-1]).sum(axis=0)
    den = (r**2).sum(axis=0)
    rho = np.clip(np.divide(num, den, out=np.zeros_like(num), where=den > 0), 0.0, 0.998)
    return np.clip((1.0 + rho) / (1.0 - rho), 1.0, 1000.0)


def _normal(data: _Data, inv_var: np.ndarray, free: list[int]
            ) -> tuple[np.ndarray, np.ndarray, float]:
    """``J' W J``, ``J' W r`` on the free parameters and the data cost ``r' W r``."""
    W = data.weight[:, None] * inv_var[None, :]
    Jf = data.J[:, :, free]
    H = np.einsum("mci,mc,mcj->ij", Jf, W, Jf)
    g = np.einsum("mci,mc,mc->i", Jf, W, data.r)
    return H, g, float((W * data.r**2).sum())


class _Problem:
    """Residual evaluation over the trials at normalised parameters."""

    def __init__(self, model: Model, est: Estimation, trials: Sequence[FitTrial]):
        self.model, self.est, self.trials = model, est, list(trials)
        nominal = model.params()
        self.cols = [model.param_labels.index(lab) for lab in est.labels]
        self.prior = np.array([nominal[i] if p.prior is None else p.prior
                               for i, p in zip(self.cols, est.parameters, strict=True)])
        self.scale = np.array([p.scale for p in est.parameters])
        self.lo = np.array([(p.lower - pr) / p.scale for p, pr in
                            zip(est.parameters, self.prior, strict=True)])
        self.hi = np.array([(p.upper - pr) / p.scale for p, pr in
                            zip(est.parameters, self.prior, strict=True)])
        states = all(t.x is not None for t in self.trials)
        measured = set.intersection(*(set(t.measured_signals) for t in self.trials))
        signals = [s for s in model.signal_labels if s in measured]
        self.res = ResidualModel(model, states=states, signals=signals,
                                 segment=est.segment)
        n = len(self.trials)
        self.weights = [est.forgetting ** (n - 1 - j) for j in range(n)]

    def params(self, theta: np.ndarray) -> np.ndarray:
        p = self.model.params()
        p[self.cols] = self.prior + self.scale * theta
        return p

    def data(self, theta: np.ndarray) -> _Data:
        p = self.params(theta)
        parts = [self.res.evaluate(t, p) for t in self.trials]
        return _stack(parts, self.weights, self.cols, self.scale)


def _select(H: np.ndarray, labels: tuple[str, ...], est: Estimation
            ) -> tuple[list[int], list[Unidentified], float]:
    """Identified parameter indices (priority order), the others with reasons, and the
    condition number over the identified ones (see the module docstring): first the
    parameters the data do not touch at all, then the separability of the rest (so a
    parameter seen only together with a weakly informed one is not pinned by the weak
    one's prior), then the information each adds on its own."""
    free = list(range(len(labels)))
    out: list[Unidentified] = []
    need = est.min_shrink**2 - 1.0
    scale = float(np.max(np.diag(H), initial=0.0))

    def uninformed(i: int) -> None:
        shrink = float(np.sqrt(1.0 + max(H[i, i], 0.0)))
        out.append(Unidentified(labels[i], f"the trials hardly inform it (they shrink its "
                                           f"prior std {shrink:.3g}x, {est.min_shrink:g}x "
                                           "needed)"))
        free.remove(i)

    for i in list(free):
        if H[i, i] <= 1e-12 * scale or H[i, i] <= 0.0:
            uninformed(i)
    cond = 1.0
    while free:
        ev, V = np.linalg.eigh(H[np.ix_(free, free)])
        cond = float(ev[-1] / ev[0]) if ev[0] > 0 else np.inf
        if cond <= est.max_condition:
            break
        v = np.abs(V[:, 0])
        part = [free[k] for k in range(len(free)) if v[k] > 0.1 * v.max()]
        drop = max(part)  # the lowest priority in the least-informed direction
        others = [labels[k] for k in part if k != drop]
        out.append(Unidentified(labels[drop], "not separable from "
                                + (", ".join(others) or "the others")
                                + f" by these trials (condition {cond:.2g} > "
                                  f"{est.max_condition:g})"))
        free.remove(drop)
    for i in list(free):
        if H[i, i] < need:
            uninformed(i)
    if free:
        ev = np.linalg.eigvalsh(H[np.ix_(free, free)])
        cond = float(ev[-1] / ev[0]) if ev[0] > 0 else np.inf
    else:
        cond = 1.0
    return free, out, cond


def _lm(problem: _Problem, theta: np.ndarray, data: _Data, free: list[int],
        inv_var: np.ndarray, max_iter: int) -> tuple[np.ndarray, _Data, int]:
    """Levenberg-Marquardt on the free parameters within the bounds, from ``theta`` whose
    residuals are ``data``; returns the estimate, its residuals and the iterations."""
    mu, its = 1e-3, 0
    H, g, c = _normal(data, inv_var, free)
    cost = c + float(theta @ theta)
    while its < max_iter:
        its += 1
        A = H + np.eye(len(free))
        grad = g + theta[free]
        step = np.linalg.solve(A + mu * np.diag(np.diag(A)), -grad)
        trial = theta.copy()
        trial[free] = np.clip(theta[free] + step, problem.lo[free], problem.hi[free])
        new_data = problem.data(trial)
        H2, g2, c2 = _normal(new_data, inv_var, free)
        new_cost = c2 + float(trial @ trial)
        if new_cost < cost:
            done = (cost - new_cost <= 1e-12 * max(cost, 1e-300)
                    or float(np.abs(trial - theta).max()) < 1e-10)
            theta, data, H, g, cost = trial, new_data, H2, g2, new_cost
            mu = max(mu / 10.0, 1e-12)
            if done:
                break
        else:
            mu *= 10.0
            if mu > 1e8:
                break
    return theta, data, its


def fit_parameters(model: Model, trials: Sequence[FitTrial], estimation: Estimation
                   ) -> ParameterFit:
    """Fit the declared parameters of ``model`` to measured trials (module docstring).

    Parameters
    ----------
    model : the model whose nominal parameters are the starting point.
    trials : the trials to fit, oldest first (see :func:`~ilc_opt.estimation.fit_trial`);
        the last ``estimation.window`` are used.
    estimation : the declared parameters and the fit's settings.

    Returns
    -------
    ParameterFit

    Raises
    ------
    ShapeError
        If no trial is given.
    LabelError, ValueRangeError
        If the model lacks a declared parameter or its value is outside the bounds.
    """
    if not trials:
        raise ShapeError("estimation: no trial to fit the parameters to")
    estimation.check_model(model.param_labels, model.params())
    problem = _Problem(model, estimation, list(trials)[-estimation.window:])
    k = len(estimation.labels)
    theta = np.zeros(k)
    data0 = problem.data(theta)
    live = np.any(data0.J != 0.0, axis=(0, 2))  # channels the parameters move at all

    def inverse_variances(d: _Data) -> np.ndarray:
        return np.where(live, 1.0 / _sigma(d, live)**2, 0.0)

    # a first fit of every parameter (the prior keeps it well posed) sets the noise levels
    # the identifiability is judged with: at the prior, model error inflates them
    every = list(range(k))
    theta, data, its = _lm(problem, theta, data0, every, inverse_variances(data0),
                           estimation.max_iterations)
    inv_var = inverse_variances(data)
    free, unidentified, cond = _select(_normal(data, inv_var, every)[0], estimation.labels,
                                       estimation)
    if len(free) < k:  # the unidentified ones back at their prior
        theta = np.where(np.isin(np.arange(k), free), theta, 0.0)
        data = problem.data(theta)
    for _ in range(_ROUNDS if free else 0):
        theta, data, n = _lm(problem, theta, data, free, inv_var, estimation.max_iterations)
        its += n
        inv_var = inverse_variances(data)
    c = _normal(data, inv_var, free)[2]
    c0 = _normal(data0, inv_var, free)[2]
    std = problem.scale.copy()
    if free:
        H = _normal(data, inv_var / _colour(data), free)[0]
        cov = np.linalg.inv(H + np.eye(len(free)))
        std[free] = problem.scale[free] * np.sqrt(np.diag(cov))
    wsum = max(float(data.weight.sum()), 1e-300)

    def rms(d: _Data) -> np.ndarray:
        return np.sqrt((d.weight[:, None] * d.r**2).sum(axis=0) / wsum)

    return ParameterFit(
        labels=estimation.labels, values=problem.prior + problem.scale * theta, std=std,
        prior=problem.prior, prior_std=problem.scale.copy(),
        identified=tuple(estimation.labels[i] for i in free),
        unidentified=tuple(unidentified), condition=cond, channels=problem.res.channels,
        rms_prior=rms(data0), rms_fit=rms(data),
        cost_prior=c0, cost=c + float(theta @ theta), iterations=its,
        trials=len(problem.trials),
    )
