"""RotorPy as a plant: frames, allocation and a cross-check against the toolkit's model."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("rotorpy")

from rotorpy.vehicles.multirotor import Multirotor  # noqa: E402

from ilc_opt.core.feedback import closed_loop, lqr_hover  # noqa: E402
from ilc_opt.domains.quadrotor import QuadrotorParams, quadrotor  # noqa: E402
from ilc_opt.domains.quadrotor.rotorpy_plant import (  # noqa: E402
    RotorPyPlant,
    ned_to_rotorpy,
    rotorpy_to_ned,
    toolkit_airframe,
)


def test_frame_conversion_round_trips_and_keeps_the_physics_signs():
    rng = np.random.default_rng(0)
    for _ in range(20):
        eul = rng.uniform([-0.5, -0.5, -3.0], [0.5, 0.5, 3.0])
        pos, vel, w = rng.normal(size=3), rng.normal(size=3), rng.normal(size=3)
        back = rotorpy_to_ned({**ned_to_rotorpy(eul, pos, vel, w), "wind": np.zeros(3)})
        for a, b in zip(back, (eul, pos, vel, w), strict=True):
            np.testing.assert_allclose(a, b, atol=1e-12)
    # at hover thrust, nose-down pitch accelerates north and positive roll east (NED)
    P = QuadrotorParams()
    veh = Multirotor(toolkit_airframe(P), control_abstraction="cmd_ctbm", aero=False)
    hover = np.sqrt(P.m * P.g / (4 * P.b))
    for eul, axis in (([0.0, -0.1, 0.0], 0), ([0.1, 0.0, 0.0], 1)):
        st = {**ned_to_rotorpy(np.array(eul), np.zeros(3), np.zeros(3), np.zeros(3)),
              "wind": np.zeros(3), "rotor_speeds": np.full(4, hover)}
        vdot_ned = np.diag([1.0, -1.0, -1.0]) @ veh.statedot(
            st, {"cmd_thrust": P.m * P.g, "cmd_moment": np.zeros(3)}, 0.01)["vdot"]
        assert vdot_ned[axis] > 0.5 and abs(vdot_ned[1 - axis]) < 1e-9


@pytest.fixture(scope="module")
def manoeuvre():
    """The toolkit's full rigid-body model with its hover LQR, flown 1 m north, 0.5 m up
    and 0.5 rad round in 1 s, plus an ILC input on every channel."""
    P = QuadrotorParams()
    quad = quadrotor("full", P, dt=0.02, substeps=4)
    x0 = quad.hover_state([1.0, -2.0, -3.0], yaw=0.3)
    lqr = lqr_hover(quad, x0, quad.hover_input(),
                    Q=[20, 20, 5, 300, 300, 300, 1, 1, 1, 8, 8, 8], R=[1, 40, 40, 40])
    cl = closed_loop(quad, lqr)
    N = 50
    t = 0.02 * np.arange(N)
    ref = {f"ref_{lab}": np.full(N, x0[i]) for i, lab in enumerate(quad.state_labels)}
    ramp = np.minimum(t, 1.0)
    ref["ref_x"], ref["ref_z"], ref["ref_psi"] = x0[3] + ramp, x0[5] - 0.5 * ramp, 0.3 + 0.5 * ramp
    u = np.stack([0.4 * np.sin(2 * t), 3e-3 * np.sin(3 * t), -4e-3 * (t < 0.8),
                  2e-3 * np.cos(t)], axis=1)
    return P, cl, x0, ref, u


def test_rotorpy_on_the_toolkit_airframe_matches_the_model_to_millimetres(manoeuvre):
    P, cl, x0, ref, u = manoeuvre
    sim = cl.simulate(x0, u, w=ref)
    plant = RotorPyPlant(cl, x0, ref, vehicle=toolkit_airframe(P, tau_m=1e-4), aero=False,
                         integrator={"method": "LSODA", "rtol": 1e-9, "atol": 1e-10})
    tr = plant.run_trial(u)
    X = tr.measurement.x
    assert np.abs(sim.x[:, 3:6] - x0[3:6]).max() > 0.4  # the vehicle really moved
    assert np.abs(X[:, 3:6] - sim.x[:, 3:6]).max() < 1e-3          # positions [m]
    assert np.abs(X[:, [0, 1, 2, 6, 7, 8]] - sim.x[:, [0, 1, 2, 6, 7, 8]]).max() < 1e-3
    # RotorPy's own allocator reproduces the toolkit's mixing: same rotor commands
    np.testing.assert_allclose(tr.rotor_commands,
                               np.sqrt(tr.measurement.signals @ P.mixing_inv().T),
                               rtol=1e-9)
    np.testing.assert_allclose(tr.measurement.y, tr.measurement.x[:-1, [3, 4, 5, 2]])


def test_a_slow_motor_makes_rotorpy_differ_from_the_model_so_the_check_can_fail(manoeuvre):
    P, cl, x0, ref, u = manoeuvre
    sim = cl.simulate(x0, u, w=ref)
    lag = RotorPyPlant(cl, x0, ref, vehicle=toolkit_airframe(P, tau_m=0.05), aero=False)
    X = lag.run_trial(u).measurement.x
    assert np.abs(X[:, 3:6] - sim.x[:, 3:6]).max() > 5e-3


def test_px4_quad_x_allocation_agrees_with_rotorpys_cross_product_allocator():
    from ilc_opt.domains.quadrotor.px4 import px4_quad_x_allocation

    P = QuadrotorParams()
    a = P.l / np.sqrt(2)
    # PX4 quad X in FLU: 1 front-right, 2 rear-left, 3 front-left, 4 rear-right; 1, 2 CCW
    pos = {"r1": [a, -a, 0], "r2": [-a, a, 0], "r3": [a, a, 0], "r4": [-a, -a, 0]}
    params = {**toolkit_airframe(P), "rotor_pos": {k: np.array(v) for k, v in pos.items()},
              "rotor_directions": np.array([-1, -1, 1, 1])}  # CCW from above: -z_up torque
    veh = Multirotor(params, control_abstraction="cmd_ctbm", aero=False)
    A_flu = veh.f_to_TM * P.b  # wrench per squared rotor speed, FLU
    np.testing.assert_allclose(np.diag([1, 1, -1, -1]) @ A_flu, px4_quad_x_allocation(P),
                               rtol=1e-12, atol=1e-18)


def test_rotorpys_x_allocation_is_the_toolkits_x_layout():
    from ilc_opt.domains.quadrotor.rotorpy_plant import rotorpy_hummingbird, rotorpy_rotors

    hb = rotorpy_hummingbird()
    R = rotorpy_rotors(hb)
    X = QuadrotorParams(b=hb["k_eta"], d=hb["k_m"], l=0.17, layout="x")
    np.testing.assert_allclose(R.mixing(), X.mixing(), rtol=1e-9, atol=1e-18)
    assert (R.omega_min, R.omega_max) == (0.0, 1500.0)
    # thrust/weight 1.3 on RotorPy's own mass and thrust coefficient
    slow = rotorpy_rotors(rotorpy_hummingbird(thrust_to_weight=1.3))
    assert 4 * slow.b * slow.omega_max**2 == pytest.approx(1.3 * hb["mass"] * 9.81)


def test_plant_setting_flies_rotorpy_with_its_own_rotors_in_group_metrics_and_plot(tmp_path):
    from ilc_opt.io.metrics import trial_metrics
    from ilc_opt.io.results import ResultStore
    from ilc_opt.problems.problem import build_problem

    problem = build_problem("problems/docking.py", trials=2, plant="rotorpy")
    assert problem.plant.vehicle["k_eta"] == 5.57e-06  # RotorPy's own X-layout Hummingbird
    rotors = problem.domain.rotors
    assert rotors.rotor_names()[0] == "front-left" and rotors.omega_max == 1500.0
    group = next(g for g in problem.constraints if g.name == "rotor_limits")
    np.testing.assert_allclose(group.H, rotors.mixing_inv())
    hist = problem.run()
    assert hist.status == "completed", hist.message
    first, second = hist.records
    N = problem.reference.N
    assert first.x.shape == (N + 1, 12) and first.signals.shape[1] == 4
    assert second.error_norm < 0.6 * first.error_norm  # measured 0.27 -> 0.12
    # the plant's extras: RotorPy's commanded speeds are its allocator's = the group's rows
    cmd = np.stack([first.extras[f"omega_cmd{i}"] for i in range(1, 5)], axis=1)
    iU = [problem.model.signal_labels.index(f"U{i}") for i in range(1, 5)]
    np.testing.assert_allclose(cmd**2, first.signals[:, iU] @ group.H.T, rtol=1e-9)
    # RotorPy's motors lag their commands (tau_m = 5 ms): the measured speeds differ
    meas = np.stack([first.extras[f"omega{i}"] for i in range(1, 5)], axis=1)
    assert 0 < np.abs(meas - cmd).max() < 0.2 * cmd.max()
    row = trial_metrics(problem, first)
    assert row["rotor_speed_max"] == pytest.approx(cmd.max())
    # stored with the trial and read back for plots
    store = ResultStore(tmp_path)
    store.save_trial(first, row)
    back = store.load_history().records[0]
    np.testing.assert_array_equal(back.extras["omega3"], first.extras["omega3"])



def test_rotorpys_rotor_drag_is_the_models_drag_at_rotorpy_drag(manoeuvre):
    """RotorPy's rotor drag (H force and its moments) on the toolkit airframe: the model
    with :func:`rotorpy_drag`'s coefficients flies as RotorPy, the drag-less one does not."""
    from ilc_opt.domains.quadrotor.rotorpy_plant import rotorpy_drag

    P, cl, x0, ref, u = manoeuvre
    vehicle = toolkit_airframe(P, tau_m=1e-4, aero={"k_d": 1.19e-4, "k_z": 2.32e-4})
    drag = rotorpy_drag(vehicle)
    om = np.sqrt(P.m * P.g / (4 * P.b))
    assert drag["drag_xy"] == pytest.approx(4 * 1.19e-4 * om)
    assert drag["damping_p"] == pytest.approx(2 * P.l**2 * 2.32e-4 * om)  # '+': 2 rotors off x
    assert drag["damping_r"] == pytest.approx(4 * P.l**2 * 1.19e-4 * om)
    X = RotorPyPlant(cl, x0, ref, vehicle=vehicle, aero=True,
                     integrator={"method": "LSODA", "rtol": 1e-9, "atol": 1e-10}
                     ).run_trial(u).measurement.x
    quad = quadrotor("full", P, dt=0.02, substeps=4, drag=True)
    lqr = lqr_hover(quadrotor("full", P, dt=0.02, substeps=4), x0, quad.hover_input(),
                    Q=[20, 20, 5, 300, 300, 300, 1, 1, 1, 8, 8, 8], R=[1, 40, 40, 40])
    with_drag = closed_loop(quad, lqr).with_params(drag)
    err = {name: np.abs(X[:, 3:12] - m.simulate(x0, u, w=ref).x[:, 3:12]).max(axis=0)
           for name, m in (("drag", with_drag), ("none", cl))}
    assert err["none"][:3].max() > 10 * err["drag"][:3].max()    # positions [m]
    assert err["none"][3:6].max() > 10 * err["drag"][3:6].max()  # body rates
    assert err["drag"][:3].max() < 1e-3


@pytest.mark.slow
@pytest.mark.filterwarnings("ignore:the learned input collapses")
def test_one_rotorpy_inspection_trial_fits_mass_inertia_and_rotor_drag():
    """From the toolkit's nominal Hummingbird (0.547 kg, inertias 2.6-2.9x RotorPy's), one
    trial of the default inspection on RotorPy's Hummingbird: mass within 2 %, inertias
    and the rotor drag within 15 % of RotorPy's (:func:`rotorpy_drag`); the thrust gain is
    named as not separable from the mass and inertias."""
    from ilc_opt.domains.quadrotor.rotorpy_plant import rotorpy_drag, rotorpy_hummingbird
    from ilc_opt.problems.problem import build_problem

    problem = build_problem("problems/opl_inspection.py", trials=1, plant="rotorpy",
                            drag="on", estimate="params")
    fit = problem.run().records[0].estimate
    hb = rotorpy_hummingbird()
    assert fit.value("m") == pytest.approx(hb["mass"], rel=0.02)
    for lab in ("Ixx", "Iyy", "Izz"):
        assert fit.value(lab) == pytest.approx(hb[lab], rel=0.15), lab
    for lab, value in rotorpy_drag(hb).items():
        assert fit.value(lab) == pytest.approx(value, rel=0.15), lab
    assert [u.label for u in fit.unidentified] == ["thrust_scale"]
