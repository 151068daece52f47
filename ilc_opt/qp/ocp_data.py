"""The optimal-control QP in flat stage buffers, as HPIPM and :mod:`~ilc_opt.qp.riccati_ipm`
read it.

Stages ``k = 0..N`` have variables ``(u_k, x_k)`` with per-stage sizes ``nx, nu, nbx, nbu,
ng, ns`` (``nx_0 = 0`` and ``nu_N = 0`` are allowed)::

    min  sum_k 1/2 [u;x]' [R S; S' Q] [u;x] + r'u + q'x + 1/2 Zl ls^2 + zl'ls + 1/2 Zu us^2 + zu'us
    s.t. x_{k+1} = A_k x_k + B_k u_k + b_k,
         lbu <= u[idxbu] <= ubu,  lbx <= x[idxbx] <= ubx,  lg - ls <= D u + C x <= ug + us,
         ls >= lls, us >= lus on the softened rows.

:class:`OcpBuffers` holds one flat column-major NumPy buffer per field, stages one after
the other; a bound whose mask entry is 0 does not exist (its value is ignored).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["OcpBuffers", "OcpDims"]


@dataclass(frozen=True)
class OcpDims:
    """Per-stage sizes (arrays of length N + 1)."""

    nx: np.ndarray
    nu: np.ndarray
    nbx: np.ndarray
    nbu: np.ndarray
    ng: np.ndarray
    ns: np.ndarray

    @property
    def N(self) -> int:
        return self.nx.size - 1

    def as_int32(self) -> dict[str, np.ndarray]:
        """The six size arrays as contiguous int32 (what the C solvers read)."""
        return {f: np.ascontiguousarray(getattr(self, f), dtype=np.int32)
                for f in ("nx", "nu", "nbx", "nbu", "ng", "ns")}


def _offsets(sizes: np.ndarray) -> tuple[np.ndarray, int]:
    off = np.zeros(sizes.size, dtype=np.int64)
    np.cumsum(sizes[:-1], out=off[1:])
    return off, int(sizes.sum())


class OcpBuffers:
    """Flat column-major NumPy buffers of every field of the OCP QP for fixed stage sizes.

    Buffers (attribute: per-stage shape, column-major): ``A`` (nx_{k+1}, nx_k), ``B``
    (nx_{k+1}, nu_k), ``b`` (nx_{k+1}) for k < N; ``Q`` (nx, nx), ``S`` (nu, nx), ``R``
    (nu, nu), ``q`` (nx), ``r`` (nu), ``idxbx``/``lbx``/``ubx`` (nbx), ``idxbu``/``lbu``/
    ``ubu`` (nbu), ``C`` (ng, nx), ``D`` (ng, nu), ``lg``/``ug`` (ng), ``Zl``/``Zu``/``zl``/
    ``zu``/``lls``/``lus`` (ns), ``idxs_rev`` (nbu + nbx + ng, -1 or the slack index);
    the masks ``m_lb``/``m_ub`` (nbu + nbx, inputs first) and ``m_lg``/``m_ug`` (ng); the
    solution ``u``, ``x``, ``sl``, ``su``, ``pi`` (nx_{k+1}), ``lam_lb``/``lam_ub`` (nbu +
    nbx), ``lam_lg``/``lam_ug`` (ng), ``lam_ls``/``lam_us`` (ns). Offsets of stage k in
    buffer F are ``off[F][k]``.
    """

    def __init__(self, dims: OcpDims) -> None:
        self.dims = dims
        ints = dims.as_int32()
        nx, nu = ints["nx"].astype(np.int64), ints["nu"].astype(np.int64)
        nbx, nbu = ints["nbx"].astype(np.int64), ints["nbu"].astype(np.int64)
        ng, ns = ints["ng"].astype(np.int64), ints["ns"].astype(np.int64)
        nx1 = np.append(nx[1:], 0)
        sizes = {
            "A": nx1 * nx, "B": nx1 * nu, "b": nx1, "Q": nx * nx, "S": nu * nx, "R": nu * nu,
            "q": nx, "r": nu, "lbx": nbx, "ubx": nbx, "lbu": nbu, "ubu": nbu,
            "C": ng * nx, "D": ng * nu, "lg": ng, "ug": ng, "Zl": ns, "Zu": ns, "zl": ns,
            "zu": ns, "lls": ns, "lus": ns,
            # solution buffers
            "u": nu, "x": nx, "sl": ns, "su": ns, "pi": nx1, "lam_lb": nbx + nbu,
            "lam_ub": nbx + nbu, "lam_lg": ng, "lam_ug": ng, "lam_ls": ns, "lam_us": ns,
            # masks (1 = bound active)
            "m_lb": nbu + nbx, "m_ub": nbu + nbx, "m_lg": ng, "m_ug": ng,
        }
        isizes = {"idxbx": nbx, "idxbu": nbu, "idxs_rev": nbu + nbx + ng}
        self.off: dict[str, np.ndarray] = {}
        self.buf: dict[str, np.ndarray] = {}
        for f, s in sizes.items():
            self.off[f], tot = _offsets(s)
            self.buf[f] = np.zeros(max(tot, 1))
        for f, s in isizes.items():
            self.off[f], tot = _offsets(s)
            self.buf[f] = np.full(max(tot, 1), -1 if f == "idxs_rev" else 0, dtype=np.int32)
        for f in ("m_lb", "m_ub", "m_lg", "m_ug"):
            self.buf[f][:] = 1.0

    def __getattr__(self, name: str) -> np.ndarray:
        buf = self.__dict__.get("buf")
        if buf is not None and name in buf:
            return buf[name]
        raise AttributeError(name)

    def load_data(self, mask_stages: np.ndarray | None = None) -> None:
        """Hand the buffers to the solver; a solver that reads them in place has nothing to
        do (HPIPM's :class:`~ilc_opt.qp.hpipm_lib.OcpQP` copies them into its structs)."""
