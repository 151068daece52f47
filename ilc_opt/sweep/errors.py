"""The error of an ill-defined sweep."""

from __future__ import annotations

from ..errors import IlcError

__all__ = ["SweepError"]


class SweepError(IlcError, ValueError):
    """A sweep is ill-defined (grid, seeds, resume mismatch) or its cluster cannot start."""
