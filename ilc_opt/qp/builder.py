"""Sparse QP of one constrained norm-optimal ILC update (docs/theory/qp.rst).

Decision variables, stage-ordered (so the KKT matrix is banded)::

    z = (du_0, dx_1, du_1, dx_2, ..., du_{N-1}, dx_N, sigma_1, ..., sigma_ns)

i.e. ``du_t`` sits at ``t*(nx+nu)`` and ``dx_t`` (t = 1..N) at ``t*(nx+nu) - nx``, so the
pair ``(dx_t, du_t)`` is contiguous; ``dx_0 = 0`` is not a variable. The slacks ``sigma``
of soft constraint groups come last.

Equality rows (dynamics of the trial-to-trial change)::

    dx_{t+1} - A_t dx_t - B_t du_t = 0,        t = 0..N-1.

Cost: the norm-optimal cost (docs/theory/laws.rst) in these variables, with the predicted next-trial
error ``e+_t = e_t - (C_t dx_t + D_t du_t)`` (``Q_t`` is already masked by the reference)::

    J = sum_t ||e+_t||^2_{Q_t} + ||du_t||^2_{R_t} + ||u_t + du_t||^2_{S_t}
        + sum_soft rows  w_g (l1 * sigma + l2 * sigma^2),

where ``w_g`` is the group's ``weight``: the linear term is an exact (L1) penalty — a soft
constraint that can be met is met exactly when ``w_g*l1`` exceeds its multiplier — and the
quadratic term keeps the slack strictly convex and spreads an unavoidable violation over
the conflicting rows. The QP is posed in OSQP form ``min 1/2 z'Pz + q'z, l <= Az <= u``
with ``1/2 z'Pz + q'z = J/2 - const``; :meth:`NormOptimalQP.objective` returns ``J``.

Constraint rows. A group imposes, at each of its samples t, ``lo <= sum_k H_k s_k(t+o_k)
<= hi`` with ``s`` the affine prediction ``value + Cx dx + Du du`` of a labelled signal
(``LTV.signal``). The builder only assembles: every group states its own terms
``(label, offset)``, row matrix ``H``, samples and bounds through
:meth:`~ilc_opt.core.constraints.ConstraintGroup.rows` (e.g.
:class:`~ilc_opt.core.constraints.SignalBounds`: H = I; ``LinearRows``: cable line/tube,
docking, waypoint holds, rotor polytopes; ``InputRate``: ``s(t+1) - s(t)``, offsets 1 and
0), whatever its kind. Each row is divided by its largest coefficient
``c`` (row normalisation; not a row whose coefficients are only rounding,
:func:`_row_scales`); a soft row becomes two rows
``a'z/c + sigma >= lo/c``, ``a'z/c - sigma <= hi/c`` plus ``sigma >= 0``, so ``sigma`` is
in the normalised row's units (for a row on one signal with unit coefficient, the
signal's unit).

Sparsity. The pattern is computed once per *structure* (N, sizes, which samples carry
output weight, the constraint groups and their samples, the kind of each label) and every
trial only refills ``P.data``, ``A.data``, ``q``, ``l``, ``u`` through a precomputed
permutation from the generating (COO) order to CSC order (the dynamics rows are laid out
in column order directly, the other rows go through scipy's COO -> CSC conversion and are
stacked below them column by column). Blocks are kept dense with
explicit structural zeros (A_t, B_t, the stage Hessian blocks, output/auxiliary signal
rows), so a linearisation with a different zero pattern never changes the pattern; state
and input labels use their exact unit pattern.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp

from ..core.constraints import ConstraintGroup, GroupRows
from ..core.ltv import LTV, Signal
from ..core.safety import apply_margin
from ..core.weights import expand_weight
from ..errors import ConstraintError, LabelError, ShapeError
from .kkt import objective as qp_objective

__all__ = [
    "NormOptimalQP",
    "QPSplit",
    "CondensedQP",
    "build_condensed",
    "structure_key",
]


# ------------------------------------------------------------------ helpers
#: a row whose largest coefficient is at most this fraction of its group's largest has
#: no coefficients to the rounding level (see :func:`_row_scales`)
_ROUNDING_ROW = 1e-12


def _row_scales(rowmax: np.ndarray) -> np.ndarray:
    """The factor ``c_i`` each row of a group is multiplied by (row normalisation).

    ``c_i = 1 / m_i`` with ``m_i`` the row's largest coefficient (``rowmax``, any shape,
    ``>= 0``), except for a row with ``m_i <= _ROUNDING_ROW * max_j m_j``: its coefficients
    are rounding (a signal the linearisation cannot move, e.g. one held at a saturation,
    whose derivative is a sum of cancelling terms) and, like a row without coefficients,
    it is not normalised (``c_i = 1``, its bound in the group's units). Divided by its
    ``m_i``, rounding would become a unit direction and the bound ``b_i / m_i``: on PX4's
    tilt held at its limit (``m_i`` 8e-17 against 0.84 for the group) the bounds were
    4.8e14, which no interior point met to its tolerance, and a soft row's penalty
    ``w (l1 s + l2 s^2)`` on a slack of that size pulled the step along the rounding."""
    own = rowmax > _ROUNDING_ROW * float(rowmax.max(initial=0.0))
    return np.where(own, 1.0 / np.where(own, rowmax, 1.0), 1.0)


def _label_kind(ltv: LTV, label: str) -> str:
    """How ``ltv.signal(label)`` resolves: 'aux', 'output', 'state' or 'input'."""
    if label in ltv.signals:
        return "aux"
    if label in ltv.output_labels:
        return "output"
    if label in ltv.state_labels:
        return "state"
    if label in ltv.input_labels:
        return "input"
    return "unknown"


@dataclass(frozen=True)
class _GroupRows:
    """A constraint group with its rows ``lo <= Hm @ [s_l(t + o_l)]_terms <= hi``
    (:meth:`~ilc_opt.core.constraints.ConstraintGroup.rows`)."""

    group: ConstraintGroup
    rows: GroupRows

    @property
    def terms(self) -> tuple[tuple[str, int], ...]:
        return self.rows.terms

    @property
    def Hm(self) -> np.ndarray:  # (k, nterms)
        return self.rows.H

    @property
    def samples(self) -> np.ndarray:  # (ns,) int
        return self.rows.samples

    @property
    def lo(self) -> np.ndarray:  # (ns, k) bounds on the signal combination
        return self.rows.lower

    @property
    def hi(self) -> np.ndarray:  # (ns, k)
        return self.rows.upper

    @property
    def k(self) -> int:
        return self.rows.k


def _normalise(group: ConstraintGroup, N: int) -> _GroupRows:
    """A group's rows (its own :meth:`~ilc_opt.core.constraints.ConstraintGroup.rows`, which
    raise ConstraintError naming it), beside the group."""
    rows = group.rows(N)
    if not isinstance(rows, GroupRows):
        raise ConstraintError(f"group {group.name!r}: rows() returned {type(rows).__name__}, "
                              "not GroupRows (build them with make_rows)")
    return _GroupRows(group, rows)


def structure_key(
    ltv: LTV, groups: Sequence[ConstraintGroup], tracked: np.ndarray
) -> tuple:
    """Hashable description of everything that fixes the QP sparsity pattern.

    Two problems with equal keys share one pattern, so a QP built for one can be refilled
    with the other's values. Bound values, weights and matrix values are not part of it.
    """
    N = ltv.N
    parts: list[object] = [N, ltv.nx, ltv.nu, ltv.ny, np.asarray(tracked, bool).tobytes()]
    for g in groups:
        gr = _normalise(g, N)
        parts.append(
            (
                type(g).__name__,
                g.name,
                bool(g.soft),
                gr.terms,
                tuple(_label_kind(ltv, lab) for lab, _ in gr.terms),
                tuple(ltv.state_labels.index(lab) if _label_kind(ltv, lab) == "state"
                      else ltv.input_labels.index(lab) if _label_kind(ltv, lab) == "input"
                      else -1 for lab, _ in gr.terms),
                (gr.Hm != 0).tobytes(),
                gr.Hm.shape,
                gr.samples.tobytes(),
            )
        )
    return tuple(parts)


def _dynamics_pattern(N: int, nx: int, nu: int, n: int) -> sp.csc_matrix:
    """CSC pattern of the dynamics rows ``dx_{t+1} - A_t dx_t - B_t du_t`` (``N nx`` rows,
    ``n`` columns), written in column order. Its data are the generating positions + 1 of
    the entries in the order :meth:`NormOptimalQP.fill` generates their values: the units
    on ``dx_{t+1}``, then ``-A_t`` (t >= 1) and ``-B_t``, each raveled in C order.

    Column block t holds du_t, with the column of B_t (rows ``t nx + i``), then dx_{t+1},
    each component p with its unit entry (row ``t nx + p``) and, for t + 1 < N, the column
    of A_{t+1} (rows ``(t+1) nx + i``): the blocks t < N-1 are one block shifted by t."""
    ri, rj = np.arange(nx, dtype=np.int32), np.arange(nu, dtype=np.int32)
    nb = nu * nx  # entries on du_t

    def block(on_u: np.ndarray, unit: np.ndarray, on_a: np.ndarray) -> np.ndarray:
        # (nu, nx) on du_t, (nx,) units and (nx, nx) A_{t+1} -> one block in column order
        on_x = np.column_stack([unit, np.broadcast_to(on_a, (nx, nx))])
        return np.concatenate([np.broadcast_to(on_u, (nu, nx)).ravel(), on_x.ravel()])

    # rows and generating positions + 1 in block 0, and their increase from block t to
    # t + 1: -A[1:][t, i, p] is the value at (t nx + i) nx + p after the N nx units,
    # -B[t, i, j] the one at (t nx + i) nu + j after the units and -A[1:]
    row0 = block(ri, ri, nx + ri)
    drow = np.full(row0.size, nx, dtype=np.int32)
    a0, b0 = N * nx, N * nx + (N - 1) * nx * nx
    pos0 = block(1 + b0 + ri * nu + rj[:, None], 1 + ri, 1 + a0 + ri * nx + ri[:, None])
    dpos = block(np.full((nu, nx), nb, dtype=np.int32), np.full(nx, nx, dtype=np.int32),
                 np.full((nx, nx), nx * nx, dtype=np.int32))
    last = np.concatenate([np.arange(nb), nb + (1 + nx) * np.arange(nx)])  # dx_N: units

    def column_order(v0: np.ndarray, dv: np.ndarray) -> np.ndarray:
        out = np.empty((N - 1) * v0.size + last.size, dtype=np.int32)
        body = out[: (N - 1) * v0.size].reshape(N - 1, v0.size)
        np.multiply(np.arange(N - 1, dtype=np.int32)[:, None], dv, out=body)
        body += v0
        out[(N - 1) * v0.size:] = v0[last] + (N - 1) * dv[last]
        return out

    count = np.zeros(n, dtype=np.int32)
    stage_count = count[: N * (nx + nu)].reshape(N, nx + nu)
    stage_count[:, :nu] = nx
    stage_count[:, nu:] = 1 + nx
    stage_count[-1, nu:] = 1
    indptr = np.zeros(n + 1, dtype=np.int32)
    np.cumsum(count, out=indptr[1:])
    return sp.csc_matrix((column_order(pos0, dpos), column_order(row0, drow), indptr),
                         shape=(N * nx, n))


class _Pattern:
    """Accumulates COO segments and turns them into a CSC pattern with a refill map.

    Entries with a negative row or column (e.g. on dx_0, which is not a variable) are
    dropped per segment; ``keep`` records the generating position + 1 of every kept entry
    (int32, as the sparse indices). ``first`` entries (of a head block, see
    :meth:`finish`) are generated before the segments."""

    def __init__(self, first: int = 0) -> None:
        self.rows: list[np.ndarray] = []
        self.cols: list[np.ndarray] = []
        self.keep: list[np.ndarray] = []
        self._n = 0  # entries generated so far
        self._count(first)

    def _count(self, k: int) -> None:
        self._n += k
        if self._n >= 2**31:
            raise ShapeError(f"QP pattern of {self._n} entries: too large for 32-bit indices")

    def add(self, rows: np.ndarray, cols: np.ndarray) -> None:
        rows, cols = np.broadcast_arrays(np.asarray(rows), np.asarray(cols))
        r = rows.astype(np.int32).ravel()
        c = cols.astype(np.int32).ravel()
        first = self._n + 1
        self._count(r.size)
        pos = np.arange(first, self._n + 1, dtype=np.int32)
        if r.size and (r.min() < 0 or c.min() < 0):
            ok = np.flatnonzero((r >= 0) & (c >= 0))
            r, c, pos = r[ok], c[ok], pos[ok]
        self.rows.append(r)
        self.cols.append(c)
        self.keep.append(pos)

    def finish(
        self, shape: tuple[int, int], upper: bool = False, head: sp.csc_matrix | None = None
    ) -> tuple[sp.csc_matrix, np.ndarray]:
        """Return (CSC matrix with zero data, index map) such that for the concatenated
        generating values ``v``: ``M.data[:] = v[index]``.

        ``head`` (CSC, data: generating position + 1, sorted distinct row indices) holds the
        first ``head.shape[0]`` rows, which no segment enters."""
        if max(shape) >= 2**31:
            raise ShapeError(f"QP of shape {shape}: too large for 32-bit sparse indices")

        def cat(parts: list[np.ndarray]) -> np.ndarray:
            return np.concatenate(parts) if parts else np.zeros(0, np.int32)
        r, c, keep = cat(self.rows), cat(self.cols), cat(self.keep)
        if upper and np.any(r > c):
            raise RuntimeError("internal: lower-triangular entry in P pattern")
        h = 0 if head is None else head.shape[0]
        if h:
            r -= h
        # COO -> CSC in scipy's compiled code (a counting sort by column, then sorted row
        # indices per column); the data carry each entry's generating position + 1 (never
        # 0, which summing duplicates would drop), so the result's data is the refill map.
        # O(nnz), no global sort.
        M = sp.coo_matrix((keep, (r, c)), shape=(shape[0] - h, shape[1])).tocsc()
        M.sort_indices()
        if M.nnz != r.size:
            raise RuntimeError("internal: duplicate entries in QP pattern")
        if head is not None:
            M = sp.vstack([head, M], format="csc")  # column by column, compiled
        index = np.subtract(M.data, 1, dtype=np.int64)
        M.data = np.zeros(M.nnz)
        M.has_canonical_format = True  # sorted row indices, no duplicates
        return M, index


@dataclass
class _GroupSpec:
    """Where a group's rows sit in ``A`` (first row ``row0``, ``nrows`` rows per copy) and,
    after :meth:`NormOptimalQP.fill`, their normalisation and bounds relative to the
    nominal; ``segs`` lists ``(row i, offset o, dx columns, du columns)`` in generating
    order; soft groups own ``nslack`` slacks from ``slack0``."""

    rows: _GroupRows
    segs: list[tuple[int, int, np.ndarray, np.ndarray]]
    row0: int
    nrows: int
    slack0: int | None = None
    nslack: int = 0
    scale: np.ndarray = field(default_factory=lambda: np.zeros(0))
    lo: np.ndarray = field(default_factory=lambda: np.zeros(0))
    hi: np.ndarray = field(default_factory=lambda: np.zeros(0))


@dataclass(frozen=True)
class QPSplit:
    """A QP solution split into ``du`` ``(N, nu)``, ``dx`` ``(N+1, nx)`` (dx_0 = 0) and
    the slacks of the soft rows."""

    du: np.ndarray
    dx: np.ndarray
    slack: np.ndarray


# --------------------------------------------------------------- the QP
class NormOptimalQP:
    """Sparse QP of one constrained norm-optimal update with a fixed sparsity pattern.

    Parameters
    ----------
    ltv : LTV
        Any linearisation with the problem's structure (sizes and labels); values are
        filled by :meth:`fill`.
    groups : sequence of ConstraintGroup
        Constraint groups (unique names), see :mod:`ilc_opt.core.constraints`.
    tracked : (N,) bool array
        Samples whose output weight ``Q_t`` may be non-zero (the reference mask's rows).
        Untracked samples get no output terms in P (a structural choice).
    soft_l1, soft_l2 : float
        Multipliers of the linear and quadratic slack penalty ``w (l1 s + l2 s^2)``.

    Attributes
    ----------
    P : scipy.sparse.csc_matrix
        Upper triangle of the cost Hessian; its ``data`` is refilled in place.
    A : scipy.sparse.csc_matrix
        Constraint matrix (dynamics rows first, then the groups in order).
    q, l, u : ndarray
        Linear cost and row bounds (``-inf``/``inf`` for none).
    pattern : object
        A token that changes only when the pattern changes (solvers compare it).
    """

    def __init__(
        self,
        ltv: LTV,
        groups: Sequence[ConstraintGroup] = (),
        tracked: np.ndarray | None = None,
        *,
        soft_l1: float = 1.0,
        soft_l2: float = 1.0,
    ) -> None:
        N, nx, nu = ltv.N, ltv.nx, ltv.nu
        self.N, self.nx, self.nu, self.ny = N, nx, nu, ltv.ny
        tracked = np.ones(N, bool) if tracked is None else np.asarray(tracked, dtype=bool)
        if tracked.shape != (N,):
            raise ShapeError(f"tracked: expected shape ({N},), got {tracked.shape}")
        if soft_l1 < 0 or soft_l2 <= 0:
            raise ConstraintError("soft_l1 must be >= 0 and soft_l2 > 0")
        self.soft_l1, self.soft_l2 = float(soft_l1), float(soft_l2)
        self.tracked = tracked
        names = [g.name for g in groups]
        dups = sorted({n for n in names if names.count(n) > 1})
        if dups:
            raise ConstraintError(f"constraint group names must be unique, repeated: {dups}")
        self.groups: tuple[ConstraintGroup, ...] = tuple(groups)
        self._rows = [_normalise(g, N) for g in self.groups]
        self.key = structure_key(ltv, self.groups, tracked)
        self.pattern = object()
        self._build_pattern(ltv)

    # ------------------------------------------------------------ layout
    @property
    def n_stage(self) -> int:
        return self.nx + self.nu

    def du_index(self, t: np.ndarray | int) -> np.ndarray:
        """First z index of du_t (t = 0..N-1)."""
        return np.asarray(t) * self.n_stage

    def dx_index(self, t: np.ndarray | int) -> np.ndarray:
        """First z index of dx_t (t = 1..N); -1 for t = 0 (dx_0 is fixed to 0)."""
        t = np.asarray(t)
        return np.where(t >= 1, t * self.n_stage - self.nx, -1)

    def _dx_cols(self, t: np.ndarray, cols: np.ndarray) -> np.ndarray:
        """z indices of components ``cols`` of dx_t, ``(len(t), len(cols))``; -1 at t = 0."""
        base = self.dx_index(t)[:, None]
        return np.where(base >= 0, base + cols[None, :], -1)

    @property
    def n(self) -> int:
        """Number of decision variables."""
        return self.N * self.n_stage + self.n_slack

    @property
    def m(self) -> int:
        """Number of constraint rows."""
        return self.A.shape[0]

    def matches(self, ltv: LTV, groups: Sequence[ConstraintGroup], tracked: np.ndarray) -> bool:
        """Whether this QP's pattern fits the given problem (else build a new one)."""
        try:
            return structure_key(ltv, tuple(groups), tracked) == self.key
        except ConstraintError:
            return False

    # ----------------------------------------------------------- pattern
    def _label_cols(self, ltv: LTV, label: str, group: str) -> tuple[np.ndarray, np.ndarray]:
        kind = _label_kind(ltv, label)
        nx, nu = self.nx, self.nu
        if kind == "unknown":
            known = [*ltv.output_labels, *ltv.state_labels, *ltv.input_labels, *ltv.signals]
            raise ConstraintError(
                f"group {group!r}: unknown signal label {label!r}; known: {known}"
            )
        if kind == "state":
            return np.array([ltv.state_labels.index(label)]), np.zeros(0, np.int64)
        if kind == "input":
            return np.zeros(0, np.int64), np.array([ltv.input_labels.index(label)])
        return np.arange(nx), np.arange(nu)

    def _build_pattern(self, ltv: LTV) -> None:
        N, nx, nu = self.N, self.nx, self.nu
        t_all = np.arange(N)
        # ---- A: dynamics rows (+I on dx_{t+1}, -A_t on dx_t (t >= 1, dense nx x nx), -B_t
        # on du_t (dense nx x nu)): built in column order by _dynamics_pattern once the
        # number of columns is known; the groups' rows follow
        Ap = _Pattern(first=N * nx * (1 + nu) + (N - 1) * nx * nx)
        row = N * nx
        # ---- groups
        self._gspec: list[_GroupSpec] = []
        n_slack = 0
        for gr in self._rows:
            g = gr.group
            ns, k = gr.samples.size, gr.k
            cols = [self._label_cols(ltv, lab, g.name) for lab, _ in gr.terms]
            offsets = sorted({o for _, o in gr.terms})
            # per row i and offset o: union of dx / du columns of the terms used
            segs: list[tuple[int, int, np.ndarray, np.ndarray]] = []
            for i in range(k):
                for o in offsets:
                    used = [j for j, (_, oj) in enumerate(gr.terms) if oj == o and gr.Hm[i, j] != 0]
                    none = [np.zeros(0, np.int64)]
                    dxc = np.unique(np.concatenate([cols[j][0] for j in used] or none))
                    duc = np.unique(np.concatenate([cols[j][1] for j in used] or none))
                    segs.append((i, o, dxc.astype(np.int64), duc.astype(np.int64)))
            base_rows = row + np.arange(ns)[:, None] * k + np.arange(k)[None, :]  # (ns, k)
            # a soft group has two copies of its rows: a'z + s >= lo and a'z - s <= hi
            copies = [base_rows, base_rows + ns * k] if g.soft else [base_rows]
            for rows_c in copies:
                for i, o, dxc, duc in segs:
                    tt = gr.samples + o
                    Ap.add(rows_c[:, i, None], self._dx_cols(tt, dxc))
                    Ap.add(rows_c[:, i, None], self.du_index(tt)[:, None] + duc[None, :])
            spec = _GroupSpec(rows=gr, segs=segs, row0=row, nrows=ns * k)
            if g.soft:
                s0 = n_slack
                zs = N * self.n_stage + s0 + np.arange(ns * k).reshape(ns, k)
                Ap.add(base_rows, zs)  # +sigma in the lower row
                Ap.add(base_rows + ns * k, zs)  # -sigma in the upper row
                Ap.add(base_rows + 2 * ns * k, zs)  # sigma >= 0
                spec.slack0, spec.nslack = s0, ns * k
                n_slack += ns * k
                row += 3 * ns * k
            else:
                row += ns * k
            self._gspec.append(spec)
        self.n_slack = n_slack
        n = N * self.n_stage + n_slack
        self.A, self._A_map = Ap.finish((row, n), head=_dynamics_pattern(N, nx, nu, n))
        # ---- P: stage Hessian blocks
        Pp = _Pattern()
        iu_u = np.triu_indices(nu)
        du0 = self.du_index(t_all)
        Pp.add(du0[:, None] + iu_u[0][None, :], du0[:, None] + iu_u[1][None, :])
        tt = t_all[self.tracked]
        self._tracked_idx = tt
        iu_x = np.triu_indices(nx)
        dxt = self.dx_index(tt)
        dxt_r = np.where(dxt[:, None] >= 0, dxt[:, None] + iu_x[0][None, :], -1)
        dxt_c = np.where(dxt[:, None] >= 0, dxt[:, None] + iu_x[1][None, :], -1)
        Pp.add(dxt_r, dxt_c)
        dr = np.where(dxt[:, None, None] >= 0,
                      dxt[:, None, None] + np.arange(nx)[None, :, None], -1)
        Pp.add(dr, self.du_index(tt)[:, None, None] + np.arange(nu)[None, None, :])
        z_slack = N * self.n_stage + np.arange(n_slack)
        Pp.add(z_slack, z_slack)
        self.P, self._P_map = Pp.finish((n, n), upper=True)
        self.q = np.zeros(n)
        self.l = np.zeros(row)
        self.u = np.zeros(row)
        self._const = 0.0
        self._iu = (iu_u, iu_x)

    # -------------------------------------------------------------- fill
    def _signals(self, ltv: LTV) -> dict[str, Signal]:
        out: dict[str, Signal] = {}
        N, nx, nu = self.N, self.nx, self.nu
        for gr in self._rows:
            for lab, _ in gr.terms:
                if lab in out:
                    continue
                try:
                    s = ltv.signal(lab)
                except LabelError as exc:
                    raise ConstraintError(f"group {gr.group.name!r}: {exc}") from None
                val = np.asarray(s.value, float)
                Cx = np.asarray(s.Cx, float)
                Du = np.asarray(s.Du, float)
                if val.shape != (N,) or Cx.shape != (N, nx) or Du.shape != (N, nu):
                    raise ConstraintError(
                        f"group {gr.group.name!r}: signal {lab!r} has shapes value {val.shape}, "
                        f"Cx {Cx.shape}, Du {Du.shape}; expected ({N},), ({N}, {nx}), ({N}, {nu})"
                    )
                if not (np.all(np.isfinite(val)) and np.all(np.isfinite(Cx))
                        and np.all(np.isfinite(Du))):
                    raise ConstraintError(f"group {gr.group.name!r}: signal {lab!r} is not finite")
                out[lab] = Signal(val, Cx, Du)
        return out

    def fill(
        self,
        ltv: LTV,
        e: np.ndarray,
        u: np.ndarray,
        Q: object,
        R: object,
        S: object | None = None,
        groups: Sequence[ConstraintGroup] | None = None,
        margins: Mapping[str, float | np.ndarray] | None = None,
        margin_cap: float = 0.5,
    ) -> None:
        """Refill all values (P, q, A, l, u) in place for a new trial.

        Parameters
        ----------
        ltv : LTV
            Linearisation along the current trial (same structure as at construction).
        e : (N, ny) array
            Measured error ``r - y`` (zero where untracked).
        u : (N, nu) array
            Current input.
        Q : weight, masked
            Output weight, expanded to ``(N, ny, ny)`` (should already be masked by the
            reference; entries at untracked samples must be zero).
        R, S : weights
            Input-change and input weights, expanded to ``(N, nu, nu)`` (``S=None``: 0).
        groups : sequence of ConstraintGroup, optional
            New values (bounds, coefficients, weights) for groups of the *same structure*
            (e.g. a moved docking point); ConstraintError if the structure differs.
        margins : mapping of group name to float or (n_samples, k) array, optional
            Back-off per group (one value or one per row) in the units of its rows
            (squared speeds for rotor-speed rows): each row's bounds become
            ``[lo + m, hi - m]``, with ``m`` capped at ``margin_cap`` times the row's
            half-width (:func:`ilc_opt.core.safety.apply_margin`).
        margin_cap : float
            Largest margin as a fraction of a row's half-width.
        """
        N, nx, nu, ny = self.N, self.nx, self.nu, self.ny
        if (ltv.N, ltv.nx, ltv.nu, ltv.ny) != (N, nx, nu, ny):
            raise ShapeError(
                f"ltv: sizes (N, nx, nu, ny) = {(ltv.N, ltv.nx, ltv.nu, ltv.ny)} do not match "
                f"the QP's {(N, nx, nu, ny)}; build a new QP"
            )
        e = np.asarray(e, float)
        u = np.asarray(u, float)
        if e.shape != (N, ny):
            raise ShapeError(f"e: expected shape ({N}, {ny}), got {e.shape}")
        if u.shape != (N, nu):
            raise ShapeError(f"u: expected shape ({N}, {nu}), got {u.shape}")
        if groups is not None:
            groups = tuple(groups)
            if structure_key(ltv, groups, self.tracked) != self.key:
                raise ConstraintError(
                    "fill(groups=...): the groups change the QP structure (names, labels, "
                    "samples or coefficient pattern); build a new NormOptimalQP"
                )
            rows = [_normalise(g, N) for g in groups]
            self.groups = groups
            self._rows = rows
            for spec, gr in zip(self._gspec, rows, strict=True):
                spec.rows = gr
        Qs = expand_weight("Q", Q, N, ny)
        Rs = expand_weight("R", R, N, nu)
        Ss = np.zeros((N, nu, nu)) if S is None else expand_weight("S", S, N, nu)
        untracked = ~self.tracked
        if np.any(Qs[untracked] != 0):
            raise ShapeError("Q: non-zero weight at samples the QP was built as untracked")
        # ---- A values, in the generating order of _build_pattern: the dynamics (1 on
        # dx_{t+1}, -A_t for t >= 1, -B_t), then the groups'
        sig = self._signals(ltv)
        vals: list[np.ndarray] = []
        for spec in self._gspec:
            vals += self._fill_group(spec, sig, (margins or {}).get(
                spec.rows.group.name, 0.0), margin_cap)
        n_a, n_b = (N - 1) * nx * nx, N * nx * nu
        n_dyn = N * nx + n_a + n_b
        v = np.empty(n_dyn + sum(x.size for x in vals))
        v[: N * nx] = 1.0
        np.negative(ltv.A[1:], out=v[N * nx: N * nx + n_a].reshape(N - 1, nx, nx))
        np.negative(ltv.B, out=v[n_dyn - n_b: n_dyn].reshape(N, nx, nu))
        if vals:
            np.concatenate(vals, out=v[n_dyn:])
        # the map is in range: mode='clip' gathers straight into the data (mode='raise'
        # buffers a copy)
        np.take(v, self._A_map, out=self.A.data, mode="clip")
        self.l[:N * nx] = 0.0
        self.u[:N * nx] = 0.0
        wslack = self._slack_weights()
        self._fill_hessian(ltv.C, ltv.D, Qs, Rs, Ss, wslack)
        self._fill_linear(ltv.C, ltv.D, Qs, Ss, e, u, wslack)

    def _fill_group(
        self, spec: _GroupSpec, sig: dict[str, Signal], margin: float | np.ndarray,
        margin_cap: float,
    ) -> list[np.ndarray]:
        """A values of one group (generating order) and its row bounds ``l``, ``u``.

        Row normalisation (docs/theory/qp.rst): each row is divided by its largest
        coefficient, so rotor-speed rows (~1e5 per N) and metre-scale rows look alike to
        the solver; violations are reported back in the group's own units.
        """
        gr = spec.rows
        g = gr.group
        ns, k = gr.samples.size, gr.k
        # combined coefficients per offset: Mx[o] (ns, k, nx), Mu[o] (ns, k, nu)
        Mx, Mu = {}, {}
        nominal = np.zeros((ns, k))
        for o in sorted({o for _, o in gr.terms}):
            jj = [j for j, (_, oj) in enumerate(gr.terms) if oj == o]
            tt = gr.samples + o
            Cs = np.stack([sig[gr.terms[j][0]].Cx[tt] for j in jj], axis=1)  # (ns, nj, nx)
            Ds = np.stack([sig[gr.terms[j][0]].Du[tt] for j in jj], axis=1)
            vs = np.stack([sig[gr.terms[j][0]].value[tt] for j in jj], axis=1)  # (ns, nj)
            H = gr.Hm[:, jj]
            # H broadcast over the samples (small matrix products: 6x faster than the
            # einsum at N = 8000, loaded machine or not)
            Mx[o] = np.matmul(H, Cs)
            Mu[o] = np.matmul(H, Ds)
            nominal += vs @ H.T
        raw = []
        rowmax = np.zeros((ns, k))
        for i, o, dxc, duc in spec.segs:
            vx = Mx[o][:, i, :][:, dxc]
            at0 = gr.samples + o == 0
            if np.any(at0):
                vx = vx.copy()
                vx[at0] = 0.0  # dx_0 is not a variable
            vu = Mu[o][:, i, :][:, duc]
            raw.append((i, vx, vu))
            for v_ in (vx, vu):
                if v_.size:
                    rowmax[:, i] = np.maximum(rowmax[:, i], np.abs(v_).max(axis=1))
        scale = _row_scales(rowmax)
        seg_vals = [(v_ * scale[:, i, None]).ravel() for i, vx, vu in raw for v_ in (vx, vu)]
        r0, nr = spec.row0, spec.nrows
        glo, ghi = apply_margin(gr.lo, gr.hi, margin, margin_cap)
        lo = (glo - nominal).ravel()
        hi = (ghi - nominal).ravel()
        sc = scale.ravel()
        spec.scale, spec.lo, spec.hi = sc, lo, hi
        if not g.soft:
            self.l[r0:r0 + nr], self.u[r0:r0 + nr] = lo * sc, hi * sc
            return seg_vals
        # s a'z + sigma >= s lo,  s a'z - sigma <= s hi,  sigma >= 0: the slack is in the
        # normalised row's units, so its penalty is as well scaled as the row (a rotor row
        # in squared speeds would otherwise give sigma ~ 1e5)
        self.l[r0:r0 + nr], self.u[r0:r0 + nr] = lo * sc, np.inf
        self.l[r0 + nr:r0 + 2 * nr], self.u[r0 + nr:r0 + 2 * nr] = -np.inf, hi * sc
        self.l[r0 + 2 * nr:r0 + 3 * nr], self.u[r0 + 2 * nr:r0 + 3 * nr] = 0.0, np.inf
        return [*seg_vals, *seg_vals, np.ones(nr), -np.ones(nr), np.ones(nr)]

    def _slack_weights(self) -> np.ndarray:
        """Penalty weight ``w_g`` of every slack, in slack order; ConstraintError if not > 0."""
        soft = [sp_ for sp_ in self._gspec if sp_.slack0 is not None]
        bad = [sp_.rows.group.name for sp_ in soft
               if not (np.isfinite(sp_.rows.group.weight) and sp_.rows.group.weight > 0)]
        if bad:
            raise ConstraintError(f"soft groups {bad}: weight must be finite and > 0")
        return np.concatenate([np.full(sp_.nslack, float(sp_.rows.group.weight))
                               for sp_ in soft] or [np.zeros(0)])

    def _fill_hessian(self, C: np.ndarray, D: np.ndarray, Qs: np.ndarray, Rs: np.ndarray,
                      Ss: np.ndarray, wslack: np.ndarray) -> None:
        """``P`` values: stage blocks ``H_t = W'QW + blockdiag(0, R + S)``, ``W = [C D]``,
        and ``w l2`` on the slacks."""
        iu_u, iu_x = self._iu
        Huu = np.swapaxes(D, 1, 2) @ (Qs @ D) + Rs + Ss  # (a 3-operand einsum: 5x slower)
        tt = self._tracked_idx
        Ct, Dt, Qt = C[tt], D[tt], Qs[tt]
        QC = np.einsum("tyz,tzi->tyi", Qt, Ct)
        Hxx = np.einsum("tyi,tyj->tij", Ct, QC)
        Hxu = np.einsum("tyi,tyj->tij", QC, Dt)
        pv = np.concatenate([
            Huu[:, iu_u[0], iu_u[1]].ravel(),
            Hxx[:, iu_x[0], iu_x[1]].ravel(),
            Hxu.ravel(),
            wslack * self.soft_l2,
        ])
        np.take(pv, self._P_map, out=self.P.data, mode="clip")

    def _fill_linear(self, C: np.ndarray, D: np.ndarray, Qs: np.ndarray, Ss: np.ndarray,
                     e: np.ndarray, u: np.ndarray, wslack: np.ndarray) -> None:
        """``q`` and the constant of ``J/2 = 1/2 z'Pz + q'z + const``."""
        N, nx, nu = self.N, self.nx, self.nu
        Qe = np.einsum("tyz,tz->ty", Qs, e)
        Su = np.einsum("tij,tj->ti", Ss, u)
        qdu = -np.einsum("tyi,ty->ti", D, Qe) + Su
        qdx = -np.einsum("tyi,ty->ti", C, Qe)
        q = self.q
        q[:] = 0.0
        idx_u = self.du_index(np.arange(N))[:, None] + np.arange(nu)
        q[idx_u.ravel()] = qdu.ravel()
        idx_x = self.dx_index(np.arange(1, N))[:, None] + np.arange(nx)
        q[idx_x.ravel()] = qdx[1:].ravel()
        q[N * self.n_stage:] = 0.5 * wslack * self.soft_l1
        self._const = 0.5 * (float(np.einsum("ty,ty->", e, Qe))
                             + float(np.einsum("ti,ti->", u, Su)))
        self._wslack = wslack

    # --------------------------------------------------------- solutions
    def split(self, z: np.ndarray) -> QPSplit:
        """Split a solution vector into ``du``, ``dx`` and the slacks."""
        N, nx, nu = self.N, self.nx, self.nu
        z = np.asarray(z, float)
        if z.shape != (self.n,):
            raise ShapeError(f"z: expected shape ({self.n},), got {z.shape}")
        stage = z[: N * self.n_stage].reshape(N, self.n_stage)
        du = stage[:, :nu].copy()
        dx = np.zeros((N + 1, nx))
        dx[1:] = stage[:, nu:]
        return QPSplit(du, dx, z[N * self.n_stage:].copy())

    def objective(self, z: np.ndarray) -> float:
        """The cost ``J`` (norm-optimal cost plus slack penalties) at ``z``."""
        return 2.0 * (qp_objective(self.P, self.q, np.asarray(z, float)) + self._const)

    def max_violation(self, z: np.ndarray) -> float:
        """Largest violation of any row ``l <= Az <= u`` (dynamics included) at ``z``."""
        Az = self.A @ z
        viol = np.maximum(self.l - Az, Az - self.u)
        return float(max(0.0, viol.max())) if viol.size else 0.0

    def _group_rows_at(self, z: np.ndarray) -> list[tuple[ConstraintGroup, np.ndarray, _GroupSpec]]:
        """Per group: the change of its rows ``a`` at ``z`` (slack removed from soft rows),
        in the group's units, beside its spec (``lo``/``hi`` relative to the nominal)."""
        Az = self.A @ z
        out = []
        for spec in self._gspec:
            gr = spec.rows
            r0, nr = spec.row0, spec.nrows
            a = Az[r0:r0 + nr]
            if spec.slack0 is not None:
                a = a - z[self.N * self.n_stage + spec.slack0:][:nr]
            out.append((gr.group, a / spec.scale, spec))
        return out

    def group_violations(self, z: np.ndarray) -> dict[str, float]:
        """Predicted violation of each group at ``z`` (slacks not counted), by name, in the
        units of the group's rows."""
        out: dict[str, float] = {}
        for group, a, spec in self._group_rows_at(z):
            v = np.maximum(spec.lo - a, a - spec.hi)
            out[group.name] = float(max(0.0, v.max()))
        return out

    def group_multipliers(
        self, z: np.ndarray, y: np.ndarray | None
    ) -> dict[str, tuple[np.ndarray | None, np.ndarray | None]]:
        """Per group (by name): the multipliers and the slacks of its rows, each
        ``(n_samples, k)``, in the units of the group's rows.

        The multiplier of a row is ``2 c y_i`` with ``y`` the OSQP-convention multiplier
        of the normalised row (``c`` its scale; a soft row sums its two copies): the
        sensitivity ``-dJ/db`` of the optimal cost ``J`` to the row's active bound ``b``,
        positive at an upper bound, negative at a lower one, zero on an inactive row.
        None without ``y`` (multipliers) or for a hard group (slacks).
        """
        out: dict[str, tuple[np.ndarray | None, np.ndarray | None]] = {}
        z0 = self.N * self.n_stage
        for spec in self._gspec:
            gr = spec.rows
            shape = (gr.samples.size, gr.k)
            r0, nr = spec.row0, spec.nrows
            dual = None
            if y is not None:
                yy = np.asarray(y, float)[r0:r0 + nr]
                if spec.slack0 is not None:
                    yy = yy + np.asarray(y, float)[r0 + nr:r0 + 2 * nr]
                dual = (2.0 * yy * spec.scale).reshape(shape)
            slack = None
            if spec.slack0 is not None:
                slack = np.asarray(z, float)[z0 + spec.slack0:z0 + spec.slack0 + nr].reshape(shape)
            out[gr.group.name] = (dual, slack)
        return out


# ------------------------------------------------------ condensed (dense)
@dataclass(frozen=True)
class CondensedQP:
    """Lifted (condensed) QP in ``w = (du, sigma)``: ``min 1/2 w'Hw + f'w`` s.t.
    ``l <= G w <= u``; ``X`` maps du to ``(dx_1..dx_N)`` (dense)."""

    H: np.ndarray
    f: np.ndarray
    G: np.ndarray
    l: np.ndarray
    u: np.ndarray
    X: np.ndarray

    def du(self, w: np.ndarray, N: int, nu: int) -> np.ndarray:
        return np.asarray(w)[: N * nu].reshape(N, nu)


def build_condensed(qp: NormOptimalQP, ltv: LTV, max_size: int = 4000) -> CondensedQP:
    """Eliminate the states of a filled :class:`NormOptimalQP` (small-N reference only).

    With ``dx = X du`` (X block lower-triangular, block (t, s) = Phi(t, s+1) B_s) the
    sparse QP becomes ``min 1/2 w'Hw + f'w``, ``H = T'PT``, ``f = T'q``, ``G = A_c T``
    with ``T`` the embedding of ``w = (du, sigma)`` into ``z`` and ``A_c`` the non-dynamics
    rows. Memory is O(N^2): raises ShapeError when ``N*max(nx, nu) > max_size``.
    """
    N, nx, nu = qp.N, qp.nx, qp.nu
    if N * max(nx, nu) > max_size:
        raise ShapeError(
            f"build_condensed: N*max(nx, nu) = {N * max(nx, nu)} exceeds max_size={max_size}"
        )
    X = np.zeros((N * nx, N * nu))  # rows: dx_1..dx_N
    for t in range(N):
        # dx_{t+1} = A_t dx_t + B_t du_t
        blk = X[t * nx:(t + 1) * nx]
        if t >= 1:
            blk[:, : t * nu] = ltv.A[t] @ X[(t - 1) * nx:t * nx, : t * nu]
        blk[:, t * nu:(t + 1) * nu] = ltv.B[t]
    ns = qp.n_slack
    zu = qp.du_index(np.arange(N))[:, None] + np.arange(nu)
    zx = qp.dx_index(np.arange(1, N + 1))[:, None] + np.arange(nx)
    zu, zx = zu.ravel(), zx.ravel()
    zs = N * qp.n_stage + np.arange(ns)
    Pfull = (qp.P + sp.triu(qp.P, 1).T).tocsr()

    def T_apply(Mcols_u, Mcols_x, Mcols_s):
        # M @ T for M given by its column blocks (sparse)
        out = np.zeros((Mcols_u.shape[0], N * nu + ns))
        out[:, : N * nu] = Mcols_u.toarray() + Mcols_x @ X
        out[:, N * nu:] = Mcols_s.toarray()
        return out

    Pc = Pfull.tocsc()
    PT = T_apply(Pc[:, zu], Pc[:, zx], Pc[:, zs])  # (n, N nu + ns)
    PTr = PT
    H = np.zeros((N * nu + ns, N * nu + ns))
    H[: N * nu] = PTr[zu] + X.T @ PTr[zx]
    H[N * nu:] = PTr[zs]
    H = 0.5 * (H + H.T)
    q = qp.q
    f = np.concatenate([q[zu] + X.T @ q[zx], q[zs]])
    r0 = N * nx
    Ac = qp.A.tocsr()[r0:].tocsc()
    G = T_apply(Ac[:, zu], Ac[:, zx], Ac[:, zs])
    return CondensedQP(H, f, G, qp.l[r0:].copy(), qp.u[r0:].copy(), X)
