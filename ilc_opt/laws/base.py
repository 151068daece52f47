"""The learning-law interface.

A learning law computes the next trial's input from the current input ``u`` ``(N, nu)``,
the measured tracking error ``e = r - y`` ``(N, ny)`` (zero on untracked entries), the
reference (its mask is the point-to-point selection) and, for model-based laws, the LTV
linearisation of the trial (``ltv``). Laws are small objects with one job; they keep no
state between trials unless documented (e.g. the PID-type sum).
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..ltv import LTV
from ..reference import Reference

__all__ = ["LearningLaw", "LawUpdate"]


@dataclass
class LawUpdate:
    """Result of one learning update: the next input and diagnostics (e.g. ``beta``)."""

    u_next: np.ndarray
    info: dict[str, Any] = field(default_factory=dict)


class LearningLaw(ABC):
    """Base class of all learning laws."""

    #: short name used in tables and result files
    name: str = "law"
    #: whether the runner must linearise the model along the trial before ``update``
    needs_model: bool = True

    @abstractmethod
    def update(
        self,
        u: np.ndarray,
        e: np.ndarray,
        reference: Reference,
        ltv: LTV | None = None,
    ) -> LawUpdate:
        """Return the input for the next trial."""

    def reset(self) -> None:  # noqa: B027 - optional hook
        """Forget any state carried between trials (default: none)."""
