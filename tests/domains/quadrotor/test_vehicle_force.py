"""The quadrotor model's steady external force: its equations, its absence and its
estimation against the toolkit plant's steady wind."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from ilc_opt.core.feedback import closed_loop, lqr_hover
from ilc_opt.domains.quadrotor import QuadrotorParams, quadrotor
from ilc_opt.domains.quadrotor.problem import airframe_estimation
from ilc_opt.domains.quadrotor.vehicle import DRAG_LABELS, FORCE_LABELS
from ilc_opt.errors import ValueRangeError

FORCE = {"F_x": 0.15, "F_y": -0.1, "F_z": 0.3}


def _ode(model):
    return ca.Function("ode", [model.x, model.u, model.w, model.p], [model.ode])


@pytest.mark.parametrize(("variant", "drag"), [("euler", False), ("full", False),
                                               ("euler", True)])
def test_force_adds_F_over_m_to_the_translational_rows_only(variant, drag):
    P = QuadrotorParams()
    model = quadrotor(variant, P, drag=drag, force=True)
    assert model.param_labels[-3:] == FORCE_LABELS
    assert (set(DRAG_LABELS) <= set(model.param_labels)) == drag
    ode = _ode(model)
    rng = np.random.default_rng(2)
    for _ in range(5):
        x = rng.normal(size=model.nx) * 0.4
        u = np.array([5.0, 0.01, -0.02, 0.003])
        w = rng.normal(size=model.nw) * 0.1
        diff = np.asarray(ode(x, u, w, model.params(FORCE)) - ode(x, u, w, model.params())
                          ).ravel()
        acc = np.array([FORCE[k] for k in FORCE_LABELS]) / P.m
        np.testing.assert_allclose(diff, np.r_[np.zeros(9), acc], atol=1e-14)


def test_the_force_equals_the_same_wind_input():
    model = quadrotor("euler", force=True)
    ode = _ode(model)
    x, u = np.zeros(model.nx), np.array([5.0, 0.0, 0.0, 0.0])
    wind = np.r_[np.zeros(3), [FORCE[k] for k in FORCE_LABELS]]
    np.testing.assert_allclose(np.asarray(ode(x, u, np.zeros(model.nw), model.params(FORCE))),
                               np.asarray(ode(x, u, wind, model.params())), atol=1e-15)


def test_without_force_the_labels_are_absent_and_the_attitude_rig_refuses_it():
    assert not set(FORCE_LABELS) & set(quadrotor("euler").param_labels)
    assert quadrotor("euler", force=True).params()[-3:].tolist() == [0.0, 0.0, 0.0]
    with pytest.raises(ValueRangeError, match="attitude rig"):
        quadrotor("attitude", force=True)


def test_zero_force_flies_as_the_force_less_model_and_a_force_pushes_it_off():
    trajs = {}
    for force, values in ((False, {}), (True, {}), (True, FORCE)):
        quad = quadrotor("euler", force=force)
        x0 = quad.hover_state([0.0, 0.0, -2.0])
        ctrl = lqr_hover(quad, x0, quad.hover_input(),
                         Q=[20, 20, 5, 300, 300, 300, 1, 1, 1, 8, 8, 8], R=[1, 40, 40, 40])
        cl = closed_loop(quad, ctrl).with_params(values)
        N = 200
        ref = {"ref_x": np.zeros(N), "ref_z": np.full(N, -2.0)}
        trajs[(force, bool(values))] = cl.simulate(x0, np.zeros((N, 4)), w=ref).x
    np.testing.assert_array_equal(trajs[(True, False)], trajs[(False, False)])
    # the hover LQR holds a steady force with the offset F / k_p (k_p: its position gain)
    offset = trajs[(True, True)][-1, 3:6] - trajs[(False, False)][-1, 3:6]
    assert np.all(np.sign(offset) == np.sign([FORCE[k] for k in FORCE_LABELS]))


def test_airframe_estimation_declares_the_force_symmetric_with_a_stated_scale():
    P = QuadrotorParams()
    est = airframe_estimation(P, force=True)
    assert est.labels == ("m", "Ixx", "Iyy", "Izz", *FORCE_LABELS, "thrust_scale")
    assert airframe_estimation(P, drag=True, force=True).labels == (
        "m", "Ixx", "Iyy", "Izz", *DRAG_LABELS, *FORCE_LABELS, "thrust_scale")
    by = {p.label: p for p in est.parameters}
    weight = P.m * P.g
    for lab in FORCE_LABELS:
        assert by[lab].prior is None  # the model's value: 0
        assert (by[lab].lower, by[lab].upper) == pytest.approx((-0.5 * weight, 0.5 * weight))
        assert by[lab].scale == pytest.approx(0.05 * weight)
    est.check_model(quadrotor("euler", force=True).param_labels,
                    quadrotor("euler", force=True).params())
