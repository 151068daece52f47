"""A Riccati-based primal-dual interior point for the optimal-control QP, compiled once.

The QP is that of :mod:`ilc_opt.qp.ocp_data` (HPIPM's form: stage-wise cost, dynamics,
boxes, general rows ``lg - ls <= D u + C x <= ug + us``, slacks ``ls >= lls``, ``us >= lus``
with cost ``1/2 Zl ls^2 + zl ls`` and likewise upper). Every existing side of a row is an
inequality ``t = g(v) - lg + ls >= 0`` (lower) or ``t = ug - g(v) + us >= 0`` (upper) with a
multiplier ``lambda >= 0``; the Lagrangian is
``f(v, s) + sum_k pi_k'(A_k x_k + B_k u_k + b_k - x_{k+1}) - sum lambda t``.

Each iteration (Mehrotra's predictor-corrector) solves the Newton system of the perturbed
KKT conditions ``lambda_i t_i = sigma mu`` twice with one factorisation:

* eliminating ``t``, ``lambda`` and the slacks row by row leaves an equality-constrained QP
  in ``(du, dx)`` with stage Hessian ``H_k + sum_i d_i g_i g_i'``, ``d_i = lambda_i / t_i``
  (a softened side: ``d (1 - d / W)``, ``W = Z + d + d_s``) and dynamics right-hand side
  the dynamics residual;
* that QP is solved by the backward Riccati recursion ``M = H + [B A]' P_{k+1} [B A]``,
  ``M_uu = L L'``, ``G = M_xu L'^-1``, ``P_k = M_xx - G G'``, ``p_k = w_x - G L^-1 w_u``
  and the forward pass ``du = -L'^-1 (G' dx + L^-1 w_u)``, ``dx+ = A dx + B du + r_dyn``,
  ``dpi = P_{k+1} dx+ + p_{k+1}``: ``O(N (nx + nu)^3)`` flops, the cost of one NOILC sweep;
* the predictor (``sigma = 0``) gives the centring ``sigma = (mu_aff / mu)^3``; the
  corrector adds the second-order term ``dt_aff dlambda_aff`` and aims at
  ``max(sigma mu, tol_comp / 10)`` (lower targets only inflate the weights); both primal
  and dual variables take the same step ``max(tau, 1 - mu) alpha_max`` (a fraction of the
  largest step that keeps ``t, lambda > 0``);
* a hard row with ``lg = ug`` is an equality with a free multiplier ``nu``, not two
  opposite inequalities (whose slacks would be driven to 0 together and their weights to
  infinity: on the bench QP's docking rows the factorisation broke down at ``d ~ 1e26``).
  Its Newton row is regularised, ``g'dv - delta dnu = -(g - lg)``, i.e. weight
  ``1 / delta`` in the stage Hessian; the fixed point is the exact solution (``delta``
  1e-9 left the stationarity residual of a bench QP stuck at 1e-8, 1e-8 to 1e-6 took the
  same iterations as HPIPM);
* below ``mu = refine_below`` a corrector step whose Newton residual ``r + J step``
  exceeds the smallest tolerance is improved by up to ``refine`` rounds of iterative
  refinement (solve ``J e = -(r + J step)`` with the same factor), each kept only if it
  lowers that residual: where the weights ``d_i`` reach 1e12-1e15 the factor is spoilt by
  rounding and an unrefined step can stall the iteration.

The stage factor is square-root: ``M = [L 0; G Lx]`` is the Cholesky factor of the whole
stage matrix, ``Lx Lx' = P_k``, and the next stage forms ``[B A]' P [B A]`` as ``W'W`` with
``W = Lx' [B A]``, which stays positive semi-definite in floating point.

It starts cold at ``u = x = 0``, ``pi = 0``, ``t = max(slack, thr)``, ``lambda = mu0 / t``
(a soft row's slack bound: ``lambda = max(z, mu0)``, the exact-penalty weight its multiplier
converges to wherever the row is met, ``t = max(mu0 / lambda, thr)``) and stops when the
stationarity, dynamics and inequality residuals (infinity norms) and the largest
``lambda_i t_i`` are below their tolerances; at the iteration cap, at a step
below ``alpha_min`` (a stalled or infeasible QP), on a non-finite iterate, or when an
input block ``M_uu`` is not positive definite (stage reported), it returns that status.
On an infeasible QP the multipliers have grown along a Farkas direction by then: the
solver front end (:class:`~ilc_opt.qp.solvers.QPSolver`) reads the certificate from them
and stops the chain; otherwise it falls back.

Solving on a guessed active set (:meth:`RiccatiIpm.solve_on`): trial after trial the QP
of an ILC update changes little, and so does the set of rows that bind. With the sides
active at the last solution (:meth:`RiccatiIpm.active_set`) held as equalities (a soft
row's slack at its bound, or free where it was free: its penalty then a function of the
row's value) and every other row left out, the QP is equality-constrained: one
factorisation of the same Riccati form (regularised equality rows, as above) and one to
three substitutions. If that solution meets every left-out row and every active side's
and slack bound's multiplier is ``>= 0``, it satisfies the KKT conditions of the whole QP
and is its optimum (the QP is convex); otherwise (status 5) the interior point solves it.
A guess whose rows fail by more than 1e-5 after the first step is refused there, so a
wrong guess costs about one interior-point iteration. A refused guess can be corrected
row by row and solved again (``rounds``; an active-set step changing every failing row
at once: it need not converge, and only the check decides). Rows whose multipliers are not
unique (dependent active rows) can make a right guess look wrong: the interior point
then solves it. Here a state pivot below 1e-13 of its diagonal counts as zero (it is
rounding; taken as real it stalled the substitutions on the bench QP's docking rows),
in the interior point only a non-positive one.

The C source (``ilc_opt/qp/riccati_ipm.c``, shipped as package data; its implementation
notes are in its header comment) is compiled with the machine's compiler
(``cc -O3 -march=native``, reassociation allowed so dot products vectorise) by
:func:`ilc_opt._codegen.shared_library`, cached on disk by the hash of the source, flags
and CPU, with the most common stage size ``(nx, nu)`` fixed at compile time (one library
per size); it reads and writes the buffers of :class:`~ilc_opt.qp.ocp_data.OcpBuffers` in
place (no copies). Without a compiler, or with ``ILC_OPT_CODEGEN=0``,
:func:`ripm_available` is False and ``solver="auto"`` starts at HPIPM.
"""

from __future__ import annotations

import ctypes
import weakref
from collections.abc import Callable
from functools import lru_cache
from typing import Any

import numpy as np

from .._codegen import NATIVE_FLAGS, c_source, codegen_mode, load_compiled
from ..errors import SolverError
from .ocp_data import OcpBuffers

__all__ = ["RIPM_STATUS", "RiccatiIpm", "ripm_available"]

#: status codes of ``ripm_solve``
RIPM_STATUS = {0: "solved", 1: "max_iter", 2: "min_step", 3: "not_finite",
               4: "factorisation_failed", 5: "guess_not_optimal"}

#: buffer order of the C ``ptrs`` argument (the enum of the C source)
_FIELDS = ("A", "B", "b", "Q", "S", "R", "q", "r", "lbx", "ubx", "lbu", "ubu", "C", "D",
           "lg", "ug", "Zl", "Zu", "zl", "zu", "lls", "lus", "idxbx", "idxbu", "idxs_rev",
           "m_lb", "m_ub", "m_lg", "m_ug", "u", "x", "sl", "su", "pi", "lam_lb", "lam_ub",
           "lam_lg", "lam_ug", "lam_ls", "lam_us")
_vp = ctypes.c_void_p


class _Lib:
    def __init__(self, path: str) -> None:
        lib = ctypes.CDLL(path)
        lib.ripm_create.restype = _vp
        lib.ripm_create.argtypes = [ctypes.c_int, _vp, _vp]
        lib.ripm_free.restype = None
        lib.ripm_free.argtypes = [_vp]
        lib.ripm_solve.restype = ctypes.c_int
        lib.ripm_solve.argtypes = [_vp, ctypes.c_int, _vp, _vp]
        lib.ripm_eqp.restype = ctypes.c_int
        lib.ripm_eqp.argtypes = [_vp, _vp, ctypes.c_int, ctypes.c_int, _vp, _vp]
        lib.ripm_active.restype = None
        lib.ripm_active.argtypes = [_vp, _vp]
        lib.ripm_nptrs.restype = ctypes.c_int
        if lib.ripm_nptrs() != len(_FIELDS):
            raise OSError("riccati_ipm: buffer table out of step with the C source")
        self.create: Callable[..., Any] = lib.ripm_create
        self.free: Callable[..., Any] = lib.ripm_free
        self.solve: Callable[..., int] = lib.ripm_solve
        self.eqp: Callable[..., int] = lib.ripm_eqp
        self.active: Callable[..., None] = lib.ripm_active


def source(nx: int, nu: int) -> str:
    """The C source (``riccati_ipm.c``) with stages of ``nx`` states, ``nu`` inputs and
    ``nx`` next states specialised (``nx = nu = 0``: no specialisation)."""
    return (f"#define NXC {int(nx)}\n#define NUC {int(nu)}\n"
            + c_source("ilc_opt.qp", "riccati_ipm.c"))


@lru_cache(maxsize=8)
def _library(nx: int = 0, nu: int = 0) -> _Lib | None:
    """The library with stages of ``nx`` states and ``nu`` inputs specialised (one build
    per pair and machine, cached on disk)."""
    what = ("the riccati_ipm QP solver "
            + (f"for stages of {nx} state{'s' * (nx != 1)} and {nu} input{'s' * (nu != 1)}"
               if nx or nu else "(any stage size)"))
    return load_compiled("ilc_riccati_ipm", source(nx, nu), _Lib, flags=NATIVE_FLAGS,
                         libs=("-lm",), what=what)


def ripm_available() -> bool:
    """Whether the solver compiles and loads here and compiling is allowed
    (``ILC_OPT_CODEGEN`` not ``0``); never raises."""
    return codegen_mode() != "0" and _library() is not None


def common_stage(nx: np.ndarray, nu: np.ndarray) -> tuple[int, int]:
    """The most frequent ``(nx_k, nu_k)`` among the stages with ``nx_{k+1} = nx_k`` (the
    size the library is specialised for); ``(0, 0)`` when there is none."""
    same = np.flatnonzero((nx[:-1] == nx[1:]) & (nx[:-1] > 0) & (nu[:-1] > 0))
    if same.size == 0:
        return 0, 0
    # one code per pair, in lexicographic order (a tie goes to the smaller pair); a
    # bincount, not np.unique(axis=0), which is slow at N = 8000 (it sorts the rows)
    base = int(nu[same].max()) + 1
    best = int(np.argmax(np.bincount(nx[same].astype(np.int64) * base + nu[same])))
    return best // base, best % base


class RiccatiIpm:
    """The interior point's workspace over one :class:`OcpBuffers` (fixed stage sizes).

    Parameters
    ----------
    ocp : OcpBuffers
        The data and solution buffers; they are read and written in place, so they must
        be refilled in place (never reallocated) between solves.
    specialise : bool
        Use the library compiled for the most common stage size (default); False: the
        generic one (the same arithmetic, run-time sizes everywhere).
    """

    def __init__(self, ocp: OcpBuffers, specialise: bool = True) -> None:
        d = ocp.dims.as_int32()
        lib = _library(*common_stage(d["nx"], d["nu"])) if specialise else _library()
        if lib is None:
            raise SolverError("riccati_ipm: no C compiler (or the build failed); the "
                              "solver is not available", solver="riccati_ipm")
        self._lib, self.ocp = lib, ocp
        self._dims = np.concatenate([d[f] for f in ("nx", "nu", "nbx", "nbu", "ng", "ns")])
        self._ptrs = np.array([ocp.buf[f].ctypes.data for f in _FIELDS], dtype=np.uint64)
        ws = lib.create(ocp.dims.N, self._dims.ctypes.data, self._ptrs.ctypes.data)
        if not ws:
            raise SolverError("riccati_ipm: out of memory for the workspace",
                              solver="riccati_ipm")
        self._ws = ws
        self._finalizer = weakref.finalize(self, lib.free, ws)
        #: rows of all stages in order (boxes on inputs, on states, general rows)
        self.n_rows = int(sum(int(d[f].sum()) for f in ("nbu", "nbx", "ng")))
        #: the active set :meth:`solve_on` tried last
        self.last_guess = np.zeros(self.n_rows, dtype=np.int8)

    def solve(self, *, tol_stat: float, tol_eq: float, tol_ineq: float, tol_comp: float,
              mu0: float = 1e-2, thr: float = 1e-1, tau: float = 0.995,
              alpha_min: float = 1e-12, delta: float = 1e-8, refine: int = 2,
              refine_below: float = 1e-8, iter_max: int = 60) -> tuple[int, int, dict[str, Any]]:
        """Solve from a cold start; return ``(status, iterations, info)`` with the final
        residuals ``res_stat``, ``res_eq``, ``res_ineq``, ``res_comp`` (infinity norms; comp
        is ``max lambda_i t_i``), the last step and, on a failed factorisation, the stage.
        The solution is left in the buffers ``u``, ``x``, ``pi``, ``lam_*``, ``sl``, ``su``."""
        arg = np.array([tol_stat, tol_eq, tol_ineq, tol_comp, mu0, thr, tau, alpha_min,
                        delta, refine, refine_below])
        out = np.zeros(7)
        code = int(self._lib.solve(self._ws, int(iter_max), arg.ctypes.data, out.ctypes.data))
        info: dict[str, Any] = {"res_stat": out[1], "res_eq": out[2], "res_ineq": out[3],
                                "res_comp": out[4], "step": out[5]}
        if code == 4:
            info["stage"] = int(out[6])
        return code, int(out[0]), info

    def active_set(self) -> np.ndarray:
        """The sides active at the last :meth:`solve`'s iterate: per row (stages in
        order; in a stage the input boxes, the state boxes, the general rows) ``-1`` where
        the lower side's multiplier exceeds its ``t``, ``1`` likewise the upper side,
        ``-3`` / ``3`` where in addition the row's slack is free (its ``t`` exceeds its
        bound's multiplier: a soft row missed; a softened equality missed from below /
        above), ``0`` otherwise and on equality rows (always held)."""
        act = np.zeros(self.n_rows, dtype=np.int8)
        self._lib.active(self._ws, act.ctypes.data)
        return act

    def solve_on(self, active: np.ndarray, *, tol_stat: float, tol_eq: float,
                 tol_ineq: float, delta: float = 1e-8, iter_max: int = 20, rounds: int = 0
                 ) -> tuple[int, int, dict[str, Any]]:
        """Solve the QP as if the sides in ``active`` (as :meth:`active_set`) were its
        only inequalities, all of them binding, and check that the result is its optimum.

        The equality-constrained QP (active sides, equality rows and softened equalities
        with their slacks at their bounds; every other row left out) is solved by Newton
        steps with one factorisation (its matrix does not depend on the iterate; the steps
        after the first correct the regularisation ``delta`` of the equality rows and the
        rounding of the factor) until the stationarity, dynamics and equality residuals
        are below their tolerances, at most ``iter_max`` steps (status 1). On the PX4
        closed loop's unconstrained QP (N = 850, 41 states, about half of the state
        pivots zero) the steps gain a factor ~5 each and took 11: at the former cap of 5
        the stationarity was 1.1e-6 against its tolerance 1e-6 (the guess was right), and
        the interior point then stalled at 1e-5 for 60 iterations; a wrong guess is
        refused after its first step whatever the cap. The result is the QP's optimum
        when every left-out side holds (``g >= lg - tol_ineq`` etc.), every active side's
        multiplier and every held slack's multiplier ``>= -tol_stat``: then
        ``(status 0)`` the solution and multipliers are written to the buffers;
        otherwise status 5 and ``info["rows"]`` the number of rows that fail
        (``info["stage"]`` the first one's stage).

        With ``rounds > 0``, a refused guess is corrected row by row up to ``rounds``
        times (an active-set step: a violated side made active, a side with the wrong
        multiplier left out, a held slack with a negative multiplier freed, a free slack
        below its bound held) and solved again; :attr:`last_guess` is the set last tried
        and ``info["corrections"]`` the rounds used.

        Costs one Riccati factorisation per round and ``iterations`` substitutions in
        all, against one factorisation and two substitutions per interior-point
        iteration."""
        act = np.array(active, dtype=np.int8, copy=True)
        if act.shape != (self.n_rows,):
            raise SolverError(f"riccati_ipm: active set of shape {act.shape}, expected "
                              f"({self.n_rows},)", solver="riccati_ipm")
        arg = np.array([tol_stat, tol_eq, tol_ineq, 0.0, 0.0, 0.0, 0.0, 0.0, delta, 0.0, 0.0])
        out = np.zeros(9)
        code = int(self._lib.eqp(self._ws, act.ctypes.data, int(rounds), int(iter_max),
                                 arg.ctypes.data, out.ctypes.data))
        self.last_guess = act
        info: dict[str, Any] = {"res_stat": out[1], "res_eq": out[2], "res_ineq": out[3],
                                "corrections": int(out[8])}
        if code in (4, 5):
            info["stage"] = int(out[6])
        if code == 5:
            info["rows"] = int(out[7])
        return code, int(out[0]), info
