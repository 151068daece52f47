"""Inspection tasks: compilation, nominal path, constraint groups, metrics, validation."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from ilc_opt.core.constraints import LinearRows
from ilc_opt.domains.quadrotor import QuadrotorParams
from ilc_opt.domains.quadrotor.tasks import (
    Dock,
    FollowConductor,
    Hold,
    Recharge,
    Task,
    Transition,
    VehicleLimits,
    compile_task,
    cruise,
    flight_line,
    min_jerk,
    validate_task,
)
from ilc_opt.errors import TaskError

DT = 0.02


def segments() -> list:
    """Two inspection sequences with docking and recharging in between (NED, altitude -z)."""
    return [
        Hold("insulator_1", (0.0, 0.0, -10.0), 0.0, 4.0, 3.0),
        Hold("insulator_2", (2.0, 1.0, -10.0), 3.0, 10.0, 2.0),
        Transition("junction_1", (4.0, 2.0, -12.5), 14.0),
        FollowConductor("span_1", (4.0, 2.0, -12.0), (24.0, 12.0, -11.0), 14.0, 26.0,
                        tube=0.1, standoff=0.5),
        Dock("charger_1", (26.0, 14.0, -5.0), 32.0, yaw=1.0),
        Recharge("charge_1", 33.0, 5.0),
        Hold("insulator_3", (26.0, 16.0, -10.0), -3.0, 42.0, 2.0),  # wraps past pi
        Transition("junction_2", (26.0, 18.0, -12.5), 46.0),
        FollowConductor("span_2", (26.0, 18.0, -12.0), (10.0, 30.0, -12.0), 46.0, 58.0,
                        profile="cruise"),
        Dock("charger_2", (10.0, 32.0, -5.0), 64.0),
    ]


def make_task(segs=None, T: float = 70.0) -> Task:
    return Task(segments() if segs is None else segs, T, (0.0, 0.0, -5.0), name="two_spans")


@pytest.fixture(scope="module")
def compiled():
    return compile_task(make_task(), DT)


def rows_ok(g: LinearRows, s: np.ndarray, tol: float = 1e-9) -> bool:
    """Whether the signal vector s satisfies the rows of g (at its first sample)."""
    lo, hi = g.bounds_at(0)
    v = g.H @ s
    return bool(np.all(v >= lo - tol) and np.all(v <= hi + tol))


# ------------------------------------------------------------------ compiling
def test_two_sequence_task_compiles(compiled):
    c = compiled
    assert c.N == 3500 and c.time.shape == (3500,) and c.time[1] == pytest.approx(DT)
    assert c.nominal_states.shape == (3500, 12)
    names = [g.name for g in c.constraints]
    assert names == ["cable:span_1", "dock:charger_1", "cable:span_2", "dock:charger_2"]
    assert c.reference.labels == ("x", "y", "z", "psi") and c.reference.is_point_to_point
    assert np.allclose(c.x0[3:6], (0, 0, -5)) and np.allclose(c.x0[9:], 0)
    # attitude and attitude rates other than psi, dpsi are zero
    assert np.all(c.nominal_states[:, [0, 1, 6, 7]] == 0)
    spec = c.metrics_spec
    assert [w.name for w in spec.waypoints] == [
        "hold:insulator_1", "hold:insulator_2", "transition:junction_1", "recharge:charge_1",
        "hold:insulator_3", "transition:junction_2"]
    assert [d.name for d in spec.docks] == ["dock:charger_1", "dock:charger_2"]


def test_nominal_passes_through_waypoints(compiled):
    c = compiled
    pos = c.nominal_states[:, 3:6]
    for seg in segments():
        S = c.segment_samples[f"{seg.kind}:{seg.name}"]
        if isinstance(seg, Hold):
            assert np.allclose(pos[list(S)], seg.position, atol=1e-12)
        elif isinstance(seg, Transition | Dock):
            assert S == (round(seg.time / DT),)
            assert np.allclose(pos[S[0]], seg.position, atol=1e-12)
        elif isinstance(seg, FollowConductor):
            q0, q1 = flight_line(seg)
            assert np.allclose(pos[S[0]], q0, atol=1e-12)
            assert np.allclose(pos[S[-1]], q1, atol=1e-12)
        elif isinstance(seg, Recharge):
            assert np.allclose(pos[list(S)], (26.0, 14.0, -5.0), atol=1e-12)
    # at rest at the docks and until T after the last one
    vel = c.nominal_states[:, 9:12]
    assert np.allclose(vel[c.segment_samples["dock:charger_1"][0]], 0)
    assert np.allclose(vel[round(64 / DT):], 0) and np.allclose(pos[-1], (10, 32, -5))
    # the reference targets the waypoints at their samples
    r = c.reference
    t_hold = c.segment_samples["hold:insulator_2"]
    for t in (t_hold[0], t_hold[len(t_hold) // 2], t_hold[-1]):
        assert r.mask[t].all() and np.allclose(r.values[t, :3], (2, 1, -10))
    t_dock = c.segment_samples["dock:charger_2"][0]
    assert r.mask[t_dock].all() and np.allclose(r.values[t_dock, :3], (10, 32, -5))


def test_nominal_is_continuous_with_consistent_velocity(compiled):
    c = compiled
    X = c.nominal_states
    for p_col, v_col in ((3, 9), (4, 10), (5, 11), (2, 8)):  # x, y, z, psi
        p, v = X[:, p_col], X[:, v_col]
        fd = np.diff(p) / DT
        # trapezoidal consistency: O(dt^2 * jerk), tiny at dt = 0.02
        assert np.max(np.abs(fd - 0.5 * (v[1:] + v[:-1]))) < 1e-3
        assert np.max(np.abs(np.diff(v))) < 0.2  # velocity continuous (|a| dt ~ 0.07)
    a = c.nominal_acceleration
    assert np.max(np.abs(np.diff(X[:, 9:12], axis=0) / DT - 0.5 * (a[1:] + a[:-1]))) < 1e-2


def test_yaw_is_unwrapped_and_follows_the_span(compiled):
    c = compiled
    psi = c.state("psi")
    assert np.max(np.abs(np.diff(psi))) < 0.1  # no 2 pi jumps
    # hold yaw -3 rad reached the short way from 1 rad: 2 pi - 3 = 3.283
    assert c.yaw["hold:insulator_3"] == pytest.approx(2 * np.pi - 3.0)
    S = c.segment_samples["hold:insulator_3"]
    assert np.allclose(psi[list(S)], 2 * np.pi - 3.0)
    assert np.allclose(c.reference.values[S[0], 3], 2 * np.pi - 3.0)
    # along the span: atan2(dy, dx); the transition points towards the cable already
    assert c.yaw["cable:span_1"] == pytest.approx(np.arctan2(10.0, 20.0))
    assert c.yaw["transition:junction_1"] == pytest.approx(np.arctan2(10.0, 20.0))
    yaw2 = c.yaw["cable:span_2"]
    assert np.cos(yaw2) == pytest.approx(-16 / 20) and np.sin(yaw2) == pytest.approx(12 / 20)


def test_follow_profiles():
    tau = np.linspace(0, 1, 2001)
    for s, ds, dds in (min_jerk(tau), cruise(tau, 0.2), cruise(tau, 0.5)):
        assert s[0] == 0 and s[-1] == pytest.approx(1.0)
        assert ds[0] == ds[-1] == 0 and abs(dds[0]) < 1e-12 and abs(dds[-1]) < 1e-12
        h = tau[1]
        assert np.max(np.abs(np.diff(s) / h - 0.5 * (ds[1:] + ds[:-1]))) < 1e-5
        assert np.max(np.abs(np.diff(ds) / h - 0.5 * (dds[1:] + dds[:-1]))) < 1e-3
    _, ds, _ = cruise(tau, 0.2)
    assert np.allclose(ds[(tau > 0.2) & (tau < 0.8)], 1 / 0.8)  # constant cruise speed


# ---------------------------------------------------------- constraint groups
def tilted_task():
    follow = FollowConductor("tilted", (1.0, 2.0, -10.0), (9.0, 8.0, -7.0), 4.0, 14.0,
                             tube=0.1, standoff=(0.3, -0.2, -0.5), subsample=5)
    return Task([Transition("above", flight_line(follow)[0], 4.0), follow], 16.0,
                (1.3, 1.8, -10.5))


def test_cable_tube_on_tilted_offset_span():
    c = compile_task(tilted_task(), DT)
    g = c.group("cable:tilted")
    assert isinstance(g, LinearRows) and g.labels == ("x", "y", "z")
    S = c.segment_samples["cable:tilted"]
    assert g.samples[0] == S[0] and g.samples[-1] == S[-1] and len(g.samples) < len(S)
    q0 = np.array([1.3, 1.8, -10.5])
    q1 = np.array([9.3, 7.8, -7.5])
    d = (q1 - q0) / np.linalg.norm(q1 - q0)
    n1 = np.cross(d, [0.0, 0.0, 1.0])
    n1 /= np.linalg.norm(n1)
    n2 = np.cross(d, n1)
    rng = np.random.default_rng(0)
    for s in np.linspace(-0.2, 1.2, 8):  # on the offset line (also beyond the ends)
        assert rows_ok(g, q0 + s * (q1 - q0))
    for ang in np.linspace(0, 2 * np.pi, 13):
        off = np.cos(ang) * n1 + np.sin(ang) * n2
        p = q0 + rng.uniform() * (q1 - q0)
        assert not rows_ok(g, p + 0.11 * off)
        assert rows_ok(g, p + 0.09 * off)  # inscribed octagon: 0.1 cos(pi/8) = 0.092
    # the conductor itself (0.6+ m away from the flight line) is rejected
    assert not rows_ok(g, np.array([1.0, 2.0, -10.0]))
    # the nominal path stays on the line over the span
    pos = c.nominal_states[:, 3:6]
    for t in S:
        assert rows_ok(g, pos[t])
    assert c.metrics(pos, c.nominal_states[:, 9:12])["cable_deviation_max"] < 1e-12


def test_dock_group_imposes_rest():
    c = compile_task(make_task(), DT)
    g = c.group("dock:charger_1")
    assert g.samples == (round(32.0 / DT),)
    lo, hi = g.bounds_at(0)
    assert np.array_equal(lo, hi)  # equalities
    idx = {lab: i for i, lab in enumerate(g.labels)}
    for lab, target in (("x", 26), ("y", 14), ("z", -5), ("dx", 0), ("dy", 0), ("dz", 0),
                        ("psi", 1.0)):
        row = np.flatnonzero(g.H[:, idx[lab]])
        assert row.size == 1 and np.count_nonzero(g.H[row[0]]) == 1
        assert lo[row[0]] / g.H[row[0], idx[lab]] == pytest.approx(target)
    # without a given yaw the heading is left free
    assert "psi" not in c.group("dock:charger_2").labels


def test_hold_and_recharge_groups_with_tolerance():
    segs = segments()
    segs[0] = replace(segs[0], tol=0.05, subsample=10)
    segs[5] = replace(segs[5], tol=0.02)
    c = compile_task(make_task(segs), DT)
    g = c.group("hold:insulator_1")
    assert g.labels == ("x", "y", "z", "psi")
    assert np.allclose(g.upper - g.lower, 0.1)
    S = c.segment_samples["hold:insulator_1"]
    assert g.samples[0] == S[0] and g.samples[-1] == S[-1]
    r = c.group("recharge:charge_1")
    assert r.labels == ("x", "y", "z", "dx", "dy", "dz")
    assert np.allclose(0.5 * (r.lower + r.upper), (26, 14, -5, 0, 0, 0))
    # ... and the learner aims at rest inside the band: a soft target, velocity 0
    still = c.group("recharge:charge_1:still")
    assert still.soft and still.labels == ("dx", "dy", "dz") and still.samples == r.samples
    assert np.all(still.lower == 0.0) and np.all(still.upper == 0.0)
    assert "recharge:charge_1:still" not in [g.name for g in compile_task(make_task(), DT)
                                             .constraints]  # no band, no target


def test_a_recharge_band_states_its_violation_probability():
    segs = segments()
    segs[5] = replace(segs[5], tol=0.02, probability=0.01)
    c = compile_task(make_task(segs), DT)
    assert c.group("recharge:charge_1").probability == 0.01
    assert c.group("recharge:charge_1:still").probability is None  # a target states none
    for bad, message in (({"probability": 0.6}, "probability must lie in (0, 0.5)"),
                         ({"tol": None, "probability": 0.01}, "probability needs a tol")):
        segs[5] = replace(segs[5], **{"tol": 0.02, **bad})
        with pytest.raises(TaskError, match=message.replace("(", r"\(").replace(")", r"\)")):
            compile_task(make_task(segs), DT)


def test_metrics_functions(compiled):
    from ilc_opt.domains.quadrotor.tasks import cable_deviation, dock_errors, waypoint_errors

    c = compiled
    pos = c.nominal_states[:, 3:6].copy()
    vel = c.nominal_states[:, 9:12].copy()
    S = c.segment_samples["hold:insulator_2"]
    pos[S[3]] += (0.0, 0.3, 0.4)
    t_c = c.segment_samples["cable:span_1"][100]
    pos[t_c] += (0.0, 0.0, -0.2)  # 0.2 m up; the span is nearly level
    t_d = c.segment_samples["dock:charger_2"][0]
    vel[t_d] = (0.3, 0.0, 0.4)
    assert waypoint_errors(c.metrics_spec, pos)["hold:insulator_2"] == pytest.approx(0.5)
    dev = cable_deviation(c.metrics_spec, pos)["cable:span_1"]
    assert 0.19 < dev <= 0.2
    assert dock_errors(c.metrics_spec, pos, vel)["dock:charger_2"] == (0.0, pytest.approx(0.5))
    m = c.metrics(pos, vel)
    assert m["waypoint_error_max"] == pytest.approx(0.5) and m["dock_speed"] == 0.5


def test_limits_from_params():
    lim = VehicleLimits.from_params(QuadrotorParams(), margin=0.5)
    assert lim.max_accel == pytest.approx(0.5 * 9.81)  # descent (g) is the binding direction
    weak = VehicleLimits.from_params(QuadrotorParams(omega_max=400.0), margin=1.0)
    a_T = 4 * 9.19e-6 * 400.0**2 / 0.547
    assert weak.max_accel == pytest.approx(a_T - 9.81)
    # a lighter limit rejects the task that the default accepts
    assert validate_task(make_task(), DT) == []
    assert validate_task(make_task(), DT, VehicleLimits(max_speed=1.0, max_accel=4.0))


# ------------------------------------------------------------------ bad tasks
def edit(i: int, **kw) -> list:
    segs = segments()
    segs[i] = replace(segs[i], **kw)
    return segs


BAD = {
    "time_outside_horizon": (edit(9, time=75.0), "dock:charger_2", "outside the horizon"),
    "negative_time": (edit(0, start=-1.0), "hold:insulator_1", "outside the horizon"),
    "decreasing_times": (edit(2, time=11.0), "transition:junction_1", "before hold:insulator_2"),
    "non_increasing_point_times": (
        [Transition("a", (0, 0, -5), 1.0), Dock("b", (0, 0, -5), 1.0)], "dock:b",
        "not after"),
    "overlapping_holds": (edit(1, start=6.0), "hold:insulator_2", "overlaps hold:insulator_1"),
    "zero_duration": (edit(1, duration=0.0), "hold:insulator_2", "duration must be > 0"),
    "negative_duration": (edit(5, duration=-2.0), "recharge:charge_1", "duration must be > 0"),
    "follow_end_before_start": (edit(3, end_time=14.0), "cable:span_1", "must be after"),
    "zero_length_span": (edit(3, end_point=(4.0, 2.0, -12.0)), "cable:span_1",
                         "zero-length conductor span"),
    "unreachable_speed": (edit(9, position=(10.0, 70.0, -5.0)), "dock:charger_2",
                          "average speed 6.78 m/s > max_speed"),
    "unreachable_accel": (edit(9, time=60.0), "dock:charger_2",
                          "needs min-jerk peak acceleration"),
    "span_too_fast": (edit(8, end_time=49.0), "cable:span_2", "max_speed"),
    "non_finite_position": (edit(0, position=(0.0, np.nan, -10.0)), "hold:insulator_1",
                            "non-finite"),
    "wrong_position_shape": (edit(2, position=(1.0, 2.0)), "transition:junction_1",
                             "3 coordinates"),
    "tube_not_positive": (edit(3, tube=0.0), "cable:span_1", "tube must be > 0"),
    "dock_at_T": (edit(9, time=70.0), "dock:charger_2", "before T"),
    "recharge_without_dock": ([Hold("h", (0, 0, -5), 0.0, 1.0, 2.0), Recharge("r", 4.0, 2.0)],
                              "recharge:r", "follow a dock"),
    "duplicate_name": (edit(1, name="insulator_1"), "hold:insulator_1", "duplicate"),
    "yaw_and_attitude_disagree": (edit(0, attitude=(0.0, 0.0, 1.0)), "hold:insulator_1",
                                  "disagrees"),
    "instant_heading_change": (
        [Transition("a", (0, 0, -5), 1.0, yaw=0.0),
         FollowConductor("s", (0, 0, -4.5), (5, 5, -4.5), 1.0, 8.0)],
        "cable:s", "heading changes"),
}


@pytest.mark.parametrize("case", list(BAD))
def test_bad_task_is_rejected_naming_the_segment(case):
    segs, label, text = BAD[case]
    T = 70.0 if len(segs) > 5 else 10.0
    with pytest.raises(TaskError) as exc:
        compile_task(make_task(segs, T=T), DT)
    hits = [p for p in exc.value.problems if label in p and text in p]
    assert hits, exc.value.problems
    assert len(exc.value.problems) == 1, exc.value.problems


def test_bad_horizon_and_sample_time():
    with pytest.raises(TaskError, match="T must be > 0"):
        compile_task(make_task(T=0.0), DT)
    with pytest.raises(TaskError, match="dt must be > 0"):
        compile_task(make_task(), -0.1)


def test_every_problem_is_reported():
    segs = segments()
    segs[1] = replace(segs[1], duration=0.0)  # field problem
    segs[3] = replace(segs[3], tube=-1.0)  # another field problem
    segs[9] = replace(segs[9], position=(10.0, 70.0, -5.0))  # unreachable
    with pytest.raises(TaskError) as exc:
        compile_task(make_task(segs), DT)
    probs = exc.value.problems
    assert len(probs) == 3, probs
    assert any("hold:insulator_2" in p and "duration" in p for p in probs)
    assert any("cable:span_1" in p and "tube" in p for p in probs)
    assert any("dock:charger_2" in p and "unreachable" in p for p in probs)
    assert "dock:charger_2" in str(exc.value) and "cable:span_1" in str(exc.value)
