"""Logged trials in and out: resampling, CSV / ULog / ROS 2 bag readers, exports, CLI.

The logs are made from a trial of the default study run on its simulated plant, written
in each format by an independent writer (tests/ulog_writer.py for ULog, rosbags' writer
for bags), read back through the toolkit and compared with the plant's arrays.
"""

from __future__ import annotations

import sys

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from ilc_opt._json import json_safe
from ilc_opt.errors import ConstraintError, LabelError, ValueRangeError
from ilc_opt.io.logs.export import export_next, read_export
from ilc_opt.io.logs.reading import LogReading
from ilc_opt.io.logs.trial_log import Series, TrialLayout, assemble_trial, resample
from ilc_opt.io.logs.update import learn_from_trial, predicted_violations, read_trial
from ilc_opt.problems.problem import build_problem, load_problem_module

pytest.importorskip("pyulog")
pytest.importorskip("rosbags")

from ulog_writer import ULogWriter  # noqa: E402  (tests/ is on sys.path under pytest)

from ilc_opt.domains.quadrotor.px4 import px4_quad_x_allocation  # noqa: E402

PROBLEM = "problems/opl_inspection.py"


@pytest.fixture(scope="module")
def study():
    """The default study and one plant trial with a non-zero ILC input."""
    problem = build_problem(PROBLEM)
    N = problem.reference.N
    t = problem.dt * np.arange(N)
    u = np.stack([0.05 * np.sin(0.7 * t), 2e-3 * np.cos(0.5 * t), -2e-3 * np.sin(0.3 * t),
                  1e-3 * np.sin(0.2 * t)], axis=1)
    meas = problem.plant.run(u, 3)
    return problem, u, meas


def _labels(problem):
    m = problem.model
    return m.input_labels, m.output_labels, m.state_labels


def _write_csv(path, stamps, columns, fmt_time):
    names = list(columns)
    rows = [",".join(["time", *names])]
    n = len(stamps)
    for k in range(n):
        cells = [fmt_time(stamps[k])]
        for c in names:
            v = columns[c]
            cells.append(f"{v[k]:.17g}" if k < len(v) else "")
        rows.append(",".join(cells))
    path.write_text("\n".join(rows) + "\n")


def _study_columns(problem, u, meas):
    ins, outs, states = _labels(problem)
    cols = {lab: u[:, i] for i, lab in enumerate(ins)}
    cols.update({f"meas_{lab}": meas.y[:, i] for i, lab in enumerate(outs)})
    cols.update({f"state_{lab}": meas.x[:, i] for i, lab in enumerate(states)})
    cmap = {lab: f"meas_{lab}" for lab in outs} | {lab: f"state_{lab}" for lab in states}
    # the measured thrust and torques: the rotor-limit group is predicted from them
    sigs = problem.model.signal_labels
    cols.update({f"sig_{lab}": meas.signals[:, i] for i, lab in enumerate(sigs)})
    cmap |= {lab: f"sig_{lab}" for lab in sigs}
    return cols, cmap


# ----------------------------------------------------------------- resampling


def test_linear_interpolation_of_an_off_rate_log_is_within_the_interpolation_bound():
    rng = np.random.default_rng(1)
    h, w = 0.004, 3.0  # a 250 Hz log of sin(w t) with 0.2 ms stamp jitter
    t = np.arange(0, 2.0, h) + rng.uniform(-2e-4, 2e-4, 500)
    s = Series(t, np.sin(w * t), "sig")
    grid = 0.1 + 0.02 * np.arange(90)
    vals, how = resample(s, grid, "linear", 0.005, 0.1)
    assert how == "linear"
    hmax = np.diff(t).max()
    assert np.max(np.abs(vals - np.sin(w * grid))) <= hmax**2 / 8 * w**2 * 1.0001


def test_zero_order_hold_takes_the_last_sample_within_the_jitter_tolerance():
    # a 10 Hz input log, one stamp 0.1 ms late of the grid point 0.2 s
    t = np.array([0.0, 0.1, 0.2001, 0.3, 0.4])
    s = Series(t, np.array([1.0, 2.0, 3.0, 4.0, 5.0]), "u")
    grid = 0.02 * np.arange(20)
    vals, how = resample(s, grid, "zoh", 0.005, 0.2)
    assert how == "zoh"
    expected = np.array([1, 1, 1, 1, 1, 2, 2, 2, 2, 2, 3, 3, 3, 3, 3, 4, 4, 4, 4, 4.0])
    np.testing.assert_array_equal(vals, expected)


@pytest.mark.parametrize("t, v, grid, match", [
    (np.array([0.0, 0.02, 0.04]), np.zeros(3), 0.02 * np.arange(4), "covers"),
    (np.array([0.0, 0.02, 0.02, 0.04]), np.zeros(4), 0.02 * np.arange(3), "do not increase"),
    (np.array([0.0, 0.02, 0.5, 0.52]), np.zeros(4), 0.02 * np.arange(20), "no sample for"),
    (np.array([0.0, 0.02, 0.04]), np.array([0, np.nan, 0]), 0.02 * np.arange(3), "finite"),
])
def test_bad_log_signals_are_refused_with_the_signal_named(t, v, grid, match):
    with pytest.raises(ValueRangeError, match=f"'sig'.*{match}"):
        resample(Series(t, v, "sig"), grid, "linear", 0.005, 0.1)


def test_partial_states_select_the_model_simulation_and_say_why(study):
    problem, u, meas = study
    layout = TrialLayout.from_problem(problem)
    ins, outs, _ = _labels(problem)
    t = problem.dt * np.arange(layout.N + 1)
    ser = {lab: Series(t[:-1], u[:, i], lab) for i, lab in enumerate(ins)}
    ser |= {f"m_{lab}": Series(t[:-1], meas.y[:, i], lab) for i, lab in enumerate(outs)}
    ser |= {"phi": Series(t, meas.x[:, 0], "phi")}
    cmap = {lab: f"m_{lab}" for lab in outs}
    trial = assemble_trial(ser, layout, cmap)
    assert trial.linearisation == "model simulation" and trial.x is None
    assert "'theta'" in trial.reason and "phi" in trial.reason
    with pytest.raises(LabelError, match="v_U2"):
        assemble_trial({k: v for k, v in ser.items() if k != "v_U2"}, layout, cmap)


# --------------------------------------------------------------------- CSV


def test_jittered_microsecond_csv_gives_the_clean_trial_and_next_input(study, tmp_path):
    problem, u, meas = study
    cols, cmap = _study_columns(problem, u, meas)
    N = problem.reference.N
    k = np.arange(N + 1)
    clean = tmp_path / "clean.csv"
    _write_csv(clean, problem.dt * k, cols, lambda s: f"{s:.6f}")
    rng = np.random.default_rng(7)
    epoch_us = 1_765_000_123_456_789  # integer microseconds since the epoch
    stamps = epoch_us + np.round(1e6 * (problem.dt * k + rng.uniform(-2e-4, 2e-4, k.size)))
    jittered = tmp_path / "jittered.csv"
    _write_csv(jittered, stamps.astype(np.int64), cols, lambda s: str(int(s)))

    a = read_trial(clean, problem, LogReading(column_map=cmap))
    b = read_trial(jittered, problem, LogReading(column_map=cmap, time_unit="us"))
    assert a.linearisation == b.linearisation == "logged states"
    for name in ("u", "y", "x"):
        ref, got = getattr(a, name), getattr(b, name)
        assert np.linalg.norm(got - ref) <= 1e-6 * np.linalg.norm(ref)
    np.testing.assert_allclose(a.x, meas.x, rtol=0, atol=1e-12)
    np.testing.assert_allclose(a.u, u, rtol=0, atol=1e-15)
    problem.law.reset()
    na, _ = learn_from_trial(problem, a)
    problem.law.reset()
    nb, _ = learn_from_trial(problem, b)
    assert np.linalg.norm(nb.u_next - na.u_next) <= 1e-6 * np.linalg.norm(na.u_next)
    assert set(b.resampling.values()) == {"aligned"}


# -------------------------------------------------------------------- ULog


def _px4_ulog(path, problem, u, meas, rng):
    """The trial as a PX4 ULog: local position, attitude quaternion, body rates, PWM."""
    N, dt = problem.reference.N, problem.dt
    x = meas.x
    phi, theta, psi = x[:, 0], x[:, 1], x[:, 2]
    dphi, dtheta, dpsi = x[:, 6], x[:, 7], x[:, 8]
    # body rates from Euler-angle rates (the inverse of the Z-Y-X kinematics)
    p = dphi - np.sin(theta) * dpsi
    q = np.cos(phi) * dtheta + np.sin(phi) * np.cos(theta) * dpsi
    r = -np.sin(phi) * dtheta + np.cos(phi) * np.cos(theta) * dpsi
    quat = Rotation.from_euler("ZYX", np.stack([psi, theta, phi], axis=1)).as_quat()
    quat = quat[:, [3, 0, 1, 2]]  # (w, x, y, z) as PX4
    A = px4_quad_x_allocation()
    om_sq = meas.signals @ np.linalg.inv(A).T
    assert om_sq.min() > 0
    pwm = 1000.0 + 1000.0 * np.sqrt(om_sq) / 700.0
    boot, t0 = 5_000_000, 12_345_678  # log start and trial start [us since boot]
    w = ULogWriter(boot)
    lp = w.add_topic("vehicle_local_position", [("float", f) for f in
                                                ("x", "y", "z", "vx", "vy", "vz")])
    att = w.add_topic("vehicle_attitude", [("float[4]", "q")])
    av = w.add_topic("vehicle_angular_velocity", [("uint64_t", "timestamp_sample"),
                                                  ("float[3]", "xyz")])
    ao = w.add_topic("actuator_outputs", [("uint32_t", "noutputs"), ("float[16]", "output")])
    ilc = w.add_topic("ilc_input", [("float", f"v_U{i}") for i in range(1, 5)])
    # the vehicle topics run from 1 s before the trial to 0.5 s after it (hovering at x_0
    # before, holding x_N after); the ILC input topic exists during the trial only
    for k in range(-50, N + 26):
        def stamp(k=k):
            return int(t0 + round(1e6 * k * dt) + rng.integers(-200, 201))
        i = min(max(k, 0), N)
        w.write(lp, stamp(), [*x[i, 3:6], *x[i, 9:12]])
        ts = stamp()  # attitude and rates of one gyro sample, published 0.3 ms later
        w.write(att, ts, [quat[i]])
        w.write(av, ts + 300, [ts, [p[i], q[i], r[i]]])
        w.write(ao, stamp(), [4, [*pwm[min(i, N - 1)], *np.zeros(12)]])
        if 0 <= k < N:
            w.write(ilc, stamp(), list(u[k]))
    w.save(path)
    return (t0 - boot) * 1e-6


ILC_MAP = [f"v_U{i}=ilc_input.v_U{i}" for i in range(1, 5)]


def test_px4_ulog_round_trip_recovers_the_trial_and_exports_read_back(study, tmp_path):
    problem, u, meas = study
    ulg = tmp_path / "flight.ulg"
    start = _px4_ulog(ulg, problem, u, meas, np.random.default_rng(3))
    trial = read_trial(ulg, problem, LogReading(preset="px4", column_map=ILC_MAP, start=start),
                       trial=3)
    assert trial.linearisation == "logged states", trial.reason
    assert set(trial.resampling.values()) == {"aligned"}

    def close(got, ref):  # float32 storage in the log
        scale = np.maximum(np.abs(ref).max(axis=0), 1e-3)
        assert np.all(np.abs(got - ref) <= 1e-5 * scale)

    close(trial.u, u)
    close(trial.x, meas.x)
    close(trial.y, meas.x[:-1, [3, 4, 5, 2]])  # the plant's noise-free outputs
    close(trial.signal_array(("U1", "U2", "U3", "U4")), meas.signals)
    assert set(trial.extras) == {"omega1", "omega2", "omega3", "omega4"}

    problem.law.reset()
    nt, res = learn_from_trial(problem, trial)
    assert trial.linearisation == "logged states"
    assert res.update.solve.status in ("success", "solved")  # HPIPM / OSQP
    for name in ("next.csv", "next.npz", "next_bag"):
        path = export_next(tmp_path / name, nt)
        back = read_export(path)
        assert back.input_labels == nt.input_labels
        np.testing.assert_array_equal(back.u_next, nt.u_next)
        np.testing.assert_allclose(back.time, nt.time, rtol=0, atol=1e-9)
        assert set(back.predicted) == set(nt.predicted)
        for lab in nt.predicted:
            np.testing.assert_array_equal(back.predicted[lab], nt.predicted[lab])
        assert back.units["v_U1"] == "N" and back.units["x"] == "m"
        md = back.metadata
        assert md["problem"] == "opl_inspection" and md["trial"] == 3
        assert md["version"] and md["settings"]["mass_scale"] == 1.10
        assert md["solve"]["status"] in ("success", "solved")
    # the exported CSV is the --applied input of the next flight
    again = read_trial(ulg, problem, LogReading(preset="px4", applied=tmp_path / "next.csv",
                                                start=start))
    np.testing.assert_array_equal(again.u, nt.u_next)
    assert again.resampling["v_U1"] == "given"


def test_check_limits_flags_a_prediction_off_the_conductor_tube(study, tmp_path):
    problem, u, meas = study
    cols, cmap = _study_columns(problem, u, meas)
    log = tmp_path / "trial.csv"
    _write_csv(log, problem.dt * np.arange(problem.reference.N + 1), cols,
               lambda s: f"{s:.6f}")
    problem.law.reset()
    nt, _ = learn_from_trial(problem, read_trial(log, problem, LogReading(column_map=cmap)))
    assert predicted_violations(problem, nt) == {}
    moved = dict(nt.predicted, y=nt.predicted["y"] + 0.5)
    bad = predicted_violations(problem, type(nt)(nt.time, nt.input_labels, nt.u_next, moved))
    assert "cable:span_1" in bad and bad["cable:span_1"] > 0.3


# ------------------------------------------------------------ ROS 2 bags


def test_ros2_bag_round_trip_with_header_stamps_and_receive_times(study, tmp_path):
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore

    problem, u, meas = study
    ts = get_typestore(Stores.ROS2_HUMBLE)
    Odom, F64 = ts.types["nav_msgs/msg/Odometry"], ts.types["std_msgs/msg/Float64MultiArray"]
    Header, Time = ts.types["std_msgs/msg/Header"], ts.types["builtin_interfaces/msg/Time"]
    geo = {n: ts.types[f"geometry_msgs/msg/{n}"] for n in
           ("PoseWithCovariance", "TwistWithCovariance", "Pose", "Twist", "Point",
            "Quaternion", "Vector3")}
    Layout, Dim = ts.types["std_msgs/msg/MultiArrayLayout"], ts.types[
        "std_msgs/msg/MultiArrayDimension"]
    N, dt = problem.reference.N, problem.dt
    rng = np.random.default_rng(5)
    t0 = 1_765_000_000_000_000_000  # ns since the epoch
    bag = tmp_path / "flight_bag"
    with Writer(bag, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        c_odom = writer.add_connection("/odom", Odom.__msgtype__, typestore=ts)
        c_state = writer.add_connection("/state", F64.__msgtype__, typestore=ts)
        c_in = writer.add_connection("/ilc/input", F64.__msgtype__, typestore=ts)
        lay = Layout(dim=[Dim(label="", size=0, stride=0)], data_offset=0)
        for k in range(N + 1):
            tk = t0 + round(k * dt * 1e9)
            st = tk + int(rng.integers(-200_000, 200_001))  # 0.2 ms header-stamp jitter
            pos = geo["Point"](x=meas.x[k, 3], y=meas.x[k, 4], z=meas.x[k, 5])
            pose = geo["PoseWithCovariance"](
                pose=geo["Pose"](position=pos, orientation=geo["Quaternion"](
                    x=0.0, y=0.0, z=0.0, w=1.0)), covariance=np.zeros(36))
            twist = geo["TwistWithCovariance"](twist=geo["Twist"](
                linear=geo["Vector3"](x=0.0, y=0.0, z=0.0),
                angular=geo["Vector3"](x=0.0, y=0.0, z=0.0)), covariance=np.zeros(36))
            # the receive time lags the header stamp by 3 ms: the header stamp counts
            msg = Odom(header=Header(stamp=Time(sec=st // 10**9, nanosec=st % 10**9),
                                     frame_id="ned"), child_frame_id="frd", pose=pose,
                       twist=twist)
            writer.write(c_odom, st + 3_000_000, ts.serialize_cdr(msg, Odom.__msgtype__))
            writer.write(c_state, tk + int(rng.integers(-200_000, 200_001)),
                         ts.serialize_cdr(F64(layout=lay, data=meas.x[k].copy()),
                                          F64.__msgtype__))
            if k < N:
                writer.write(c_in, tk + int(rng.integers(-200_000, 200_001)),
                             ts.serialize_cdr(F64(layout=lay, data=u[k].copy()),
                                              F64.__msgtype__))
    ins, outs, states = _labels(problem)
    cmap = [f"{lab}=/state.data[{i}]" for i, lab in enumerate(states)]
    cmap += [f"{lab}=/ilc/input.data[{i}]" for i, lab in enumerate(ins)]
    cmap += [f"{c}=/odom.pose.pose.position.{c}" for c in ("x", "y", "z")]
    cmap += ["psi=/state.data[2]"]
    trial = read_trial(bag, problem, LogReading(column_map=cmap))
    assert trial.linearisation == "logged states"
    assert set(trial.resampling.values()) == {"aligned"}
    np.testing.assert_array_equal(trial.u, u)
    np.testing.assert_array_equal(trial.x, meas.x)
    np.testing.assert_array_equal(trial.y, meas.x[:-1, [3, 4, 5, 2]])
    problem.law.reset()
    # the bag has no thrust/torque topic: the rotor-limit group needs U1..U4, so the
    # model's values along the logged states are asked for explicitly
    with pytest.raises(ConstraintError, match="rotor_limits.*'U1'"):
        learn_from_trial(problem, trial)
    nt, _ = learn_from_trial(problem, trial, signal_source="model")
    back = read_export(export_next(tmp_path / "next_bag", nt))
    np.testing.assert_array_equal(back.u_next, nt.u_next)
    assert back.metadata["settings"] == json_safe(problem.settings)


def test_ros_enu_bag_round_trip_gives_the_ned_trial_and_the_clean_next_input(study, tmp_path):
    """A ROS 2 bag in ROS conventions (REP 103/105: Odometry in ENU with the body FLU,
    quaternion x, y, z, w, twist in the body frame), written with rosbags' writer from the
    study's trial, read with ``--preset ros_enu``: the NED/FRD trial and the next input of
    the same trial logged in the toolkit's own frames."""
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore

    problem, u, meas = study
    ts = get_typestore(Stores.ROS2_HUMBLE)
    T = {n: ts.types[n] for n in (
        "nav_msgs/msg/Odometry", "std_msgs/msg/Float64MultiArray", "std_msgs/msg/Header",
        "builtin_interfaces/msg/Time", "std_msgs/msg/MultiArrayLayout",
        "std_msgs/msg/MultiArrayDimension", *(f"geometry_msgs/msg/{g}" for g in (
            "PoseWithCovariance", "TwistWithCovariance", "Pose", "Twist", "Point",
            "Quaternion", "Vector3")))}
    g = {k.split("/")[-1]: v for k, v in T.items()}
    enu = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])  # NED <-> ENU
    flu = np.diag([1.0, -1.0, -1.0])                                       # FRD <-> FLU
    N, dt, x = problem.reference.N, problem.dt, meas.x
    phi, theta, psi = x[:, 0], x[:, 1], x[:, 2]
    dphi, dtheta, dpsi = x[:, 6], x[:, 7], x[:, 8]
    pqr = np.stack([dphi - np.sin(theta) * dpsi,
                    np.cos(phi) * dtheta + np.sin(phi) * np.cos(theta) * dpsi,
                    -np.sin(phi) * dtheta + np.cos(phi) * np.cos(theta) * dpsi], axis=1)
    R_ned = Rotation.from_euler("ZYX", np.stack([psi, theta, phi], axis=1)).as_matrix()
    quat = Rotation.from_matrix(enu @ R_ned @ flu).as_quat()  # (x, y, z, w), FLU -> ENU
    v_body = np.einsum("tji,tj->ti", R_ned, x[:, 9:12]) @ flu.T  # R^T v, then FRD -> FLU
    # a level vehicle nose north has ROS yaw +pi/2
    assert Rotation.from_matrix(enu @ np.eye(3) @ flu).as_euler("ZYX")[0] == pytest.approx(
        np.pi / 2)
    rng = np.random.default_rng(11)
    t0 = 1_765_000_000_000_000_000
    bag = tmp_path / "ros_bag"
    lay = g["MultiArrayLayout"](dim=[g["MultiArrayDimension"](label="", size=0, stride=0)],
                                data_offset=0)

    def arr(v):
        F64 = g["Float64MultiArray"]
        return ts.serialize_cdr(F64(layout=lay, data=np.asarray(v, float).copy()),
                                F64.__msgtype__)

    with Writer(bag, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        c_odom = writer.add_connection("/odom", g["Odometry"].__msgtype__, typestore=ts)
        c_in = writer.add_connection("/ilc/input", g["Float64MultiArray"].__msgtype__,
                                     typestore=ts)
        c_w = writer.add_connection("/ilc/wrench", g["Float64MultiArray"].__msgtype__,
                                    typestore=ts)
        V3 = g["Vector3"]
        for k in range(N + 1):
            tk = t0 + round(k * dt * 1e9)
            st = tk + int(rng.integers(-200_000, 200_001))  # 0.2 ms stamp jitter
            pose = g["Pose"](position=g["Point"](**dict(zip("xyz", enu @ x[k, 3:6],
                                                            strict=True))),
                             orientation=g["Quaternion"](**dict(zip("xyzw", quat[k],
                                                                    strict=True))))
            twist = g["Twist"](linear=V3(**dict(zip("xyz", v_body[k], strict=True))),
                               angular=V3(**dict(zip("xyz", flu @ pqr[k], strict=True))))
            msg = g["Odometry"](
                header=g["Header"](stamp=g["Time"](sec=st // 10**9, nanosec=st % 10**9),
                                   frame_id="odom"), child_frame_id="base_link",
                pose=g["PoseWithCovariance"](pose=pose, covariance=np.zeros(36)),
                twist=g["TwistWithCovariance"](twist=twist, covariance=np.zeros(36)))
            writer.write(c_odom, st + 2_000_000,
                         ts.serialize_cdr(msg, g["Odometry"].__msgtype__))
            if k < N:
                writer.write(c_in, tk + int(rng.integers(-200_000, 200_001)), arr(u[k]))
                writer.write(c_w, tk + int(rng.integers(-200_000, 200_001)),
                             arr(meas.signals[k]))
    ins = problem.model.input_labels
    cmap = [f"{lab}=/ilc/input.data[{i}]" for i, lab in enumerate(ins)]
    cmap += [f"U{i + 1}=/ilc/wrench.data[{i}]" for i in range(4)]
    trial = read_trial(bag, problem, LogReading(preset="ros_enu", column_map=cmap), trial=3)
    assert trial.linearisation == "logged states", trial.reason
    np.testing.assert_allclose(trial.x, x, rtol=0, atol=1e-9)
    np.testing.assert_array_equal(trial.u, u)
    # the same trial logged in the toolkit's frames (CSV, no jitter) learns the same input
    cols, cmap_csv = _study_columns(problem, u, meas)
    cmap_csv |= {lab: f"state_{lab}" for lab in ("x", "y", "z", "psi")}  # noise-free y
    csv = tmp_path / "ned.csv"
    _write_csv(csv, dt * np.arange(N + 1), cols, lambda s: f"{s:.6f}")
    problem.law.reset()
    ref, _ = learn_from_trial(problem, read_trial(csv, problem, LogReading(column_map=cmap_csv)))
    problem.law.reset()
    nt, _ = learn_from_trial(problem, trial)
    assert np.linalg.norm(nt.u_next - ref.u_next) <= 1e-6 * np.linalg.norm(ref.u_next)
    back = read_export(export_next(tmp_path / "next_bag", nt))
    np.testing.assert_array_equal(back.u_next, nt.u_next)
    # a velocity published in the world frame is read with velocity_frame="world"
    from ilc_opt.domains.quadrotor.ros import RosEnuPreset

    series = {f"/odom.twist.twist.linear.{c}": Series(np.arange(2.0), np.full(2, v), "")
              for c, v in zip("xyz", (1.0, 2.0, 3.0), strict=True)}
    series |= {f"/odom.pose.pose.position.{c}": Series(np.arange(2.0), np.zeros(2), "")
               for c in "xyz"}
    series |= {f"/odom.pose.pose.orientation.{c}": Series(np.arange(2.0), np.full(2, w), "")
               for c, w in zip("xyzw", (0.0, 0.0, 0.0, 1.0), strict=True)}
    series |= {f"/odom.twist.twist.angular.{c}": Series(np.arange(2.0), np.zeros(2), "")
               for c in "xyz"}
    om = np.array([400.0, 450.0, 500.0, 420.0])
    series |= {f"/rotors.data[{i}]": Series(np.arange(2.0), np.full(2, om[i]), "")
               for i in range(4)}
    from ilc_opt.domains.quadrotor import QuadrotorParams

    A = QuadrotorParams(layout="x").mixing()
    out = RosEnuPreset(velocity_frame="world", rotors="/rotors", allocation=A)(series)
    np.testing.assert_allclose([out[c].v[0] for c in ("dx", "dy", "dz")], [2.0, 1.0, -3.0])
    np.testing.assert_allclose([out[f"U{i}"].v[0] for i in range(1, 5)], A @ om**2)
    assert [out[f"omega{i}"].v[0] for i in range(1, 5)] == list(om)
    with pytest.raises(LabelError, match="no '/odom.pose.pose.position.x'"):
        RosEnuPreset()({})


# -------------------------------------------------------------------- CLI


def test_update_command_reads_a_ulog_and_writes_checked_exports(study, tmp_path, capsys):
    from ilc_opt.commands.cli import main

    problem, u, meas = study
    ulg = tmp_path / "flight.ulg"
    start = _px4_ulog(ulg, problem, u, meas, np.random.default_rng(4))
    assert abs(start - 7.345678) < 1e-9
    out, npz = tmp_path / "next.csv", tmp_path / "next.npz"
    rc = main(["update", PROBLEM, "--trial", str(ulg), "--preset", "px4",
               *[a for m in ILC_MAP for a in ("--map", m)], "--out", str(out),
               "--export", str(npz), "--check-limits"])
    text = capsys.readouterr().out
    assert rc == 0, text
    assert "linearisation: logged states" in text
    assert "status success" in text or "status solved" in text
    assert "every constraint group holds" in text
    a, b = read_export(out), read_export(npz)
    np.testing.assert_array_equal(a.u_next, b.u_next)
    assert a.metadata["source"] == str(ulg)


def test_update_command_names_a_missing_signal(study, tmp_path, capsys):
    from ilc_opt.commands.cli import main

    problem, u, meas = study
    ulg = tmp_path / "flight.ulg"
    _px4_ulog(ulg, problem, u, meas, np.random.default_rng(4))
    rc = main(["update", PROBLEM, "--trial", str(ulg), "--preset", "px4",
               "--out", str(tmp_path / "n.csv")])
    assert rc == 2
    err = capsys.readouterr().err
    assert "v_U1" in err and "--map" in err
    assert not (tmp_path / "n.csv").exists()


# ------------------------------------------------------ problem-file imports


def test_problem_files_import_modules_beside_them(tmp_path):
    body = ("import helper\nfrom ilc_opt.problems.problem import Problem\n"
            "VALUE = helper.VALUE\ndef build(**kw):\n    raise RuntimeError\n")
    for name, value in (("a", 1), ("b", 2)):
        d = tmp_path / name
        d.mkdir()
        (d / "helper.py").write_text(f"VALUE = {value}\n")
        (d / "prob.py").write_text(body)
    path_before = list(sys.path)
    assert load_problem_module(tmp_path / "a" / "prob.py").VALUE == 1
    assert load_problem_module(tmp_path / "b" / "prob.py").VALUE == 2
    assert sys.path == path_before and "helper" not in sys.modules


def test_pid_controller_states_are_reconstructed_from_the_logged_plant_states(tmp_path):
    problem = build_problem("problems/attitude_sine_step.py")
    N = problem.reference.N
    u = 1e-3 * np.sin(0.05 * np.arange(N))[:, None] * np.ones((1, 3))
    meas = problem.plant.run(u, 0)
    ins, outs, states = _labels(problem)
    plant_states = [s for s in states if not s.startswith("ctrl_z")]
    cols = {lab: u[:, i] for i, lab in enumerate(ins)}
    cols |= {f"meas_{lab}": meas.y[:, i] for i, lab in enumerate(outs)}
    cols |= {f"state_{lab}": meas.x[:, states.index(lab)] for lab in plant_states}
    cmap = {lab: f"meas_{lab}" for lab in outs} | {lab: f"state_{lab}" for lab in plant_states}
    log = tmp_path / "rig.csv"
    _write_csv(log, problem.dt * np.arange(N + 1), cols, lambda s: f"{s:.6f}")
    trial = read_trial(log, problem, LogReading(column_map=cmap))
    assert trial.linearisation == "logged states"
    assert "ctrl_z0" in trial.reason and "reconstructed" in trial.reason
    # the plant's own integrator states, recovered from its logged attitude alone
    assert np.abs(meas.x[:, 6:]).max() > 1e-3
    np.testing.assert_allclose(trial.x, meas.x, rtol=0, atol=1e-12)


def test_check_limits_refuses_an_unconstrained_update_that_breaks_the_docking(
        tmp_path, capsys):
    from ilc_opt.commands.cli import main

    problem = build_problem(PROBLEM, law="noilc")
    N = problem.reference.N
    meas = problem.plant.run(np.zeros((N, 4)), 0)
    cols, cmap = _study_columns(problem, np.zeros((N, 4)), meas)
    log = tmp_path / "trial.csv"
    _write_csv(log, problem.dt * np.arange(N + 1), cols, lambda s: f"{s:.6f}")
    out = tmp_path / "next.csv"
    rc = main(["update", PROBLEM, "--trial", str(log), "--set", "law=noilc", "--out", str(out),
               *[a for lab, src in cmap.items() for a in ("--map", f"{lab}={src}")],
               "--check-limits"])
    cap = capsys.readouterr()
    assert rc == 2 and not out.exists()
    assert "law noilc" in cap.out
    assert "breaks dock:charger by" in cap.err and "nothing written" in cap.err


def test_non_finite_samples_outside_the_trial_window_are_ignored():
    t = 0.01 * np.arange(200)
    v = np.sin(t)
    v[:20] = np.nan  # e.g. an estimator not yet valid before take-off
    grid = 0.5 + 0.02 * np.arange(40)
    vals, how = resample(Series(t, v, "sig"), grid, "linear", 0.005, 0.2)
    assert how == "linear"
    np.testing.assert_allclose(vals, np.sin(grid), atol=0.01**2 / 8 * 1.0001)
