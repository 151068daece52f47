"""The parameter fit (ilc_opt.estimation.fit): recovery of known parameters, their standard
deviations, what the data do not identify, bounds and forgetting."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from ilc_opt import SimulatedPlant
from ilc_opt.core.model import Model
from ilc_opt.errors import LabelError, ShapeError, ValueRangeError
from ilc_opt.estimation import EstimatedParameter, Estimation, fit_parameters, fit_trial

TRUE = {"m": 1.3, "k": 5.0, "c": 0.3}


def _msd(dt: float = 0.01, gain: bool = False) -> Model:
    """m q'' + c q' + k q = b f; with ``gain`` the input gain b is a fourth parameter."""
    x, u = ca.SX.sym("x", 2), ca.SX.sym("f")
    p = ca.SX.sym("p", 4 if gain else 3)
    force = p[3] * u if gain else u
    ode = ca.vertcat(x[1], (force - p[1] * x[0] - p[2] * x[1]) / p[0])
    return Model.from_ode(x, u, ode, x[0], dt=dt, p=p,
                          p_values=[1.0, 4.0, 0.5] + ([1.0] if gain else []),
                          param_labels=("m", "k", "c") + (("b",) if gain else ()),
                          state_labels=("q", "dq"), output_labels=("q",), name="msd")


def _est(*extra: EstimatedParameter, **kw) -> Estimation:
    return Estimation([EstimatedParameter("m", 0.1, 10.0, 0.3),
                       EstimatedParameter("k", 0.1, 20.0, 1.0),
                       EstimatedParameter("c", 0.0, 5.0, 0.2), *extra], **kw)


def _trial(model: Model, U: np.ndarray, *, noise: float = 0.0, states: bool = True,
           seed: int = 1, **true: float):
    plant = SimulatedPlant(model, x0=[0.0, 0.0], params={**TRUE, **true},
                           measurement_noise=noise, seed=seed)
    meas = plant.run(U, 0)
    return fit_trial(model, U, meas.y, x0=np.zeros(2), x=meas.x if states else None)


U = 2.0 * np.sin(np.linspace(0.0, 20.0, 500))[:, None]


@pytest.mark.parametrize("states", [True, False], ids=["one-step", "output-error"])
def test_noise_free_trial_recovers_the_true_parameters(states):
    model = _msd()
    fit = fit_parameters(model, [_trial(model, U, states=states)], _est())
    assert fit.identified == ("m", "k", "c") and fit.unidentified == ()
    for lab, v in TRUE.items():
        assert fit.value(lab) == pytest.approx(v, rel=1e-6)
    assert fit.cost < 1e-6 * fit.cost_prior
    assert model.params().tolist() == [1.0, 4.0, 0.5]  # the model itself is untouched


def test_noisy_outputs_give_estimates_within_their_standard_deviation():
    model = _msd()
    fits = [fit_parameters(model, [_trial(model, U, noise=2e-3, states=False, seed=s)], _est())
            for s in range(8)]
    z = np.array([[(f.value(lab) - v) / f.std[f.labels.index(lab)] for lab, v in TRUE.items()]
                  for f in fits])
    assert np.all(np.abs(z) < 4.0)
    # the standard deviations are of the right size: z has unit spread (loose: 8 draws)
    assert 0.3 < float(np.sqrt(np.mean(z**2))) < 3.0


def test_a_parameter_the_trial_does_not_excite_is_named_and_kept_at_its_prior():
    # no input: the system rests at zero, so nothing informs the mass, spring or damper
    model = _msd()
    fit = fit_parameters(model, [_trial(model, np.zeros((300, 1)))], _est())
    assert fit.identified == ()
    assert {u.label for u in fit.unidentified} == {"m", "k", "c"}
    assert "hardly inform" in fit.unidentified[0].reason
    np.testing.assert_array_equal(fit.values, [1.0, 4.0, 0.5])
    np.testing.assert_array_equal(fit.std, fit.prior_std)


def test_a_gain_that_enters_only_as_a_ratio_is_kept_at_its_prior():
    # q'' = (b f - k q - c q') / m: only b/m, k/m, c/m are seen; b has the lowest priority
    model = _msd(gain=True)
    fit = fit_parameters(model, [_trial(model, U, b=1.2)],
                         _est(EstimatedParameter("b", 0.5, 2.0, 0.2)))
    assert fit.identified == ("m", "k", "c")
    (kept,) = fit.unidentified
    assert kept.label == "b" and "not separable from m, k, c" in kept.reason
    assert fit.value("b") == 1.0
    # the identified ones absorb the gain: the ratios are the plant's
    assert fit.value("m") == pytest.approx(1.3 / 1.2, rel=1e-6)
    assert fit.value("k") == pytest.approx(5.0 / 1.2, rel=1e-6)


def test_an_estimate_never_leaves_its_bounds():
    model = _msd()
    est = Estimation([EstimatedParameter("m", 0.5, 1.1, 0.3),  # the true 1.3 is outside
                      EstimatedParameter("k", 0.1, 20.0, 1.0),
                      EstimatedParameter("c", 0.0, 5.0, 0.2)])
    fit = fit_parameters(model, [_trial(model, U)], est)
    assert fit.value("m") == pytest.approx(1.1)
    assert 0.5 <= fit.value("m") <= 1.1


def test_forgetting_follows_a_drifting_parameter():
    model = _msd()
    old, new = _trial(model, U, m=1.0), _trial(model, U, m=1.6)
    even = fit_parameters(model, [old, new], _est(window=2))
    recent = fit_parameters(model, [old, new], _est(window=2, forgetting=0.01))
    assert abs(recent.value("m") - 1.6) < 0.2 * abs(even.value("m") - 1.6)


def test_bad_declarations_are_named():
    with pytest.raises(ValueRangeError, match="'m': lower=2.0 must be below upper=1.0"):
        EstimatedParameter("m", 2.0, 1.0, 0.1)
    with pytest.raises(ValueRangeError, match=r"'m': scale"):
        EstimatedParameter("m", 0.1, 2.0, 0.0)
    with pytest.raises(ValueRangeError, match=r"parameter\(s\) \['m'\] declared twice"):
        Estimation([EstimatedParameter("m", 0.1, 2.0, 0.1)] * 2)
    model = _msd()
    trial = _trial(model, U)
    with pytest.raises(LabelError, match="no parameter 'mass'"):
        fit_parameters(model, [trial], Estimation([EstimatedParameter("mass", 0.1, 2.0, 0.1)]))
    with pytest.raises(ValueRangeError, match="the model's value 1.0 is outside"):
        fit_parameters(model, [trial], Estimation([EstimatedParameter("m", 2.0, 3.0, 0.1)]))
    with pytest.raises(ShapeError, match="no trial"):
        fit_parameters(model, [], _est())


def test_the_estimate_reader_looks_for_the_result_stores_summary_file():
    from ilc_opt.estimation.record import SUMMARY_NAME
    from ilc_opt.io.results import SUMMARY_FILE

    assert SUMMARY_NAME == SUMMARY_FILE
