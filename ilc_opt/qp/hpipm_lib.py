"""ctypes binding of HPIPM's OCP QP interior-point solver (the library shipped in the casadi wheel).

HPIPM solves the optimal-control QP over stages ``k = 0..N`` with variables ``(u_k, x_k)``::

    min  sum_k 1/2 [u;x]' [R S; S' Q] [u;x] + r'u + q'x + 1/2 Zl ls^2 + zl'ls + 1/2 Zu us^2 + zu'us
    s.t. x_{k+1} = A_k x_k + B_k u_k + b_k,
         lbu <= u[idxbu] <= ubu,  lbx <= x[idxbx] <= ubx,  lg - ls <= D u + C x <= ug + us,
         ls, us >= 0 on the softened rows,

with per-stage sizes ``nx, nu, nbx, nbu, ng, ns`` (``nx_0 = 0`` is allowed). Its C API is
opaque-struct plus caller-provided memory (``*_strsize``/``*_memsize`` then ``*_create``),
so nothing is compiled at install time: :func:`load` opens ``libhpipm.so`` from the
installed casadi package and :class:`OcpQP` owns the structs and their memory.

Matrices are passed column-major through ``d_ocp_qp_set_all`` (one call for all stages,
pointer arrays into flat NumPy buffers); bounds that are infinite are switched off with
HPIPM's constraint masks (``d_ocp_qp_set_lb_mask`` ...). The argument conventions are those
of HPIPM's public headers since the August-2025 API (``set_all`` with ``idxs_rev``);
:func:`load` checks for the symbols it relies on.
"""

from __future__ import annotations

import ctypes
import importlib.util
import os
from functools import lru_cache

import numpy as np

from ..errors import SolverError
from .ocp_data import OcpBuffers, OcpDims

__all__ = ["HPIPM_STATUS", "HpipmLibrary", "OcpQP", "hpipm_available", "load"]

#: HPIPM's ``enum hpipm_status``
HPIPM_STATUS = {0: "success", 1: "max_iter", 2: "min_step", 3: "nan_sol", 4: "incons_eq"}
#: HPIPM's ``enum hpipm_mode``
MODES = {"speed_abs": 0, "speed": 1, "balance": 2, "robust": 3}

_vp = ctypes.c_void_p
_i = ctypes.c_int
_sz = ctypes.c_size_t
_REQUIRED = (
    "d_ocp_qp_dim_strsize", "d_ocp_qp_dim_memsize", "d_ocp_qp_dim_create",
    "d_ocp_qp_dim_set_all", "d_ocp_qp_strsize", "d_ocp_qp_memsize", "d_ocp_qp_create",
    "d_ocp_qp_set_all", "d_ocp_qp_set_lb_mask", "d_ocp_qp_set_ub_mask",
    "d_ocp_qp_set_lg_mask", "d_ocp_qp_set_ug_mask", "d_ocp_qp_set_idxs_rev",
    "d_ocp_qp_sol_strsize", "d_ocp_qp_sol_memsize", "d_ocp_qp_sol_create",
    "d_ocp_qp_sol_get_all", "d_ocp_qp_ipm_arg_strsize", "d_ocp_qp_ipm_arg_memsize",
    "d_ocp_qp_ipm_arg_create", "d_ocp_qp_ipm_arg_set_default", "d_ocp_qp_ipm_arg_set",
    "d_ocp_qp_ipm_ws_strsize", "d_ocp_qp_ipm_ws_memsize", "d_ocp_qp_ipm_ws_create",
    "d_ocp_qp_ipm_solve", "d_ocp_qp_ipm_get_status", "d_ocp_qp_ipm_get_iter",
    "d_ocp_qp_ipm_get_max_res_stat", "d_ocp_qp_ipm_get_max_res_eq",
    "d_ocp_qp_ipm_get_max_res_ineq", "d_ocp_qp_ipm_get_max_res_comp",
)
# symbols removed by the API change this binding follows (their presence means an older,
# incompatible d_ocp_qp_set_all)
_OLD_API = ("d_ocp_qp_dim_set_nsbx",)


def _library_dir() -> str:
    spec = importlib.util.find_spec("casadi")
    if spec is None or not spec.submodule_search_locations:
        raise SolverError("HPIPM: the casadi package (which ships libhpipm.so) is not installed",
                          solver="hpipm")
    return list(spec.submodule_search_locations)[0]


class HpipmLibrary:
    """The loaded ``libhpipm.so`` with the prototypes of the functions used here."""

    def __init__(self, path: str) -> None:
        d = os.path.dirname(path)
        # libhpipm links against libblasfeo; load it globally first so the loader finds it
        blasfeo = os.path.join(d, "libblasfeo.so")
        if os.path.exists(blasfeo):
            ctypes.CDLL(blasfeo, mode=ctypes.RTLD_GLOBAL)
        self.path = path
        self.lib = lib = ctypes.CDLL(path)
        missing = [s for s in _REQUIRED if not hasattr(lib, s)]
        if missing:
            raise SolverError(f"HPIPM library {path} lacks {missing[:3]}... (unsupported version)",
                              solver="hpipm")
        if any(hasattr(lib, s) for s in _OLD_API):
            raise SolverError(f"HPIPM library {path} has the pre-2025 API (unsupported version)",
                              solver="hpipm")
        for name in ("d_ocp_qp_dim_strsize", "d_ocp_qp_strsize", "d_ocp_qp_sol_strsize",
                     "d_ocp_qp_ipm_arg_strsize", "d_ocp_qp_ipm_ws_strsize"):
            getattr(lib, name).restype = _sz
            getattr(lib, name).argtypes = []
        lib.d_ocp_qp_dim_memsize.restype = _sz
        lib.d_ocp_qp_dim_memsize.argtypes = [_i]
        for name in ("d_ocp_qp_memsize", "d_ocp_qp_sol_memsize", "d_ocp_qp_ipm_arg_memsize"):
            getattr(lib, name).restype = _sz
            getattr(lib, name).argtypes = [_vp]
        lib.d_ocp_qp_ipm_ws_memsize.restype = _sz
        lib.d_ocp_qp_ipm_ws_memsize.argtypes = [_vp, _vp]
        lib.d_ocp_qp_dim_create.argtypes = [_i, _vp, _vp]
        lib.d_ocp_qp_dim_set_all.argtypes = [_vp] * 7
        for name in ("d_ocp_qp_create", "d_ocp_qp_sol_create", "d_ocp_qp_ipm_arg_create"):
            getattr(lib, name).argtypes = [_vp, _vp, _vp]
        lib.d_ocp_qp_ipm_ws_create.argtypes = [_vp, _vp, _vp, _vp]
        lib.d_ocp_qp_set_all.argtypes = [_vp] * 27
        for name in ("d_ocp_qp_set_lb_mask", "d_ocp_qp_set_ub_mask", "d_ocp_qp_set_lg_mask",
                     "d_ocp_qp_set_ug_mask", "d_ocp_qp_set_idxs_rev"):
            getattr(lib, name).argtypes = [_i, _vp, _vp]
        lib.d_ocp_qp_sol_get_all.argtypes = [_vp] * 12
        lib.d_ocp_qp_ipm_arg_set_default.argtypes = [_i, _vp]
        lib.d_ocp_qp_ipm_arg_set.argtypes = [ctypes.c_char_p, _vp, _vp]
        lib.d_ocp_qp_ipm_solve.argtypes = [_vp, _vp, _vp, _vp]
        for name in ("d_ocp_qp_ipm_get_status", "d_ocp_qp_ipm_get_iter",
                     "d_ocp_qp_ipm_get_max_res_stat", "d_ocp_qp_ipm_get_max_res_eq",
                     "d_ocp_qp_ipm_get_max_res_ineq", "d_ocp_qp_ipm_get_max_res_comp"):
            getattr(lib, name).argtypes = [_vp, _vp]


@lru_cache(maxsize=1)
def load() -> HpipmLibrary:
    """Open HPIPM from the installed casadi package (cached); SolverError if absent."""
    d = _library_dir()
    path = os.path.join(d, "libhpipm.so")
    if not os.path.exists(path):
        raise SolverError(f"HPIPM: {path} not found (this casadi build does not ship HPIPM)",
                          solver="hpipm")
    try:
        return HpipmLibrary(path)
    except OSError as exc:
        raise SolverError(f"HPIPM: cannot load {path}: {exc}", solver="hpipm") from None


def hpipm_available() -> bool:
    """Whether HPIPM loads (never raises)."""
    try:
        load()
    except SolverError:
        return False
    return True


class _Mem:
    """A 64-byte aligned block of ``nbytes`` owned by a NumPy array."""

    def __init__(self, nbytes: int) -> None:
        self.buf = np.zeros(int(nbytes) + 128, dtype=np.uint8)
        base = self.buf.ctypes.data
        self.ptr = base + (-base) % 64


def _ptrs(buf: np.ndarray, offsets: np.ndarray) -> np.ndarray:
    """Array of C pointers ``&buf[offsets[k]]`` (as uint64), for HPIPM's ``double **``."""
    return (buf.ctypes.data + offsets.astype(np.uint64) * buf.itemsize).astype(np.uint64)


class OcpQP(OcpBuffers):
    """HPIPM's dim, qp, sol, ipm_arg and ipm_ws structs for fixed stage sizes, beside the
    flat buffers of :class:`~ilc_opt.qp.ocp_data.OcpBuffers` (fill them, then
    :meth:`load_data` and :meth:`solve`)."""

    def __init__(self, dims: OcpDims, mode: str = "balance") -> None:
        super().__init__(dims)
        self.h = h = load()
        lib = h.lib
        N = dims.N
        ints = dims.as_int32()
        self._ints = ints
        self._dim_s = _Mem(lib.d_ocp_qp_dim_strsize())
        self._dim_m = _Mem(lib.d_ocp_qp_dim_memsize(N))
        self.dim = self._dim_s.ptr
        lib.d_ocp_qp_dim_create(N, self.dim, self._dim_m.ptr)
        lib.d_ocp_qp_dim_set_all(*(ints[f].ctypes.data for f in
                                   ("nx", "nu", "nbx", "nbu", "ng", "ns")), self.dim)
        self._qp_s = _Mem(lib.d_ocp_qp_strsize())
        self._qp_m = _Mem(lib.d_ocp_qp_memsize(self.dim))
        self.qp = self._qp_s.ptr
        lib.d_ocp_qp_create(self.dim, self.qp, self._qp_m.ptr)
        self._sol_s = _Mem(lib.d_ocp_qp_sol_strsize())
        self._sol_m = _Mem(lib.d_ocp_qp_sol_memsize(self.dim))
        self.sol = self._sol_s.ptr
        lib.d_ocp_qp_sol_create(self.dim, self.sol, self._sol_m.ptr)
        self._arg_s = _Mem(lib.d_ocp_qp_ipm_arg_strsize())
        self._arg_m = _Mem(lib.d_ocp_qp_ipm_arg_memsize(self.dim))
        self.arg = self._arg_s.ptr
        lib.d_ocp_qp_ipm_arg_create(self.dim, self.arg, self._arg_m.ptr)
        if mode not in MODES:
            raise SolverError(f"HPIPM: unknown mode {mode!r}; choose from {sorted(MODES)}",
                              solver="hpipm")
        lib.d_ocp_qp_ipm_arg_set_default(MODES[mode], self.arg)
        self._ws_s: _Mem | None = None
        self._p = {f: _ptrs(b, self.off[f]) for f, b in self.buf.items()}

    def set_arg(self, reset_workspace: bool = True, **values: float | int) -> None:
        """Set IPM arguments by HPIPM's field names (``iter_max``, ``tol_stat``, ``tol_eq``,
        ``tol_ineq``, ``tol_comp``, ``mu0``, ``reg_prim``, ``warm_start``, ``pred_corr``,
        ...); integers for the integer fields. The workspace is rebuilt at the next solve
        unless ``reset_workspace`` is False (allowed for tolerances and ``mu0``)."""
        ints = {"iter_max", "warm_start", "pred_corr", "cond_pred_corr", "ric_alg",
                "comp_dual_sol_eq", "comp_res_exit", "comp_res_pred", "split_step",
                "var_init_scheme", "t_lam_min", "t0_init", "update_fact_exit", "abs_form"}
        for k, v in values.items():
            c = ctypes.c_int(int(v)) if k in ints else ctypes.c_double(float(v))
            self.h.lib.d_ocp_qp_ipm_arg_set(k.encode(), ctypes.byref(c), self.arg)
        if reset_workspace:
            self._ws_s = None  # the workspace depends on some arguments

    def load_data(self, mask_stages: np.ndarray | None = None) -> None:
        """Copy all buffers into HPIPM's qp struct; masks only for ``mask_stages``."""
        lib, p = self.h.lib, self._p
        args: list[int | None] = [p[f].ctypes.data for f in (
            "A", "B", "b", "Q", "S", "R", "q", "r", "idxbx", "lbx", "ubx", "idxbu", "lbu",
            "ubu", "C", "D", "lg", "ug", "Zl", "Zu", "zl", "zu")]
        args += [None, p["idxs_rev"].ctypes.data, p["lls"].ctypes.data, p["lus"].ctypes.data,
                 self.qp]
        lib.d_ocp_qp_set_all(*args)
        if mask_stages is not None:
            for k in np.asarray(mask_stages, dtype=np.int64).tolist():
                lib.d_ocp_qp_set_lb_mask(k, int(p["m_lb"][k]), self.qp)
                lib.d_ocp_qp_set_ub_mask(k, int(p["m_ub"][k]), self.qp)
                lib.d_ocp_qp_set_lg_mask(k, int(p["m_lg"][k]), self.qp)
                lib.d_ocp_qp_set_ug_mask(k, int(p["m_ug"][k]), self.qp)

    def solve(self) -> tuple[int, int, dict[str, float]]:
        """Run the IPM; return (status code, iterations, max residuals stat/eq/ineq/comp),
        and unpack the solution into the ``u``, ``x``, ``sl``, ``su``, ``pi``, ``lam_*``
        buffers."""
        lib = self.h.lib
        if self._ws_s is None:
            self._ws_s = _Mem(lib.d_ocp_qp_ipm_ws_strsize())
            self._ws_m = _Mem(lib.d_ocp_qp_ipm_ws_memsize(self.dim, self.arg))
            lib.d_ocp_qp_ipm_ws_create(self.dim, self.arg, self._ws_s.ptr, self._ws_m.ptr)
        ws = self._ws_s.ptr
        lib.d_ocp_qp_ipm_solve(self.qp, self.sol, self.arg, ws)
        st, it = ctypes.c_int(0), ctypes.c_int(0)
        lib.d_ocp_qp_ipm_get_status(ws, ctypes.byref(st))
        lib.d_ocp_qp_ipm_get_iter(ws, ctypes.byref(it))
        res = {}
        for k in ("stat", "eq", "ineq", "comp"):
            v = ctypes.c_double(0.0)
            getattr(lib, f"d_ocp_qp_ipm_get_max_res_{k}")(ws, ctypes.byref(v))
            res[k] = float(v.value)
        p = self._p
        lib.d_ocp_qp_sol_get_all(self.sol, *(p[f].ctypes.data for f in (
            "u", "x", "sl", "su", "pi", "lam_lb", "lam_ub", "lam_lg", "lam_ug", "lam_ls",
            "lam_us")))
        return int(st.value), int(it.value), res
