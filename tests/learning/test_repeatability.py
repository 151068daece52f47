"""The non-repeating floor of an error from two trials of one input."""

from __future__ import annotations

import numpy as np
import pytest

from ilc_opt import LinearModel, Reference, SimulatedPlant
from ilc_opt.errors import ValueRangeError
from ilc_opt.learning.repeatability import floor_of, repeatability


def test_the_floor_of_white_noise_is_its_std_over_root_two():
    model = LinearModel([[1.0, 0.1], [0.0, 1.0]], [[0.005], [0.1]], [[1.0, 0.0]], dt=0.1)
    sigma = 0.02
    plant = SimulatedPlant(model, x0=[0.0, 0.0], measurement_noise=sigma, seed=3)
    N = 4000
    ref = Reference.full(np.sin(np.linspace(0, 6, N))[:, None])
    rep = repeatability(plant, ref, np.zeros((N, 1)))
    # half the difference of two independent N(0, s^2): std s / sqrt 2; RMS over N samples
    assert rep.floor_rms == pytest.approx(sigma / np.sqrt(2), rel=0.05)
    # the mean of the two errors is the repeating part (the reference) plus s / sqrt 2
    assert rep.repeating_rms == pytest.approx(np.sqrt(np.mean(ref.values**2) + sigma**2 / 2),
                                              rel=0.01)
    assert rep.true_floor_rms == 0.0


def test_a_floor_needs_two_trials_and_equal_shapes():
    with pytest.raises(ValueRangeError, match="shapes"):
        floor_of(np.zeros(3), np.zeros(4))
    with pytest.raises(ValueRangeError, match="must differ"):
        repeatability(None, None, None, trials=(1, 1))  # type: ignore[arg-type]
