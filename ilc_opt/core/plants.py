"""Plants: whatever runs a trial and returns measurements.

A plant is any object with ``run(u, trial) -> Measurement`` or a plain callable
``u -> y`` (wrapped by :func:`as_plant`); the latter is how logged real flights and other
tools plug in. :class:`SimulatedPlant` runs a CasADi model with its own parameters (model
mismatch), repeating exogenous disturbances, non-repeating seeded noise and gusts.

Noise is drawn from ``numpy.random.default_rng((seed, trial))``, so trial j of a run is
reproducible on its own (a resumed run sees the same noise as an uninterrupted one).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable

import numpy as np

from .._validate import as_array, check_positive
from ..errors import ShapeError, ValueRangeError
from .model import Model

__all__ = [
    "Measurement",
    "Plant",
    "SimulatedPlant",
    "CallablePlant",
    "GustModel",
    "as_plant",
]


@dataclass(frozen=True)
class Measurement:
    """Measured trial: outputs ``y`` (N, ny); states ``x`` (N+1, nx) and auxiliary
    ``signals`` (N, ns) when the plant has them; ``u`` is the input actually applied;
    ``y_true`` (N, ny) the outputs before measurement noise, when the plant knows them
    (a simulation does; a vehicle does not) -- the runner then also reports the *true*
    error norm ``||r - y_true||``, which no sensor noise inflates.

    ``extras`` are plant-side series ``{name: (N,)}`` at the output samples (actual rotor
    speeds, clipping flags, battery voltage): not learnt from, but kept with the trial for
    the domain's metrics and plots. A name must not be one of the model's labels.

    ``measured_signals`` names the columns of ``signals`` that were measured when only some
    were (a flight log that has the motor commands but not the model's internal signals:
    the others are the model's values along the trial); None: every column is measured.
    A constraint group is predicted only from a measured signal (or with the explicit
    ``signal_source="model"``).

    Raises
    ------
    ShapeError
        If an extra is not an ``(N,)`` series, N = ``len(y)``.
    """

    y: np.ndarray
    x: np.ndarray | None = None
    signals: np.ndarray | None = None
    u: np.ndarray | None = None
    w: np.ndarray | None = None
    y_true: np.ndarray | None = None
    extras: Mapping[str, np.ndarray] = field(default_factory=dict)
    measured_signals: tuple[str, ...] | None = None

    def __post_init__(self) -> None:
        n = np.shape(self.y)[0] if np.ndim(self.y) else 0
        checked = {}
        for name, value in self.extras.items():
            arr = np.asarray(value, dtype=float)
            if arr.shape != (n,):
                raise ShapeError(f"measurement extra {name!r}: shape {arr.shape}, expected "
                                 f"({n},) (one value per output sample)")
            checked[str(name)] = arr
        object.__setattr__(self, "extras", checked)


@runtime_checkable
class Plant(Protocol):
    """Anything that runs a trial.

    A plant may declare ``measures``, the state and auxiliary-signal labels its
    measurements report besides the outputs (see :class:`CallablePlant`); constraint
    groups are predicted from the measured values of their signals, so a problem whose
    groups need a signal the plant does not report is refused, naming the group and the
    signal (:func:`ilc_opt.learning.learn.check_measured_signals`).
    """

    def run(self, u: np.ndarray, trial: int) -> Measurement: ...


@dataclass
class CallablePlant:
    """Wrap ``fun(u) -> y`` (or ``-> Measurement``) as a plant.

    ``measures``: the state and auxiliary-signal labels ``fun`` reports in its
    :class:`Measurement` besides the outputs, when known in advance (a problem whose
    constraint groups need a signal it does not report is then refused when it is built);
    None: judged on the first trial's measurement.
    """

    fun: Callable[[np.ndarray], object]
    measures: tuple[str, ...] | None = None

    def run(self, u: np.ndarray, trial: int) -> Measurement:
        out = self.fun(u)
        if isinstance(out, Measurement):
            return out
        y = np.asarray(out, dtype=float)
        if y.ndim == 1:
            y = y[:, None]
        if y.ndim != 2 or y.shape[0] != u.shape[0]:
            raise ShapeError(f"plant callable: returned y of shape {y.shape}, expected "
                             f"({u.shape[0]}, ny)")
        return Measurement(y=y)


def as_plant(plant: Plant | Callable[[np.ndarray], object]) -> Plant:
    """Return ``plant`` if it has ``run``, else wrap a callable ``u -> y``."""
    if isinstance(plant, Plant):
        return plant
    if callable(plant):
        return CallablePlant(plant)
    raise TypeError(f"plant: expected an object with run(u, trial) or a callable, got {plant!r}")


@dataclass(frozen=True)
class GustModel:
    """Wind gusts as first-order filtered white noise (a Dryden-like low-pass):

        g_{t+1} = a g_t + sigma sqrt(1 - a^2) n_t,   a = exp(-dt / tau),  n_t ~ N(0, 1),

    a stationary process with standard deviation ``sigma`` and correlation time ``tau``
    [s], added to the exogenous inputs ``labels`` of the plant's model (e.g. wind forces
    [N])."""

    labels: tuple[str, ...]
    sigma: float = 0.05
    tau: float = 1.0

    def sample(self, N: int, dt: float, rng: np.random.Generator) -> np.ndarray:
        check_positive("GustModel.tau", self.tau)
        check_positive("GustModel.sigma", self.sigma, allow_zero=True)
        a = np.exp(-dt / self.tau)
        n = rng.standard_normal((N, len(self.labels)))
        g = np.empty_like(n)
        g[0] = self.sigma * n[0]
        s = self.sigma * np.sqrt(1 - a * a)
        for t in range(1, N):
            g[t] = a * g[t - 1] + s * n[t]
        return g


@dataclass
class SimulatedPlant:
    """A simulated plant (see the module docstring).

    Parameters
    ----------
    model : Model
        The plant's model (e.g. a quadrotor with saturation, closed with its controller).
    x0 : (nx,) initial state (the same every trial: ILC assumes a repeated initial state).
    params : parameter overrides ``{label: value}`` (model mismatch: m, Ixx, ...).
    exog : repeating exogenous inputs, an ``(N, nw)`` array or ``{label: (N,) array}``
        (controller reference, disturbance torques, steady wind).
    input_noise : std of the non-repeating input noise as a fraction of ``|u_t|`` (per entry).
    measurement_noise : std of additive output noise, scalar or per output.
    gusts : optional :class:`GustModel` added to the wind-force exogenous inputs.
    seed : base seed of the per-trial noise generators.

    Examples
    --------
    Noise is seeded per trial: a trial repeated gives the same measurement, the next trial
    a new one.

    >>> import numpy as np
    >>> from ilc_opt import LinearModel, SimulatedPlant
    >>> model = LinearModel([[1.0, 0.1], [0.0, 1.0]], [[0.005], [0.1]], [[1.0, 0.0]],
    ...                     dt=0.1)
    >>> plant = SimulatedPlant(model, x0=[0.0, 0.0], measurement_noise=0.01, seed=3)
    >>> u = np.ones((20, 1))
    >>> a, b, c = plant.run(u, 0), plant.run(u, 0), plant.run(u, 1)
    >>> a.x.shape, a.y.shape, bool(np.array_equal(a.y, b.y)), bool(np.array_equal(a.y, c.y))
    ((21, 2), (20, 1), True, False)
    """

    model: Model
    x0: np.ndarray
    params: Mapping[str, float] = field(default_factory=dict)
    exog: np.ndarray | Mapping[str, np.ndarray | float] | None = None
    input_noise: float = 0.0
    measurement_noise: float | np.ndarray = 0.0
    gusts: GustModel | None = None
    seed: int = 0

    def __post_init__(self) -> None:
        self.x0 = as_array("x0", self.x0, (self.model.nx,))
        self._p = self.model.params(dict(self.params))
        check_positive("input_noise", self.input_noise, allow_zero=True)
        if (isinstance(self.seed, bool) or not isinstance(self.seed, int | np.integer)
                or self.seed < 0):  # numpy refuses it only at the first trial otherwise
            raise ValueRangeError(f"seed: must be an integer >= 0, got {self.seed!r}")

    def exogenous(self, N: int, trial: int) -> np.ndarray:
        """Exogenous inputs of trial ``trial``: the repeating part plus gusts."""
        W = self.model.exog(self.exog, N)
        if self.gusts is not None:
            rng = np.random.default_rng((self.seed, trial, 1))
            W = W.copy()
            W[:, self.model.exog_index(self.gusts.labels)] += self.gusts.sample(
                N, self.model.dt, rng)
        return W

    def run(self, u: np.ndarray, trial: int) -> Measurement:
        u = as_array("u", u, (None, self.model.nu))
        N = u.shape[0]
        rng = np.random.default_rng((self.seed, trial, 0))
        u_applied = u
        if self.input_noise > 0:
            u_applied = u + self.input_noise * np.abs(u) * rng.standard_normal(u.shape)
        W = self.exogenous(N, trial)
        traj = self.model.simulate(self.x0, u_applied, w=W, p=self._p)
        y = traj.y
        sigma = np.broadcast_to(np.asarray(self.measurement_noise, dtype=float),
                                (self.model.ny,))
        if np.any(sigma > 0):
            y = y + sigma * rng.standard_normal(y.shape)
        return Measurement(y=y, x=traj.x, signals=traj.signals, u=u_applied, w=W, y_true=traj.y)
