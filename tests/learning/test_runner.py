"""Trial runner, plants and feedback-in-the-loop on real CasADi models."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from ilc_opt.core.feedback import PID, closed_loop, lqr_hover
from ilc_opt.core.linear_model import LinearModel
from ilc_opt.core.model import Model
from ilc_opt.core.plants import GustModel, SimulatedPlant
from ilc_opt.core.reference import Reference
from ilc_opt.domains.quadrotor import HEADING_FRAME, quadrotor, thesis_disturbance_torque
from ilc_opt.errors import ShapeError
from ilc_opt.laws import DType, Gradient, NormOptimal, PType
from ilc_opt.learning.runner import run_trials


def two_mass_model(dt: float = 0.01) -> Model:
    """Motor inertia J1 driving a load J2 through a shaft (k, c); output: load angle."""
    x, u, p = ca.SX.sym("x", 4), ca.SX.sym("u", 1), ca.SX.sym("p", 4)
    J1, J2, k, c = p[0], p[1], p[2], p[3]
    th1, th2, w1, w2 = x[0], x[1], x[2], x[3]
    tq = k * (th1 - th2) + c * (w1 - w2)
    ode = ca.vertcat(w1, w2, (u[0] - tq) / J1, tq / J2)
    return Model.from_ode(x, u, ode, th2, dt=dt, p=p, p_values=[0.01, 0.02, 2.0, 0.05],
                          param_labels=("J1", "J2", "k", "c"),
                          state_labels=("th1", "th2", "w1", "w2"), input_labels=("tau",),
                          output_labels=("th2",), name="two-mass")


def smooth_step(N: int, dt: float, amp: float = 1.0) -> np.ndarray:
    s = np.clip(np.arange(N) * dt / (N * dt * 0.5), 0, 1)
    return amp * (10 * s**3 - 15 * s**4 + 6 * s**5)


@pytest.mark.parametrize("law", [NormOptimal(Q=1.0, R=1e-2), Gradient(beta="optimal")],
                         ids=["noilc", "gradient-optimal"])
def test_mismatched_two_mass_system_under_pid_converges_monotonically(law):
    model = two_mass_model()
    pid = PID(labels=("th2",), rates=("w2",), inputs=("tau",), kp=[0.8], ki=[0.5], kd=[0.08])
    cl = closed_loop(model, pid)
    N = 300
    r = smooth_step(N, model.dt)
    ref = Reference.full(r[:, None], cl.output_labels)
    plant = SimulatedPlant(cl, x0=np.zeros(cl.nx), params={"J2": 0.03},  # +50% load inertia
                           exog={"ref_th2": r})
    hist = run_trials(cl, plant, ref, law, trials=6, x0=np.zeros(cl.nx),
                      model_exog={"ref_th2": r})
    norms = hist.error_norms
    assert hist.status == "completed"
    assert np.all(np.diff(norms) < 0), norms
    assert norms[-1] < 0.5 * norms[0]


def quad_hover_problem(N: int = 300):
    quad = quadrotor()
    x0 = quad.hover_state([0.0, 0.0, -1.0])
    fb = lqr_hover(quad, x0, quad.hover_input(), Q=[10, 10, 1, 5, 5, 5, 1, 1, 1, 2, 2, 2],
                   R=[1, 50, 50, 50], heading_frame=HEADING_FRAME)
    cl = closed_loop(quad, fb)
    t = np.arange(N) * quad.dt
    s = np.clip(t / (0.6 * N * quad.dt), 0, 1)
    s = 10 * s**3 - 15 * s**4 + 6 * s**5
    pos = np.outer(s, [1.5, 1.0, -0.5]) + [0.0, 0.0, -1.0]
    exog = {f"ref_{lab}": np.full(N, x0[i]) for i, lab in enumerate(quad.state_labels)}
    exog.update({f"ref_{c}": pos[:, i] for i, c in enumerate("xyz")})
    ref = Reference.full(np.c_[pos, np.zeros(N)], cl.output_labels)
    return quad, x0, fb, cl, exog, ref


def test_quadrotor_lqr_noilc_with_mismatch_reduces_error_tenfold():
    quad, x0, fb, cl, exog, ref = quad_hover_problem()
    plant_model = closed_loop(quadrotor(saturate=True, gyroscopic=True), fb)
    plant = SimulatedPlant(
        plant_model, x0=x0,
        params={"m": 0.547 * 1.1, "Ixx": 10.7e-3 * 1.15, "Iyy": 10.7e-3 * 1.15,
                "Izz": 18.4e-3 * 1.15, "thrust_scale": 0.95},
        exog={**exog, "F_wind_x": 0.1})
    hist = run_trials(cl, plant, ref, NormOptimal(Q=1.0, R=1e-3), trials=10, x0=x0,
                      model_exog=exog)
    assert hist.status == "completed"
    assert hist.error_norms[-1] < hist.error_norms[0] / 10, hist.error_norms
    # the total plant input is exposed as signals U1..U4 and linearised exactly
    assert hist[-1].signals.shape == (ref.N, 4)


def attitude_rig_study(N: int = 400):
    rig = quadrotor("attitude", dt=0.02)
    t = np.arange(N) * rig.dt
    T = N * rig.dt
    r = np.zeros((N, 3))
    r[:, 0] = 0.35 * np.sin(2 * np.pi * t / T)
    ref = Reference.full(r, rig.output_labels)
    return rig, ref


def test_ptype_diverges_dtype_and_model_based_converge_on_attitude_rig():
    rig, ref = attitude_rig_study()
    x0 = np.zeros(rig.nx)
    plant = SimulatedPlant(rig, x0=x0)
    # thesis 5.7.1: P-type with gains 0.01..0.2 on the open-loop rig diverges
    hist_p = run_trials(rig, plant, ref, PType(gamma=0.2), trials=16, x0=x0,
                        divergence_factor=10)
    assert hist_p.status == "diverged" and hist_p.error_norms.max() > 10 * hist_p.error_norms[0]
    # D-type (alpha = 0.2) learns, slowly and not monotonically, on the same rig
    hist_d = run_trials(rig, plant, ref, DType(alpha=0.2), trials=16, x0=x0,
                        divergence_factor=10)
    assert hist_d.status == "completed"
    assert hist_d.error_norms[-1] < 0.7 * hist_d.error_norms[0]
    hist_n = run_trials(rig, plant, ref, NormOptimal(Q=1.0, R=1e-6), trials=8, x0=x0)
    assert np.all(np.diff(hist_n.error_norms) < 0)
    assert hist_n.error_norms[-1] < 0.05 * hist_n.error_norms[0]


def test_plain_callable_is_a_plant_and_divergence_is_reported():
    lm = LinearModel([[0.9]], [[1.0]], [[1.0]], [[0.5]], dt=0.1)
    N = 50
    ref = Reference.full(np.ones((N, 1)))
    calls = []

    def plant(u):
        calls.append(1)
        return lm.simulate([0.0], u).y

    hist = run_trials(lm, plant, ref, NormOptimal(R=1e-2), trials=4, x0=[0.0])
    assert len(calls) == 4 and np.all(np.diff(hist.error_norms) < 0)
    # a far too large fixed gradient step diverges: reported, finished trials kept
    bound = 2.0 / lm.ltv(N).norm_estimate() ** 2
    hist = run_trials(lm, plant, ref, Gradient(beta=50 * bound), trials=30, x0=[0.0],
                      divergence_factor=100)
    assert hist.status == "diverged" and "exceeds" in hist.message
    assert len(hist) >= 2 and hist[-1].u_next is None


def test_resume_continues_from_the_last_trial():
    lm = LinearModel([[0.9]], [[1.0]], [[1.0]], [[0.5]], dt=0.1)
    ref = Reference.full(np.ones((40, 1)))
    plant = SimulatedPlant(lm, x0=[0.0], measurement_noise=0.01, seed=3)
    full = run_trials(lm, plant, ref, NormOptimal(R=1e-2), trials=5, x0=[0.0])
    part = run_trials(lm, plant, ref, NormOptimal(R=1e-2), trials=3, x0=[0.0])
    resumed = run_trials(lm, plant, ref, NormOptimal(R=1e-2), trials=5, x0=[0.0], history=part)
    np.testing.assert_allclose(resumed.error_norms, full.error_norms, rtol=1e-12)


def test_true_and_learned_error_norms_are_those_of_the_noise_free_and_filtered_outputs():
    lm = LinearModel([[0.9]], [[1.0]], [[1.0]], [[0.5]], dt=0.1)
    ref = Reference.full(np.ones((40, 1)))
    plant = SimulatedPlant(lm, x0=[0.0], measurement_noise=0.05, seed=1)

    def halve(y):  # an output filter the learned-from error must show
        return 0.5 * y

    hist = run_trials(lm, plant, ref, NormOptimal(R=1e-2), trials=3, x0=[0.0],
                      output_filter=halve)
    for rec in hist.records:
        clean = lm.simulate([0.0], rec.u).y  # the plant is the model: its noise-free output
        assert rec.true_error_norm == pytest.approx(np.linalg.norm(ref.error(clean)),
                                                    rel=1e-12)
        assert abs(rec.error_norm - rec.true_error_norm) > 1e-3  # the noise is in e only
        assert rec.learned_error_norm == pytest.approx(
            np.linalg.norm(ref.error(halve(rec.y))), rel=1e-12)
    # a plant that cannot know its noise-free outputs reports none
    bare = run_trials(lm, lambda u: plant.run(u, 0).y, ref, NormOptimal(R=1e-2), trials=1,
                      x0=[0.0])
    assert bare[0].true_error_norm is None


def test_simulated_plant_noise_is_seeded_per_trial_and_gusts_are_stationary():
    rig, ref = attitude_rig_study(200)
    plant = SimulatedPlant(rig, x0=np.zeros(rig.nx), input_noise=0.05,
                           measurement_noise=0.001, seed=7)
    u = np.full((200, 3), 1e-3)
    a, b, c = plant.run(u, 0), plant.run(u, 0), plant.run(u, 1)
    np.testing.assert_array_equal(a.y, b.y)
    assert not np.allclose(a.y, c.y)
    g = GustModel(("a", "b", "c"), sigma=0.2, tau=0.5).sample(20000, 0.02, np.random.default_rng(0))
    assert g.std(axis=0) == pytest.approx([0.2, 0.2, 0.2], rel=0.1)
    d = thesis_disturbance_torque(np.array([1.0, 3.0, 7.0]))
    np.testing.assert_allclose(d[1], np.exp(-0.3) * np.array([np.sin(3), np.cos(3), 0]))
    assert not d[0].any() and not d[2].any()


def test_runner_checks_shapes():
    lm = LinearModel([[0.9]], [[1.0]], [[1.0]], dt=0.1)
    ref = Reference.full(np.ones((10, 1)))
    with pytest.raises(ShapeError, match="u0"):
        run_trials(lm, lambda u: u, ref, NormOptimal(), trials=2, u0=np.zeros((9, 1)))
    with pytest.raises(ShapeError, match="measured y"):
        run_trials(lm, lambda u: np.zeros((10, 2)), ref, DType(0.1), trials=1)
