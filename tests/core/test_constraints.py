"""Measured constraint violations (what the result summary reports per trial)."""

from __future__ import annotations

import numpy as np
import pytest

from ilc_opt.core.constraints import InputRate, LinearRows, SignalBounds, group_violation
from ilc_opt.domains.quadrotor import QuadrotorParams, cable_tube, rotor_speed_limits
from ilc_opt.errors import ConstraintError


def lookup(data: dict[str, np.ndarray]):
    return lambda label: data[label]


def test_bounds_rows_and_rates_report_the_largest_excess():
    data = {"a": np.array([0.0, 1.5, -0.2, 0.3]), "b": np.array([1.0, 1.0, 1.0, 4.0])}
    g = SignalBounds("box", labels=("a",), lower=-0.1, upper=1.0)
    assert group_violation(g, lookup(data), 4) == pytest.approx(0.5)
    g = SignalBounds("box", labels=("a",), lower=-0.1, upper=1.0, samples=(0, 3))
    assert group_violation(g, lookup(data), 4) == 0.0
    rows = LinearRows("sum", labels=("a", "b"), H=[[1.0, 1.0]], lower=[0.0], upper=[2.0])
    assert group_violation(rows, lookup(data), 4) == pytest.approx(2.3)
    rate = InputRate("rate", labels=("b",), max_rate=1.0)
    assert group_violation(rate, lookup(data), 4) == pytest.approx(2.0)


def test_rotor_limits_are_reported_in_rad_per_second():
    P = QuadrotorParams()
    g = rotor_speed_limits(P.mixing(), 700.0, omega_min=100.0)
    om = np.array([[710.0, 700.0, 650.0, 700.0], [90.0, 300.0, 300.0, 300.0]])
    U = (om**2) @ P.mixing().T
    data = {f"U{i + 1}": U[:, i] for i in range(4)}
    assert group_violation(g, lookup(data), 2) == pytest.approx(10.0)


def test_tube_violation_is_the_distance_beyond_the_inscribed_polygon():
    p0, p1 = np.array([0.0, 0.0, -5.0]), np.array([10.0, 3.0, -6.0])
    g = cable_tube(p0, p1, 0.1, samples=(0,), facets=8)
    d = (p1 - p0) / np.linalg.norm(p1 - p0)
    n = np.cross(d, [0.0, 0.0, 1.0])
    n /= np.linalg.norm(n)
    for dist, expect_ok in ((0.05, True), (0.2, False)):
        p = p0 + 0.5 * (p1 - p0) + dist * n
        data = {c: np.array([p[i]]) for i, c in enumerate("xyz")}
        v = group_violation(g, lookup(data), 1)
        assert (v == 0.0) == expect_ok
    with pytest.raises(ConstraintError, match="zero-length span"):
        cable_tube(p0, p0, 0.1, samples=(0,))
