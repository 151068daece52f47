"""Output filters: the fixed zero-phase low-pass and the noise-matched one.

The noise-matched filter must find the band where a column's noise outweighs its motion,
smooth only there, leave a noise-free column untouched (whatever its frequency content),
and give a noisier sensor a lower cut-off.
"""

from __future__ import annotations

import numpy as np
import pytest

from ilc_opt.core.filters import NoiseMatchedLowpass, ZeroPhaseLowpass, noise_matched_cutoffs
from ilc_opt.errors import ValueRangeError

DT = 0.02
T = np.arange(1500) * DT


def _motion() -> np.ndarray:
    """A slow manoeuvre: content below ~1 Hz (a 0.2 Hz swing and a 0.7 Hz wobble)."""
    return np.sin(2 * np.pi * 0.2 * T) + 0.3 * np.sin(2 * np.pi * 0.7 * T)


def test_noisy_column_is_smoothed_above_its_motion_and_clean_column_left_as_is():
    rng = np.random.default_rng(3)
    clean = _motion()
    fast = 0.05 * np.sin(2 * np.pi * 6.0 * T)  # a fast transient the learner must see
    y = np.c_[clean + 0.05 * rng.standard_normal(T.size), clean + fast]
    f = NoiseMatchedLowpass(DT)
    fc = f.cutoffs(y)
    assert 0.7 < fc[0] < 6.25  # above the motion, below half the Nyquist frequency
    assert np.isinf(fc[1])  # no noise: no cut-off
    out = f(y)
    np.testing.assert_array_equal(out[:, 1], y[:, 1])  # the 6 Hz content survives
    rms_in = np.sqrt(np.mean((y[:, 0] - clean) ** 2))
    rms_out = np.sqrt(np.mean((out[:, 0] - clean) ** 2))
    assert rms_out < 0.4 * rms_in  # most of the noise removed, the motion kept


def test_a_noisier_sensor_gets_a_lower_cutoff():
    rng = np.random.default_rng(5)
    noise = rng.standard_normal(T.size)
    fc = [noise_matched_cutoffs((_motion() + 0.05 * np.sin(2 * np.pi * 2.0 * T)
                                 + s * noise)[:, None], DT)[0] for s in (0.002, 0.02, 0.2)]
    assert fc[0] > fc[1] > fc[2], fc


def test_fixed_lowpass_has_zero_phase_and_rejects_a_cutoff_at_nyquist():
    y = np.sin(2 * np.pi * 0.3 * T)[:, None]
    out = ZeroPhaseLowpass(2.0, DT)(y)
    lag = np.argmax(np.correlate(out[:, 0], y[:, 0], "full")) - (T.size - 1)
    assert lag == 0
    with pytest.raises(ValueRangeError, match="Nyquist"):
        ZeroPhaseLowpass(25.0, DT)
    with pytest.raises(ValueRangeError, match="ratio"):
        NoiseMatchedLowpass(DT, ratio=0.0)


def test_inspection_problems_take_the_output_filter_setting_and_name_a_bad_one():
    from pathlib import Path

    from ilc_opt.problems.problem import build_problem

    path = Path(__file__).resolve().parents[2] / "problems" / "opl_inspection.py"
    assert isinstance(build_problem(path).output_filter, NoiseMatchedLowpass)
    lp = build_problem(path, output_filter="lowpass", filter_hz=2.0).output_filter
    assert isinstance(lp, ZeroPhaseLowpass) and lp.cutoff == 2.0
    assert build_problem(path, output_filter="off").output_filter is None
    with pytest.raises(ValueRangeError, match="output_filter=median"):
        build_problem(path, output_filter="median")
