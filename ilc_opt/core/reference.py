"""Tracking references: full trajectories and point-to-point selections.

A :class:`Reference` is a time-major array ``values`` ``(N, ny)`` plus a boolean ``mask``
of the tracked (sample, channel) pairs. Full tracking of some channels is a mask that is
true on whole columns; point-to-point tracking (thesis 6.1–6.18) is a mask that is true
only at the selected samples. The error of a trial is ``e = r - y`` on tracked entries and
0 elsewhere, which is exactly ``Phi^T Phi (r - y)`` for the selection operator Phi.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from .._validate import as_array, label_indices
from ..errors import ShapeError, ValueRangeError

__all__ = ["Reference"]


@dataclass(frozen=True)
class Reference:
    """Reference values with a mask of tracked entries.

    Parameters
    ----------
    values : (N, ny) array
        Target outputs; entries where ``mask`` is false are ignored (may be NaN).
    mask : (N, ny) bool array
        True where the (sample, channel) pair is tracked.
    labels : tuple of str
        Output labels of the channels (the model's output labels).

    Examples
    --------
    Point-to-point tracking of one output at two samples:

    >>> import numpy as np
    >>> from ilc_opt import Reference
    >>> ref = Reference.points(10, ("y",), [(4, "y", 1.0), (9, "y", -1.0)])
    >>> ref.is_point_to_point
    True
    >>> ref.error(np.zeros((10, 1)))[:, 0]            # e = r - y on tracked entries only
    array([ 0.,  0.,  0.,  0.,  1.,  0.,  0.,  0.,  0., -1.])
    >>> ref.selection().shape                         # Phi: M x (N ny)
    (2, 10)
    """

    values: np.ndarray
    mask: np.ndarray
    labels: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        mask = np.asarray(self.mask, dtype=bool)
        if mask.ndim != 2:
            raise ShapeError(f"mask: expected shape (N, ny), got {mask.shape}")
        vals = as_array("values", self.values, mask.shape, finite=False)
        if not np.all(np.isfinite(vals[mask])):
            t, c = np.argwhere(mask & ~np.isfinite(vals))[0]
            raise ValueRangeError(f"values: non-finite target at sample {t}, channel {c}")
        if self.labels and len(self.labels) != mask.shape[1]:
            raise ShapeError(f"labels: expected {mask.shape[1]} labels, got {len(self.labels)}")
        object.__setattr__(self, "values", np.where(mask, vals, 0.0))
        object.__setattr__(self, "mask", mask)
        object.__setattr__(self, "labels", tuple(self.labels))

    @property
    def N(self) -> int:
        return self.mask.shape[0]

    @property
    def ny(self) -> int:
        return self.mask.shape[1]

    def check_trackable(self, name: str = "reference") -> None:
        """Refuse a reference a run cannot learn from: no sample (``N = 0``) or no tracked
        entry (an all-false mask: every error would be zero, the run a fake success).

        Raises
        ------
        ShapeError, ValueRangeError
            The message names ``name`` and the remedy.
        """
        if self.N == 0:
            raise ShapeError(f"{name}: has no sample (N = 0); a trial needs T >= dt")
        if not self.mask.any():
            raise ValueRangeError(f"{name}: tracks nothing (its mask is false everywhere); "
                                  "mark the tracked samples and channels")

    @property
    def is_point_to_point(self) -> bool:
        """True when some tracked channel is not tracked at every sample."""
        cols = self.mask.any(axis=0)
        return bool(np.any(~self.mask[:, cols]))

    # --------------------------------------------------------- constructors
    @classmethod
    def full(
        cls,
        values: np.ndarray,
        labels: Sequence[str] = (),
        tracked: Sequence[str] | None = None,
    ) -> Reference:
        """Track the channels ``tracked`` (default: all) at every sample."""
        vals = np.asarray(values, dtype=float)
        if vals.ndim == 1:
            vals = vals[:, None]
        mask = np.zeros(vals.shape, dtype=bool)
        if tracked is None:
            mask[:] = True
        else:
            mask[:, label_indices("output", labels, tracked)] = True
        return cls(vals, mask, tuple(labels))

    @classmethod
    def points(
        cls,
        N: int,
        labels: Sequence[str],
        points: Sequence[tuple[int, str, float]],
    ) -> Reference:
        """Point-to-point reference from ``(sample, channel label, target)`` triples."""
        vals = np.zeros((N, len(labels)))
        mask = np.zeros((N, len(labels)), dtype=bool)
        for k, (t, label, target) in enumerate(points):
            if not (0 <= int(t) < N):
                raise ValueRangeError(f"points[{k}]: sample {t} outside 0..{N - 1}")
            (c,) = label_indices("output", labels, [label])
            vals[int(t), c] = float(target)
            mask[int(t), c] = True
        return cls(vals, mask, tuple(labels))

    @classmethod
    def points_at_times(
        cls,
        N: int,
        dt: float,
        labels: Sequence[str],
        points: Sequence[tuple[float, str, float]],
    ) -> Reference:
        """Like :meth:`points` with times in seconds (rounded to the nearest sample)."""
        return cls.points(N, labels, [(int(round(t / dt)), c, v) for t, c, v in points])

    # ------------------------------------------------------------- algebra
    def error(self, y: np.ndarray) -> np.ndarray:
        """Tracking error ``e = r - y`` on tracked entries, 0 elsewhere, ``(N, ny)``."""
        y = as_array("y", y, self.mask.shape, finite=False)
        return np.where(self.mask, self.values - y, 0.0)

    def selection(self) -> sp.csr_matrix:
        """Sparse selection operator Phi, ``(M, N*ny)``, picking the tracked entries
        of a stage-ordered output vector (``y.ravel()``)."""
        idx = np.flatnonzero(self.mask.ravel())
        return sp.csr_matrix(
            (np.ones(idx.size), (np.arange(idx.size), idx)), shape=(idx.size, self.mask.size)
        )

    def channel_norms(self, e: np.ndarray) -> np.ndarray:
        """Per-channel Euclidean norm of an error over the trial, ``(ny,)``."""
        return np.linalg.norm(np.where(self.mask, e, 0.0), axis=0)
