"""The quadrotor model's aerodynamic drag: its equations, its absence and its estimation."""

from __future__ import annotations

import numpy as np
import pytest
from model_terms import ode_function, term_differences
from scipy.spatial.transform import Rotation
from span_transfer import assert_carried_to_span2

from ilc_opt.core.feedback import closed_loop, lqr_hover
from ilc_opt.domains.quadrotor import QuadrotorParams, quadrotor
from ilc_opt.domains.quadrotor.problem import airframe_estimation
from ilc_opt.domains.quadrotor.vehicle import DRAG_LABELS
from ilc_opt.errors import ValueRangeError

DRAG = {"drag_xy": 0.22, "drag_z": 0.44, "damping_p": 6e-3, "damping_q": 7e-3,
        "damping_r": 5e-3}


@pytest.mark.parametrize("variant", ["euler", "full"])
def test_drag_adds_minus_R_D_Rt_v_over_m_and_minus_K_w_over_I(variant):
    P = QuadrotorParams()
    model = quadrotor(variant, P, drag=True)
    assert model.param_labels[-5:] == DRAG_LABELS
    for x, diff in term_differences(model, DRAG, seed=1):
        phi, theta, psi = x[0:3]
        R = Rotation.from_euler("ZYX", [psi, theta, phi]).as_matrix()  # body -> NED
        D = np.diag([DRAG["drag_xy"], DRAG["drag_xy"], DRAG["drag_z"]])
        acc = -R @ D @ R.T @ x[9:12] / P.m
        K = np.array([DRAG["damping_p"], DRAG["damping_q"], DRAG["damping_r"]])
        rot = -K * x[6:9] / np.array([P.Ixx, P.Iyy, P.Izz])
        np.testing.assert_allclose(diff, np.r_[np.zeros(6), rot, acc], atol=1e-14)


def test_the_attitude_rig_has_the_damping_and_no_drag_force():
    model = quadrotor("attitude", drag=True)
    ode = ode_function(model)
    x = np.array([0.1, -0.2, 0.3, 0.5, -0.4, 0.2])
    u, w = np.array([0.01, 0.0, -0.01]), np.zeros(model.nw)
    diff = np.asarray(ode(x, u, w, model.params(DRAG)) - ode(x, u, w, model.params())).ravel()
    P = QuadrotorParams()
    K = np.array([DRAG["damping_p"], DRAG["damping_q"], DRAG["damping_r"]])
    np.testing.assert_allclose(diff, np.r_[np.zeros(3), -K * x[3:6] / [P.Ixx, P.Iyy, P.Izz]],
                               atol=1e-14)


def test_without_drag_the_terms_and_labels_are_absent_and_coefficients_are_refused():
    assert not set(DRAG_LABELS) & set(quadrotor("euler").param_labels)
    with pytest.raises(ValueRangeError, match=r"drag_z=0\.3.*drag=True"):
        quadrotor("euler", QuadrotorParams(drag_z=0.3))
    with pytest.raises(ValueRangeError, match="damping_q"):
        QuadrotorParams(damping_q=-1e-3)
    model = quadrotor("euler", QuadrotorParams(drag_z=0.3), drag=True)
    assert model.params()[model.param_labels.index("drag_z")] == 0.3


def test_zero_drag_flies_as_the_drag_less_model_and_drag_slows_the_flight():
    trajs = {}
    for drag, values in ((False, {}), (True, {}), (True, DRAG)):
        quad = quadrotor("euler", drag=drag)
        x0 = quad.hover_state([0.0, 0.0, -2.0])
        ctrl = lqr_hover(quad, x0, quad.hover_input(),
                         Q=[20, 20, 5, 300, 300, 300, 1, 1, 1, 8, 8, 8], R=[1, 40, 40, 40])
        cl = closed_loop(quad, ctrl).with_params(values)
        N = 150
        ref = {"ref_x": np.linspace(0.0, 2.0, N), "ref_z": np.full(N, -2.0)}
        trajs[(drag, bool(values))] = cl.simulate(x0, np.zeros((N, 4)), w=ref).x
    np.testing.assert_allclose(trajs[(True, False)], trajs[(False, False)], atol=1e-12)
    lag = trajs[(False, False)][:, 3] - trajs[(True, True)][:, 3]
    assert lag[-1] > 5e-3  # the drag makes the vehicle fall behind its moving reference


def test_airframe_estimation_declares_the_drag_bounded_at_zero_with_a_stated_scale():
    P = QuadrotorParams()
    assert airframe_estimation(P).labels == ("m", "Ixx", "Iyy", "Izz", "thrust_scale")
    est = airframe_estimation(P, drag=True)
    assert est.labels == ("m", "Ixx", "Iyy", "Izz", *DRAG_LABELS, "thrust_scale")
    by = {p.label: p for p in est.parameters}
    for lab, ref in (("drag_xy", P.m), ("drag_z", P.m), ("damping_p", P.Ixx),
                     ("damping_q", P.Iyy), ("damping_r", P.Izz)):
        assert by[lab].lower == 0.0 and by[lab].prior is None  # the model's value: 0
        assert by[lab].scale == pytest.approx(ref)  # a deceleration rate of 1/s
    est.check_model(quadrotor("euler", drag=True).param_labels,
                    quadrotor("euler", drag=True).params())


@pytest.mark.slow
@pytest.mark.filterwarnings("ignore:the learned input collapses")
def test_the_toolkit_plant_has_no_drag_and_the_fit_says_so_and_carries_it_on(tmp_path):
    """The toolkit's plant is drag-free: with the drag terms in the model the fit keeps
    them at (or within a few per cent of a prior std from) 0, finds the mass and inertias
    as without them, and the next task starts from it only with the drag terms."""
    from ilc_opt.problems.problem import build_problem

    problem = build_problem("problems/opl_inspection.py", trials=1, drag="on",
                            estimate="params")
    fit = problem.run().records[0].estimate
    s, P = problem.settings, QuadrotorParams()
    assert fit.value("m") == pytest.approx(P.m * s["mass_scale"] / s["thrust_scale"],
                                           rel=5e-3)
    assert fit.value("Ixx") == pytest.approx(P.Ixx * s["inertia_scale"] / s["thrust_scale"],
                                             rel=5e-3)
    scale = {p.label: p.scale for p in airframe_estimation(P, drag=True).parameters}
    for lab in DRAG_LABELS:
        assert 0.0 <= fit.value(lab) < 0.03 * scale[lab], lab
    assert_carried_to_span2(problem.name, fit, tmp_path, "drag", DRAG_LABELS)
