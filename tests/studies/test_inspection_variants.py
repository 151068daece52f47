"""Inspection variants: the forms of the conductor constraint, the orientation band on the span,
free timing and the multi-sequence inspection task.

Mathematics: the plane row of :func:`cable_plane` is exactly the signed distance to the
vertical plane through a tilted span; the two line rows measure the distance to the line;
the compiled groups of ``FollowConductor(form=..., attitude_tol=...)`` are those rows on
the span's samples; ``track_points=False`` tracks the span's end points only. On the plant
(slow tests): the violation metric of each new group is the excess of the plant's true
plane distance / tilt over its bound, both constraints bind on trial 0 and are met after
learning; the free-timing span stays in its tube; two sequences with recharging dock and
rest within their tolerances.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from ilc_opt.domains.quadrotor import cable_line, cable_plane
from ilc_opt.domains.quadrotor.tasks import FollowConductor, Task, compile_task
from ilc_opt.errors import ConstraintError, TaskError, ValueRangeError
from ilc_opt.io.metrics import trial_metrics
from ilc_opt.problems.problem import build_problem

PROBLEMS = Path(__file__).resolve().parents[2] / "problems"
P0, P1 = np.array([1.0, -2.0, -6.0]), np.array([13.0, 3.0, -8.5])  # tilted span


def test_plane_row_is_the_signed_distance_to_the_vertical_plane_of_the_span():
    g = cable_plane(P0, P1, 0.05, samples=(0,))
    n = g.H[0]
    d = (P1 - P0) / np.linalg.norm(P1 - P0)
    normal = np.cross(d, [0.0, 0.0, 1.0])
    normal /= np.linalg.norm(normal)
    rng = np.random.default_rng(1)
    for p in rng.normal(0.0, 5.0, (20, 3)) + P0:
        dist = float(normal @ (p - P0))
        assert abs(abs(n @ p - (g.lower[0] + 0.05)) - abs(dist)) < 1e-12
    # the line and every point above or below it lie in the plane: the row is zero there
    for a, h in ((0.0, 0.0), (0.3, -2.0), (1.7, 4.0)):
        p = P0 + a * (P1 - P0) + [0.0, 0.0, h]
        assert abs(n @ p - (g.lower[0] + 0.05)) < 1e-12
    assert g.upper[0] - g.lower[0] == pytest.approx(0.1) and g.unit == "m"


def test_plane_with_a_given_normal_and_its_errors():
    d = P1 - P0
    other = np.cross(d, np.cross(d, [0.0, 0.0, 1.0]))  # in the vertical plane: a tilted one
    g = cable_plane(P0, P1, 0.0, samples=(0,), normal=other)
    np.testing.assert_allclose(g.H[0], other / np.linalg.norm(other))
    assert g.lower[0] == g.upper[0] == pytest.approx(g.H[0] @ P1)
    with pytest.raises(ConstraintError, match="not orthogonal"):
        cable_plane(P0, P1, 0.1, samples=(0,), normal=[0.0, 0.0, 1.0])
    with pytest.raises(ConstraintError, match="vertical span"):
        cable_plane(P0, P0 + [0.0, 0.0, -3.0], 0.1, samples=(0,))


def test_line_rows_measure_the_distance_to_the_line():
    g = cable_line(P0, P1, samples=(0,))
    rng = np.random.default_rng(2)
    d = (P1 - P0) / np.linalg.norm(P1 - P0)
    for p in rng.normal(0.0, 3.0, (10, 3)) + P0:
        r = g.H @ p - g.lower
        off = (p - P0) - d * (d @ (p - P0))
        assert np.linalg.norm(r) == pytest.approx(np.linalg.norm(off), abs=1e-12)


def _task(**span):
    seg = FollowConductor("span", start_point=P0, end_point=P1, start_time=4.0,
                          end_time=14.0, standoff=1.0, subsample=10, **span)
    return Task(segments=[seg], T=18.0, start_position=P0 + [-2.0, -2.0, 1.0])


@pytest.mark.parametrize("form, rows", [("tube", 4), ("line", 2), ("plane", 1)])
def test_compiled_forms_and_the_attitude_band(form, rows):
    c = compile_task(_task(form=form, tube=0.05, attitude_tol=0.1), 0.02)
    cable = c.group("cable:span")
    att = c.group("cable_attitude:span")
    assert cable.H.shape == (rows, 3)
    assert cable.samples == att.samples == tuple(range(200, 701, 10))
    if form == "line":
        np.testing.assert_array_equal(cable.lower, cable.upper)
    heading = c.yaw["cable:span"]
    assert heading == pytest.approx(np.arctan2(*(P1 - P0)[1::-1]))
    assert att.labels == ("phi", "theta", "psi") and att.unit == "rad"
    np.testing.assert_allclose(att.lower, [-0.1, -0.1, heading - 0.1])
    np.testing.assert_allclose(att.upper, [0.1, 0.1, heading + 0.1])


def test_free_timing_tracks_the_span_end_points_only():
    def span_targets(track):
        c = compile_task(_task(track_points=track), 0.02)
        S = set(c.segment_samples["cable:span"])
        mask = c.reference.mask[:, c.output_labels.index("x")]
        return sorted(t for t in np.flatnonzero(mask) if t in S), c

    fixed, _ = span_targets(True)
    free, c = span_targets(False)
    assert free == [200, 700] and len(fixed) == 51
    assert c.group("cable:span").samples == tuple(range(200, 701, 10))


@pytest.mark.parametrize("span, message", [
    ({"form": "circle"}, "span: form must be one of"),
    ({"form": "plane", "end_point": P0 + [0.0, 0.0, -2.0]}, "form 'plane' needs a span"),
    ({"attitude_tol": -0.1}, "attitude_tol must be >= 0"),
])
def test_bad_span_options_are_reported(span, message):
    task = _task()
    seg = replace(task.segments[0], **span)
    with pytest.raises(TaskError, match=message):
        compile_task(replace(task, segments=[seg]), 0.02)


def _plant_run(path, trials, **settings):
    problem = build_problem(path, **settings)
    rows, records = [], []

    def keep(rec, hist):
        rows.append(trial_metrics(problem, rec))
        records.append(rec)

    hist = problem.run(trials, callback=keep)
    assert hist.status == "completed", hist.message
    return problem, rows, records


@pytest.mark.slow
def test_plane_and_attitude_band_on_the_plant():
    tol = 0.02
    problem, rows, records = _plant_run(PROBLEMS / "cable_plane.py", 4, plane_tol=tol)
    plane = next(g for g in problem.constraints if g.name == "cable:span_1")
    att = next(g for g in problem.constraints if g.name == "cable_attitude:span_1")
    labels = problem.model.state_labels
    for row, rec in zip(rows, records, strict=True):
        x = rec.x[np.asarray(plane.samples)]
        pos = x[:, [labels.index(c) for c in ("x", "y", "z")]]
        dist = pos @ plane.H[0] - (plane.lower[0] + tol)  # signed plane distance, true states
        assert row["violation_cable_span_1"] == pytest.approx(
            max(0.0, np.max(np.abs(dist)) - tol), abs=1e-12)
        ang = x[:, [labels.index(c) for c in ("phi", "theta", "psi")]]
        excess = np.maximum(ang - att.upper, att.lower - ang)
        assert row["violation_cable_attitude_span_1"] == pytest.approx(
            max(0.0, excess.max()), abs=1e-12)
    # both bind on the first flight (LQR alone) and are met after learning
    assert rows[0]["violation_cable_span_1"] > 2e-3
    assert rows[0]["violation_cable_attitude_span_1"] > 2e-3
    assert rows[-1]["violation_cable_span_1"] < 2e-3
    assert rows[-1]["violation_cable_attitude_span_1"] < 1e-3


@pytest.mark.slow
def test_free_timing_span_stays_in_its_tube_on_the_plant():
    problem, rows, _ = _plant_run(PROBLEMS / "cable_free_timing.py", 4)
    assert rows[-1]["cable_deviation_max"] < 0.1
    assert rows[-1]["violation_cable_span_1"] == 0.0
    assert rows[-1]["waypoint_error_max"] < rows[0]["waypoint_error_max"] / 3


@pytest.mark.slow
def test_three_sequences_compile_and_bad_counts_are_refused():
    problem = build_problem(PROBLEMS / "inspection_sequences.py", sequences=3)
    names = [g.name for g in problem.constraints]
    for k in (1, 2, 3):
        assert {f"cable:span_{k}", f"dock:charger_{k}", f"recharge:recharge_{k}"} <= set(names)
    assert problem.reference.N == round(3 * 34.0 / 0.02)
    with pytest.raises(ValueRangeError, match="sequences=4"):
        build_problem(PROBLEMS / "inspection_sequences.py", sequences=4)


@pytest.mark.slow
def test_two_sequences_with_recharging_on_the_plant():
    tol = 0.05
    problem, rows, records = _plant_run(PROBLEMS / "inspection_sequences.py", 3, dt=0.04,
                                        rest_tol=tol)
    labels = problem.model.state_labels
    cols = [labels.index(c) for c in ("x", "y", "z", "dx", "dy", "dz")]
    for k in (1, 2):
        group = next(g for g in problem.constraints if g.name == f"recharge:recharge_{k}")
        dock = next(g for g in problem.constraints if g.name == f"dock:charger_{k}")
        target = np.r_[dock.lower[:3], 0.0, 0.0, 0.0]
        for row, rec in zip(rows, records, strict=True):
            dev = np.abs(rec.x[np.asarray(group.samples)][:, cols] - target)
            assert row[f"violation_recharge_recharge_{k}"] == pytest.approx(
                max(0.0, dev.max() - tol), abs=1e-12)
        assert rows[0][f"violation_recharge_recharge_{k}"] > 5e-3
        assert rows[-1][f"violation_recharge_recharge_{k}"] < 2e-3
    assert rows[-1]["waypoint_error_max"] < rows[0]["waypoint_error_max"] / 2
    assert rows[-1]["dock_position_error"] < 0.05 and rows[-1]["dock_speed"] < 0.05
