"""Map the stage-ordered OSQP-form QP of :class:`~ilc_opt.qp.builder.NormOptimalQP` onto
HPIPM's optimal-control QP, from the assembled matrices alone.

The QP ``min 1/2 z'Pz + q'z, l <= Az <= u`` has ``z = (du_0, dx_1, du_1, ..., du_{N-1},
dx_N, sigma)``; stage ``k`` of the OCP QP holds ``u_k = du_k`` (k < N) and ``x_k = dx_k``
(k >= 1, ``x_0`` is empty since ``dx_0 = 0``). Every row is classified by its column
pattern, so any row the builder emits is supported without the builder telling which group
it came from:

* the first ``N nx`` rows are the dynamics ``dx_{t+1} - A_t dx_t - B_t du_t = b_t``
  (checked: unit coefficient on ``dx_{t+1}``, nothing beyond stage t);
* a row with one stage entry (and no slack) is a box on that variable (a second box on the
  same variable becomes a general row);
* a row whose entries lie in one stage k is a general row ``D u_k + C x_k`` of stage k;
* a row coupling stages k-1 and k (an input rate ``du_k - du_{k-1}``, a signal difference)
  is a general row of stage k after *state augmentation*: the stage k-1 variables it uses
  are carried in extra components ``w_k`` of ``x_k`` (``w_k = E [u_{k-1}; x_{k-1}]``, zero
  cost), so ``nx_k = nx + nw_k``; rows spanning more stages are not supported;
* a slack column ``sigma`` (soft rows) enters a lower row ``a'z + s sigma >= lo`` and/or an
  upper row ``a'z - s sigma <= hi`` with the same ``a`` and one row ``sigma >= 0``; the
  pair becomes one general row with HPIPM's slacks ``ls = us = s sigma`` (at most one is
  non-zero at the optimum since ``lo <= hi``, so the single penalty
  ``1/2 p sigma^2 + c sigma`` becomes ``Zl = Zu = p/s^2``, ``zl = zu = c/s``);
* the cost must be block diagonal by stage (slacks: diagonal only).

:class:`OcpLayout` is built once per sparsity pattern (vectorised, no per-stage Python
loop; the builder's dense dynamics pattern is recognised from a few entries per column
instead of entry by entry) and refills HPIPM's buffers from ``P.data``, ``A.data``, ``q``,
``l``, ``u`` through precomputed index maps. Infinite bounds are masked out. A structure it
cannot map raises :class:`~ilc_opt.errors.SolverError` (the solver chain then falls back).

Dual variables are returned in OSQP's convention ``P z + q + A'y = 0``, ``y_i > 0`` where
row i is at its upper bound and ``y_i < 0`` at its lower bound: ``y = -pi`` on the dynamics
rows, ``lam_ub - lam_lb`` (divided by the coefficient) on boxes, ``lam_ug - lam_lg`` on
general rows, and the ``sigma >= 0`` rows from stationarity in ``sigma``.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import TypeVar

import numpy as np
import scipy.sparse as sp

from ..errors import SolverError
from .ocp_data import OcpBuffers, OcpDims

__all__ = ["OcpLayout", "StageInfo"]

B = TypeVar("B", bound=OcpBuffers)


def _unsupported(msg: str) -> SolverError:
    return SolverError(f"HPIPM: QP structure not supported: {msg}", solver="hpipm")


@dataclass(frozen=True)
class StageInfo:
    """What the mapping needs besides the matrices: horizon and stage sizes."""

    N: int
    nx: int
    nu: int

    @classmethod
    def of(cls, qp: object) -> StageInfo:
        try:
            return cls(int(qp.N), int(qp.nx), int(qp.nu))  # type: ignore[attr-defined]
        except AttributeError:
            raise _unsupported("the QP has no stage layout (N, nx, nu)") from None


def _coo(M: sp.csc_matrix) -> tuple[np.ndarray, np.ndarray]:
    """Row and column of every stored entry of a CSC matrix, in ``M.data`` order."""
    cols = np.repeat(np.arange(M.shape[1], dtype=np.int64), np.diff(M.indptr))
    return M.indices.astype(np.int64), cols


def _put_negated(buf: np.ndarray, dst: np.ndarray | slice, src: np.ndarray,
                 k: np.ndarray) -> None:
    """``buf[dst] = -src[k]``, gathered straight into ``buf`` when ``dst`` is a slice."""
    if isinstance(dst, slice):
        view = buf[dst]
        np.take(src, k, out=view, mode="clip")  # k is in range; 'raise' would buffer
        np.negative(view, out=view)
    else:
        buf[dst] = -src[k]


@dataclass(frozen=True)
class _Dynamics:
    """The stored entries of the dynamics rows of ``A`` (the first ``N nx`` rows) by data
    index: the unit entries on ``dx_{t+1}`` and the entries of the blocks ``A_t`` (on the
    columns of ``dx_t``) and ``B_t`` (on those of ``du_t``), each block's in column order.

    ``a_rows``/``b_rows`` locate the block entries of any pattern: the row of each within
    its block and the number of entries per column of A; None when every entry of every
    block is stored, in column order (:meth:`dense`)."""

    N: int
    nx: int
    nu: int
    count: np.ndarray  # (n,) dynamics entries per column of A
    ident_k: np.ndarray  # (N nx,) the unit entries
    a_k: np.ndarray
    b_k: np.ndarray
    a_rows: tuple[np.ndarray, np.ndarray] | None = None
    b_rows: tuple[np.ndarray, np.ndarray] | None = None

    @classmethod
    def dense(cls, A: sp.csc_matrix, N: int, nx: int, nu: int) -> _Dynamics | None:
        """The entries if the dynamics rows have exactly the builder's pattern (every entry
        of ``A_t`` and ``B_t`` stored) in a canonical ``A`` (sorted row indices, no
        duplicates), else None.

        With sorted distinct rows per column, the rows of the first, second and last
        dynamics entry of each column and of the entry after them prove the pattern, so
        no entry is classified."""
        ns_, ndyn = nx + nu, N * nx
        cnt = np.diff(A.indptr)
        count = np.zeros(A.shape[1], dtype=np.int64)
        stage_count = count[: N * ns_].reshape(N, ns_)
        stage_count[:, :nu] = nx  # B_t on du_t
        stage_count[:, nu:] = 1 + nx  # the unit entry and A_{t+1} on dx_{t+1} ...
        stage_count[N - 1, nu:] = 1  # ... and only the unit entry on dx_N
        if not A.has_canonical_format or np.any(cnt < count):
            return None
        start = A.indptr[:-1].astype(np.int64)
        ind = A.indices
        more = cnt > count
        if np.any(ind[(start + count)[more]] < ndyn):
            return None  # a dynamics entry beyond the pattern
        col = start[: N * ns_].reshape(N, ns_)
        cu, cx = col[:, :nu], col[:, nu:]  # first entry on du_t and on dx_{t+1}
        ri = np.arange(nx)
        t_nx = np.arange(N)[:, None] * nx  # first row of stage t's dynamics
        if nx and not (np.array_equal(ind[cx], t_nx + ri)  # the unit entries
                       # B_t: rows t nx .. t nx + nx - 1
                       and np.all(ind[cu] == t_nx) and np.all(ind[cu + nx - 1] == t_nx + nx - 1)
                       # A_{t+1}: rows (t+1) nx .. (t+1) nx + nx - 1 after the unit entry
                       and np.all(ind[cx[:-1] + 1] == t_nx[1:])
                       and np.all(ind[cx[:-1] + nx] == t_nx[1:] + nx - 1)):
            return None
        return cls(N, nx, nu, count, ident_k=cx.ravel(), a_k=(cx[:-1, :, None] + (1 + ri)).ravel(),
                   b_k=(cu[:, :, None] + ri).ravel())

    @classmethod
    def classify(cls, A: sp.csc_matrix, col_stage: np.ndarray, col_isx: np.ndarray,
                 col_pos: np.ndarray, N: int, nx: int, nu: int) -> _Dynamics:
        """The entries of any pattern, classified entry by entry (SolverError if a row is
        not ``dx_{t+1} - A_t dx_t - B_t du_t``)."""
        ndyn, nz = N * nx, col_stage.size
        ar, ac = _coo(A)
        dk = np.flatnonzero(ar < ndyn)
        dr, dc = ar[dk], ac[dk]
        if np.any(dc >= nz):
            raise _unsupported("slack variable in a dynamics row")
        t, i = np.divmod(dr, nx)
        st, isx, pos = col_stage[dc], col_isx[dc], col_pos[dc]
        ident = (st == t + 1) & isx
        if np.any(ident & (pos != i)):
            raise _unsupported("dynamics row with a non-identity dx_{t+1} block")
        if np.count_nonzero(ident) != ndyn:
            raise _unsupported("dynamics row without its dx_{t+1} entry")
        if np.any(~ident & (st != t)):
            raise _unsupported("dynamics row beyond stages t, t+1")
        ja = np.flatnonzero(isx & ~ident)
        jb = np.flatnonzero(~isx)
        return cls(N, nx, nu, np.bincount(dc, minlength=A.shape[1]), dk[ident], dk[ja], dk[jb],
                   a_rows=(i[ja], np.bincount(dc[ja], minlength=nz)),
                   b_rows=(i[jb], np.bincount(dc[jb], minlength=nz)))

    def targets(self, oA: np.ndarray, oB: np.ndarray, nxk1: np.ndarray,
                col_stage: np.ndarray, col_pos: np.ndarray
                ) -> tuple[np.ndarray | slice, np.ndarray | slice]:
        """Where the entries go in HPIPM's A and B buffers (offsets ``oA``, ``oB`` per
        stage, ``nxk1[t]`` rows in stage t's blocks): ``A_t[i, pos]`` at
        ``oA[t] + pos nxk1[t] + i``, likewise ``B_t``. Slices when all blocks are stored
        and have ``nx`` rows (no augmented state): the entries then fill the buffers in
        order."""
        N, nx = self.N, self.nx
        if self.a_rows is None or self.b_rows is None:
            if np.all(nxk1[:N] == nx):
                return slice(0, int(oA[N])), slice(0, int(oB[N]))
            ri = np.arange(nx)
            t = np.arange(N)[:, None, None]
            a_dst = oA[t[1:]] + ri[:, None] * nxk1[t[1:]] + ri  # (t, pos, i), t >= 1
            b_dst = oB[t] + np.arange(self.nu)[:, None] * nxk1[t] + ri  # (t, j, i)
            return a_dst.ravel(), b_dst.ravel()
        (a_i, a_count), (b_i, b_count) = self.a_rows, self.b_rows
        col_rows = nxk1[col_stage]
        return (np.repeat(oA[col_stage] + col_pos * col_rows, a_count) + a_i,
                np.repeat(oB[col_stage] + col_pos * col_rows, b_count) + b_i)


def _offsets(sizes: np.ndarray) -> np.ndarray:
    """Offsets of consecutive blocks of the given sizes, ``o_k = sum_{i<k} size_i``."""
    o = np.zeros(sizes.size, dtype=np.int64)
    np.cumsum(sizes[:-1], out=o[1:])
    return o


@dataclass(frozen=True)
class _Entries:
    """The entries of ``A`` beyond the dynamics rows: per column the count ``below`` (of
    every column); of those on stage variables the row ``er``, column ``ec``, data index
    ``ek`` and column stage ``est``; stage entries per row ``nstage_r``; the rows and data
    indices of the slack entries (in slack order)."""

    below: np.ndarray
    er: np.ndarray
    ec: np.ndarray
    ek: np.ndarray
    est: np.ndarray
    nstage_r: np.ndarray
    slack_rows: np.ndarray
    slack_k: np.ndarray


@dataclass(frozen=True)
class _SoftRows:
    """The slacks' rows: the sign-row mask (per row), the soft rows (sorted by slack),
    the representative and the second soft row per slack (-1: none) and which slacks
    have two."""

    is_sign: np.ndarray
    rows: np.ndarray
    rep: np.ndarray
    other: np.ndarray
    two: np.ndarray


@dataclass(frozen=True)
class _GeneralRows:
    """HPIPM's general rows: their OSQP rows ``grow``, slack index ``hsoft`` (-1: hard),
    stage ``kmax``, and the stage of every OSQP row ``kmax_r`` (-1: none)."""

    grow: np.ndarray
    hsoft: np.ndarray
    kmax: np.ndarray
    kmax_r: np.ndarray


@dataclass(frozen=True)
class _Augmentation:
    """The coupling entries (``coup``: of a general row on a stage k-1 variable; ``gsel``
    the entries of general rows, ``eks`` each entry's row stage), their stages and
    columns, and the augmented components: ``key = stage nz + column`` (sorted), their
    stage, column and slot within ``w_k``, and ``nw_k``."""

    gsel: np.ndarray
    eks: np.ndarray
    coup: np.ndarray
    cpl_stage: np.ndarray
    cpl_col: np.ndarray
    key: np.ndarray
    aug_stage: np.ndarray
    aug_col: np.ndarray
    aug_slot: np.ndarray
    nw: np.ndarray


@dataclass(frozen=True)
class _StageSizes:
    """Stage sizes and the offsets of each stage's blocks in HPIPM's flat buffers."""

    nxk: np.ndarray
    nuk: np.ndarray
    nxk1: np.ndarray
    nbu: np.ndarray
    nbx: np.ndarray
    ngk: np.ndarray
    nsk: np.ndarray
    oA: np.ndarray
    oB: np.ndarray
    ob: np.ndarray
    oQ: np.ndarray
    oS: np.ndarray
    oR: np.ndarray
    oq: np.ndarray
    or_: np.ndarray
    ogC: np.ndarray
    ogD: np.ndarray
    og: np.ndarray
    onbu: np.ndarray
    onbx: np.ndarray
    ons: np.ndarray
    oidx: np.ndarray


class OcpLayout:
    """Row/column classification of one QP pattern and the index maps into HPIPM's buffers.

    Parameters
    ----------
    qp : QPData with ``N``, ``nx``, ``nu``
        The assembled QP (its values are used only to read bound infinities and signs,
        which :meth:`fill` re-checks).
    """

    def __init__(self, qp: object) -> None:
        info = StageInfo.of(qp)
        P: sp.csc_matrix = qp.P  # type: ignore[attr-defined]
        A: sp.csc_matrix = qp.A  # type: ignore[attr-defined]
        l, u = np.asarray(qp.l), np.asarray(qp.u)  # type: ignore[attr-defined]
        self._classify_columns(info, A, P)
        # ---- dynamics rows: the builder's dense pattern, else classified entry by entry
        N, nx, nu = info.N, info.nx, info.nu
        dyn = (_Dynamics.dense(A, N, nx, nu)
               or _Dynamics.classify(A, self.col_stage, self.col_isx, self.col_pos, N, nx, nu))
        self._ident_k = dyn.ident_k
        ent = self._entries(A, dyn)
        soft = self._classify_slacks(l, u, ent)
        general = self._classify_plain_rows(ent, soft)
        rows = self._general_rows(A, ent, soft, general)
        aug = self._augmentation(ent, rows)
        sizes = self._stage_sizes(rows, aug)
        self._dynamics_targets(dyn, sizes, aug)
        self._box_targets(sizes)
        self._general_targets(ent, rows, aug, sizes)
        self._cost_targets(P, sizes)
        self._mask_stages_all: np.ndarray | None = None

    # ---------------------------------------------------------- classification
    def _classify_columns(self, info: StageInfo, A: sp.csc_matrix, P: sp.csc_matrix) -> None:
        """Sizes and the column map: column ``c < N (nx + nu)`` of ``z`` is position
        ``c mod (nx + nu)`` of stage ``c div (nx + nu)``, ``du`` first (positions
        ``< nu``), then ``dx`` of the next stage; the ``n - N (nx + nu)`` columns after
        them are slacks."""
        N, nx, nu = info.N, info.nx, info.nu
        self.N, self.nxb, self.nu = N, nx, nu
        ns_ = nx + nu
        nz = N * ns_
        n, m = A.shape[1], A.shape[0]
        if n < nz or P.shape != (n, n):
            raise _unsupported(f"{n} columns for N(nx+nu) = {nz}")
        self.n, self.m, self.nz = n, m, nz
        self.nsl = n - nz
        # ---- columns: stage, is-state, position within u or x
        c = np.arange(nz)
        cp = c % ns_
        self.col_isx = cp >= nu
        self.col_stage = c // ns_ + self.col_isx
        self.col_pos = np.where(self.col_isx, cp - nu, cp)
        self.ndyn = N * nx
        if m < self.ndyn:
            raise _unsupported("fewer rows than dynamics rows")

    def _entries(self, A: sp.csc_matrix, dyn: _Dynamics) -> _Entries:
        """The entries of ``A`` beyond the dynamics rows, in column order, those on stage
        variables first (SolverError for a row with more than one slack)."""
        nz, m, ndyn = self.nz, self.m, self.ndyn
        below = np.diff(A.indptr) - dyn.count
        okk = np.flatnonzero(A.indices >= ndyn)
        orr = A.indices[okk].astype(np.int64)
        n_st = int(below[:nz].sum())
        er, ek = orr[:n_st], okk[:n_st]
        ec = np.repeat(np.arange(nz), below[:nz])
        nstage_r = np.bincount(er, minlength=m)
        nslack_r = np.bincount(orr[n_st:], minlength=m)
        if np.any(nslack_r > 1):
            raise _unsupported("row with more than one slack variable")
        # the stage of each entry's column
        est = np.repeat(self.col_stage, below[:nz])
        return _Entries(below, er, ec, ek, est, nstage_r, orr[n_st:], okk[n_st:])

    def _classify_slacks(self, l: np.ndarray, u: np.ndarray, ent: _Entries) -> _SoftRows:
        """The rows of the slacks: per slack ``j`` one sign row ``sigma_j >= 0`` (no stage
        entry, bounds ``[0, inf)``) and one or two soft rows ``a'z +- s sigma_j``; sets
        ``sign_row``, ``soft_rep`` (the representative soft row), ``soft_other`` (the
        second one, -1 if none) and ``soft_coef_k`` (the data index of each one's slack
        coefficient)."""
        m, nsl = self.m, self.nsl
        # slack entries: row, slack index, data index
        sr, sj, sk = ent.slack_rows, np.repeat(np.arange(nsl), ent.below[self.nz:]), ent.slack_k
        # sign rows: one slack entry, no stage entry, [0, inf), last such row per slack
        cand = (ent.nstage_r[sr] == 0) & (l[sr] == 0) & np.isposinf(u[sr])
        sign_row = np.full(nsl, -1, dtype=np.int64)
        np.maximum.at(sign_row, sj[cand], sr[cand])
        if np.any(sign_row < 0):
            raise _unsupported("slack variable without its sigma >= 0 row")
        is_sign = np.zeros(m, bool)
        is_sign[sign_row] = True
        if np.count_nonzero(is_sign[sr]) != nsl:
            raise _unsupported("slack variable in several sigma >= 0 rows")
        self.sign_row = sign_row
        # soft rows (stage part + one slack): 1 or 2 per slack
        soft = ~is_sign[sr]
        sfr, sfj, sfk = sr[soft], sj[soft], sk[soft]
        order = np.lexsort((sfr, sfj))
        sfr, sfj, sfk = sfr[order], sfj[order], sfk[order]
        cnt = np.bincount(sfj, minlength=nsl)
        if np.any(cnt == 0) or np.any(cnt > 2):
            raise _unsupported("slack variable in zero or more than two soft rows")
        first = np.zeros(nsl + 1, dtype=np.int64)
        np.cumsum(cnt, out=first[1:])
        rep = sfr[first[:-1]]  # representative row of each slack
        two = cnt == 2
        other = np.where(two, sfr[np.minimum(first[:-1] + 1, sfr.size - 1)], -1)
        self.soft_rep, self.soft_other = rep, other
        self.soft_coef_k = np.full((nsl, 2), -1, dtype=np.int64)
        self.soft_coef_k[:, 0] = sfk[first[:-1]]
        self.soft_coef_k[two, 1] = sfk[first[:-1][two] + 1]
        return _SoftRows(is_sign, sfr, rep, other, two)

    def _classify_plain_rows(self, ent: _Entries, soft: _SoftRows) -> np.ndarray:
        """The rows that are neither dynamics, sign nor soft rows: without a stage entry
        (``empty_rows``, checked in :meth:`fill`), boxes (one stage entry, the first box
        on each variable: ``box_row``, ``box_col``, ``box_k``) and general rows (the
        mask returned)."""
        m = self.m
        plain = np.ones(m, bool)
        plain[: self.ndyn] = False
        plain[soft.is_sign] = False
        plain[soft.rows] = False
        empty = plain & (ent.nstage_r == 0)
        self.empty_rows = np.flatnonzero(empty)
        plain &= ~empty
        single = plain & (ent.nstage_r == 1)
        # the stage entry of each single-entry row
        sel = single[ent.er]
        br, bc, bk = ent.er[sel], ent.ec[sel], ent.ek[sel]
        # first box per variable stays a box, later ones become general rows
        o = np.lexsort((br, bc))
        br, bc, bk = br[o], bc[o], bk[o]
        firstvar = np.ones(br.size, bool)
        firstvar[1:] = bc[1:] != bc[:-1]
        self.box_row, self.box_col, self.box_k = br[firstvar], bc[firstvar], bk[firstvar]
        is_box = np.zeros(m, bool)
        is_box[self.box_row] = True
        return plain & ~is_box

    def _general_rows(self, A: sp.csc_matrix, ent: _Entries, soft: _SoftRows,
                      general: np.ndarray) -> _GeneralRows:
        """HPIPM's general rows: the plain general rows, then the soft representatives,
        each of the stage ``k`` of its last stage entry; a row may span stages ``k-1``
        and ``k`` only, and the two soft rows of a slack must share their stage part."""
        N, m, nsl = self.N, self.m, self.nsl
        grow = np.concatenate([np.flatnonzero(general), soft.rep])  # OSQP row of each hrow
        hsoft = np.concatenate([np.full(np.count_nonzero(general), -1), np.arange(nsl)])
        # the stages each row spans, from its stage entries (per OSQP row)
        er, est = ent.er, ent.est
        kmax_r = np.full(m, -1, dtype=np.int64)
        np.maximum.at(kmax_r, er, est)
        kmin_r = np.full(m, N + 1, dtype=np.int64)
        np.minimum.at(kmin_r, er, est)
        kmax, kmin = kmax_r[grow], kmin_r[grow]
        # soft rows with no stage entry (e.g. a state bound at t = 0): stage 0, zero row
        kmax[kmax < 0] = 0
        kmin[kmin > N] = 0
        kmax_r[grow] = kmax
        if np.any(kmax - kmin > 1):
            raise _unsupported("a row spans more than two consecutive stages")
        # ---- soft pairs must share their stage part
        two = soft.two
        if np.any(two):
            self._check_pairs(A, soft.rep[two], soft.other[two], er, ent.ec, ent.ek)
        return _GeneralRows(grow, hsoft, kmax, kmax_r)

    def _augmentation(self, ent: _Entries, rows: _GeneralRows) -> _Augmentation:
        """The state augmentation for rows coupling stages ``k-1`` and ``k``: each stage
        ``k-1`` variable such a row uses is carried in a component ``w_k`` of ``x_k``
        (``nw_k`` of them, in the order of their columns)."""
        N, nz = self.N, self.nz
        is_g = np.zeros(self.m, bool)
        is_g[rows.grow] = True
        gsel = is_g[ent.er]  # the entries of HPIPM general rows
        eks = rows.kmax_r[ent.er]  # the stage of each entry's row
        coup = gsel & (ent.est == eks - 1)
        cpl_stage, cpl_col = eks[coup], ent.ec[coup]
        key = np.unique(cpl_stage * nz + cpl_col)
        aug_stage, aug_col = key // nz, key % nz
        nw = np.bincount(aug_stage, minlength=N + 1)
        aug_first = np.zeros(N + 2, dtype=np.int64)
        np.cumsum(nw, out=aug_first[1:])
        aug_slot = np.arange(key.size) - aug_first[aug_stage]
        return _Augmentation(gsel, eks, coup, cpl_stage, cpl_col, key, aug_stage, aug_col,
                             aug_slot, nw)

    def _stage_sizes(self, rows: _GeneralRows, aug: _Augmentation) -> _StageSizes:
        """HPIPM's stage sizes (``dims``: ``nx_k = nx + nw_k`` for ``k >= 1``, ``nx_0 =
        0``; ``nu_k = nu`` for ``k < N``; boxes, general rows and slacks per stage) and the
        offsets of each stage's block in the flat buffers (as OcpQP's)."""
        N, nx, nu = self.N, self.nxb, self.nu
        nxk = np.full(N + 1, nx, dtype=np.int64)
        nxk[0] = 0
        nxk += aug.nw
        nuk = np.full(N + 1, nu, dtype=np.int64)
        nuk[N] = 0
        bst = self.col_stage[self.box_col]
        bisx = self.col_isx[self.box_col]
        nbu = np.bincount(bst[~bisx], minlength=N + 1)
        nbx = np.bincount(bst[bisx], minlength=N + 1)
        ngk = np.bincount(rows.kmax, minlength=N + 1)
        nsk = np.bincount(rows.kmax[rows.hsoft >= 0], minlength=N + 1)
        self.dims = OcpDims(nxk, nuk, nbx, nbu, ngk, nsk)
        self.nw = aug.nw
        self._nxk, self._nuk = nxk, nuk
        nxk1 = np.append(nxk[1:], 0)
        sizes = _StageSizes(nxk, nuk, nxk1, nbu, nbx, ngk, nsk,
                            oA=_offsets(nxk1 * nxk), oB=_offsets(nxk1 * nuk),
                            ob=_offsets(nxk1), oQ=_offsets(nxk * nxk),
                            oS=_offsets(nuk * nxk), oR=_offsets(nuk * nuk),
                            oq=_offsets(nxk), or_=_offsets(nuk), ogC=_offsets(ngk * nxk),
                            ogD=_offsets(ngk * nuk), og=_offsets(ngk), onbu=_offsets(nbu),
                            onbx=_offsets(nbx), ons=_offsets(nsk),
                            oidx=_offsets(nbu + nbx + ngk))
        self._ob, self._oq, self._or, self._og = sizes.ob, sizes.oq, sizes.or_, sizes.og
        return sizes

    # -------------------------------------------------------------- index maps
    def _dynamics_targets(self, dyn: _Dynamics, sizes: _StageSizes,
                          aug: _Augmentation) -> None:
        """Where the dynamics values go: ``A_t[i, pos] = -a``, ``B_t[i, pos] = -a``; the
        unit entries ``w_k[slot] = (stage k-1 variable)`` of the augmentation in
        ``A_{k-1}``/``B_{k-1}``; the row of ``b`` of each dynamics row."""
        nx, oA, oB, nxk1 = self.nxb, sizes.oA, sizes.oB, sizes.nxk1
        self.dynA_dst, self.dynB_dst = dyn.targets(oA, oB, nxk1, self.col_stage,
                                                   self.col_pos)
        self.dynA_k, self.dynB_k = dyn.a_k, dyn.b_k
        # augmentation: w_k[slot] = (stage k-1 variable) -> unit entries in A_{k-1}/B_{k-1}
        ws, wc, wsl = aug.aug_stage, aug.aug_col, aug.aug_slot
        wrow = nx + wsl  # row of x_k (stage ws >= 1 so nx base is nx)
        wx = self.col_isx[wc]
        self.augA_dst = oA[ws[wx] - 1] + self.col_pos[wc[wx]] * nxk1[ws[wx] - 1] + wrow[wx]
        self.augB_dst = oB[ws[~wx] - 1] + self.col_pos[wc[~wx]] * nxk1[ws[~wx] - 1] + wrow[~wx]
        # the row index of b per dynamics row
        td, id_ = np.arange(self.ndyn) // nx, np.arange(self.ndyn) % nx
        self.b_dst = sizes.ob[td] + id_

    def _box_targets(self, sizes: _StageSizes) -> None:
        """The boxes ordered per stage, ``u`` boxes then ``x`` boxes, and their places in
        ``lbu/ubu``, ``lbx/ubx``, ``idxbu/idxbx`` and the multipliers ``[bu, bx]``."""
        onbu, onbx, nbu = sizes.onbu, sizes.onbx, sizes.nbu
        bst = self.col_stage[self.box_col]
        bisx = self.col_isx[self.box_col]
        bpos = self.col_pos[self.box_col]
        o = np.lexsort((bpos, bisx, bst))  # per stage: u boxes then x boxes
        self.box_row, self.box_col, self.box_k = self.box_row[o], self.box_col[o], self.box_k[o]
        bst, bisx, bpos = bst[o], bisx[o], bpos[o]
        rank = np.arange(bst.size) - np.searchsorted(bst * 2 + bisx, bst * 2 + bisx)
        self.bu_dst = onbu[bst[~bisx]] + rank[~bisx]
        self.bx_dst = onbx[bst[bisx]] + rank[bisx]
        self.bu_sel, self.bx_sel = np.flatnonzero(~bisx), np.flatnonzero(bisx)
        self.idxbu = bpos[~bisx].astype(np.int32)
        self.idxbx = bpos[bisx].astype(np.int32)
        # index of each box in [bu, bx] of its stage (for the masks and multipliers)
        self.box_stage = bst
        self.box_lam = np.where(bisx, onbu[bst] + onbx[bst] + nbu[bst] + rank,
                                onbu[bst] + onbx[bst] + rank)

    def _general_targets(self, ent: _Entries, rows: _GeneralRows, aug: _Augmentation,
                         sizes: _StageSizes) -> None:
        """The general rows ordered by stage (soft ones last, numbered within the stage)
        and the places of their entries in ``C`` (stage k states, and stage k-1 variables
        through ``w_k``) and ``D`` (stage k inputs), of their bounds and multipliers, and
        of the slacks (``idxs_rev``, ``Z``/``z``)."""
        nx, nz = self.nxb, self.nz
        grow, hsoft, kmax = rows.grow, rows.hsoft, rows.kmax
        og, ogC, ogD, ngk, nsk = sizes.og, sizes.ogC, sizes.ogD, sizes.ngk, sizes.nsk
        er, ec, ek = ent.er, ent.ec, ent.ek
        ho = np.lexsort((hsoft >= 0, kmax))
        hrank = np.empty(grow.size, dtype=np.int64)
        hrank[ho] = np.arange(grow.size) - np.searchsorted(kmax[ho], kmax[ho])
        self.g_row, self.g_stage, self.g_rank, self.g_soft = grow, kmax, hrank, hsoft
        self.g_dst = og[kmax] + hrank
        # entries: stage k (C or D, by column) or stage k-1 through w
        hrank_r = np.zeros(self.m, dtype=np.int64)
        hrank_r[grow] = hrank
        same = aug.gsel & (ent.est == aug.eks)
        ex = np.repeat(self.col_isx, ent.below[:nz])
        cx, cu = same & ex, same & ~ex
        cs = self.col_stage
        g_dst = (np.where(self.col_isx, ogC[cs], ogD[cs]) + self.col_pos * ngk[cs])[ec]
        g_dst += hrank_r[er]
        self.gC_dst, self.gC_k = g_dst[cx], ek[cx]
        self.gD_dst, self.gD_k = g_dst[cu], ek[cu]
        cpl_stage = aug.cpl_stage
        slot = aug.aug_slot[np.searchsorted(aug.key, cpl_stage * nz + aug.cpl_col)]
        self.gW_dst = ogC[cpl_stage] + (nx + slot) * ngk[cpl_stage] + hrank_r[er[aug.coup]]
        self.gW_k = ek[aug.coup]
        # soft: slack index within the stage, idxs_rev and the Z/z targets
        sidx = np.flatnonzero(hsoft >= 0)
        sj_ = hsoft[sidx]
        s_stage = kmax[sidx]
        s_rank = hrank[sidx] - (ngk[s_stage] - nsk[s_stage])  # soft rows sort last
        self.s_slack = sj_
        self.s_dst = sizes.ons[s_stage] + s_rank
        self.s_idxrev = (sizes.oidx[s_stage] + sizes.nbu[s_stage] + sizes.nbx[s_stage]
                         + hrank[sidx])
        self.s_rank = s_rank
        self.g_lam = og[kmax] + hrank  # lam_lg / lam_ug index

    def _cost_targets(self, P: sp.csc_matrix, sizes: _StageSizes) -> None:
        """The places of the cost entries: ``P`` must be upper triangular and block
        diagonal by stage (``R``, ``Q``, ``S`` of each stage; on slacks diagonal only,
        ``Psl``), ``q`` splits into ``q`` (states) and ``r`` (inputs)."""
        nz = self.nz
        pr, pc = _coo(P)
        if np.any(pr > pc):
            raise _unsupported("P is not upper triangular")
        # upper triangular: the entries on slacks are those of the last (slack) columns
        k0 = int(P.indptr[nz])
        if np.any(pr[k0:] != pc[k0:]):
            raise _unsupported("slack variable coupled in the cost")
        self.Psl_k, self.Psl_j = np.arange(k0, pr.size), pr[k0:] - nz
        pr, pc, pk = pr[:k0], pc[:k0], np.arange(k0)
        ps_r, ps_c = self.col_stage[pr], self.col_stage[pc]
        if np.any(ps_r != ps_c):
            raise _unsupported("cost couples different stages")
        kq = ps_r
        xr, xc = self.col_isx[pr], self.col_isx[pc]
        posr, posc = self.col_pos[pr], self.col_pos[pc]
        nxq, nuq = sizes.nxk[kq], sizes.nuk[kq]
        oQ, oS, oR = sizes.oQ, sizes.oS, sizes.oR
        uu, xx = ~xr & ~xc, xr & xc
        ux = xr != xc
        self.R1 = oR[kq[uu]] + posc[uu] * nuq[uu] + posr[uu]
        self.R2 = oR[kq[uu]] + posr[uu] * nuq[uu] + posc[uu]
        self.R_k = pk[uu]
        self.Q1 = oQ[kq[xx]] + posc[xx] * nxq[xx] + posr[xx]
        self.Q2 = oQ[kq[xx]] + posr[xx] * nxq[xx] + posc[xx]
        self.Q_k = pk[xx]
        upos = np.where(xr, posc, posr)[ux]
        xpos = np.where(xr, posr, posc)[ux]
        self.S_dst = oS[kq[ux]] + xpos * nuq[ux] + upos
        self.S_k = pk[ux]
        cz = np.arange(nz)
        cx_ = self.col_isx
        self.qx_dst = sizes.oq[self.col_stage[cx_]] + self.col_pos[cx_]
        self.qx_src = cz[cx_]
        self.qu_dst = sizes.or_[self.col_stage[~cx_]] + self.col_pos[~cx_]
        self.qu_src = cz[~cx_]

    # ------------------------------------------------------------------ setup
    @staticmethod
    def _check_pairs(A: sp.csc_matrix, r1: np.ndarray, r2: np.ndarray, er: np.ndarray,
                     ec: np.ndarray, ek: np.ndarray) -> None:
        """The two soft rows of a slack must have the same stage columns."""
        rows = np.concatenate([r1, r2])
        tag = np.concatenate([np.arange(r1.size), np.arange(r2.size)])
        which = np.concatenate([np.zeros(r1.size, np.int64), np.ones(r2.size, np.int64)])
        pos = np.full(A.shape[0], -1, dtype=np.int64)
        pos[rows] = np.arange(rows.size)
        sel = pos[er] >= 0
        pr = pos[er[sel]]
        key_pair = tag[pr]
        w = which[pr]
        c = ec[sel]
        a = np.lexsort((c[w == 0], key_pair[w == 0]))
        b = np.lexsort((c[w == 1], key_pair[w == 1]))
        ca, cb = c[w == 0][a], c[w == 1][b]
        pa, pb = key_pair[w == 0][a], key_pair[w == 1][b]
        if ca.size != cb.size or np.any(ca != cb) or np.any(pa != pb):
            raise _unsupported("the lower and upper rows of a soft constraint differ")

    def new_ocp(self, make: Callable[[OcpDims], B] = OcpBuffers) -> B:  # type: ignore[assignment]
        """Buffers ``make(dims)`` for these stage sizes with the constant entries set (HPIPM:
        ``make`` builds :class:`~ilc_opt.qp.hpipm_lib.OcpQP`)."""
        ocp = make(self.dims)
        ocp.A[self.augA_dst] = 1.0
        ocp.B[self.augB_dst] = 1.0
        ocp.idxbu[: self.idxbu.size] = self.idxbu
        ocp.idxbx[: self.idxbx.size] = self.idxbx
        ocp.idxs_rev[self.s_idxrev] = self.s_rank.astype(np.int32)
        return ocp

    # ------------------------------------------------------------------- fill
    def fill(self, ocp: OcpBuffers, qp: object) -> None:
        """Copy the values of ``qp`` into ``ocp``'s buffers (and into HPIPM's structs)."""
        A, P = qp.A, qp.P  # type: ignore[attr-defined]
        l, u, q = np.asarray(qp.l), np.asarray(qp.u), np.asarray(qp.q)  # type: ignore
        ad, pd = A.data, P.data
        if not np.all(ad[self._ident_k] == 1.0):
            raise _unsupported("dynamics coefficient on dx_{t+1} is not 1")
        dl, du_ = l[: self.ndyn], u[: self.ndyn]
        if not np.array_equal(dl, du_):
            raise _unsupported("dynamics row that is not an equality")
        _put_negated(ocp.A, self.dynA_dst, ad, self.dynA_k)
        _put_negated(ocp.B, self.dynB_dst, ad, self.dynB_k)
        ocp.b[self.b_dst] = dl
        # cost
        ocp.R[self.R1] = pd[self.R_k]
        ocp.R[self.R2] = pd[self.R_k]
        ocp.Q[self.Q1] = pd[self.Q_k]
        ocp.Q[self.Q2] = pd[self.Q_k]
        ocp.S[self.S_dst] = pd[self.S_k]
        ocp.q[self.qx_dst] = q[self.qx_src]
        ocp.r[self.qu_dst] = q[self.qu_src]
        # boxes
        a = ad[self.box_k]
        if np.any(a == 0):
            raise _unsupported("a box row has a zero coefficient in this fill")
        lo = l[self.box_row] / a
        hi = u[self.box_row] / a
        neg = a < 0
        lo[neg], hi[neg] = hi[neg], lo[neg].copy()
        mlo, mhi = np.isfinite(lo), np.isfinite(hi)
        lo, hi = np.where(mlo, lo, 0.0), np.where(mhi, hi, 0.0)
        ocp.lbu[self.bu_dst] = lo[self.bu_sel]
        ocp.ubu[self.bu_dst] = hi[self.bu_sel]
        ocp.lbx[self.bx_dst] = lo[self.bx_sel]
        ocp.ubx[self.bx_dst] = hi[self.bx_sel]
        ocp.m_lb[self.box_lam] = mlo
        ocp.m_ub[self.box_lam] = mhi
        self._box_coef = a
        # general rows
        ocp.C[self.gC_dst] = ad[self.gC_k]
        ocp.D[self.gD_dst] = ad[self.gD_k]
        ocp.C[self.gW_dst] = ad[self.gW_k]
        glo, ghi = l[self.g_row].copy(), u[self.g_row].copy()
        sidx = np.flatnonzero(self.g_soft >= 0)
        if self.nsl:
            j = self.g_soft[sidx]
            c1 = ad[self.soft_coef_k[j, 0]]
            two = self.soft_other[j] >= 0
            c2 = np.where(two, ad[np.maximum(self.soft_coef_k[j, 1], 0)], 0.0)
            r1, r2 = self.soft_rep[j], self.soft_other[j]
            # lower rows have +s sigma and no upper bound, upper rows -s sigma and no lower
            if np.any((c1 > 0) & ~np.isposinf(u[r1])) or np.any((c1 < 0) & ~np.isneginf(l[r1])):
                raise _unsupported("soft row with two finite bounds")
            if np.any(two & ((np.sign(c1) == np.sign(c2)) | (np.abs(c1) != np.abs(c2)))):
                raise _unsupported("soft row pair with unequal slack coefficients")
            s = np.abs(c1)
            lo_s = np.where(c1 > 0, l[r1], np.where(two, l[np.maximum(r2, 0)], -np.inf))
            hi_s = np.where(c1 < 0, u[r1], np.where(two, u[np.maximum(r2, 0)], np.inf))
            glo[sidx], ghi[sidx] = lo_s, hi_s
            psl = np.zeros(self.nsl)
            psl[self.Psl_j] = pd[self.Psl_k]
            qs = q[self.nz:]
            Z = psl[j] / s**2
            zz = qs[j] / s
            ocp.Zl[self.s_dst], ocp.Zu[self.s_dst] = Z, Z
            ocp.zl[self.s_dst], ocp.zu[self.s_dst] = zz, zz
            self._soft_s = (j, s, c1, c2, two)
            self._psl = psl
        mglo, mghi = np.isfinite(glo), np.isfinite(ghi)
        ocp.lg[self.g_dst] = np.where(mglo, glo, 0.0)
        ocp.ug[self.g_dst] = np.where(mghi, ghi, 0.0)
        ocp.m_lg[self.g_lam] = mglo
        ocp.m_ug[self.g_lam] = mghi
        er = self.empty_rows
        if er.size and (np.any(l[er] > 0) or np.any(u[er] < 0)):
            raise _unsupported("a row without variables is violated (infeasible bound at t=0?)")
        masked = np.concatenate([self.box_stage[~(mlo & mhi)], self.g_stage[~(mglo & mghi)]])
        stages = np.unique(masked)
        # stages masked in an earlier fill must be reset too
        prev = self._mask_stages_all
        allst = stages if prev is None else np.union1d(stages, prev)
        self._mask_stages_all = stages
        ocp.load_data(mask_stages=allst)

    # --------------------------------------------------------------- solution
    def extract(self, ocp: OcpBuffers, qp: object) -> tuple[np.ndarray, np.ndarray]:
        """Primal ``z`` and duals ``y`` (OSQP convention) from the solution buffers."""
        z = np.zeros(self.n)
        cs, cx, cp = self.col_stage, self.col_isx, self.col_pos
        oq, orr_ = self._oq, self._or
        z[: self.nz][cx] = ocp.x[oq[cs[cx]] + cp[cx]]
        z[: self.nz][~cx] = ocp.u[orr_[cs[~cx]] + cp[~cx]]
        y = np.zeros(self.m)
        y[: self.ndyn] = -ocp.pi[self.b_dst]
        a = self._box_coef
        y[self.box_row] = (ocp.lam_ub[self.box_lam] - ocp.lam_lb[self.box_lam]) / a
        plain = self.g_soft < 0
        gl = self.g_lam
        y[self.g_row[plain]] = ocp.lam_ug[gl[plain]] - ocp.lam_lg[gl[plain]]
        if self.nsl:
            j, s, c1, c2, two = self._soft_s
            sidx = np.flatnonzero(~plain)
            lam_l, lam_u = ocp.lam_lg[gl[sidx]], ocp.lam_ug[gl[sidx]]
            # on an equality row (lo == hi) at sigma = 0 HPIPM may return both multipliers
            # large; only their difference is defined, so the common part is removed (a
            # row with lo < hi never has both positive)
            common = np.minimum(lam_l, lam_u)
            lam_l, lam_u = lam_l - common, lam_u - common
            sl, su = ocp.sl[self.s_dst], ocp.su[self.s_dst]
            sigma = np.maximum(np.maximum(sl, su), 0.0) / s
            z[self.nz + j] = sigma
            r1, r2 = self.soft_rep[j], self.soft_other[j]
            y1 = np.where(c1 > 0, -lam_l, lam_u)
            y[r1] = y1
            y2 = np.where(c1 > 0, lam_u, -lam_l)
            y[r2[two]] = y2[two]
            # sigma >= 0 rows from stationarity in sigma
            q = np.asarray(qp.q)  # type: ignore[attr-defined]
            grad = self._psl[j] * sigma + q[self.nz + j] + c1 * y1 + np.where(two, c2 * y2, 0)
            y[self.sign_row[j]] = np.minimum(-grad, 0.0)
        return z, y
