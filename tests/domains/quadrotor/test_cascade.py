"""The cascaded position PID of the quadrotor domain (ilc_opt.domains.quadrotor.cascade).

The thrust/attitude setpoints reproduce the commanded thrust vector through the model's own
translational dynamics; the closed loop holds hover exactly, is asymptotically stable
there, tracks position steps and a heading change on a plant with a heavier mass, weaker
rotors and a steady wind (the integrals remove the offsets), and its linearisation is the
finite-difference Jacobian of the closed-loop step. Bad models and gains are refused.
The inspection problems accept it as their feedback (``--set feedback=pid``).
"""

from __future__ import annotations

from pathlib import Path

import casadi as ca
import numpy as np
import pytest

from ilc_opt import closed_loop
from ilc_opt.domains.quadrotor import QuadrotorParams, quadrotor
from ilc_opt.domains.quadrotor.cascade import CascadedPID, thrust_attitude_setpoints
from ilc_opt.errors import ValueRangeError
from ilc_opt.io.metrics import trial_metrics
from ilc_opt.problems.problem import build_problem

P = QuadrotorParams()
DT = 0.02
REPO = Path(__file__).resolve().parents[3]


def refs(t, x=0.0, y=0.0, z=0.0, psi=0.0):
    """Controller reference exogenous inputs (zero reference velocity)."""
    n = len(t)
    return {"ref_x": np.broadcast_to(x, (n,)), "ref_y": np.broadcast_to(y, (n,)),
            "ref_z": np.broadcast_to(z, (n,)), "ref_psi": np.broadcast_to(psi, (n,)),
            "ref_dx": 0.0, "ref_dy": 0.0, "ref_dz": 0.0}


@pytest.mark.parametrize("psi", [0.0, 0.7, -2.5])
def test_setpoints_give_the_commanded_thrust_vector(psi):
    """With phi, theta at the setpoints and thrust U1, the euler model's acceleration
    -R e_z U1 / m + g e_z equals the one asked for, g e_z - F / m."""
    rng = np.random.default_rng(3)
    for _ in range(5):
        F = np.array([*rng.normal(0, 2.0, 2), P.m * P.g + rng.normal(0, 1.0)])
        U1, phi, theta = (float(v) for v in thrust_attitude_setpoints(ca.DM(F), psi))
        cph, sph, cth, sth = np.cos(phi), np.sin(phi), np.cos(theta), np.sin(theta)
        Re3 = np.array([cph * sth * np.cos(psi) + sph * np.sin(psi),
                        cph * sth * np.sin(psi) - sph * np.cos(psi), cph * cth])
        np.testing.assert_allclose(U1 * Re3, F, atol=1e-12)


def test_hover_is_an_equilibrium_and_stable():
    cl = closed_loop(quadrotor("euler", P, dt=DT), CascadedPID(P))
    N = 200
    t = np.arange(N) * DT
    traj = cl.simulate(np.zeros(cl.nx), np.zeros((N, 4)), w=refs(t))
    assert np.max(np.abs(traj.x)) < 1e-12
    np.testing.assert_allclose(traj.signals[:, cl.signal_labels.index("U1")], P.m * P.g)
    A = cl.linearize(traj).A[0]
    assert max(abs(np.linalg.eigvals(A))) < 1.0


def test_tracks_steps_on_a_mismatched_plant_with_wind():
    """Steps of 1 m north, -1 m east, 0.5 m up and 0.5 rad of heading, on a plant with
    +10 % mass, -5 % thrust coefficient, +15 % inertia and a steady 0.1 N wind."""
    plant = closed_loop(quadrotor("euler", P, dt=DT, saturate=True), CascadedPID(P))
    N = int(30.0 / DT)
    t = np.arange(N) * DT
    w = {**refs(t, x=np.where(t > 1, 1.0, 0.0), y=np.where(t > 1, -1.0, 0.0),
                z=np.where(t > 1, -0.5, 0.0), psi=np.where(t > 1, 0.5, 0.0)),
         "F_wind_x": 0.1, "F_wind_y": -0.1}
    p = plant.params({"m": 1.1 * P.m, "thrust_scale": 0.95, "Ixx": 1.15 * P.Ixx,
                      "Iyy": 1.15 * P.Iyy, "Izz": 1.15 * P.Izz})
    x = plant.simulate(np.zeros(plant.nx), np.zeros((N, 4)), w=w, p=p).x
    i = plant.state_index(["x", "y", "z", "psi"])
    # nose-down pitch first to go north, negative roll to go west
    k = int(1.3 / DT)
    assert x[k, plant.state_index("theta")[0]] < -0.05
    assert x[k, plant.state_index("phi")[0]] < -0.05
    np.testing.assert_allclose(x[-1, i], [1.0, -1.0, -0.5, 0.5], atol=5e-3)
    assert np.max(np.abs(x[-50:, plant.state_index(["dx", "dy", "dz"])])) < 1e-2
    assert np.max(np.abs(x[:, plant.state_index(["phi", "theta"])])) <= 0.6 + 0.05


def test_linearisation_is_the_finite_difference_jacobian():
    cl = closed_loop(quadrotor("euler", P, dt=DT), CascadedPID(P))
    N = 60
    t = np.arange(N) * DT
    w = refs(t, x=0.8 * np.sin(t), y=0.5, z=-0.3, psi=0.4)
    rng = np.random.default_rng(0)
    v = rng.normal(0, 0.05, (N, 4))
    traj = cl.simulate(np.zeros(cl.nx), v, w=w)
    lt = cl.linearize(traj)
    step = cl.step_function()

    def F(*args):
        return np.asarray(step(*args)[0]).ravel()

    W = cl.exog(w, N)
    p = cl.params()
    h = 1e-6
    for k in (5, 30, 59):
        xk, uk = traj.x[k], v[k]
        A_fd = np.column_stack([
            (F(xk + h * e, uk, W[k], p) - F(xk - h * e, uk, W[k], p)) / (2 * h)
            for e in np.eye(cl.nx)])
        B_fd = np.column_stack([
            (F(xk, uk + h * e, W[k], p) - F(xk, uk - h * e, W[k], p)) / (2 * h)
            for e in np.eye(4)])
        np.testing.assert_allclose(lt.A[k], A_fd, atol=1e-6)
        np.testing.assert_allclose(lt.B[k], B_fd, atol=1e-6)


def test_bad_model_and_gains_are_refused():
    with pytest.raises(ValueRangeError, match="6-DOF quadrotor"):
        closed_loop(quadrotor("attitude", P, dt=DT), CascadedPID(P))
    with pytest.raises(ValueRangeError, match="kp_pos"):
        CascadedPID(P, kp_pos=(1.0, -1.0, 1.0))
    with pytest.raises(ValueRangeError, match="max_tilt"):
        CascadedPID(P, max_tilt=2.0)


@pytest.mark.slow
def test_inspection_problems_take_the_cascade_as_feedback():
    """``--set feedback=pid``: the docking flight learns with the cascaded PID in the loop
    (measured on the plant: error, dock position and speed fall, rotor limits hold)."""
    problem = build_problem(REPO / "problems" / "docking.py", feedback="pid")
    assert problem.model.nx == 12 + 6 and "ref_dx" in problem.model.exog_labels
    rows = []
    hist = problem.run(5, callback=lambda rec, h: rows.append(trial_metrics(problem, rec)))
    assert hist.status == "completed", hist.message
    assert hist.error_norms[-1] < 0.25 * hist.error_norms[0]
    assert rows[-1]["dock_position_error"] < 0.25 * rows[0]["dock_position_error"]
    assert rows[-1]["dock_speed"] < 0.25 * rows[0]["dock_speed"]
    assert all(r["violation_rotor_limits"] == 0.0 for r in rows)
    with pytest.raises(ValueRangeError, match="feedback=mpc"):
        build_problem(REPO / "problems" / "docking.py", feedback="mpc")
