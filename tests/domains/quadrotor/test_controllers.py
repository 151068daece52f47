"""The integral backstepping attitude controller on the quadrotor models.

The closed loop's error dynamics must be the linear system the derivation promises
(poles of s^3 + (c1+c2) s^2 + (1+lam+c1 c2) s + c2 lam, coupling cancelled even at large
rates and with unequal inertias), its exact Jacobians must agree with finite differences
of the simulated map, and on the attitude rig it must track a smooth reference better
than the attitude studies' PID (feed-forward) while staying stable at dt = 0.02 s.
"""

from __future__ import annotations

import numpy as np
import pytest

from ilc_opt import PID, closed_loop
from ilc_opt.domains.quadrotor import (
    Backstepping,
    QuadrotorParams,
    quadrotor,
    reference_derivatives,
)
from ilc_opt.errors import ModelError, ValueRangeError

GAINS = dict(c1=(6.0, 5.0, 4.0), c2=(6.0, 7.0, 3.0), lam=(4.0, 2.0, 1.5))


def _bct(params, **gains):
    return Backstepping(inertia=(params.Ixx, params.Iyy, params.Izz), **gains)


def _error_poles(c1, c2, lam):
    return np.roots([1.0, c1 + c2, 1.0 + lam + c1 * c2, c2 * lam])


def test_discrete_poles_are_the_error_polynomial():
    """Closed-loop eigenvalues at rest = exp(dt * roots) of each axis' error polynomial."""
    P = QuadrotorParams()
    dt = 1e-3
    rig = quadrotor("attitude", P, dt=dt)
    cl = closed_loop(rig, _bct(P, **GAINS))
    N = 3
    traj = cl.simulate(np.zeros(cl.nx), np.zeros((N, 3)),
                       w=cl.exog(reference_derivatives(np.zeros((N, 3)), dt), N))
    A = cl.linearize(traj).A[0]
    got = np.sort_complex(np.linalg.eigvals(A))
    want = np.sort_complex(np.exp(dt * np.concatenate(
        [_error_poles(*(np.asarray(GAINS[k])[i] for k in ("c1", "c2", "lam")))
         for i in range(3)])))
    # ZOH sampling shifts the poles by O(dt^2 |s|^2) ~ 1e-4
    np.testing.assert_allclose(got, want, atol=2e-4)


def test_coupling_is_cancelled_at_large_rates():
    """With unequal inertias and 3 rad/s on every axis, the angle error still follows
    the linear error system (the Euler-rate coupling is cancelled exactly)."""
    P = QuadrotorParams(Ixx=0.01, Iyy=0.02, Izz=0.035, Jp=0.0)
    dt, N = 5e-4, 3000
    rig = quadrotor("attitude", P, dt=dt)
    cl = closed_loop(rig, _bct(P, **GAINS))
    x0 = np.zeros(cl.nx)
    x0[3:6] = 3.0                                    # initial rates, reference at rest
    traj = cl.simulate(x0, np.zeros((N, 3)),
                       w=cl.exog(reference_derivatives(np.zeros((N, 3)), dt), N))
    # linear prediction of (xi, z1, z2) per axis: z1 = -angle, z2 = c1 z1 + lam xi - rate
    t = np.arange(N) * dt
    for i in range(3):
        c1, c2, lam = (np.asarray(GAINS[k])[i] for k in ("c1", "c2", "lam"))
        F = np.array([[0.0, 1.0, 0.0], [-lam, -c1, 1.0], [0.0, -1.0, -c2]])
        s0 = np.array([0.0, 0.0, -3.0])
        w, V = np.linalg.eig(F)
        coef = np.linalg.solve(V, s0)
        z1 = np.real((V[1] * coef) @ np.exp(np.outer(w, t)))
        # the zero-order hold lags the continuous law by O(dt): 0.3 % here (the same
        # with equal inertias, i.e. without any coupling to cancel)
        np.testing.assert_allclose(-traj.y[:, i], z1, atol=5e-3 * np.abs(z1).max())
    # without the cancellation (a model with other inertias) the prediction is off
    wrong = closed_loop(rig, Backstepping(inertia=(0.02, 0.02, 0.02), **GAINS))
    traj_w = wrong.simulate(x0, np.zeros((N, 3)),
                            w=wrong.exog(reference_derivatives(np.zeros((N, 3)), dt), N))
    assert np.abs(traj_w.y - traj.y).max() > 0.01


def test_jacobians_match_finite_differences():
    P = QuadrotorParams()
    dt, N = 0.02, 40
    rig = quadrotor("attitude", P, dt=dt)
    cl = closed_loop(rig, _bct(P))
    t = np.arange(N) * dt
    r = np.stack([0.3 * np.sin(t), 0.2 * np.cos(t), 0.1 * np.sin(2 * t)], axis=1)
    w = cl.exog(reference_derivatives(r, dt), N)
    rng = np.random.default_rng(0)
    u = 0.01 * rng.standard_normal((N, 3))
    x0 = np.zeros(cl.nx)
    x0[3:6] = (0.5, -0.4, 0.3)
    lin = cl.linearize(cl.simulate(x0, u, w=w))
    k, h = 17, 1e-6
    x_k = cl.simulate(x0, u, w=w).x[k]
    step = cl.simulate  # one sample from x_k: a 1-sample trial
    for j in range(cl.nx):
        dx = np.zeros(cl.nx)
        dx[j] = h
        fp = step(x_k + dx, u[k:k + 1], w=w[k:k + 1]).x[1]
        fm = step(x_k - dx, u[k:k + 1], w=w[k:k + 1]).x[1]
        np.testing.assert_allclose((fp - fm) / (2 * h), lin.A[k][:, j], atol=1e-6)
    for j in range(3):
        du = np.zeros((1, 3))
        du[0, j] = h
        fp = step(x_k, u[k:k + 1] + du, w=w[k:k + 1]).x[1]
        fm = step(x_k, u[k:k + 1] - du, w=w[k:k + 1]).x[1]
        np.testing.assert_allclose((fp - fm) / (2 * h), lin.B[k][:, j], atol=1e-6)


def test_stable_at_the_studies_sample_time_and_beats_pid_on_a_sine():
    """dt = 0.02 s, plant inertia +10 %, rotor saturation: the BCT loop is stable and its
    sine error is below a fifth of the PID's (feed-forward of the reference)."""
    P = QuadrotorParams()
    dt, N = 0.02, 400
    rig = quadrotor("attitude", P, dt=dt)
    plant = quadrotor("attitude", P, dt=dt, saturate=True)
    cl = closed_loop(rig, _bct(P))
    rest = cl.exog(reference_derivatives(np.zeros((3, 3)), dt), 3)
    lin0 = cl.linearize(cl.simulate(np.zeros(cl.nx), np.zeros((3, 3)), w=rest))
    assert np.abs(np.linalg.eigvals(lin0.A[0])).max() < 1.0
    t = np.arange(N) * dt
    r = np.zeros((N, 3))
    r[:, 0] = r[:, 1] = 0.35 * np.sin(2 * np.pi * t / 8.0)
    p_plant = {"Ixx": P.Ixx * 1.1, "Iyy": P.Iyy * 1.1, "Izz": P.Izz * 1.1}
    bct = closed_loop(plant, _bct(P))
    tr_b = bct.simulate(np.zeros(bct.nx), np.zeros((N, 3)),
                        w=reference_derivatives(r, dt), p=bct.params(p_plant))
    yaw = P.Izz / P.Ixx
    pid = closed_loop(plant, PID(labels=("phi", "theta", "psi"), rates=("dphi", "dtheta", "dpsi"),
                                 inputs=("U2", "U3", "U4"), kp=[0.685, 0.685, 0.685 * yaw],
                                 ki=[0.3, 0.3, 0.3 * yaw], kd=[0.12, 0.12, 0.12 * yaw]))
    tr_p = pid.simulate(np.zeros(pid.nx), np.zeros((N, 3)),
                        w={f"ref_{a}": r[:, i] for i, a in enumerate(("phi", "theta", "psi"))},
                        p=pid.params(p_plant))
    e_b, e_p = np.linalg.norm(r - tr_b.y, axis=0), np.linalg.norm(r - tr_p.y, axis=0)
    assert np.all(e_b[:2] < 0.2 * e_p[:2]), (e_b, e_p)
    assert np.all(np.isfinite(tr_b.x)) and np.abs(tr_b.y).max() < 0.5


def test_bad_gains_and_models_are_refused():
    P = QuadrotorParams()
    with pytest.raises(ValueRangeError, match="Backstepping.c2"):
        closed_loop(quadrotor("attitude", P), _bct(P, c2=(1.0, -1.0, 1.0)))
    with pytest.raises(ModelError, match="Euler angles and their rates"):
        closed_loop(quadrotor("full", P), _bct(P))
    with pytest.raises(ValueRangeError, match="angles"):
        reference_derivatives(np.zeros((5, 2)), 0.02)
