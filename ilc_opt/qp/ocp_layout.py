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

:class:`OcpLayout` is built once per sparsity pattern (vectorised over all entries, no
per-stage Python loop) and refills HPIPM's buffers from ``P.data``, ``A.data``, ``q``, ``l``,
``u`` through precomputed index maps. Infinite bounds are masked out. A structure it cannot
map raises :class:`~ilc_opt.errors.SolverError` (the solver chain then falls back).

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
        N, nx, nu = info.N, info.nx, info.nu
        self.N, self.nxb, self.nu = N, nx, nu
        P: sp.csc_matrix = qp.P  # type: ignore[attr-defined]
        A: sp.csc_matrix = qp.A  # type: ignore[attr-defined]
        l, u = np.asarray(qp.l), np.asarray(qp.u)  # type: ignore[attr-defined]
        ns_ = nx + nu
        nz = N * ns_
        n, m = A.shape[1], A.shape[0]
        if n < nz or P.shape != (n, n):
            raise _unsupported(f"{n} columns for N(nx+nu) = {nz}")
        self.n, self.m, self.nz = n, m, nz
        nsl = n - nz
        # ---- columns: stage, is-state, position within u or x
        c = np.arange(nz)
        cp = c % ns_
        self.col_isx = cp >= nu
        self.col_stage = c // ns_ + self.col_isx
        self.col_pos = np.where(self.col_isx, cp - nu, cp)
        ndyn = N * nx
        self.ndyn = ndyn
        if m < ndyn:
            raise _unsupported("fewer rows than dynamics rows")
        ar, ac = _coo(A)
        # ---- dynamics entries
        dmask = ar < ndyn
        dk = np.flatnonzero(dmask)
        dr, dc = ar[dk], ac[dk]
        if np.any(dc >= nz):
            raise _unsupported("slack variable in a dynamics row")
        t, i = np.divmod(dr, nx)
        st, isx, pos = self.col_stage[dc], self.col_isx[dc], self.col_pos[dc]
        ident = (st == t + 1) & isx
        if np.any(ident & (pos != i)):
            raise _unsupported("dynamics row with a non-identity dx_{t+1} block")
        if np.count_nonzero(ident) != ndyn:
            raise _unsupported("dynamics row without its dx_{t+1} entry")
        if np.any(~ident & (st != t)):
            raise _unsupported("dynamics row beyond stages t, t+1")
        self._ident_k = dk[ident]
        # ---- other rows
        okk = np.flatnonzero(~dmask)
        orr, occ = ar[okk], ac[okk]
        is_sl = occ >= nz
        nstage_r = np.bincount(orr[~is_sl], minlength=m)
        nslack_r = np.bincount(orr[is_sl], minlength=m)
        if np.any(nslack_r > 1):
            raise _unsupported("row with more than one slack variable")
        # slack entries: row, slack index, data index
        sr, sj, sk = orr[is_sl], occ[is_sl] - nz, okk[is_sl]
        # sign rows: one slack entry, no stage entry, [0, inf), last such row per slack
        cand = (nstage_r[sr] == 0) & (l[sr] == 0) & np.isposinf(u[sr])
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
        # ---- plain rows: box or general
        plain = np.ones(m, bool)
        plain[:ndyn] = False
        plain[is_sign] = False
        plain[sfr] = False
        empty = plain & (nstage_r == 0)
        self.empty_rows = np.flatnonzero(empty)
        plain &= ~empty
        single = plain & (nstage_r == 1)
        # the stage entry of each single-entry row
        st_mask = ~is_sl
        er, ec, ek = orr[st_mask], occ[st_mask], okk[st_mask]
        sel = single[er]
        br, bc, bk = er[sel], ec[sel], ek[sel]
        # first box per variable stays a box, later ones become general rows
        o = np.lexsort((br, bc))
        br, bc, bk = br[o], bc[o], bk[o]
        firstvar = np.ones(br.size, bool)
        firstvar[1:] = bc[1:] != bc[:-1]
        self.box_row, self.box_col, self.box_k = br[firstvar], bc[firstvar], bk[firstvar]
        is_box = np.zeros(m, bool)
        is_box[self.box_row] = True
        general = plain & ~is_box
        # ---- HPIPM general rows: plain general rows and soft representatives
        grow = np.concatenate([np.flatnonzero(general), rep])  # OSQP row of each hrow
        hsoft = np.concatenate([np.full(np.count_nonzero(general), -1), np.arange(nsl)])
        hid = np.full(m, -1, dtype=np.int64)
        hid[grow] = np.arange(grow.size)
        gsel = hid[er] >= 0
        gh, gc, gk = hid[er[gsel]], ec[gsel], ek[gsel]
        gst = self.col_stage[gc]
        kmax = np.full(grow.size, -1, dtype=np.int64)
        np.maximum.at(kmax, gh, gst)
        kmin = np.full(grow.size, N + 1, dtype=np.int64)
        np.minimum.at(kmin, gh, gst)
        # soft rows with no stage entry (e.g. a state bound at t = 0): stage 0, zero row
        kmax[kmax < 0] = 0
        kmin[kmin > N] = 0
        if np.any(kmax - kmin > 1):
            raise _unsupported("a row spans more than two consecutive stages")
        # ---- soft pairs must share their stage part
        if np.any(two):
            self._check_pairs(A, rep[two], other[two], er, ec, ek)
        # ---- state augmentation for rows coupling stages k-1 and k
        coup = (gst == kmax[gh] - 1)
        cpl_stage, cpl_col = kmax[gh[coup]], gc[coup]
        key = np.unique(cpl_stage * nz + cpl_col)
        aug_stage, aug_col = key // nz, key % nz
        nw = np.bincount(aug_stage, minlength=N + 1)
        aug_first = np.zeros(N + 2, dtype=np.int64)
        np.cumsum(nw, out=aug_first[1:])
        aug_slot = np.arange(key.size) - aug_first[aug_stage]
        # ---- stage sizes
        nxk = np.full(N + 1, nx, dtype=np.int64)
        nxk[0] = 0
        nxk += nw
        nuk = np.full(N + 1, nu, dtype=np.int64)
        nuk[N] = 0
        bst = self.col_stage[self.box_col]
        bisx = self.col_isx[self.box_col]
        nbu = np.bincount(bst[~bisx], minlength=N + 1)
        nbx = np.bincount(bst[bisx], minlength=N + 1)
        ngk = np.bincount(kmax, minlength=N + 1)
        nsk = np.bincount(kmax[hsoft >= 0], minlength=N + 1)
        self.dims = OcpDims(nxk, nuk, nbx, nbu, ngk, nsk)
        self.nw = nw
        self._nxk, self._nuk = nxk, nuk
        nxk1 = np.append(nxk[1:], 0)
        # offsets of each stage's block in the flat buffers (same as OcpQP's)
        def offs(sizes: np.ndarray) -> np.ndarray:
            o = np.zeros(sizes.size, dtype=np.int64)
            np.cumsum(sizes[:-1], out=o[1:])
            return o
        oA, oB, ob = offs(nxk1 * nxk), offs(nxk1 * nuk), offs(nxk1)
        oQ, oS, oR = offs(nxk * nxk), offs(nuk * nxk), offs(nuk * nuk)
        oq, orr_ = offs(nxk), offs(nuk)
        ogC, ogD, og = offs(ngk * nxk), offs(ngk * nuk), offs(ngk)
        onbu, onbx = offs(nbu), offs(nbx)
        ons, oidx = offs(nsk), offs(nbu + nbx + ngk)
        self._ob, self._oq, self._or, self._og = ob, oq, orr_, og
        # ---- dynamics values: A_t[i, pos] = -a, B_t[i, pos] = -a
        ja = np.flatnonzero(isx & ~ident)  # entries of A_t (ja) and of B_t (jb)
        jb = np.flatnonzero(~isx)
        tA, tB = t[ja], t[jb]
        self.dynA_dst = oA[tA] + pos[ja] * nxk1[tA] + i[ja]
        self.dynA_k = dk[ja]
        self.dynB_dst = oB[tB] + pos[jb] * nxk1[tB] + i[jb]
        self.dynB_k = dk[jb]
        # augmentation: w_k[slot] = (stage k-1 variable) -> unit entries in A_{k-1}/B_{k-1}
        ws, wc, wsl = aug_stage, aug_col, aug_slot
        wrow = nx + wsl  # row of x_k (stage ws >= 1 so nx base is nx)
        wx = self.col_isx[wc]
        self.augA_dst = oA[ws[wx] - 1] + self.col_pos[wc[wx]] * nxk1[ws[wx] - 1] + wrow[wx]
        self.augB_dst = oB[ws[~wx] - 1] + self.col_pos[wc[~wx]] * nxk1[ws[~wx] - 1] + wrow[~wx]
        # the row index of b per dynamics row
        td, id_ = np.arange(ndyn) // nx, np.arange(ndyn) % nx
        self.b_dst = ob[td] + id_
        # ---- boxes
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
        # ---- general rows, ordered by stage; soft ones numbered within the stage
        ho = np.lexsort((hsoft >= 0, kmax))
        hrank = np.empty(grow.size, dtype=np.int64)
        hrank[ho] = np.arange(grow.size) - np.searchsorted(kmax[ho], kmax[ho])
        self.g_row, self.g_stage, self.g_rank, self.g_soft = grow, kmax, hrank, hsoft
        self.g_dst = og[kmax] + hrank
        # entries: stage k (C or D) or stage k-1 through w
        gk_stage = kmax[gh]
        same = gst == gk_stage
        gx = self.col_isx[gc]
        cx = same & gx
        cu = same & ~gx
        self.gC_dst = ogC[gk_stage[cx]] + self.col_pos[gc[cx]] * ngk[gk_stage[cx]] + hrank[gh[cx]]
        self.gC_k = gk[cx]
        self.gD_dst = ogD[gk_stage[cu]] + self.col_pos[gc[cu]] * ngk[gk_stage[cu]] + hrank[gh[cu]]
        self.gD_k = gk[cu]
        slot = aug_slot[np.searchsorted(key, gk_stage[coup] * nz + gc[coup])]
        self.gW_dst = (ogC[gk_stage[coup]] + (nx + slot) * ngk[gk_stage[coup]]
                       + hrank[gh[coup]])
        self.gW_k = gk[coup]
        # soft: slack index within the stage, idxs_rev and the Z/z targets
        sidx = np.flatnonzero(hsoft >= 0)
        sj_ = hsoft[sidx]
        s_stage = kmax[sidx]
        s_rank = hrank[sidx] - (ngk[s_stage] - nsk[s_stage])  # soft rows sort last
        self.s_slack = sj_
        self.s_dst = ons[s_stage] + s_rank
        self.s_idxrev = oidx[s_stage] + nbu[s_stage] + nbx[s_stage] + hrank[sidx]
        self.s_rank = s_rank
        self.g_lam = og[kmax] + hrank  # lam_lg / lam_ug index
        # ---- cost entries
        pr, pc = _coo(P)
        pk = np.arange(pr.size)
        if np.any(pr > pc):
            raise _unsupported("P is not upper triangular")
        psl = (pr >= nz) | (pc >= nz)
        if np.any(psl & (pr != pc)):
            raise _unsupported("slack variable coupled in the cost")
        self.Psl_k, self.Psl_j = pk[psl], pr[psl] - nz
        pr, pc, pk = pr[~psl], pc[~psl], pk[~psl]
        ps_r, ps_c = self.col_stage[pr], self.col_stage[pc]
        if np.any(ps_r != ps_c):
            raise _unsupported("cost couples different stages")
        kq = ps_r
        xr, xc = self.col_isx[pr], self.col_isx[pc]
        posr, posc = self.col_pos[pr], self.col_pos[pc]
        nxq, nuq = nxk[kq], nuk[kq]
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
        self.qx_dst = oq[self.col_stage[cx_]] + self.col_pos[cx_]
        self.qx_src = cz[cx_]
        self.qu_dst = orr_[self.col_stage[~cx_]] + self.col_pos[~cx_]
        self.qu_src = cz[~cx_]
        self.nsl = nsl
        self._mask_stages_all: np.ndarray | None = None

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
        ocp.A[self.dynA_dst] = -ad[self.dynA_k]
        ocp.B[self.dynB_dst] = -ad[self.dynB_k]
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
