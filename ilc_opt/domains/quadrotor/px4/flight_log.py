"""A PX4 flight log (ULog) read as a trial of a PX4 problem, the same way for every caller.

:class:`PX4FlightPreset` is the ``--preset px4`` of the PX4 problems: it derives, from the
topics of a PX4 ULog, the labels of the PX4 cascade model and the plant-side extras

=========================================  ===============================================
PX4 topic.field                            label / extra
=========================================  ===============================================
``vehicle_local_position.x, y, z``         outputs ``x, y, z`` (EKF2's estimate, NED) [m]
``vehicle_local_position.heading``         output ``psi`` [rad], unwrapped
``vehicle_local_position.vx, vy, vz``      signals ``dx, dy, dz`` [m/s]
``vehicle_attitude_setpoint.q_d``          signal ``tilt`` [rad] of the thrust setpoint
``actuator_motors.control[0..3]``          signals ``m1..m4`` and extras ``motor1..4``
                                           (PX4's normalised motor commands, clipped to
                                           [0, 1] by its allocator)
``vehicle_local_position_groundtruth``     extras ``true_x, true_y, true_z``,
                                           ``true_dx, true_dy, true_dz`` (SIH's truth; not
                                           in a real vehicle's log)
``vehicle_attitude_groundtruth.q``         extra ``true_psi`` [rad]
``vehicle_thrust_setpoint.xyz``            extras ``thrust_setpoint_x, _y, _z``
``vehicle_torque_setpoint.xyz``            extras ``torque_setpoint_x, _y, _z``
                                           (PX4's normalised thrust and torques, FRD)
both setpoints                             signals ``md1..md4``: the motor commands the
                                           allocator is asked for before desaturation,
                                           ``M [tau, 0, 0, T_z]``
                                           (:func:`~.cascade.allocation_demand`; equal to
                                           ``actuator_motors`` within 1e-6 while in [0, 1]),
                                           zero-phase low-passed at 5 Hz
                                           (:data:`DEMAND_CUTOFF_HZ`)
``control_allocator_status``               extras ``unallocated_thrust`` (z) and
                                           ``unallocated_torque`` (norm), normalised, held
                                           between their 5 Hz samples
=========================================  ===============================================

:func:`read_px4_trial` cuts a flight onto a trial's grid with the toolkit's log pipeline
(:func:`ilc_opt.io.logs.trial_log.assemble_trial`: estimates interpolated at ``t_k``), the
input being the one flown (``trajectory_setpoint`` is logged at 5 Hz only, so it comes
from the plan, not the log), and sample 0 at the vehicle time ``t0`` [us since PX4's
boot, the clock of its log]. :class:`~.plant.PX4SitlPlant` and ``ilc-opt update --preset
px4`` both read flights this way, so both learn the same next setpoints from one log.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ....core.filters import ZeroPhaseLowpass
from ....errors import ValueRangeError
from ....io.logs.trial_log import Series, TrialData, TrialLayout, assemble_trial
from ....io.logs.ulog import read_ulog_series, ulog_start_us
from .cascade import PX4Params, allocation_demand, px4_allocation_matrix
from .preset import quat_to_euler

__all__ = ["PX4FlightPreset", "read_px4_trial", "REQUIRED_TOPICS", "px4_flight_preset",
           "DEMAND_CUTOFF_HZ"]

#: cut-off [Hz] of the zero-phase low-pass of the motor demand read from a log: SIH's IMU
#: noise makes the rate controller's torque jitter by 0.02-0.04 RMS (spikes to 0.27) at
#: its 250 Hz, which no setpoint can change and which a trial's grid would alias; the
#: demand a plan can move (the thrust and the attitude's response to the setpoints) lies
#: well below it
DEMAND_CUTOFF_HZ = 5.0

#: topics every PX4 trial log must hold
REQUIRED_TOPICS = ("vehicle_local_position", "actuator_motors")


@dataclass
class PX4FlightPreset:
    """The PX4 problems' topic preset (see the module docstring).

    Parameters
    ----------
    allocation : the normalised allocation matrix ``M`` (4 x 6) by which the motor demand
        ``md1..md4`` is derived (:func:`~.cascade.px4_allocation_matrix`; default: that of
        PX4's default airframe, ``sihsim_quadx``).

    Attributes
    ----------
    extras : the plant-side series the last call derived (the truth only where the log
        has SITL's ground truth).
    """

    allocation: np.ndarray | None = None
    extras: tuple[str, ...] = field(default=(), init=False)

    def __call__(self, series: dict[str, Series]) -> dict[str, Series]:
        topics = {name.split(".", 1)[0] for name in series}
        missing = [t for t in REQUIRED_TOPICS if t not in topics]
        if missing:
            raise ValueRangeError(f"lacks the topic {missing[0]!r} a PX4 trial needs")
        out: dict[str, Series] = {}
        lp = "vehicle_local_position"
        for lab, f in (("x", "x"), ("y", "y"), ("z", "z"), ("dx", "vx"), ("dy", "vy"),
                       ("dz", "vz")):
            out[lab] = series[f"{lp}.{f}"]
        h = series[f"{lp}.heading"]
        out["psi"] = Series(h.t, np.unwrap(h.v), h.source)
        sp = "vehicle_attitude_setpoint"
        if sp in topics:  # the tilt of the thrust setpoint: cos = 1 - 2 (qx^2 + qy^2)
            qx, qy = series[f"{sp}.q_d[1]"], series[f"{sp}.q_d[2]"]
            c = np.clip(1.0 - 2.0 * (qx.v**2 + qy.v**2), -1.0, 1.0)
            out["tilt"] = Series(qx.t, np.arccos(c), f"{sp}.q_d -> tilt")
        extras: list[str] = []
        for i in range(4):
            s = series[f"actuator_motors.control[{i}]"]
            out[f"m{i + 1}"] = out[f"motor{i + 1}"] = s
            extras.append(f"motor{i + 1}")
        gt = "vehicle_local_position_groundtruth"
        if gt in topics:
            for lab, f in (("x", "x"), ("y", "y"), ("z", "z"), ("dx", "vx"), ("dy", "vy"),
                           ("dz", "vz")):
                out[f"true_{lab}"] = series[f"{gt}.{f}"]
                extras.append(f"true_{lab}")
        att = "vehicle_attitude_groundtruth"
        if att in topics:
            q = [series[f"{att}.q[{i}]"] for i in range(4)]
            psi = np.unwrap(quat_to_euler(np.stack([s.v for s in q], axis=1))[:, 2])
            out["true_psi"] = Series(q[0].t, psi, f"{att}.q -> psi")
            extras.append("true_psi")
        for topic, name in (("vehicle_thrust_setpoint", "thrust_setpoint"),
                            ("vehicle_torque_setpoint", "torque_setpoint")):
            if topic in topics:  # PX4's normalised thrust (body z) and torques (FRD)
                for i, axis in enumerate("xyz"):
                    out[f"{name}_{axis}"] = series[f"{topic}.xyz[{i}]"]
                    extras.append(f"{name}_{axis}")
        thr, tq = "vehicle_thrust_setpoint", "vehicle_torque_setpoint"
        if thr in topics and tq in topics:
            out.update(self._demand(series, thr, tq))
        ca = "control_allocator_status"
        if ca in topics:
            th = series[f"{ca}.unallocated_thrust[2]"]
            tq = np.linalg.norm(np.stack([series[f"{ca}.unallocated_torque[{i}]"].v
                                          for i in range(3)], axis=1), axis=1)
            out["unallocated_thrust"] = _held(Series(th.t, np.abs(th.v), th.source))
            out["unallocated_torque"] = _held(Series(th.t, tq, f"{ca}.unallocated_torque"))
            extras += ["unallocated_thrust", "unallocated_torque"]
        self.extras = tuple(extras)
        return out

    def _demand(self, series: dict[str, Series], thr: str, tq: str) -> dict[str, Series]:
        """``md1..md4`` on the torque setpoint's stamps (the thrust setpoint, published
        with it by the rate controller, interpolated onto them), zero-phase low-passed at
        :data:`DEMAND_CUTOFF_HZ`."""
        mix = (px4_allocation_matrix(PX4Params()) if self.allocation is None
               else np.asarray(self.allocation, dtype=float))
        torque = [series[f"{tq}.xyz[{i}]"] for i in range(3)]
        t = torque[0].t
        thrust = series[f"{thr}.xyz[2]"]
        md = np.asarray(allocation_demand(mix, np.stack([s.v for s in torque], axis=1),
                                          np.interp(t, thrust.t, thrust.v)))
        step = float(np.median(np.diff(t))) if t.size > 1 else 0.0
        if t.size > 12 and 0.0 < step < 0.5 / DEMAND_CUTOFF_HZ:
            md = ZeroPhaseLowpass(DEMAND_CUTOFF_HZ, step)(md)
        return {f"md{i + 1}": Series(t, md[:, i], f"{thr}, {tq} -> md{i + 1} (low-passed)")
                for i in range(4)}


def _held(s: Series, step: float = 0.01) -> Series:
    """A slowly logged series (``control_allocator_status``: 5 Hz) held between its
    samples, as a series every ``step`` seconds (so the trial grid reads the last value)."""
    t = np.arange(s.t[0], s.t[-1] + 0.5 * step, step)
    idx = np.searchsorted(s.t, t, side="right") - 1
    return Series(t, s.v[np.clip(idx, 0, None)], f"{s.source} (held)")


def px4_flight_preset(layout: object, allocation: np.ndarray | None = None
                      ) -> PX4FlightPreset:
    """The preset factory of :attr:`~.domain.PX4Domain.log_presets`."""
    return PX4FlightPreset(allocation=allocation)


def read_px4_trial(path: str | Path, layout: TrialLayout, u: np.ndarray, t0_us: int,
                   *, trial: int | None = None,
                   allocation: np.ndarray | None = None) -> TrialData:
    """The flight log ``path`` as a trial of ``layout`` flown with the input ``u``, sample 0
    at the vehicle time ``t0_us`` (module docstring); ``allocation`` as for
    :class:`PX4FlightPreset`.

    Raises
    ------
    ValueRangeError
        The file cannot be read, lacks a needed topic (named with the file), or does not
        cover the trial.
    """
    series = read_ulog_series(path)
    preset = PX4FlightPreset(allocation=allocation)
    try:
        series = {**series, **preset(series)}
    except ValueRangeError as exc:
        raise ValueRangeError(f"ULog {str(path)!r}: {exc}") from None
    start = (int(t0_us) - ulog_start_us(path)) * 1e-6
    return assemble_trial(series, layout, start=start, applied_input=u,
                          extras=preset.extras, source=str(path), trial=trial)
