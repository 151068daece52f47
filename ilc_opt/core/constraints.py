"""Constraint groups for constrained ILC updates (docs/theory/qp.rst).

Every constraint kind is one class that builds and evaluates its own rows through the small
protocol of :class:`ConstraintGroup`; the QP builder (:mod:`ilc_opt.qp.builder`), the
introspection of an update (:mod:`ilc_opt.qp.introspect`), the constraint plots
(:mod:`ilc_opt.plots.constraints`), the safeguards (:mod:`ilc_opt.learning.learn`) and the metrics
(:mod:`ilc_opt.io.metrics`) only use the protocol, so a new kind touches no other module.

A group imposes, at each of its samples ``t``, the ``k`` rows

.. math::

   \\text{lo}_t \\le H \\, [s_{l_1}(t + o_1), \\dots, s_{l_m}(t + o_m)]^\\top \\le \\text{hi}_t

on *terms* ``(l_j, o_j)``: a signal label and a sample offset (``InputRate`` uses
``s(t+1) - s(t)``, offsets 1 and 0). :meth:`ConstraintGroup.rows` returns them as a
:class:`GroupRows` (the ``(k, m)`` matrix ``H``, the samples and the ``(n_samples, k)``
bounds); :meth:`GroupRows.evaluate` gives the row values along any trajectory, measured or
predicted. Prediction of a labelled signal s on the next trial is affine in the QP variables
(``LTV.signal``): ``s_t + Cs_t dx_t + Ds_t du_t``, so the rows are linear in them.

Every group has a ``name`` (used in error messages and diagnostics), may be ``soft`` (each
row gets a slack variable whose use is penalised by ``weight`` in the QP cost, so a
conflicting task still returns the best compromise and the violation is reported) and
refers to quantities by *label*: any input, state or output label of the model, or an
auxiliary signal of the linearisation (e.g. the total plant input ``U1``..``U4`` with
feedback in the loop). Samples are integer indices 0..N-1; ``None`` means every sample. A
group's ``unit`` names the unit of its rows (and so of its violation), e.g. ``"N m"``.

**Adding a kind.** Subclass :class:`ConstraintGroup` as a frozen dataclass with a
``labels`` field (the signals its rows act on) and implement :meth:`~ConstraintGroup.rows`
with :meth:`~ConstraintGroup.make_rows`; optionally :meth:`~ConstraintGroup.row_names`,
:meth:`~ConstraintGroup.violation`, :meth:`~ConstraintGroup.to_group_units` /
:meth:`~ConstraintGroup.from_group_units`, :meth:`~ConstraintGroup.configuration_warnings`
and :attr:`~ConstraintGroup.bounded_labels`. Nothing else changes: the builder, the law and
its safeguards, the introspection, the metrics and the plots take it as it is.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from ..errors import ConstraintError

__all__ = [
    "ConstraintGroup",
    "GroupRows",
    "SignalBounds",
    "LinearRows",
    "InputRate",
    "samples_in",
    "group_violation",
    "row_values",
    "is_target",
]

#: ``label -> (N,)`` trajectory of a labelled signal (measured or predicted)
Values = Callable[[str], np.ndarray]


def samples_in(t0: float, t1: float, dt: float, N: int, every: int = 1) -> tuple[int, ...]:
    """Sample indices with t0 <= t*dt <= t1 (clipped to 0..N-1), every ``every``-th one."""
    a = max(0, int(np.ceil(t0 / dt - 1e-9)))
    b = min(N - 1, int(np.floor(t1 / dt + 1e-9)))
    idx = list(range(a, b + 1, max(1, int(every))))
    if idx and idx[-1] != b:
        idx.append(b)
    return tuple(idx)


@dataclass(frozen=True)
class GroupRows:
    """The rows of a group on a horizon of ``N`` samples (built by
    :meth:`ConstraintGroup.make_rows`, which checks them).

    At each sample ``t = samples[i]`` the rows are
    ``lower[i] <= H @ [s_l(t + o) for (l, o) in terms] <= upper[i]``.

    Attributes
    ----------
    terms : tuple of (label, offset)
        The signal and sample offset of each column of ``H``.
    H : (k, len(terms)) array
        Finite row coefficients.
    samples : (n_samples,) int64 array
        Distinct samples with ``0 <= t + o <= N - 1`` for every term.
    lower, upper : (n_samples, k) arrays
        Bounds per sample and row (``-inf``/``inf`` for none, ``lower == upper``: equality).
    """

    terms: tuple[tuple[str, int], ...]
    H: np.ndarray
    samples: np.ndarray
    lower: np.ndarray
    upper: np.ndarray

    @property
    def k(self) -> int:
        """Rows per sample."""
        return int(self.H.shape[0])

    def evaluate(self, values: Values) -> np.ndarray:
        """Row values ``H [s_l(t + o)]_terms`` along a trajectory, ``(n_samples, k)``.

        ``values(label)`` returns the ``(N,)`` trajectory of a labelled signal (measured or
        predicted); the values are in the units the QP uses for the rows (e.g. squared
        rotor speeds for rotor-speed rows).
        """
        cols = [np.asarray(values(lab), dtype=float)[self.samples + o] for lab, o in self.terms]
        return np.stack(cols, axis=1) @ self.H.T

    @property
    def is_target(self) -> bool:
        """Whether every row is an equality (``lower == upper``)."""
        return not bool(np.any(self.upper > self.lower))


@dataclass(frozen=True)
class ConstraintGroup:
    """A named group of constraint rows on labelled signals: the protocol of every kind.

    Common fields: a unique ``name``, soft/hard, the slack weight, the ``unit`` of the
    group's rows (free text, used to label its violation in summaries and reports) and the
    ``probability`` with which a trial may violate the group (None: never; a chance
    constraint in (0, 0.5), whose back-off is its quantile times the non-repeating
    standard deviation of the rows, see :mod:`ilc_opt.core.safety`; a target, all rows
    equalities, states none). A concrete kind declares the signal labels its rows act on
    as a field ``labels`` and implements :meth:`rows`; everything else has a default built
    on it.
    """

    name: str
    soft: bool = False
    weight: float = 1e4
    unit: str = ""
    probability: float | None = None

    if TYPE_CHECKING:
        # every concrete group declares the signal labels its rows act on as a field

        @property
        def labels(self) -> tuple[str, ...]: ...

    # ------------------------------------------------------------------ the rows
    def rows(self, N: int) -> GroupRows:
        """The group's rows on a horizon of ``N`` samples (see :class:`GroupRows`).

        Every kind implements this, normally as ``return self.make_rows(N, ...)``; raises
        :class:`~ilc_opt.errors.ConstraintError` naming the group for an invalid group.
        """
        raise ConstraintError(
            f"group {self.name!r}: unsupported constraint type {type(self).__name__} "
            "(it does not define its rows)")

    def make_rows(
        self,
        N: int,
        terms: Sequence[tuple[str, int]],
        H: np.ndarray,
        samples: Sequence[int] | range,
        lower: object,
        upper: object,
    ) -> GroupRows:
        """Check and normalise rows ``lower <= H [s_l(t + o)]_terms <= upper`` at
        ``samples`` into a :class:`GroupRows`; ConstraintError naming the group if invalid.

        Parameters
        ----------
        N : horizon (samples 0..N-1).
        terms : ``(label, offset)`` per column of ``H``.
        H : ``(k, len(terms))`` finite coefficients.
        samples : the constrained samples (integers, distinct, non-empty, with
            ``0 <= t + o <= N - 1`` for every offset ``o``).
        lower, upper : bounds, a scalar, ``(k,)`` or ``(len(samples), k)``; no NaN,
            ``lower <= upper`` (to 1e-12).
        """
        name = self.name
        terms = tuple((str(lab), int(o)) for lab, o in terms)
        Hm = np.asarray(H, dtype=float)
        try:
            smp = (np.arange(samples.start, samples.stop, samples.step, dtype=np.int64)
                   if isinstance(samples, range)
                   else np.asarray([int(s) for s in samples], dtype=np.int64))
        except (TypeError, ValueError):
            raise ConstraintError(f"group {name!r}: samples must be integers") from None
        if smp.size == 0:
            raise ConstraintError(f"group {name!r}: no samples")
        offsets = [o for _, o in terms] or [0]
        min_off, max_off = min(0, *offsets), max(0, *offsets)
        if smp.min() + min_off < 0 or smp.max() + max_off > N - 1:
            raise ConstraintError(
                f"group {name!r}: samples must lie in {-min_off}..{N - 1 - max_off} for "
                f"N = {N}, got {int(smp.min())}..{int(smp.max())}"
            )
        if np.unique(smp).size != smp.size:
            raise ConstraintError(f"group {name!r}: repeated samples")
        if Hm.ndim != 2 or Hm.shape[1] != len(terms):
            raise ConstraintError(f"group {name!r}: row matrix has shape {Hm.shape}, "
                                  f"expected (k, {len(terms)})")
        k = Hm.shape[0]
        if not np.all(np.isfinite(Hm)):
            raise ConstraintError(f"group {name!r}: non-finite coefficients")
        out = []
        for which, b in (("lower", lower), ("upper", upper)):
            v = np.asarray(b, dtype=float)
            if v.shape in ((), (k,)):
                v = np.broadcast_to(v, (smp.size, k))
            elif v.shape != (smp.size, k):
                raise ConstraintError(
                    f"group {name!r}: {which} bound has shape {v.shape}, expected ({k},) "
                    f"or ({smp.size}, {k})"
                )
            if np.any(np.isnan(v)):
                raise ConstraintError(f"group {name!r}: NaN in {which} bound")
            out.append(np.ascontiguousarray(v, dtype=float))
        if np.any(out[0] > out[1] + 1e-12):
            raise ConstraintError(f"group {name!r}: lower > upper in some row")
        rows = GroupRows(terms, Hm, smp, out[0], out[1])
        self._check_probability(rows)
        return rows

    def _check_probability(self, rows: GroupRows) -> None:
        """A stated violation probability lies in (0, 0.5) and belongs to a group with
        some inequality row."""
        p = self.probability
        if p is None:
            return
        if isinstance(p, bool) or not isinstance(p, int | float | np.floating) \
                or not 0.0 < float(p) < 0.5:
            raise ConstraintError(f"group {self.name!r}: probability must be a number in "
                                  f"(0, 0.5) or None (never), got {p!r}")
        if rows.is_target:
            raise ConstraintError(f"group {self.name!r}: a target (every row an equality) "
                                  "cannot state a violation probability")

    def row_names(self, k: int) -> tuple[str, ...]:
        """Names of the ``k`` rows per sample (plot legends); ``row 0``.. by default."""
        return tuple(f"row {i}" for i in range(k))

    def row_values(
        self, values: Values, N: int
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(rows, lower, upper)`` of the group along a trajectory, each
        ``(n_samples, k)``, in the units the QP uses for the rows (see
        :meth:`GroupRows.evaluate`)."""
        gr = self.rows(N)
        return gr.evaluate(values), gr.lower, gr.upper

    def is_target(self, N: int) -> bool:
        """Whether every row is an equality (``lo == hi``: a docking point, a cable line):
        a target to reach rather than a region to stay in."""
        return self.rows(N).is_target

    # ---------------------------------------------------------------- evaluation
    def sample_indices(self, N: int) -> np.ndarray:
        """The constrained samples as an integer array (every sample when ``None``)."""
        samples = getattr(self, "samples", None)
        return np.asarray(list(range(N) if samples is None else samples), dtype=int)

    def violation(self, S: np.ndarray, idx: np.ndarray) -> float:
        """Largest violation (0 when met) of the group by the signal trajectories ``S``
        ``(N, len(labels))`` at the samples ``idx``, in the group's unit.

        By default, with ``g`` = :meth:`to_group_units` and the rows ``r_t`` of
        :meth:`rows` at the samples ``t`` in ``idx``:
        ``max(0, max_t (g(r_t) - g(hi_t)), max_t (g(lo_t) - g(r_t)))``.
        """
        cols = {lab: S[:, j] for j, lab in enumerate(self.labels)}
        gr = self.rows(S.shape[0])
        at = np.isin(gr.samples, idx)
        if not np.any(at):
            return 0.0
        conv = self.to_group_units
        r = conv(gr.evaluate(cols.__getitem__)[at])
        excess = np.maximum(r - conv(gr.upper[at]), conv(gr.lower[at]) - r)
        return float(max(0.0, np.max(excess)))

    def to_group_units(self, rows: np.ndarray) -> np.ndarray:
        """Row values (as the QP sees them) in the group's own units; identity here.

        A group whose rows are a monotone transform of the quantity it limits (rotor
        speeds through squared speeds) overrides this and :meth:`from_group_units`, so
        that margins and violations are measured in the limited quantity's unit.
        """
        return np.asarray(rows, dtype=float)

    def from_group_units(self, values: np.ndarray) -> np.ndarray:
        """Inverse of :meth:`to_group_units`."""
        return np.asarray(values, dtype=float)

    # ------------------------------------------------------------------- reports
    def configuration_warnings(self) -> list[str]:
        """What looks wrong in the group as configured (one line each; none here), e.g. a
        zero-width limit that freezes a signal (:mod:`ilc_opt.qp.introspect`)."""
        return []

    @property
    def bounded_labels(self) -> tuple[str, ...]:
        """Signals the group bounds one by one with unit coefficients (``lo <= s_t <=
        hi``): plots draw them in the group's panel instead of a panel of their own."""
        return ()

    def softened(self, weight: float | None = None) -> ConstraintGroup:
        """A copy of this group with ``soft=True``."""
        from dataclasses import replace

        return replace(self, soft=True, weight=self.weight if weight is None else weight)


@dataclass(frozen=True)
class SignalBounds(ConstraintGroup):
    """``lower <= s <= upper`` elementwise for the signals ``labels`` at ``samples``
    (rows ``H = I`` on the labels at offset 0).

    ``lower``/``upper`` are scalars or one value per label; use ``-inf``/``inf`` for none.
    """

    labels: tuple[str, ...] = ()
    lower: object = -np.inf
    upper: object = np.inf
    samples: tuple[int, ...] | None = None

    def __post_init__(self) -> None:
        if not self.labels:
            raise ConstraintError(f"group {self.name!r}: no labels given")
        object.__setattr__(self, "labels", tuple(self.labels))
        n = len(self.labels)
        for which in ("lower", "upper"):
            v = np.asarray(getattr(self, which), dtype=float)
            if v.shape not in ((), (n,)):
                raise ConstraintError(
                    f"group {self.name!r}: {which} must be a scalar or {n} values, "
                    f"got shape {v.shape}"
                )
            object.__setattr__(self, which, np.broadcast_to(v, (n,)).copy())
        if np.any(np.asarray(self.lower) > np.asarray(self.upper)):
            raise ConstraintError(f"group {self.name!r}: lower > upper for some label")

    def rows(self, N: int) -> GroupRows:
        """``lower <= I [s_l(t)]_labels <= upper`` at ``samples`` (every sample if None)."""
        return self.make_rows(N, [(lab, 0) for lab in self.labels], np.eye(len(self.labels)),
                              range(N) if self.samples is None else self.samples,
                              self.lower, self.upper)

    def row_names(self, k: int) -> tuple[str, ...]:
        """The labels."""
        return tuple(self.labels)

    @property
    def bounded_labels(self) -> tuple[str, ...]:
        """The labels."""
        return tuple(self.labels)

    def violation(self, S: np.ndarray, idx: np.ndarray) -> float:
        """``max(0, max_t (s_t - upper), max_t (lower - s_t))`` over ``idx``."""
        v = S[idx]
        return float(max(0.0, np.max(v - self.upper), np.max(self.lower - v)))

    def configuration_warnings(self) -> list[str]:
        """A label with ``lower == upper`` is fixed to one value."""
        lo = np.asarray(self.lower, float)
        hi = np.asarray(self.upper, float)
        frozen = [lab for lab, a, b in zip(self.labels, lo, hi, strict=True) if a == b]
        if not frozen:
            return []
        return [f"group {self.name!r}: lower = upper for {', '.join(frozen)} fixes "
                "them to one value; learning cannot change them"]


@dataclass(frozen=True)
class LinearRows(ConstraintGroup):
    """``lower <= H @ s_t <= upper`` at ``samples`` for the signal vector s = ``labels``.

    ``H`` is ``(k, len(labels))``; ``lower``/``upper`` are ``(k,)`` (equality when equal) or
    ``(len(samples), k)`` for sample-dependent bounds.
    """

    labels: tuple[str, ...] = ()
    H: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))
    lower: np.ndarray = field(default_factory=lambda: np.zeros(0))
    upper: np.ndarray = field(default_factory=lambda: np.zeros(0))
    samples: tuple[int, ...] | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "labels", tuple(self.labels))
        H = np.atleast_2d(np.asarray(self.H, dtype=float))
        if H.shape[1] != len(self.labels):
            raise ConstraintError(
                f"group {self.name!r}: H has shape {H.shape}, expected (k, {len(self.labels)})"
            )
        k = H.shape[0]
        ns = None if self.samples is None else len(self.samples)
        bounds = []
        for which in ("lower", "upper"):
            v = np.asarray(getattr(self, which), dtype=float)
            if v.shape == () or v.shape == (k,):
                v = np.broadcast_to(v, (k,)).copy()
            elif ns is None or v.shape != (ns, k):
                raise ConstraintError(
                    f"group {self.name!r}: {which} has shape {v.shape}, expected ({k},)"
                    + (f" or ({ns}, {k})" if ns is not None else "")
                )
            bounds.append(v)
        if np.any(bounds[0] > bounds[1] + 1e-12):
            raise ConstraintError(f"group {self.name!r}: lower > upper in some row")
        object.__setattr__(self, "H", H)
        object.__setattr__(self, "lower", bounds[0])
        object.__setattr__(self, "upper", bounds[1])
        if self.samples is not None:
            object.__setattr__(self, "samples", tuple(int(s) for s in self.samples))

    def rows(self, N: int) -> GroupRows:
        """``lower <= H [s_l(t)]_labels <= upper`` at ``samples`` (every sample if None)."""
        if not self.labels or self.H.size == 0:
            raise ConstraintError(f"group {self.name!r}: no labels/rows given")
        return self.make_rows(N, [(lab, 0) for lab in self.labels], self.H,
                              range(N) if self.samples is None else self.samples,
                              self.lower, self.upper)

    def bounds_at(self, i: int) -> tuple[np.ndarray, np.ndarray]:
        """Bounds for the i-th imposed sample."""
        lo = self.lower if self.lower.ndim == 1 else self.lower[i]
        hi = self.upper if self.upper.ndim == 1 else self.upper[i]
        return lo, hi

    def violation(self, S: np.ndarray, idx: np.ndarray) -> float:
        """``max(0, max_t (H s_t - upper_t), max_t (lower_t - H s_t))`` over ``idx``."""
        v = S[idx] @ self.H.T
        lo = np.broadcast_to(self.lower, v.shape)
        hi = np.broadcast_to(self.upper, v.shape)
        return float(max(0.0, np.max(v - hi), np.max(lo - v)))


@dataclass(frozen=True)
class InputRate(ConstraintGroup):
    """``|s_{t+1} - s_t| <= max_rate`` (per sample, not per second) for signals ``labels``:
    rows ``[I, -I]`` on the terms ``(s, 1)`` and ``(s, 0)``."""

    labels: tuple[str, ...] = ()
    max_rate: object = np.inf
    samples: tuple[int, ...] | None = None  # t such that the pair (t, t+1) is constrained

    def __post_init__(self) -> None:
        object.__setattr__(self, "labels", tuple(self.labels))
        r = np.broadcast_to(np.asarray(self.max_rate, dtype=float), (len(self.labels),)).copy()
        if np.any(r < 0):
            raise ConstraintError(f"group {self.name!r}: max_rate must be >= 0")
        object.__setattr__(self, "max_rate", r)

    def rows(self, N: int) -> GroupRows:
        """``-max_rate <= s(t+1) - s(t) <= max_rate`` at ``samples`` (0..N-2 if None)."""
        labels = tuple(self.labels)
        if not labels:
            raise ConstraintError(f"group {self.name!r}: no labels given")
        n = len(labels)
        r = np.asarray(self.max_rate, dtype=float)
        return self.make_rows(
            N, tuple((lab, 1) for lab in labels) + tuple((lab, 0) for lab in labels),
            np.hstack([np.eye(n), -np.eye(n)]),
            range(N - 1) if self.samples is None else self.samples, -r, r)

    def row_names(self, k: int) -> tuple[str, ...]:
        """``Δs`` per label."""
        return tuple(f"\N{GREEK CAPITAL LETTER DELTA}{lab}" for lab in self.labels)

    def violation(self, S: np.ndarray, idx: np.ndarray) -> float:
        """``max(0, max_t |s_{t+1} - s_t| - max_rate)`` over the pairs starting in ``idx``."""
        idx = idx[idx < S.shape[0] - 1]
        if idx.size == 0:
            return 0.0
        rate = np.abs(S[idx + 1] - S[idx])
        return float(max(0.0, np.max(rate - self.max_rate)))

    def configuration_warnings(self) -> list[str]:
        """A label with ``max_rate == 0`` on every sample is held constant over the whole
        trial (on chosen ``samples`` it is a hold there, e.g. a terminal hold: no
        warning)."""
        rate = np.broadcast_to(np.asarray(self.max_rate, float), (len(self.labels),))
        frozen = [lab for lab, r in zip(self.labels, rate, strict=True) if r == 0]
        if not frozen or self.samples is not None:
            return []
        return [f"group {self.name!r}: max_rate = 0 for {', '.join(frozen)} holds "
                "them constant over the trial; learning cannot shape them"]


def group_violation(
    group: ConstraintGroup,
    values: Values,
    N: int,
) -> float:
    """Largest violation of ``group`` by a trajectory (0 when it is met), in the group's
    ``unit`` (see each group's ``violation``).

    ``values(label)`` returns the ``(N,)`` trajectory of a labelled signal (measured or
    predicted). Used to report the plant's actual constraint violations per trial.
    """
    idx = group.sample_indices(N)
    if idx.size == 0:
        return 0.0
    S = np.stack([np.asarray(values(lab), dtype=float) for lab in group.labels], axis=1)
    return group.violation(S, idx)


def row_values(
    group: ConstraintGroup, values: Values, N: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The rows ``H [s_l(t + o_l)]`` of a group along a trajectory, with their bounds
    (:meth:`ConstraintGroup.row_values`).

    ``values(label)`` returns the ``(N,)`` trajectory of a labelled signal (measured or
    predicted). Returns ``(rows, lo, hi)``, each ``(n_samples, k)``, in the units the QP
    uses for the group (e.g. squared rotor speeds for rotor-speed rows).
    """
    return group.row_values(values, N)


def is_target(group: ConstraintGroup, N: int) -> bool:
    """Whether every row of ``group`` is an equality (``lo == hi``: a docking point, a
    cable line): a target to reach rather than a region to stay in
    (:meth:`ConstraintGroup.is_target`)."""
    return group.is_target(N)

