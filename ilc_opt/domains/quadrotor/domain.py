"""The quadrotor flight domain: what a quadrotor task problem measures and plots.

:class:`QuadrotorDomain` plugs a compiled inspection task and the plant's vehicle into the
generic core (:class:`ilc_opt.problems.domain.Domain`). It declares

* the task metrics of :mod:`.tasks.metrics` the task has (waypoint error, cable-tube
  deviation, dock position error and speed, all measured on the plant's true positions
  and velocities),
* :data:`ROTOR_SPEED_MIN` / :data:`ROTOR_SPEED_MAX` [rad/s]: the rotor speeds the total
  commanded wrench asks of the plant's rotors (before any actuator clipping, so a violated
  limit is visible rather than hidden by saturation): the plant's own commands when its
  measurement carries them (extras ``omega_cmd1..4``, e.g. RotorPy's allocator), else
  ``Om = sqrt(M^{-1} U)`` of ``U1..U4`` with the allocation ``M`` of the plant's rotors
  (:attr:`QuadrotorDomain.rotors`: layout '+', 'x' or the vehicle's own matrix),

the units of the quadrotor's signal labels (:data:`UNITS`) and two plots:
``flight_path_3d.png`` (flight paths in the task's scene) and ``rotor_speeds.png`` (the
plant's measured rotor speeds, extras ``omega1..4``, when it reports them, else the commanded
ones, against the plant's rotor limits).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any, ClassVar

import numpy as np

from ...errors import LabelError, ValueRangeError
from ...learning.runner import TrialRecord
from ...problems.domain import MetricSpec, PlotContext, SignalLookup
from .plots import plot_rotor_speeds, plot_task_paths
from .px4 import px4_preset
from .ros import ros_enu_preset
from .tasks import CompiledTask, task_metric_specs, task_metrics
from .vehicle import QuadrotorModel, QuadrotorParams

__all__ = ["QuadrotorDomain", "ROTOR_SPEED_MIN", "ROTOR_SPEED_MAX", "UNITS", "ROTOR_EXTRAS",
           "COMMAND_EXTRAS"]

ROTOR_SPEED_MIN = MetricSpec("rotor_speed_min", "rotor min", "rad/s", worse="min",
                             brief=True, fmt=".0f")
ROTOR_SPEED_MAX = MetricSpec("rotor_speed_max", "rotor max", "rad/s", brief=True, fmt=".0f")

#: units of the quadrotor's state, output and wrench labels (NED)
UNITS: Mapping[str, str] = MappingProxyType({
    **{k: "m" for k in ("x", "y", "z")},
    **{k: "m/s" for k in ("dx", "dy", "dz")},
    **{k: "rad" for k in ("phi", "theta", "psi")},
    **{k: "rad/s" for k in ("dphi", "dtheta", "dpsi", "p", "q", "r",
                            *(f"omega{i}" for i in range(1, 5)),
                            *(f"omega_cmd{i}" for i in range(1, 5)))},
    "U1": "N", **{k: "N m" for k in ("U2", "U3", "U4")},
    # learning inputs added to the controller's command take their signal's unit
    "v_U1": "N", **{k: "N m" for k in ("v_U2", "v_U3", "v_U4")},
})

_POSITION = ("x", "y", "z")
_VELOCITY = ("dx", "dy", "dz")
_WRENCH = ("U1", "U2", "U3", "U4")
#: plant-side extras: measured and commanded rotor speeds [rad/s], the plant's numbering
ROTOR_EXTRAS = tuple(f"omega{i}" for i in range(1, 5))
COMMAND_EXTRAS = tuple(f"omega_cmd{i}" for i in range(1, 5))


@dataclass(frozen=True)
class QuadrotorDomain:
    """Metrics and plots of a quadrotor flight (see the module docstring).

    Parameters
    ----------
    task : the compiled task flown (task metrics and the 3-D scene), if any.
    vehicle : the plant's quadrotor model, if any.
    rotors : the plant's rotors (allocation and limits of the rotor metrics and plot);
        default ``vehicle.physical``.

    Raises
    ------
    ValueRangeError
        If both are None, or their sample times differ.
    """

    task: CompiledTask | None = None
    vehicle: QuadrotorModel | None = None
    rotors: QuadrotorParams | None = None
    metrics: tuple[MetricSpec, ...] = field(init=False)
    plot_files: ClassVar[tuple[str, ...]] = ("flight_path_3d.png", "rotor_speeds.png")
    units: ClassVar[Mapping[str, str]] = UNITS
    #: log topic presets of ``ilc-opt update --preset NAME``: name -> factory(layout)
    log_presets: ClassVar[Mapping[str, Callable[[Any], Any]]] = MappingProxyType(
        {"px4": px4_preset, "ros_enu": ros_enu_preset})

    def __post_init__(self) -> None:
        if self.task is None and self.vehicle is None:
            raise ValueRangeError("QuadrotorDomain: give a task, a vehicle or both")
        if (self.task is not None and self.vehicle is not None
                and abs(self.task.dt - self.vehicle.dt) > 1e-12):
            raise ValueRangeError(f"QuadrotorDomain: task dt={self.task.dt} differs from "
                                  f"the vehicle's dt={self.vehicle.dt}")
        if self.rotors is None and self.vehicle is not None:
            object.__setattr__(self, "rotors", self.vehicle.physical)
        specs = task_metric_specs(self.task.metrics_spec) if self.task is not None else ()
        if self.rotors is not None:
            specs += (ROTOR_SPEED_MIN, ROTOR_SPEED_MAX)
        object.__setattr__(self, "metrics", specs)

    @property
    def dt(self) -> float:
        """Sample time [s] of the task (else of the vehicle model)."""
        return float(self.task.dt if self.task is not None else self.vehicle.dt)  # type: ignore[union-attr]

    def measure(self, record: TrialRecord, values: SignalLookup) -> dict[str, float | None]:
        """Task metrics on the true positions and velocities (a plant that reports states)
        and the commanded rotor-speed range (a plant that reports the wrench signals)."""
        out: dict[str, float | None] = {}
        if self.task is not None and record.x is not None:
            pos = np.stack([values(c) for c in _POSITION], axis=1)
            vel = np.stack([values(c) for c in _VELOCITY], axis=1)
            measured = task_metrics(self.task.metrics_spec, pos, vel)
            out.update({m.name: measured[m.name] for m in self.metrics if m.name in measured})
        speeds = self._rotor_speeds(record, values, COMMAND_EXTRAS)
        if speeds is not None:
            out[ROTOR_SPEED_MIN.name] = float(speeds.min())
            out[ROTOR_SPEED_MAX.name] = float(speeds.max())
        return out

    def _rotor_speeds(self, record: TrialRecord, values: SignalLookup,
                      extras: tuple[str, ...]) -> np.ndarray | None:
        """``(N, 4)`` rotor speeds of a trial: the plant's ``extras`` when it reports them,
        else commanded by ``U1..U4`` through :attr:`rotors`; None if neither is measured."""
        if self.rotors is None:
            return None
        if all(k in record.extras for k in extras):
            return np.stack([record.extras[k] for k in extras], axis=1)
        if record.signals is None:
            return None
        try:
            U = np.stack([values(c) for c in _WRENCH], axis=1)
        except LabelError:
            return None
        return self.rotors.rotor_speeds(U)

    def draw_plots(self, ctx: PlotContext) -> None:
        """``flight_path_3d.png`` (with a task and true states) and ``rotor_speeds.png``
        (with the plant's rotors and their measured speeds or the wrench signals) of the
        selected trials."""
        history = ctx.history
        if not len(history):
            return
        first = history[0]
        N = ctx.reference.N
        if self.task is not None and first.x is not None:
            paths = {}
            for t in ctx.trials:
                values = ctx.values(history[t])
                paths[history[t].trial] = np.stack([values(c)[:N] for c in _POSITION], axis=1)
            plot_task_paths(self.task, paths, ctx.out("flight_path_3d.png"),
                            title=f"{ctx.title or 'flight'}: learned flight paths")
        if self.rotors is not None:
            speeds = {}
            for t in ctx.trials:
                w = self._rotor_speeds(history[t], ctx.values(history[t]), ROTOR_EXTRAS)
                if w is None:
                    return
                speeds[history[t].trial] = w[:N]
            measured = all(k in first.extras for k in ROTOR_EXTRAS)
            plot_rotor_speeds(np.arange(N) * ctx.dt, speeds, self.rotors.omega_max,
                              self.rotors.omega_min, path=ctx.out("rotor_speeds.png"),
                              rotor_names=self.rotors.rotor_names(),
                              title=f"{ctx.title or 'flight'}: rotor speeds ("
                              f"{'measured on the plant' if measured else 'commanded'})")
