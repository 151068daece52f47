"""The quadrotor model's steady external force: its equations, its absence and its
estimation against the toolkit plant's steady wind."""

from __future__ import annotations

import numpy as np
import pytest
from model_terms import ode_function, term_differences
from span_transfer import assert_carried_to_span2

from ilc_opt.core.feedback import closed_loop, lqr_hover
from ilc_opt.domains.quadrotor import QuadrotorParams, quadrotor
from ilc_opt.domains.quadrotor.problem import airframe_estimation
from ilc_opt.domains.quadrotor.vehicle import DRAG_LABELS, FORCE_LABELS
from ilc_opt.errors import ValueRangeError

FORCE = {"F_x": 0.15, "F_y": -0.1, "F_z": 0.3}


@pytest.mark.parametrize(("variant", "drag"), [("euler", False), ("full", False),
                                               ("euler", True)])
def test_force_adds_F_over_m_to_the_translational_rows_only(variant, drag):
    P = QuadrotorParams()
    model = quadrotor(variant, P, drag=drag, force=True)
    assert model.param_labels[-3:] == FORCE_LABELS
    assert (set(DRAG_LABELS) <= set(model.param_labels)) == drag
    for _, diff in term_differences(model, FORCE, seed=2):
        acc = np.array([FORCE[k] for k in FORCE_LABELS]) / P.m
        np.testing.assert_allclose(diff, np.r_[np.zeros(9), acc], atol=1e-14)


def test_the_force_equals_the_same_wind_input():
    model = quadrotor("euler", force=True)
    ode = ode_function(model)
    x, u = np.zeros(model.nx), np.array([5.0, 0.0, 0.0, 0.0])
    wind = np.r_[np.zeros(3), [FORCE[k] for k in FORCE_LABELS]]
    np.testing.assert_allclose(np.asarray(ode(x, u, np.zeros(model.nw), model.params(FORCE))),
                               np.asarray(ode(x, u, wind, model.params())), atol=1e-15)


def test_without_force_the_labels_are_absent_and_the_attitude_rig_refuses_it():
    assert not set(FORCE_LABELS) & set(quadrotor("euler").param_labels)
    assert quadrotor("euler", force=True).params()[-3:].tolist() == [0.0, 0.0, 0.0]
    with pytest.raises(ValueRangeError, match="attitude rig"):
        quadrotor("attitude", force=True)


def test_zero_force_flies_as_the_force_less_model_and_a_force_as_the_same_wind():
    plain, forced = quadrotor("euler"), quadrotor("euler", force=True)
    x0 = plain.hover_state([0.0, 0.0, -2.0])
    ctrl = lqr_hover(plain, x0, plain.hover_input(),
                     Q=[20, 20, 5, 300, 300, 300, 1, 1, 1, 8, 8, 8], R=[1, 40, 40, 40])
    N, u = 200, np.zeros((200, 4))
    ref = {"ref_x": np.zeros(N), "ref_z": np.full(N, -2.0)}
    wind = {f"F_wind_{k[-1]}": np.full(N, FORCE[k]) for k in FORCE_LABELS}
    still = closed_loop(plain, ctrl).simulate(x0, u, w=ref).x
    np.testing.assert_array_equal(closed_loop(forced, ctrl).simulate(x0, u, w=ref).x, still)
    pushed = closed_loop(forced, ctrl).with_params(FORCE).simulate(x0, u, w=ref).x
    blown = closed_loop(plain, ctrl).simulate(x0, u, w={**ref, **wind}).x
    np.testing.assert_allclose(pushed, blown, atol=1e-12)
    # the hover LQR (no integral action) holds a steady force at an offset along it
    offset = pushed[-1, 3:6] - still[-1, 3:6]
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


@pytest.mark.slow
@pytest.mark.filterwarnings("ignore:the learned input collapses")
def test_the_fit_finds_the_toolkit_plants_steady_wind_and_carries_it_on(tmp_path):
    """The toolkit's plant blows a steady wind (``wind_north``, ``wind_east``) the model's
    inputs set to 0. One trial's fit finds it as the force that, with the fitted mass
    ``m / thrust_scale``, accelerates the model as the wind the plant: ``wind /
    thrust_scale``, up to the trial mean of the gusts (std ~ sigma sqrt(2 tau / T) = 0.01
    N). ``F_z`` (no vertical wind) and the mass act alike at hover and are told apart only
    by the tilting thrust: ``F_z`` lies within three of its (larger) standard deviations of
    0, and the hover thrust the pair needs, ``m g + F_z``, is the plant's ``m_p g /
    thrust_scale`` within 0.5 %. The next task starts from it only with the force
    terms."""
    from ilc_opt.problems.problem import build_problem

    problem = build_problem("problems/opl_inspection.py", trials=1, force="on",
                            estimate="params")
    fit = problem.run().records[0].estimate
    s = problem.settings
    std = dict(zip(fit.labels, fit.std, strict=True))
    for lab, wind in (("F_x", s["wind_north"]), ("F_y", s["wind_east"]), ("F_z", 0.0)):
        truth = wind / s["thrust_scale"]
        assert abs(fit.value(lab) - truth) < 3.0 * std[lab], lab
        if lab != "F_z":
            assert abs(fit.value(lab) - truth) < 0.02, lab
    P = QuadrotorParams()
    hover = P.m * s["mass_scale"] * P.g / s["thrust_scale"]
    assert fit.value("m") * P.g + fit.value("F_z") == pytest.approx(hover, rel=5e-3)
    assert_carried_to_span2(problem.name, fit, tmp_path, "force", FORCE_LABELS)
