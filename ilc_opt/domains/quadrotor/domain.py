"""The quadrotor flight domain: what a quadrotor task problem measures and plots.

:class:`QuadrotorDomain` plugs a compiled inspection task and the plant's vehicle into the
generic core (:class:`ilc_opt.domain.Domain`). It declares

* the task metrics of :mod:`.tasks.metrics` the task has (waypoint error, cable-tube
  deviation, dock position error and speed, all measured on the plant's true positions
  and velocities),
* :data:`ROTOR_SPEED_MIN` / :data:`ROTOR_SPEED_MAX` [rad/s]: the rotor speeds the total
  commanded wrench ``U1..U4`` asks of the rotors, ``Om = sqrt(M^{-1} U)`` (before any
  actuator clipping, so a violated limit is visible rather than hidden by saturation),

the units of the quadrotor's signal labels (:data:`UNITS`) and two plots:
``flight_path_3d.png`` (flight paths in the task's scene) and ``rotor_speeds.png``.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any, ClassVar

import numpy as np

from ...domain import MetricSpec, PlotContext, SignalLookup
from ...errors import LabelError, ValueRangeError
from ...runner import TrialRecord
from .plots import plot_flight_path_3d, plot_rotor_speeds, task_scene
from .px4 import px4_preset
from .tasks import CompiledTask, task_metric_specs, task_metrics
from .vehicle import QuadrotorModel

__all__ = ["QuadrotorDomain", "ROTOR_SPEED_MIN", "ROTOR_SPEED_MAX", "UNITS"]

ROTOR_SPEED_MIN = MetricSpec("rotor_speed_min", "rotor min", "rad/s", worse="min",
                             brief=True, fmt=".0f")
ROTOR_SPEED_MAX = MetricSpec("rotor_speed_max", "rotor max", "rad/s", brief=True, fmt=".0f")

#: units of the quadrotor's state, output and wrench labels (NED)
UNITS: Mapping[str, str] = MappingProxyType({
    **{k: "m" for k in ("x", "y", "z")},
    **{k: "m/s" for k in ("dx", "dy", "dz")},
    **{k: "rad" for k in ("phi", "theta", "psi")},
    **{k: "rad/s" for k in ("dphi", "dtheta", "dpsi", "p", "q", "r",
                            "omega1", "omega2", "omega3", "omega4")},
    "U1": "N", **{k: "N m" for k in ("U2", "U3", "U4")},
    # learning inputs added to the controller's command take their signal's unit
    "v_U1": "N", **{k: "N m" for k in ("v_U2", "v_U3", "v_U4")},
})

_POSITION = ("x", "y", "z")
_VELOCITY = ("dx", "dy", "dz")
_WRENCH = ("U1", "U2", "U3", "U4")


@dataclass(frozen=True)
class QuadrotorDomain:
    """Metrics and plots of a quadrotor flight (see the module docstring).

    Parameters
    ----------
    task : the compiled task flown (task metrics and the 3-D scene), if any.
    vehicle : the plant's quadrotor model (rotor speeds from ``U1..U4``), if any.

    Raises
    ------
    ValueRangeError
        If both are None, or their sample times differ.
    """

    task: CompiledTask | None = None
    vehicle: QuadrotorModel | None = None
    metrics: tuple[MetricSpec, ...] = field(init=False)
    plot_files: ClassVar[tuple[str, ...]] = ("flight_path_3d.png", "rotor_speeds.png")
    units: ClassVar[Mapping[str, str]] = UNITS
    #: log topic presets of ``ilc-opt update --preset NAME``: name -> factory(layout)
    log_presets: ClassVar[Mapping[str, Callable[[Any], Any]]] = MappingProxyType(
        {"px4": px4_preset})

    def __post_init__(self) -> None:
        if self.task is None and self.vehicle is None:
            raise ValueRangeError("QuadrotorDomain: give a task, a vehicle or both")
        if (self.task is not None and self.vehicle is not None
                and abs(self.task.dt - self.vehicle.dt) > 1e-12):
            raise ValueRangeError(f"QuadrotorDomain: task dt={self.task.dt} differs from "
                                  f"the vehicle's dt={self.vehicle.dt}")
        specs = task_metric_specs(self.task.metrics_spec) if self.task is not None else ()
        if self.vehicle is not None:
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
        if self.vehicle is not None and record.signals is not None:
            try:
                U = np.stack([values(c) for c in _WRENCH], axis=1)
            except LabelError:
                return out
            speeds = self.vehicle.rotor_speeds(U)
            out[ROTOR_SPEED_MIN.name] = float(speeds.min())
            out[ROTOR_SPEED_MAX.name] = float(speeds.max())
        return out

    def draw_plots(self, ctx: PlotContext) -> None:
        """``flight_path_3d.png`` (with a task and true states) and ``rotor_speeds.png``
        (with a vehicle and the wrench signals) of the selected trials."""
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
            scene = task_scene(self.task)
            plot_flight_path_3d(
                paths, ctx.out("flight_path_3d.png"), pylons=scene["pylons"],
                conductor=scene["conductor"], flight_lines=scene["flight_lines"],
                tube_radius=scene["tube_radius"], waypoints=scene["waypoints"],
                dock=np.array(scene["docks"]) if scene["docks"] else None,
                title=f"{ctx.title or 'flight'}: learned flight paths")
        if self.vehicle is not None and first.signals is not None:
            speeds = {}
            for t in ctx.trials:
                values = ctx.values(history[t])
                try:
                    U = np.stack([values(c) for c in _WRENCH], axis=1)
                except LabelError:
                    return
                speeds[history[t].trial] = self.vehicle.rotor_speeds(U)
            plot_rotor_speeds(np.arange(N) * ctx.dt, speeds, self.vehicle.omega_max,
                              path=ctx.out("rotor_speeds.png"))
