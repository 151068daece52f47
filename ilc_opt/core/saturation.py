"""Saturation the plant measured itself: limits a plant enforces beyond the model's sight.

A plant may clip what it is told to do (a motor controller limits its speed, an amplifier
its current) and report the commands it was given, before clipping, as plant-side series
(:attr:`~ilc_opt.core.plants.Measurement.extras`). A :class:`Saturation` declares such series as
belonging to a constraint group: a sample at which a series lies outside
``[lower, upper]`` is a violation of that group by the excess,

.. math::

    v_g = \\max_{c,\\,t} \\max\\big(0,\\; s_c(t) - \\text{upper},\\;
          \\text{lower} - s_c(t)\\big),

in the series' unit (which should be the group's unit, e.g. rad/s for rotor speeds). The
safeguards of the learning step (:mod:`ilc_opt.learning.learn`) add it to the group's measured
violation, so a trial the plant could not fly as commanded never counts as one within the
limits, even when the model's prediction of the group's rows says it is.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from ..errors import ConstraintError

__all__ = ["Saturation", "saturation_violation", "saturated_share"]


@dataclass(frozen=True)
class Saturation:
    """Plant-side series (``Measurement.extras``) that show a limit the plant enforced.

    Parameters
    ----------
    group : str
        The constraint group the limit belongs to.
    extras : tuple of str
        The names of the series (the commands before the plant clipped them).
    lower, upper : float
        The plant's limits of the series (``-inf``/``inf``: none).
    """

    group: str
    extras: tuple[str, ...]
    lower: float = -np.inf
    upper: float = np.inf

    def __post_init__(self) -> None:
        object.__setattr__(self, "extras", tuple(self.extras))
        if not self.extras:
            raise ConstraintError(f"saturation of group {self.group!r}: no extras named")
        if not self.lower < self.upper:
            raise ConstraintError(f"saturation of group {self.group!r}: lower {self.lower} "
                                  f"must be below upper {self.upper}")

    def excess(self, extras: Mapping[str, np.ndarray]) -> np.ndarray:
        """Per sample, the largest excess of the series over the limits (0 within them),
        ``(N,)``.

        Raises
        ------
        ConstraintError
            A declared series that the measurement does not carry (naming it).
        """
        missing = [name for name in self.extras if name not in extras]
        if missing:
            raise ConstraintError(f"saturation of group {self.group!r}: the measurement "
                                  f"carries no extras {missing}")
        S = np.stack([np.asarray(extras[name], dtype=float) for name in self.extras], axis=1)
        return self.beyond(S)

    def beyond(self, values: np.ndarray) -> np.ndarray:
        """Per row of ``values`` ``(n, k)`` (in the series' unit), the largest excess over
        the limits, ``max_c max(0, v_c - upper, lower - v_c)``, ``(n,)``: the excess of the
        plant's own series (:meth:`excess`), or of the group's rows as the model predicts
        them in the group's unit (what the plant would clip, for
        :mod:`ilc_opt.problems.feasibility`)."""
        V = np.asarray(values, dtype=float).reshape(len(values), -1)
        over = np.maximum(V - self.upper, self.lower - V)
        return np.maximum(np.max(over, axis=1, initial=-np.inf), 0.0)


def saturation_violation(saturation: Sequence[Saturation],
                         extras: Mapping[str, np.ndarray]) -> dict[str, float]:
    """The largest measured excess per group (0 within the limits); groups without a
    declared saturation are absent."""
    out: dict[str, float] = {}
    for sat in saturation:
        v = float(np.max(sat.excess(extras), initial=0.0))
        out[sat.group] = max(out.get(sat.group, 0.0), v)
    return out


def saturated_share(saturation: Sequence[Saturation], extras: Mapping[str, np.ndarray],
                    group: str) -> float:
    """The fraction of samples at which some series of ``group`` lies outside its limits
    (0 without a declared saturation of that group)."""
    masks = [sat.excess(extras) > 0 for sat in saturation if sat.group == group]
    if not masks:
        return 0.0
    return float(np.mean(np.any(np.stack(masks, axis=1), axis=1)))
