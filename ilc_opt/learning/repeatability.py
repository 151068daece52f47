"""How much of a trial's error repeats: fly one input twice.

ILC removes the part of the error that repeats from trial to trial; the rest (sensor noise,
gusts, an estimator's drift, a start that differs) is its *floor*. Flying the same input
twice on a plant gives errors ``e_a = r - y_a`` and ``e_b = r - y_b``; with
``e = e_rep + n`` and independent, equally distributed non-repeating parts ``n``,

    (e_a + e_b) / 2 = e_rep + (n_a + n_b) / 2,      (e_a - e_b) / 2 = (n_a - n_b) / 2,

so the RMS of half the difference estimates the RMS of ``n`` divided by ``sqrt 2``, and
``sqrt(2) * floor`` the non-repeating error of one trial: the floor a learner's error
(which carries one realisation of ``n``) can reach is ``sqrt 2`` times :attr:`floor_rms`.
:func:`repeatability` measures it at the reference's tracked entries, on the measured
outputs and, where the plant knows them, on the true ones.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..core.plants import Measurement, Plant
from ..core.reference import Reference
from ..errors import ValueRangeError

__all__ = ["Repeatability", "repeatability", "floor_of"]


@dataclass(frozen=True)
class Repeatability:
    """Two trials of one input (see the module docstring).

    Attributes
    ----------
    measurements : the two trials.
    floor_rms : RMS of half the difference of their errors at the tracked entries.
    repeating_rms : RMS of the mean of their errors there.
    true_floor_rms, true_repeating_rms : the same on the true outputs (None when the plant
        does not know them).
    """

    measurements: tuple[Measurement, Measurement]
    floor_rms: float
    repeating_rms: float
    true_floor_rms: float | None
    true_repeating_rms: float | None


def floor_of(a: np.ndarray, b: np.ndarray) -> float:
    """RMS of half the difference of two equally shaped arrays: the non-repeating part's
    RMS over ``sqrt 2`` (module docstring)."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    if a.shape != b.shape or a.size == 0:
        raise ValueRangeError(f"floor: arrays of shapes {a.shape} and {b.shape}")
    return float(np.sqrt(np.mean(((a - b) / 2.0) ** 2)))


def repeatability(plant: Plant, reference: Reference, u: np.ndarray,
                  trials: tuple[int, int] = (0, 1)) -> Repeatability:
    """Fly ``u`` twice on ``plant`` (as the trials ``trials``, which seed a plant's noise)
    and measure how much of the error repeats (module docstring)."""
    if trials[0] == trials[1]:
        raise ValueRangeError(f"repeatability: trials {trials} must differ (their noise)")
    ma, mb = plant.run(u, trials[0]), plant.run(u, trials[1])
    m = reference.mask

    def pair(ya: np.ndarray, yb: np.ndarray) -> tuple[float, float]:
        ea, eb = reference.error(ya)[m], reference.error(yb)[m]
        return floor_of(ea, eb), float(np.sqrt(np.mean(((ea + eb) / 2.0) ** 2)))

    floor, rep = pair(ma.y, mb.y)
    t_floor = t_rep = None
    if ma.y_true is not None and mb.y_true is not None:
        t_floor, t_rep = pair(ma.y_true, mb.y_true)
    return Repeatability((ma, mb), floor, rep, t_floor, t_rep)
