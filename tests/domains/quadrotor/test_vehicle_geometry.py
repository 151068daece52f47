"""Vehicle geometry: '+' and 'x' rotor layouts and any allocation matrix, in the mixing, the
rotor-limit group (rows and their Jacobian), the rotor metrics and the problems."""

from __future__ import annotations

import numpy as np
import pytest

from ilc_opt.core.constraints import row_values
from ilc_opt.core.feedback import closed_loop, lqr_hover
from ilc_opt.domains.quadrotor import (
    HEADING_FRAME,
    QuadrotorParams,
    quadrotor,
    rotor_speed_limits,
)
from ilc_opt.errors import ConstraintError, ValueRangeError

rng = np.random.default_rng(7)

#: an asymmetric hexagon-arm-like quad: rotors at unequal arms and angles, unequal spins
USER = np.array([[1.0, 1.0, 1.0, 1.0],
                 [0.10, -0.14, -0.09, 0.12],
                 [0.13, 0.08, -0.11, -0.12],
                 [-0.03, 0.025, -0.028, 0.022]]) * 8e-6


@pytest.mark.parametrize("kind", ["+", "x", "user"])
def test_allocation_round_trips(kind):
    P = QuadrotorParams(allocation=USER) if kind == "user" else QuadrotorParams(layout=kind)
    M, Minv = P.mixing(), P.mixing_inv()
    np.testing.assert_allclose(M @ Minv, np.eye(4), atol=1e-10)
    np.testing.assert_allclose(Minv @ M, np.eye(4), atol=1e-10)
    om = rng.uniform(50.0, P.omega_max, (25, 4))
    np.testing.assert_allclose(P.rotor_speeds((om**2) @ M.T), om, rtol=1e-10)
    # the group's rows are the squared rotor speeds of the same allocation
    g = rotor_speed_limits(P)
    np.testing.assert_allclose(((om**2) @ M.T) @ g.H.T, om**2, rtol=1e-10)
    assert (g.omega_min, g.omega_max) == (P.omega_min, P.omega_max)


def test_x_layout_geometry():
    P = QuadrotorParams(layout="x")
    M = P.mixing()
    a = P.l / np.sqrt(2.0)
    # rotor i at body (x_i, y_i) FRD: roll column -y_i b, pitch column x_i b
    pos = np.array([[a, -a], [a, a], [-a, a], [-a, -a]])  # FL, FR, RR, RL
    np.testing.assert_allclose(M[1], -pos[:, 1] * P.b)
    np.testing.assert_allclose(M[2], pos[:, 0] * P.b)
    assert P.rotor_names() == ("front-left", "front-right", "rear-right", "rear-left")
    assert QuadrotorParams().rotor_names() == ("front", "left", "rear", "right")
    # hover needs equal speeds on both layouts; a pure roll torque speeds up the left pair
    hover = np.array([P.hover_thrust(), 0, 0, 0])
    for layout in "+x":
        w = QuadrotorParams(layout=layout).rotor_speeds(hover[None])[0]
        np.testing.assert_allclose(w, w[0])
    w = P.rotor_speeds(np.array([[P.hover_thrust(), 0.05, 0, 0]]))[0]
    assert w[0] > w[1] and w[3] > w[2] and w[0] == pytest.approx(w[3])
    np.testing.assert_array_equal(P.spins(), [1, -1, 1, -1])  # 1 and 3 clockwise


def test_bad_geometry_is_refused_with_the_item_named():
    with pytest.raises(ValueRangeError, match="layout"):
        QuadrotorParams(layout="h")
    with pytest.raises(ValueRangeError, match="allocation.*shape"):
        QuadrotorParams(allocation=np.eye(3))
    with pytest.raises(ValueRangeError, match="allocation.*singular"):
        QuadrotorParams(allocation=np.ones((4, 4)))
    with pytest.raises(ValueRangeError, match="omega_min"):
        QuadrotorParams(omega_min=800.0)
    with pytest.raises(ConstraintError, match="omega_max"):
        rotor_speed_limits(np.eye(4))


def test_rotor_limit_rows_jacobian_by_finite_differences_on_an_x_vehicle():
    """The rows ``M^-1 U_t`` of the rotor-limit group on an 'x' vehicle, linearised along a
    moving trial (what the QP predicts them with), against central differences of the same
    rows on the nonlinear closed loop (gyroscopic term from the 'x' spins on)."""
    P = QuadrotorParams(layout="x")
    quad = quadrotor("euler", P, dt=0.02, gyroscopic=True)
    x0 = quad.hover_state([0.0, 0.0, -2.0], yaw=0.2)
    lqr = lqr_hover(quad, x0, quad.hover_input(), Q=[20, 20, 5, 300, 300, 300, 1, 1, 1, 8, 8, 8],
                    R=[1, 40, 40, 40], heading_frame=HEADING_FRAME)
    cl = closed_loop(quad, lqr)
    N = 60
    t = 0.02 * np.arange(N)
    ref = {f"ref_{lab}": np.full(N, x0[i]) for i, lab in enumerate(quad.state_labels)}
    ref["ref_x"], ref["ref_z"] = 0.8 * np.minimum(t, 1.0), -2.0 - 0.4 * np.minimum(t, 1.0)
    u = np.stack([0.3 * np.sin(3 * t), 4e-3 * np.sin(2 * t), -3e-3 * np.cos(t),
                  2e-3 * np.sin(t)], axis=1)
    group = rotor_speed_limits(P)

    def rows(v):
        sim = cl.simulate(x0, v, w=ref)
        sig = {lab: sim.signals[:, i] for i, lab in enumerate(cl.signal_labels)}
        return row_values(group, sig.__getitem__, N)[0]

    ltv = cl.linearize(cl.simulate(x0, u, w=ref))
    du = rng.standard_normal((N, 4)) * [0.05, 1e-3, 1e-3, 1e-3]
    dx = np.zeros((N + 1, ltv.nx))
    for k in range(N):
        dx[k + 1] = ltv.A[k] @ dx[k] + ltv.B[k] @ du[k]
    dU = {}
    for lab in ("U1", "U2", "U3", "U4"):
        s = ltv.signal(lab)
        dU[lab] = np.einsum("ti,ti->t", s.Cx, dx[:-1]) + np.einsum("ti,ti->t", s.Du, du)
    lin = row_values(group, dU.__getitem__, N)[0]  # the rows are linear in U
    h = 1e-3
    fd = (rows(u + h * du) - rows(u - h * du)) / (2 * h)
    assert np.abs(lin).max() > 1e3  # the rows really move [rad^2/s^2]
    np.testing.assert_allclose(lin, fd, rtol=1e-5, atol=1e-5 * np.abs(fd).max())
    # and they are the 'x' vehicle's rows: the '+' rows of the same change differ
    plus = row_values(rotor_speed_limits(QuadrotorParams()), dU.__getitem__, N)[0]
    assert np.abs(plus - lin).max() > 0.1 * np.abs(lin).max()


@pytest.mark.parametrize("layout", ["+", "x"])
def test_layout_setting_reaches_the_group_the_metrics_and_the_plant(layout):
    from ilc_opt.io.metrics import trial_metrics
    from ilc_opt.problems.problem import build_problem

    problem = build_problem("problems/docking.py", trials=1, layout=layout)
    P = problem.domain.rotors
    assert P.layout == layout
    group = next(g for g in problem.constraints if g.name == "rotor_limits")
    np.testing.assert_allclose(group.H, P.mixing_inv())
    hist = problem.run()
    rec = hist.records[0]
    iU = [problem.model.signal_labels.index(f"U{i}") for i in range(1, 5)]
    w = P.rotor_speeds(rec.signals[:, iU])
    row = trial_metrics(problem, rec)
    assert row["rotor_speed_max"] == pytest.approx(w.max())
    assert row["rotor_speed_min"] == pytest.approx(w.min())


def test_plant_setting_is_checked_and_names_the_missing_extra(monkeypatch):
    import sys

    from ilc_opt.problems.problem import build_problem

    with pytest.raises(ValueRangeError, match="plant=gazebo"):
        build_problem("problems/docking.py", trials=1, plant="gazebo")
    # RotorPy not importable (as without the extra): one line naming the setting and extra
    for mod in ("rotorpy", "rotorpy.vehicles", "rotorpy.vehicles.hummingbird_params",
                "rotorpy.vehicles.multirotor"):
        monkeypatch.setitem(sys.modules, mod, None)
    with pytest.raises(ValueRangeError, match=r"plant=rotorpy.*ilc_opt\[rotorpy\]"):
        build_problem("problems/docking.py", trials=1, plant="rotorpy")


def test_rotor_limit_group_of_an_x_vehicle_holds_on_the_plant():
    """The default study on an 'x' vehicle with the rotors capped at thrust/weight 1.2,
    flown in 130 % of its time: the constrained update keeps the rotor speeds the plant
    commands of its 'x' rotors (from its measured thrust and torques through the 'x'
    allocation, computed here independently of the group) within the limit on every trial,
    where unconstrained NOILC on the same flights exceeds it. Both learn through the fixed
    1 Hz output filter: with it NOILC crosses this cap by 2.5 rad/s, with the noise-matched
    default it only reaches it (+0.08 rad/s)."""
    from ilc_opt.problems.problem import build_problem

    def speeds(law):
        problem = build_problem("problems/opl_inspection.py", layout="x",
                                thrust_to_weight=1.2, time_scale=1.3, trials=5, law=law,
                                output_filter="lowpass")
        hist = problem.run()
        assert hist.status == "completed", hist.message
        P = problem.domain.rotors
        a = P.b * P.l / np.sqrt(2.0)
        M = np.array([[P.b] * 4, [a, -a, -a, a], [a, a, -a, -a], [-P.d, P.d, -P.d, P.d]])
        iU = [problem.model.signal_labels.index(f"U{i}") for i in range(1, 5)]
        w = [np.sqrt(np.clip(r.signals[:, iU] @ np.linalg.inv(M).T, 0, None)).max()
             for r in hist.records]
        return np.array(w), hist.error_norms, P.omega_max

    w_on, err_on, omega_max = speeds("constrained")
    w_off, _, _ = speeds("noilc")
    assert w_off.max() > omega_max + 1.0                  # the limit binds (2.5 rad/s over)
    assert w_on.max() <= omega_max * (1 + 1e-6), w_on     # and the group holds on the plant
    assert w_on.max() > omega_max - 5.0                   # ... while it is active
    assert err_on[-1] < 0.4 * err_on[0]


def test_plant_side_extras_are_checked_kept_stored_and_looked_up(tmp_path):
    """Generic path of ``Measurement.extras``: a series of the wrong length is refused with
    its name; the runner keeps them per trial, the store writes and reads them back and the
    metrics' signal lookup finds them by name."""
    from ilc_opt.core.linear_model import LinearModel
    from ilc_opt.core.plants import Measurement, SimulatedPlant
    from ilc_opt.core.reference import Reference
    from ilc_opt.errors import ShapeError
    from ilc_opt.io.metrics import signal_lookup
    from ilc_opt.io.results import ResultStore
    from ilc_opt.laws import NormOptimal
    from ilc_opt.problems.problem import Problem

    with pytest.raises(ShapeError, match="extra 'volt'.*\\(5,\\)"):
        Measurement(y=np.zeros((5, 1)), extras={"volt": np.zeros(6)})
    model = LinearModel([[1.0, 0.1], [0.0, 1.0]], [[0.005], [0.1]], [[1.0, 0.0]], dt=0.1)
    sim = SimulatedPlant(model, x0=[0.0, 0.0])

    class Battery:
        def run(self, u, trial):
            m = sim.run(u, trial)
            return Measurement(y=m.y, x=m.x, u=u, extras={"volt": 12.0 - trial - u[:, 0]})

    N = 30
    ref = Reference.full(np.sin(np.linspace(0, 3, N)), labels=model.output_labels)
    problem = Problem(name="battery", model=model, plant=Battery(), reference=ref,
                      law=NormOptimal(Q=1.0, R=1e-3), trials=3, x0=np.zeros(2))
    hist = problem.run()
    for r in hist.records:
        np.testing.assert_allclose(r.extras["volt"], 12.0 - r.trial - r.u[:, 0])
        np.testing.assert_array_equal(signal_lookup(problem, r)("volt"), r.extras["volt"])
    store = ResultStore(tmp_path)
    for r in hist.records:
        store.save_trial(r)
    back = store.load_history().records
    for a, b in zip(hist.records, back, strict=True):
        np.testing.assert_array_equal(a.extras["volt"], b.extras["volt"])
