"""Helper of the quadrotor model-term tests: what an optional term adds to the ODE."""

from __future__ import annotations

from collections.abc import Iterator, Mapping

import casadi as ca
import numpy as np

from ilc_opt.core.model import Model


def ode_function(model: Model) -> ca.Function:
    """``(x, u, w, p) -> dx/dt`` of ``model``."""
    return ca.Function("ode", [model.x, model.u, model.w, model.p], [model.ode])


def term_differences(model: Model, values: Mapping[str, float], seed: int,
                     draws: int = 5) -> Iterator[tuple[np.ndarray, np.ndarray]]:
    """``(x, f(x, u, w, p(values)) - f(x, u, w, p))`` at ``draws`` random states and
    exogenous inputs (a hover-like thrust and small torques): the ODE's change when the
    parameters ``values`` replace the nominal ones."""
    ode = ode_function(model)
    rng = np.random.default_rng(seed)
    for _ in range(draws):
        x = rng.normal(size=model.nx) * 0.4
        u = np.array([5.0, 0.01, -0.02, 0.003])
        w = rng.normal(size=model.nw) * 0.1
        yield x, np.asarray(ode(x, u, w, model.params(values)) - ode(x, u, w, model.params())
                            ).ravel()
