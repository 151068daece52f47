"""Offline (non-causal) filtering of measured trials before learning.

ILC updates happen between trials, with the whole measured trial available, so the
measurement can be smoothed with a **zero-phase** filter (forward-backward, no lag):
high-frequency measurement noise is removed without delaying the signal, a classic
robustness measure of ILC (the "Q-filter"). Filters map ``y (N, ny) -> y_f (N, ny)``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from .._validate import check_positive
from ..errors import ValueRangeError

__all__ = ["ZeroPhaseLowpass", "NoiseMatchedLowpass", "noise_matched_cutoffs"]


@dataclass(frozen=True)
class ZeroPhaseLowpass:
    """Butterworth low-pass applied forward and backward (``scipy.signal.sosfiltfilt``).

    The magnitude response is ``|H(f)|^2`` of an ``order``-th order Butterworth filter with
    cut-off ``cutoff`` [Hz] and the phase is zero. ``channels`` selects the filtered
    output columns (default all).
    """

    cutoff: float
    dt: float
    order: int = 2
    channels: Sequence[int] | None = None

    def __post_init__(self) -> None:
        check_positive("cutoff", self.cutoff)
        check_positive("dt", self.dt)
        if self.cutoff >= 0.5 / self.dt:
            raise ValueRangeError(
                f"cutoff: {self.cutoff} Hz is not below the Nyquist frequency {0.5 / self.dt} Hz")

    def __call__(self, y: np.ndarray) -> np.ndarray:
        import scipy.signal  # lazily: importing scipy.signal costs ~0.7 s

        sos = scipy.signal.butter(self.order, self.cutoff, fs=1.0 / self.dt, output="sos")
        out = np.array(y, dtype=float, copy=True)
        cols = range(out.shape[1]) if self.channels is None else self.channels
        for c in cols:
            out[:, c] = scipy.signal.sosfiltfilt(sos, out[:, c])
        return out


def noise_matched_cutoffs(y: np.ndarray, dt: float, ratio: float = 3.0,
                          segment: int = 128) -> np.ndarray:
    """Per output column, the frequency [Hz] above which the measured trial carries more
    sensor noise than motion (``inf`` for a column without noise).

    The power spectral density ``P(f)`` of each column is estimated by Welch's method
    (Hann segments of ``segment`` samples, half overlap, linear detrend). A vehicle in
    closed loop does not move at the top of the band, so the median of ``P`` over the
    upper half of the band, ``f > f_N / 2`` (``f_N = 1 / (2 dt)``), is the column's
    white-noise floor ``P_n``. The cut-off is the lowest frequency with
    ``P(f) < ratio * P_n``: below it the motion's power exceeds the noise's ``ratio - 1``
    times over; above it the column is mostly noise. A column whose floor is below
    ``1e-12`` of its total power has no measurable noise and gets ``inf``, as does one
    whose spectrum never falls to the threshold below ``f_N / 2``.
    """
    import scipy.signal  # lazily: importing scipy.signal costs ~0.7 s

    check_positive("dt", dt)
    check_positive("ratio", ratio)
    y = np.asarray(y, dtype=float)
    n = min(int(segment), y.shape[0])
    f, P = scipy.signal.welch(y, fs=1.0 / dt, nperseg=n, axis=0, detrend="linear")
    top = f > f[-1] / 2
    out = np.full(y.shape[1], np.inf)
    for c in range(y.shape[1]):
        floor = float(np.median(P[top, c]))
        if floor <= 1e-12 * float(np.sum(P[:, c])) or floor <= 0.0:
            continue
        below = np.nonzero((P[:, c] < ratio * floor) & ~top & (f > 0))[0]
        if len(below):
            out[c] = float(f[below[0]])
    return out


@dataclass(frozen=True)
class NoiseMatchedLowpass:
    """Zero-phase Butterworth low-pass whose cut-off each output column takes from the
    trial's own noise (:func:`noise_matched_cutoffs`): a column is smoothed only above the
    frequency where its sensor noise outweighs its motion, and a column without noise
    (an attitude from a gyro-integrating estimator, a simulated angle) is not filtered.

    Unlike a fixed cut-off, nothing the plant does above a guessed bandwidth is removed
    from a clean signal, and the bandwidth follows the sensor: a noisier sensor gets a
    lower cut-off. ``ratio`` is the motion-to-noise power ratio at the cut-off plus one.
    """

    dt: float
    ratio: float = 3.0
    order: int = 2
    segment: int = 128

    def __post_init__(self) -> None:
        check_positive("dt", self.dt)
        check_positive("ratio", self.ratio)

    def cutoffs(self, y: np.ndarray) -> np.ndarray:
        """The cut-off [Hz] per column for the trial ``y`` (``inf``: not filtered)."""
        return noise_matched_cutoffs(y, self.dt, self.ratio, self.segment)

    def __call__(self, y: np.ndarray) -> np.ndarray:
        fc = self.cutoffs(y)
        out = np.array(y, dtype=float, copy=True)
        for c, f in enumerate(fc):
            if np.isfinite(f):
                out[:, [c]] = ZeroPhaseLowpass(f, self.dt, self.order)(out[:, [c]])
        return out
