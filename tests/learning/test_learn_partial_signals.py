"""Logs that measure some auxiliary signals: the rest from the model, groups judged on
what was measured; signals of the input alone are known exactly."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from ilc_opt.core.constraints import SignalBounds
from ilc_opt.core.model import Model
from ilc_opt.errors import ConstraintError, ModelError
from ilc_opt.io.logs.trial_log import TrialData
from ilc_opt.learning.learn import check_measured_signals, model_signals


def _model() -> Model:
    x, u, w = ca.SX.sym("x", 2), ca.SX.sym("u"), ca.SX.sym("w")
    return Model.from_ode(x, u, ca.vertcat(x[1], -x[0] + u + w), x[0], dt=0.05, w=w,
                          state_labels=("q", "dq"), input_labels=("u",),
                          output_labels=("q",), exog_labels=("w",),
                          signals={"force": u + w - x[0], "setpoint": 2 * u + w})


def test_with_signals_adds_a_state_as_a_signal_and_keeps_the_rest():
    m = _model()
    m2 = m.with_signals({"dq": m.x[1]})
    assert m2.signal_labels == ("force", "setpoint", "dq")
    x = np.array([[0.3, -0.7]])
    s = model_signals(m2, np.vstack([x, x]), np.array([[0.2]]), np.array([[0.1]]))
    assert np.allclose(s, [[0.2 + 0.1 - 0.3, 0.5, -0.7]])
    with pytest.raises(ModelError, match=r"signals \['force'\] exist already"):
        m.with_signals({"force": m.x[0]})


def test_input_signals_are_those_without_a_state():
    assert _model().input_signal_labels == ("setpoint",)


def _trial(m: Model, logged: dict) -> TrialData:
    N = 30
    u = np.sin(np.arange(N) * 0.3)[:, None]
    return TrialData(time=np.arange(N) * m.dt, dt=m.dt, u=u, y=np.zeros((N, 1)), x=None,
                     states={}, signals=logged, extras={"true_q": np.ones(N)},
                     input_labels=m.input_labels, output_labels=m.output_labels,
                     state_labels=m.state_labels, linearisation="model simulation",
                     reason="")


def test_signals_a_log_lacks_are_the_models_along_its_simulation():
    m = _model()
    force = np.full(30, 9.0)
    trial = _trial(m, {"force": force})
    meas = trial.measurement(m, np.array([0.1, 0.0]), {"w": 0.5})
    sim = m.simulate([0.1, 0.0], trial.u, w={"w": 0.5})
    assert meas.measured_signals == ("force",)
    assert np.array_equal(meas.signals[:, 0], force)          # measured, as logged
    assert np.allclose(meas.signals[:, 1], sim.signals[:, 1])  # the model's
    assert np.array_equal(meas.y_true[:, 0], np.ones(30))      # true_<output> extras


def test_a_group_is_judged_on_measured_signals_only():
    m = _model()
    meas = _trial(m, {"setpoint": np.zeros(30)}).measurement(m, np.zeros(2), {"w": 0.0})
    assert meas.measured_signals == ("setpoint",)
    on_force = SignalBounds("force_limit", labels=("force",), upper=1.0)
    with pytest.raises(ConstraintError, match="'force_limit': needs the signal 'force'"):
        check_measured_signals(m, [on_force], meas=meas)
    # a signal of the input alone is known exactly, logged or not
    meas2 = _trial(m, {"force": np.zeros(30)}).measurement(m, np.zeros(2), {"w": 0.0})
    on_setpoint = SignalBounds("setpoint_limit", labels=("setpoint",), upper=1.0)
    check_measured_signals(m, [on_setpoint], meas=meas2)
