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

from ._validate import check_positive
from .errors import ValueRangeError

__all__ = ["ZeroPhaseLowpass"]


@dataclass(frozen=True)
class ZeroPhaseLowpass:
    """Butterworth low-pass applied forward and backward (``scipy.signal.sosfiltfilt``).

    The magnitude response is |H(f)|^2 of an ``order``-th order Butterworth filter with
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
