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
    import json

    from ilc_opt.estimation import PARAMETERS_FORMAT, estimate_entry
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
    path = tmp_path / "span1.json"
    path.write_text(json.dumps({"format": PARAMETERS_FORMAT, "problem": problem.name,
                                "sources": [], "estimate": estimate_entry(fit)}))
    with pytest.raises(ValueRangeError, match="F_x"):
        build_problem("problems/opl_inspection_span2.py", model_from=str(path))
    span2 = build_problem("problems/opl_inspection_span2.py", model_from=str(path),
                          force="on").model
    for lab in ("m", *FORCE_LABELS):
        assert span2.params()[span2.param_labels.index(lab)] == fit.value(lab)
