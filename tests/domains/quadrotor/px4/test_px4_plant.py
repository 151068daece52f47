"""PX4 SITL flown over real MAVLink: instances, the link, one flight, its ULog on the grid.

The tests marked ``px4`` start real PX4 SITL instances (SIH) and are skipped, saying why,
where ``run-sitl`` is not found (see :func:`conftest.run_sitl`).
"""

from __future__ import annotations

import os
import socket
import time

import numpy as np
import pytest

from ilc_opt.domains.quadrotor.px4.flight import FlightPlan, fly_setpoints
from ilc_opt.domains.quadrotor.px4.flight_log import PX4FlightPreset, read_px4_trial
from ilc_opt.domains.quadrotor.px4.sitl import (
    SitlError,
    find_run_sitl,
    px4_running,
    start_sitl,
)
from ilc_opt.errors import ValueRangeError
from ilc_opt.io.logs.trial_log import TrialLayout
from ilc_opt.io.logs.ulog import read_ulog_series

pymavlink = pytest.importorskip("pymavlink", reason="the PX4 link needs pymavlink")
from ilc_opt.domains.quadrotor.px4.link import LinkLost, Px4Link  # noqa: E402

DT = 0.02
START = np.array([-2.0, 1.0, -2.5])


def _gone(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return True
    return False


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def test_missing_sitl_says_where_it_looked_and_how_to_get_it(tmp_path):
    with pytest.raises(SitlError, match=r"no run-sitl script at .*nothing.*ILC_OPT_PX4_SITL"):
        find_run_sitl(tmp_path / "nothing")


def test_no_heartbeat_names_the_endpoint():
    url = f"udpin:127.0.0.1:{_free_udp_port()}"
    t = time.monotonic()
    with pytest.raises(SitlError, match=f"MAVLink {url}: no heartbeat from PX4 within 1 s"):
        Px4Link(url, heartbeat_timeout=1.0)
    assert time.monotonic() - t < 5


def _plan(n: int = 300) -> FlightPlan:
    t = np.arange(n) * DT
    sp = np.zeros((n, 10))
    sp[:, :3] = START
    sp[:, 0] += 1.5 * np.sin(0.8 * t)
    sp[:, 3] = 1.2 * np.cos(0.8 * t)
    sp[:, 6] = -0.96 * np.sin(0.8 * t)
    sp[:, 9] = 0.3
    return FlightPlan(sp, DT, START, start_yaw=0.3)


@pytest.fixture(scope="module")
def flight(run_sitl, tmp_path_factory):
    """One real flight of :func:`_plan` at 4x: (plan, record, ULog path, PX4's pid)."""
    plan = _plan()
    with start_sitl(run_sitl, speed=4,
                    workdir=tmp_path_factory.mktemp("sitl")) as sitl:
        link = Px4Link(sitl.url)
        try:
            record = fly_setpoints(link, plan)
        finally:
            link.close()
    return plan, record, sitl.flight_logs()[-1], sitl.pid


@pytest.mark.px4
def test_no_px4_process_outlives_its_instance(flight):
    assert _gone(flight[3])


@pytest.mark.px4
def test_setpoints_reach_px4_on_the_vehicle_clock(flight):
    """Each logged ``trajectory_setpoint`` (PX4's own record of what it flew) equals the
    sample of the plan due at its timestamp on the vehicle's clock, whatever the speed-up."""
    from pyulog import ULog

    plan, record, path, _ = flight
    ts = ULog(str(path), message_name_filter_list=["trajectory_setpoint"]).get_dataset(
        "trajectory_setpoint").data
    t = ts["timestamp"].astype(np.int64)
    inside = (t >= record.t0_us + 20_000) & (t < record.t_end_us)
    k = (t[inside] - record.t0_us) // int(DT * 1e6)
    x = ts["position[0]"][inside]
    assert inside.sum() >= 8  # logged at 5 Hz over 6 s
    match = np.isclose(x, plan.setpoints[k, 0].astype(np.float32), atol=1e-6)
    late = np.isclose(x, plan.setpoints[k - 1, 0].astype(np.float32), atol=1e-6)
    assert np.all(match | late) and match.mean() >= 0.75, (match, late)


def _layout(n: int) -> TrialLayout:
    return TrialLayout(N=n, dt=DT, input_labels=tuple(f"v_{i}" for i in range(10)),
                       output_labels=("x", "y", "z", "psi"),
                       signal_labels=("m1", "m2", "m3", "m4", "md1", "md2", "md3", "md4",
                                      "dx", "dy", "dz", "tilt"))


@pytest.mark.px4
def test_the_flight_log_on_the_grid_follows_the_plan(flight):
    plan, record, path, _ = flight
    log = read_px4_trial(path, _layout(plan.N), np.zeros((plan.N, 10)), record.t0_us)
    assert {"true_x", "true_y", "true_z", "true_psi", "motor1"} <= set(log.extras)
    # PX4 tracks its own (GPS-grade) estimate; the truth differs from it by a bias that
    # changes from boot to boot (0.3-1.3 m seen) and a slowly varying rest
    err = np.linalg.norm(log.y[:, :3] - plan.setpoints[:, :3], axis=1)
    assert np.sqrt(np.mean(err**2)) < 1.0, np.sqrt(np.mean(err**2))
    truth = np.stack([log.extras[f"true_{a}"] for a in "xyz"], axis=1)
    est_error = truth - log.y[:, :3]
    assert np.all(np.std(est_error, axis=0) < 0.3), np.std(est_error, axis=0)
    motors = np.stack([log.signals[f"m{i}"] for i in range(1, 5)], axis=1)
    assert np.all((motors >= 0) & (motors <= 1))
    assert np.isfinite([log.signals[f"md{i}"] for i in range(1, 5)]).all()
    assert np.isclose(np.median(log.y[:, 3]), 0.3, atol=0.1)
    assert np.median(log.signals["tilt"]) < 0.3


@pytest.mark.px4
def test_the_motor_demand_is_what_the_allocator_output_while_in_range(flight):
    """The allocator's demand, computed from PX4's logged thrust and torque setpoints
    through the allocation matrix, equals PX4's logged motor outputs (at their stamps)
    wherever no motor saturates; the preset's ``md1..md4`` are it low-passed."""
    from ilc_opt.core.filters import ZeroPhaseLowpass
    from ilc_opt.domains.quadrotor.px4.cascade import (
        PX4Params,
        allocation_demand,
        px4_allocation_matrix,
    )
    from ilc_opt.domains.quadrotor.px4.flight_log import DEMAND_CUTOFF_HZ

    series = read_ulog_series(flight[2])
    torque = [series[f"vehicle_torque_setpoint.xyz[{i}]"] for i in range(3)]
    thrust = series["vehicle_thrust_setpoint.xyz[2]"]
    tq = torque[0].t
    raw = np.asarray(allocation_demand(px4_allocation_matrix(PX4Params()),
                                       np.stack([s.v for s in torque], axis=1),
                                       np.interp(tq, thrust.t, thrust.v)))
    motors = [series[f"actuator_motors.control[{i}]"] for i in range(4)]
    # the output published with a setpoint carries its stamp (the allocator runs on it);
    # an output whose setpoint the logger dropped has no partner and is left out
    k = np.clip(np.searchsorted(tq, motors[0].t), 0, tq.size - 1)
    paired = np.abs(tq[k] - motors[0].t) < 1e-6
    demand = raw[k[paired]]
    out = np.stack([m.v for m in motors], axis=1)[paired]
    assert paired.mean() > 0.9
    inside = np.all((demand > 0.02) & (demand < 0.98), axis=1) & (out.max(axis=1) > 0.1)
    assert inside.sum() > 100
    np.testing.assert_allclose(demand[inside], out[inside], atol=1e-5)
    derived = PX4FlightPreset()(series)
    smooth = ZeroPhaseLowpass(DEMAND_CUTOFF_HZ, float(np.median(np.diff(tq))))(raw)
    for i in range(4):
        np.testing.assert_allclose(derived[f"md{i + 1}"].v, smooth[:, i], atol=1e-12)


@pytest.mark.px4
def test_a_log_without_a_needed_topic_is_refused_naming_it(flight, tmp_path):
    from pyulog import ULog

    _, record, path, _ = flight
    names = {d.name for d in ULog(str(path)).data_list} - {"actuator_motors"}
    log = ULog(str(path), message_name_filter_list=sorted(names))
    cut = tmp_path / "cut.ulg"
    log.write_ulog(str(cut))
    with pytest.raises(ValueRangeError, match=r"cut\.ulg.*lacks the topic 'actuator_motors'"):
        read_px4_trial(cut, _layout(100), np.zeros((100, 10)), record.t0_us)


@pytest.mark.px4
def test_a_lost_link_is_reported(run_sitl, tmp_path):
    with start_sitl(run_sitl, speed=4, workdir=tmp_path) as sitl:
        link = Px4Link(sitl.url, link_timeout=1.0)
        link.pump(0.1)
        os.killpg(sitl.pid, 9)
        with pytest.raises(LinkLost, match="link lost"):
            end = time.monotonic() + 10
            while time.monotonic() < end:
                link.pump(0.05)
        link.close()
    assert _gone(sitl.pid)


@pytest.mark.px4
def test_instances_side_by_side_take_their_own_ports(run_sitl, tmp_path):
    with start_sitl(run_sitl, workdir=tmp_path / "a") as a, \
            start_sitl(run_sitl, workdir=tmp_path / "b") as b:
        assert a.instance != b.instance and a.api_port != b.api_port
        with pytest.raises(SitlError, match=f"instance {a.instance} is in use"):
            start_sitl(run_sitl, instance=a.instance, workdir=tmp_path / "c")
        assert px4_running(a.instance) and px4_running(b.instance)
        for inst in (a, b):  # each answers on its own port
            link = Px4Link(inst.url, heartbeat_timeout=20)
            link.close()
    assert _gone(a.pid) and _gone(b.pid)


@pytest.mark.px4
def test_px4_dies_with_the_process_that_started_it_even_by_sigkill(run_sitl, tmp_path):
    import subprocess
    import sys

    code = ("import sys, time; from ilc_opt.domains.quadrotor.px4.sitl import start_sitl; "
            f"s = start_sitl({str(run_sitl)!r}, workdir={str(tmp_path / 'w')!r}); "
            "print(s.pid, flush=True); time.sleep(600)")
    proc = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
    pid = int(proc.stdout.readline())
    assert not _gone(pid)
    proc.kill()  # SIGKILL: no atexit, no finally
    proc.wait()
    end = time.monotonic() + 10
    while time.monotonic() < end and not _gone(pid):
        time.sleep(0.2)
    assert _gone(pid)


def test_a_negative_hold_before_the_trial_is_refused_naming_it():
    from ilc_opt.domains.quadrotor.px4.cascade import PX4Params, px4_closed_loop, px4_hover_state
    from ilc_opt.domains.quadrotor.px4.plant import PX4SitlPlant

    params = PX4Params()
    model = px4_closed_loop(params, dt=0.02)
    start = (0.0, 0.0, -2.0)
    with pytest.raises(ValueRangeError, match="phase_wait_s=-1"):
        PX4SitlPlant(model, px4_hover_state(params, start), {}, np.array(start),
                     phase_wait_s=-1.0)
