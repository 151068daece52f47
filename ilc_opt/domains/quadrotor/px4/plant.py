"""PX4 as a plant: one trial = one flight of a fresh PX4 SITL instance, read from its ULog.

:class:`PX4SitlPlant` flies the ILC input of a PX4 problem: the learning model's inputs
``v_<l>`` are offsets of the offboard setpoint ``l`` in :data:`~.cascade.SETPOINT_LABELS`
(position, velocity, acceleration feed-forward, yaw) from its nominal value, the model's
exogenous input ``ref_<l>``; PX4 receives ``ref + v``. Each trial

1. boots a fresh PX4 SITL instance (so every trial starts from the same state: the same
   parameters, a new estimator) in a new working directory whose ``parameters.bson`` holds
   the vehicle's parameters (:attr:`PX4SitlPlant.params`, set once on a first boot and
   kept by PX4's own parameter file: the logger profile, a weaker vehicle, the
   positioning source are read at boot);
2. flies :func:`~.flight.fly_setpoints` (take-off, settle at the start, a random hold
   there (:attr:`PX4SitlPlant.phase_wait_s`), the setpoints paced by the vehicle's clock,
   landing);
3. stops the instance by its pid (also on Ctrl-C and on any error), keeps its ULog (as
   ``flight_NNN.ulg`` in the result directory of ``ilc-opt run``, else in ``log_dir``) and
   reads it onto the trial grid (:func:`~.flight_log.read_flight_log`).

The measurement: outputs ``x, y, z, psi`` from PX4's own estimate (EKF2's
``vehicle_local_position``), their truth (``vehicle_local_position_groundtruth``, SIH's
state) as ``y_true``; the auxiliary signals PX4 logs at the trial's rate are measured
(the motor commands ``m1..m4`` from ``actuator_motors``, the setpoint as flown ``sp_<l>``,
the estimated velocity ``dx, dy, dz``); the signals PX4 does not log at that rate are the
model's along its own simulation of the trial (the model's states are not all measurable:
its motor states and controller integrators are PX4-internal, so the trial is linearised
along the model's simulation, ``x = None``). Extras: ``true_x, true_y, true_z``,
``true_dx, true_dy, true_dz``, ``est_error`` (EKF2's position error [m]), ``motor1..4``
(PX4's motor outputs), ``motor_max``,
``unallocated_thrust`` and ``unallocated_torque`` (``control_allocator_status``).
"""

from __future__ import annotations

import math
import shutil
import tempfile
import time
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from ....core.plants import Measurement
from ....errors import ShapeError, ValueRangeError
from ....io.logs.flight_record import FlightRecordFile, write_flight_record
from ....io.logs.trial_log import TrialData, TrialLayout
from .flight import FlightAborted, FlightPlan, FlightRecord, SettleCriterion, fly_setpoints
from .flight_log import read_px4_trial
from .link import LinkLost, Px4Link
from .sitl import SitlError, start_sitl

__all__ = ["PX4SitlPlant", "PX4Trial", "SETPOINT_FIELDS", "LOGGER_PROFILE",
           "PRECISE_POSITIONING", "VisionFeed", "setpoints_of"]

#: the offboard setpoint's fields, in the order of :class:`~.flight.FlightPlan`
SETPOINT_FIELDS = ("x", "y", "z", "vx", "vy", "vz", "ax", "ay", "az", "yaw")
#: PX4's logger profile for a trial: default (1) + estimator replay (2) + high rate (16:
#: motor outputs, thrust/torque and attitude setpoints at their full rate) + vision (128)
LOGGER_PROFILE = 1 | 2 | 16 | 128


def PRECISE_POSITIONING(noise: float) -> dict[str, float | int]:  # noqa: N802
    """EKF2's parameters for an external position source of std ``noise`` [m]: vision
    horizontal and vertical position, velocity and heading fused (``EKF2_EV_CTRL``
    1 + 2 + 4 + 8), height from vision (``EKF2_HGT_REF`` 3), GPS, barometer and
    magnetometer off, the vision noise floors at ``noise`` [m] and ``noise`` [m/s]."""
    return {"EKF2_EV_CTRL": 15, "EKF2_HGT_REF": 3, "EKF2_GPS_CTRL": 0, "EKF2_BARO_CTRL": 0,
            "EKF2_MAG_TYPE": 5, "EKF2_EVP_NOISE": float(max(noise, 0.01)),
            "EKF2_EVV_NOISE": 0.05, "EKF2_EVA_NOISE": 0.02,
            "EKF2_EV_DELAY": 0.0}


_EARTH_RADIUS = 6_371_000.0  # [m], flat-earth conversion over a few hundred metres


@dataclass
class VisionFeed:
    """SITL's ground truth with noise, sent back to PX4 as an external position fix.

    On every ``HIL_STATE_QUATERNION`` (requested at 50 Hz) the true position -- latitude,
    longitude and altitude relative to the first message (the vehicle at rest where it
    booted), flat earth -- plus white noise of std ``noise`` [m], the true velocity plus
    white noise of std ``noise`` [m/s] (variance stated as 5 cm/s: EKF2 refused the
    vehicle as "horizontal velocity unstable" at 1 cm/s) and the true attitude go out as
    ``ODOMETRY``, stamped
    with the vehicle's own time (PX4 stamps it on arrival; its lag behind the truth
    measured 0 +- 10 ms). EKF2's tilt estimate still wanders by about a degree in flight
    (SIH's IMU noise), which no position source removes (docs/px4.md).
    """

    link: Px4Link
    noise: float
    rng: np.random.Generator
    origin: tuple[float, float, float] | None = None

    def start(self) -> None:
        """Request the ground truth and feed every message back."""
        self.link.add_handler(self._on)
        self.link.set_message_interval(115, 50.0)  # HIL_STATE_QUATERNION

    def _on(self, msg: Any) -> None:
        if msg.get_type() != "HIL_STATE_QUATERNION":
            return
        lat, lon, alt = msg.lat * 1e-7, msg.lon * 1e-7, msg.alt * 1e-3
        if self.origin is None:
            self.origin = (lat, lon, alt)
        lat0, lon0, alt0 = self.origin
        north = math.radians(lat - lat0) * _EARTH_RADIUS
        east = math.radians(lon - lon0) * _EARTH_RADIUS * math.cos(math.radians(lat0))
        noise = self.noise * self.rng.standard_normal(6)
        pos = np.array([north, east, alt0 - alt]) + noise[:3]
        vel = np.array([msg.vx, msg.vy, msg.vz]) * 0.01 + noise[3:]  # [cm/s] NED
        self.link.send_odometry(int(msg.time_usec), pos, msg.attitude_quaternion, vel,
                                self.noise**2, 0.05**2)


def setpoints_of(model: Any, exog: Any, u: np.ndarray) -> np.ndarray:
    """The offboard setpoints ``(N, 10)`` (:data:`SETPOINT_FIELDS`) of the ILC input ``u``
    of a PX4 model: ``ref_<l> + v_<l>``."""
    N = u.shape[0]
    W = model.exog(exog, N)
    ref = np.column_stack([W[:, model.exog_labels.index(f"ref_{f}")] for f in SETPOINT_FIELDS])
    v = np.column_stack([u[:, model.input_labels.index(f"v_{f}")] for f in SETPOINT_FIELDS])
    return ref + v


@dataclass(frozen=True)
class PX4Trial:
    """One flown trial: its measurement, the flight's record and its log on the grid."""

    measurement: Measurement
    flight: FlightRecord
    log: TrialData


@dataclass
class PX4SitlPlant:
    """PX4 SITL (SIH) as the plant of a PX4 problem (see the module docstring).

    Parameters
    ----------
    model : the learning model (:func:`~.cascade.px4_closed_loop`: inputs ``v_<l>``,
        exogenous ``ref_<l>``, outputs ``x, y, z, psi``).
    x0 : the model's initial state (at rest at the start).
    exog : the model's exogenous inputs ``{ref_<l>: (N,)}`` (the nominal setpoint).
    start, start_yaw : where the vehicle settles before sample 0 (NED [m], [rad]).
    params : PX4 parameters of the vehicle (``int`` values as INT32 parameters), set before
        the first flight and kept for every trial (e.g. ``{"SIH_T_MAX": 3.2}``).
    run_sitl : PX4 SITL's ``run-sitl`` (default: :func:`~.sitl.find_run_sitl`).
    speed : simulated-time speed-up (changes wall time only).
    instance : SITL instance index (MAVLink port offset); None: the lowest free one, so
        the workers of a sweep fly side by side.
    settle : the settling criterion at the start.
    log_dir : where the flight logs go without a result directory (default: a temporary
        directory, removed with the plant: a sweep keeps its rows, not its logs).
    precise_noise : None: PX4 positions itself (EKF2 on SIH's GPS-grade sensors). A std
        [m]: SITL's ground truth (``HIL_STATE_QUATERNION``, 50 Hz) plus white noise of that
        std (its velocity with 5 cm/s), drawn from ``default_rng((seed, trial))``, is fed to
        EKF2 as an external vision position, velocity and heading (``ODOMETRY``,
        :class:`VisionFeed`), with GPS, barometer and magnetometer fusion off
        (:func:`PRECISE_POSITIONING`): the positioning of RTK or motion capture.
    seed : seed of the precise position's noise and of the hold before sample 0.
    phase_wait_s : once settled at the start, the vehicle holds there a random
        ``U(0, phase_wait_s)`` seconds of its own time, drawn from
        ``default_rng((seed, trial, 1))``, before sample 0. SIH's sensor noise is a fixed
        function of its clock (its generator is seeded with a constant at boot), so two
        flights whose trials start at the same vehicle time fly the same noise
        realisation -- and settling, itself driven by that noise, tends to end at the same
        moments: re-flights of one input that started together differed by 0.05 in error
        norm (half-difference), the others by 0.4-0.6, and a learner whose trials
        coincided learned that noise as if it repeated. With the hold every trial starts at
        its own moment and draws its own realisation, as a real vehicle's flights do.
    stall_retries : how often an aborted flight (:class:`~.flight.FlightAborted`) or one
        whose link was lost (:class:`~.link.LinkLost`) is flown again.
    allocation : the allocation matrix by which the log's motor demand is derived
        (:class:`~.flight_log.PX4FlightPreset`; None: PX4's default airframe's).
    """

    model: Any
    x0: np.ndarray
    exog: Mapping[str, np.ndarray]
    start: np.ndarray
    start_yaw: float = 0.0
    params: Mapping[str, float | int] = field(default_factory=dict)
    run_sitl: str | None = None
    speed: float = 4.0
    instance: int | None = None
    settle: SettleCriterion = field(default_factory=SettleCriterion)
    log_dir: Path | None = None
    precise_noise: float | None = None
    seed: int = 0
    phase_wait_s: float = 5.0
    stall_retries: int = 3
    allocation: np.ndarray | None = field(default=None, repr=False)
    _claim: Callable[[Iterable[str]], None] | None = field(default=None, repr=False)
    _param_file: Path | None = field(default=None, repr=False)
    _tmp: tempfile.TemporaryDirectory[str] | None = field(default=None, init=False,
                                                          repr=False)
    _params_dir: tempfile.TemporaryDirectory[str] | None = field(default=None, init=False,
                                                                 repr=False)

    def __post_init__(self) -> None:
        missing = [f"v_{f}" for f in SETPOINT_FIELDS if f"v_{f}" not in self.model.input_labels]
        if missing:
            raise ValueRangeError(f"PX4 plant: model {self.model.name!r} lacks the setpoint "
                                  f"inputs {missing}")
        if not (np.isfinite(self.phase_wait_s) and self.phase_wait_s >= 0.0):
            raise ValueRangeError(f"PX4 plant: phase_wait_s={self.phase_wait_s}: expected "
                                  "a duration >= 0 [s]")
        self.start = np.asarray(self.start, dtype=float).reshape(3)
        self.x0 = np.asarray(self.x0, dtype=float)

    @property
    def measures(self) -> tuple[str, ...]:
        """The labels a trial reports besides the outputs: every auxiliary signal."""
        return tuple(self.model.signal_labels)

    def attach_results(self, directory: Path, claim: Callable[[Iterable[str]], None]) -> None:
        """Keep each trial's flight log in ``directory`` (``flight_NNN.ulg``), recording
        each name with ``claim`` before it is written (the result store's ownership)."""
        self.log_dir, self._claim = Path(directory), claim

    # ----------------------------------------------------------------- the flight
    def setpoints(self, u: np.ndarray) -> np.ndarray:
        """The setpoints ``(N, 10)`` PX4 receives for the ILC input ``u``: ``ref + v``."""
        return setpoints_of(self.model, self.exog, u)

    def _prepared_params(self) -> Path:
        """PX4's parameter file with :attr:`params` and the logger profile, written by
        PX4 itself on a first boot (PX4 reads its logger profile and estimator sources at
        boot)."""
        if self._param_file is not None and self._param_file.is_file():
            return self._param_file
        self._params_dir = tempfile.TemporaryDirectory(prefix="ilc-opt-px4-params-")
        work = Path(self._params_dir.name)
        with start_sitl(self.run_sitl, instance=self.instance, speed=self.speed,
                        workdir=work) as sitl:
            link = Px4Link(sitl.url)
            try:
                link.set_param("SDLOG_PROFILE", LOGGER_PROFILE, integer=True)
                extra = PRECISE_POSITIONING(self.precise_noise) if self.precise_noise else {}
                for name, value in {**self.params, **extra}.items():
                    link.set_param(name, value, integer=isinstance(value, int))
            finally:
                link.close()
            bson = work / "parameters.bson"
            before = bson.stat().st_mtime_ns if bson.exists() else 0
            end = time.monotonic() + 10.0
            while time.monotonic() < end:  # PX4 saves its parameters shortly after a change
                time.sleep(0.2)
                if bson.exists() and bson.stat().st_mtime_ns != before:
                    time.sleep(0.5)
                    break
        self._param_file = bson
        return bson

    def run_trial(self, u: np.ndarray, trial: int = 0) -> PX4Trial:
        """Fly one trial with ILC input ``u`` ``(N, nu)`` (see the module docstring); a
        flight aborted before its trial was flown as planned (:class:`~.flight.FlightAborted`:
        PX4 left offboard mode during take-off, as when SITL booted without its barometer,
        or the setpoint stream fell behind the simulated clock) or whose link fell silent
        (:class:`~.link.LinkLost`: a simulator starved on a loaded machine stops sending,
        seen once in a four-instance sweep at a load of 10) is flown again on a fresh
        instance, up to :attr:`stall_retries` times.

        Raises
        ------
        SitlError
            SITL missing or not starting, offboard/arming refused, link lost, no landing
            (the run then stops as failed and keeps every finished trial).
        """
        for attempt in range(self.stall_retries + 1):
            try:
                return self._fly_trial(u, trial)
            except (FlightAborted, LinkLost):
                if attempt == self.stall_retries:
                    raise
        raise AssertionError("unreachable")  # pragma: no cover

    def _fly_trial(self, u: np.ndarray, trial: int) -> PX4Trial:
        model = self.model
        u = np.asarray(u, dtype=float)
        if u.ndim != 2 or u.shape[1] != model.nu:
            raise ShapeError(f"PX4 plant: u has shape {u.shape}, expected (N, {model.nu})")
        N, dt = u.shape[0], float(model.dt)
        plan = FlightPlan(self.setpoints(u), dt, self.start, self.start_yaw)
        bson = self._prepared_params()
        work = Path(tempfile.mkdtemp(prefix=f"ilc-opt-px4-trial{trial}-"))
        shutil.copy2(bson, work / "parameters.bson")
        try:
            with start_sitl(self.run_sitl, instance=self.instance, speed=self.speed,
                            workdir=work) as sitl:
                link = Px4Link(sitl.url)
                try:
                    if self.precise_noise:
                        VisionFeed(link, self.precise_noise,
                                   np.random.default_rng((self.seed, trial))).start()
                    wait = np.random.default_rng((self.seed, trial, 1)).uniform(
                        0.0, self.phase_wait_s)
                    record = fly_setpoints(link, plan, settle=self.settle, wait_s=wait)
                except SitlError as exc:
                    sitl.stop()
                    raise type(exc)(f"{exc}{self._keep_failed(sitl.flight_logs(), trial)}"
                                    ) from None
                finally:
                    link.close()
                sitl.stop()
                logs = sitl.flight_logs()
            if not logs:
                raise SitlError(f"PX4 wrote no flight log in {work / 'log'}")
            kept = self._keep(logs[-1], trial, u, record)
        finally:
            shutil.rmtree(work, ignore_errors=True)
        layout = TrialLayout(N=N, dt=dt, input_labels=tuple(model.input_labels),
                             output_labels=tuple(model.output_labels),
                             state_labels=tuple(model.state_labels),
                             signal_labels=tuple(model.signal_labels))
        data = read_px4_trial(kept, layout, u, record.t0_us, trial=trial,
                              allocation=self.allocation)
        meas = replace(data.measurement(model, self.x0, self.exog),
                       w=model.exog(self.exog, N))
        return PX4Trial(meas, record, data)

    def _keep_failed(self, logs: list[Path], trial: int) -> str:
        """Keep a failed flight's ULog as ``flight_NNN.failed.ulg``; the message tail."""
        if not logs:
            return ""
        target = self._copy(logs[-1], f"flight_{trial:03d}.failed.ulg")
        return f" (the flight's log: {target})"

    def _copy(self, ulog: Path, name: str) -> Path:
        if self.log_dir is None:  # no result directory (a sweep): removed with the plant
            self._tmp = tempfile.TemporaryDirectory(prefix="ilc-opt-px4-logs-")
            self.log_dir = Path(self._tmp.name)
        if self._claim is not None:
            self._claim([name])
        self.log_dir.mkdir(parents=True, exist_ok=True)
        target = self.log_dir / name
        tmp = target.with_name(f".{name}.tmp")
        shutil.copyfile(ulog, tmp)
        tmp.replace(target)
        return target

    def _keep(self, ulog: Path, trial: int, u: np.ndarray, record: FlightRecord) -> Path:
        """Keep the flight's ULog as ``flight_NNN.ulg`` beside its flight record (the input
        flown and the vehicle time of sample 0, :mod:`ilc_opt.io.logs.flight_record`)."""
        stem = f"flight_{trial:03d}"
        names = [f"{stem}.ulg", f"{stem}.json", f"{stem}_input.csv"]
        if self._claim is not None:
            self._claim(names)
        target = self._copy(ulog, names[0])
        assert self.log_dir is not None
        write_flight_record(self.log_dir / names[1], FlightRecordFile(
            t0_us=record.t0_us, input=names[2], trial=trial, wall_s=record.wall_s,
            trial_wall_s=record.trial_wall_s, settle_s=record.settle_s,
            late_max_s=record.late_max_s, speed=self.speed),
            u, tuple(self.model.input_labels), float(self.model.dt))
        return target

    def run(self, u: np.ndarray, trial: int) -> Measurement:
        """The plant protocol: one trial's :class:`~ilc_opt.core.plants.Measurement`."""
        return self.run_trial(u, trial).measurement
