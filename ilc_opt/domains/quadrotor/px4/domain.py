"""What a PX4 trial measures and plots: the task on PX4's estimate and on the truth.

A PX4 vehicle knows where it is only through its estimator (EKF2); the learner learns from
that estimate, but what the task asks of the vehicle (a waypoint, the conductor tube, the
dock) holds or fails in the world. :class:`PX4Domain` therefore measures each task metric
twice: on the estimate (the outputs ``x, y, z`` and the velocity signals ``dx, dy, dz``)
and, where the plant knows it (SITL's ground truth, extras ``true_x, true_y, true_z`` and
``true_dx, true_dy, true_dz``), on the truth, with the estimator's own error beside them:

* :data:`ESTIMATOR_ERROR` -- RMS of ``|p_est - p_true|`` over the trial [m];
* :data:`MOTOR_MAX` -- the largest normalised motor output PX4 commanded (extras
  ``motor1..4``; PX4's allocator clips at 1, so saturation shows as 1.0);
* :data:`MOTOR_SATURATED` -- the share of samples with a motor output at or above
  :data:`SATURATION_LEVEL` [%];
* :data:`UNALLOCATED_MAX` -- the largest thrust PX4 could not allocate (extra
  ``unallocated_thrust``, normalised).

Plots: ``flight_path_3d.png`` (the true paths where known, else the estimate, in the
task's scene) and ``motor_outputs.png`` (PX4's motor outputs against [0, 1]).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from functools import partial
from types import MappingProxyType
from typing import Any, ClassVar

import numpy as np

from ....io._atomic import atomic_write
from ....learning.runner import TrialRecord
from ....problems.domain import MetricSpec, PlotContext, SignalLookup
from ..plots import plot_task_paths
from ..tasks import CompiledTask, task_metric_specs, task_metrics
from .flight_log import px4_flight_preset

__all__ = ["PX4Domain", "ESTIMATOR_ERROR", "MOTOR_MAX", "MOTOR_SATURATED", "UNALLOCATED_MAX",
           "SATURATION_LEVEL", "PX4_UNITS"]

ESTIMATOR_ERROR = MetricSpec("estimator_error_rms", "estimator error", "m", brief=True,
                             fmt=".3f")
MOTOR_MAX = MetricSpec("motor_output_max", "motor max", "1", brief=True, fmt=".3f")
MOTOR_SATURATED = MetricSpec("motor_saturated_share", "motors saturated", "%", brief=True,
                             fmt=".1f")
UNALLOCATED_MAX = MetricSpec("unallocated_thrust_max", "unallocated thrust", "1", fmt=".3f")
#: a motor output at or above this counts as saturated (PX4 clips at 1)
SATURATION_LEVEL = 0.99

#: units of the PX4 problems' labels
PX4_UNITS: Mapping[str, str] = MappingProxyType({
    **{k: "m" for k in ("x", "y", "z", "v_x", "v_y", "v_z", "sp_x", "sp_y", "sp_z")},
    **{k: "m/s" for k in ("dx", "dy", "dz", "v_vx", "v_vy", "v_vz", "sp_vx", "sp_vy",
                          "sp_vz", "vel_sp_x", "vel_sp_y", "vel_sp_z")},
    **{k: "m/s^2" for k in ("v_ax", "v_ay", "v_az", "sp_ax", "sp_ay", "sp_az", "acc_sp_x",
                            "acc_sp_y", "acc_sp_z")},
    **{k: "rad" for k in ("phi", "theta", "psi", "v_yaw", "sp_yaw", "tilt")},
    **{k: "rad/s" for k in ("p", "q", "r")},
    **{f"m{i}": "1" for i in range(1, 5)}, **{f"md{i}": "1" for i in range(1, 5)},
    "thrust_sp": "1",
    # the cascade's internal states and signals: motor states and normalised commands,
    # filtered gyro and its derivative, integrators, setpoints
    **{f"u{i}": "1" for i in range(1, 5)},
    **{f"{k}_{a}": "rad/s" for k in ("gyro_lp1", "gyro_lp2", "gyro_prev", "rate_sp")
       for a in "pqr"},
    **{f"dgyro_{a}": "rad/s^2" for a in "pqr"},
    **{f"{k}_{a}": "1" for k in ("rate_int", "torque_sp") for a in "pqr"},
    **{f"{k}_{a}": "1" for k in ("thr_sp",) for a in "xyz"},
    **{f"vel_int_{a}": "m/s^2" for a in "xyz"}, **{f"vel_prev_{a}": "m/s" for a in "xyz"},
    **{f"vel_deriv_{a}": "m/s^2" for a in "xyz"},
    "yaw_torque_lp": "1", "cos_tilt": "1", "tilt_att": "rad",
})

_TRUE_POS = ("true_x", "true_y", "true_z")
_TRUE_VEL = ("true_dx", "true_dy", "true_dz")
_MOTORS = tuple(f"motor{i}" for i in range(1, 5))


def _true_spec(spec: MetricSpec) -> MetricSpec:
    return MetricSpec(f"true_{spec.name}", f"{spec.label} (true)", spec.unit, worse=spec.worse,
                      brief=spec.brief, fmt=spec.fmt)


@dataclass(frozen=True)
class PX4Domain:
    """Metrics and plots of a task flown by PX4 (see the module docstring).

    Parameters
    ----------
    task : the compiled task flown.
    allocation : the vehicle's normalised allocation matrix (4 x 6) by which a log's motor
        demand is derived (:class:`~.flight_log.PX4FlightPreset`; None: PX4's default
        airframe's).
    """

    task: CompiledTask
    allocation: np.ndarray | None = field(default=None, compare=False)
    metrics: tuple[MetricSpec, ...] = field(init=False)
    plot_files: ClassVar[tuple[str, ...]] = ("flight_path_3d.png", "motor_outputs.png")
    units: ClassVar[Mapping[str, str]] = PX4_UNITS

    def __post_init__(self) -> None:
        specs = task_metric_specs(self.task.metrics_spec)
        object.__setattr__(self, "metrics", (
            *specs, *(_true_spec(s) for s in specs), ESTIMATOR_ERROR, MOTOR_MAX,
            MOTOR_SATURATED, UNALLOCATED_MAX))

    @property
    def log_presets(self) -> Mapping[str, Callable[[Any], Any]]:
        """Log topic presets of ``ilc-opt update --preset NAME``."""
        return MappingProxyType({"px4": partial(px4_flight_preset,
                                                allocation=self.allocation)})

    @property
    def dt(self) -> float:
        """Sample time [s] of the task."""
        return float(self.task.dt)

    def measure(self, record: TrialRecord, values: SignalLookup) -> dict[str, float | None]:
        """The task metrics on the estimate and on the truth, the estimator's error and the
        motor outputs (see the module docstring)."""
        spec = self.task.metrics_spec
        N = spec.N
        out: dict[str, float | None] = {}
        pos = np.stack([values(c)[:N] for c in ("x", "y", "z")], axis=1)
        vel = np.stack([values(c)[:N] for c in ("dx", "dy", "dz")], axis=1)
        names = [s.name for s in task_metric_specs(spec)]
        est = task_metrics(spec, pos, vel)
        out.update({n: est[n] for n in names})
        ex = record.extras
        if all(k in ex for k in (*_TRUE_POS, *_TRUE_VEL)):
            tpos = np.stack([ex[k][:N] for k in _TRUE_POS], axis=1)
            tvel = np.stack([ex[k][:N] for k in _TRUE_VEL], axis=1)
            true = task_metrics(spec, tpos, tvel)
            out.update({f"true_{n}": true[n] for n in names})
            out[ESTIMATOR_ERROR.name] = float(np.sqrt(np.mean(
                np.sum((pos - tpos) ** 2, axis=1))))
        if all(k in ex for k in _MOTORS):
            motors = np.stack([ex[k][:N] for k in _MOTORS], axis=1)
            out[MOTOR_MAX.name] = float(motors.max())
            out[MOTOR_SATURATED.name] = float(
                100.0 * np.mean(np.any(motors >= SATURATION_LEVEL, axis=1)))
        if "unallocated_thrust" in ex:
            out[UNALLOCATED_MAX.name] = float(np.max(ex["unallocated_thrust"][:N]))
        return out

    def fly(self, problem: Any, u: np.ndarray, **options: Any) -> int:
        """``ilc-opt fly``: check and fly the input ``u`` of ``problem`` on a PX4 vehicle
        (:func:`~.fly.fly_input`; ``options``: ``url``, ``dry_run``, ``record``,
        ``corridor``, ``min_altitude``)."""
        from .fly import fly_input

        return fly_input(problem, u, **options)

    def draw_plots(self, ctx: PlotContext) -> None:
        """``flight_path_3d.png`` and ``motor_outputs.png`` of the selected trials."""
        history = ctx.history
        if not len(history):
            return
        N = ctx.reference.N
        paths = {}
        truth = all(k in history[0].extras for k in _TRUE_POS)
        for t in ctx.trials:
            rec = history[t]
            if truth:
                paths[rec.trial] = np.stack([rec.extras[k][:N] for k in _TRUE_POS], axis=1)
            else:
                values = ctx.values(rec)
                paths[rec.trial] = np.stack([values(c)[:N] for c in ("x", "y", "z")], axis=1)
        plot_task_paths(self.task, paths, ctx.out("flight_path_3d.png"),
                        title=f"{ctx.title or 'flight'}: flight paths "
                              f"({'true, SITL ground truth' if truth else 'PX4 estimate'})")
        if all(k in history[0].extras for k in _MOTORS):
            _plot_motors(ctx, N)


def _plot_motors(ctx: PlotContext, N: int) -> None:
    import matplotlib.pyplot as plt

    t = np.arange(N) * ctx.dt
    fig, axes = plt.subplots(4, 1, figsize=(9, 7.5), sharex=True)
    colors = plt.cm.viridis(np.linspace(0.0, 0.85, max(len(ctx.trials), 1)))
    for ax, name, i in zip(axes, _MOTORS, range(4), strict=True):
        for c, tr in zip(colors, ctx.trials, strict=True):
            rec = ctx.history[tr]
            ax.plot(t, rec.extras[name][:N], color=c, lw=0.9, label=f"trial {rec.trial}")
        ax.axhline(1.0, color="k", ls="--", lw=0.8)
        ax.axhline(SATURATION_LEVEL, color="tab:red", ls=":", lw=0.8)
        ax.set_ylabel(f"motor {i + 1}")
        ax.set_ylim(-0.02, 1.05)
    axes[0].legend(loc="lower right", fontsize=8, ncol=3)
    axes[-1].set_xlabel("time [s]")
    fig.suptitle(f"{ctx.title or 'flight'}: PX4 motor outputs (clipped at 1; "
                 f"dotted: {SATURATION_LEVEL} counts as saturated)")
    fig.tight_layout()
    atomic_write(ctx.out("motor_outputs.png"),  # never through a link at that name
                 lambda fh: fig.savefig(fh, format="png", dpi=110))
    plt.close(fig)
