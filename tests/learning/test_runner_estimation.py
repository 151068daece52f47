"""Parameter estimation in the trial loop: run_trials learns on the corrected model."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from ilc_opt import NormOptimal, Reference, SimulatedPlant, run_trials
from ilc_opt.estimation import EstimatedParameter, Estimation
from ilc_opt.problems.problem import load_problem_module

MSD = Path(__file__).resolve().parents[1] / "data" / "estimated_msd.py"
TRUE = {"m": 1.3, "k": 5.0, "c": 0.3}


def _est() -> Estimation:
    return Estimation([EstimatedParameter("m", 0.1, 10.0, 0.3),
                       EstimatedParameter("k", 0.1, 20.0, 1.0),
                       EstimatedParameter("c", 0.0, 5.0, 0.2)])


def test_the_loop_learns_on_the_corrected_model():
    model = load_problem_module(MSD).msd_model(0.01)
    N = 300
    ref = Reference.full(0.1 * np.sin(np.linspace(0.0, 2 * np.pi, N))[:, None])
    plant = SimulatedPlant(model, x0=[0.0, 0.0], params=TRUE)
    law = NormOptimal(Q=1.0, R=1e-7)
    plain = run_trials(model, plant, ref, law, trials=4, x0=np.zeros(2))
    fitted = run_trials(model, plant, ref, law, trials=4, x0=np.zeros(2), estimation=_est())
    assert all(r.estimate is None for r in plain.records)
    first = fitted.records[0].estimate  # u = 0 at rest: nothing to learn from yet
    assert first is not None and first.identified == () and first.values.tolist() == [1, 4, .5]
    for r in fitted.records[1:]:
        assert r.estimate is not None and r.estimate.value("m") == pytest.approx(1.3, rel=1e-5)
    # both flew the same nominal first update; from then on the corrected model learns faster
    assert fitted.error_norms[1] == pytest.approx(plain.error_norms[1], rel=1e-12)
    assert fitted.error_norms[2] < 0.2 * plain.error_norms[2]
    assert fitted.error_norms[3] < 0.5 * plain.error_norms[3]
