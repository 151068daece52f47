"""The NOILC Riccati sweep in C (``noilc_riccati.c``, package data), compiled with the
machine's compiler.

The same recursion as :func:`ilc_opt.laws.riccati.noilc_riccati` (backward gains, forward
input change, docs/theory/riccati.rst), written as plain C loops over row-major stage
arrays with the dimensions as run-time arguments, so one library serves every model. It
is built by :func:`ilc_opt._codegen.shared_library` (``cc -O3 -march=native``, reassociation
allowed so the row updates vectorise; cached on disk by the hash of the source, flags and
CPU), with the model's sizes fixed at compile time (one library per size; other sizes
take the run-time path of the same library), and called through ctypes on the NumPy
buffers, without copies of the stage arrays. Per stage it forms P A, P B,
Z = C'QC + A'PA, H, G, g, the Cholesky factor H = L L' and [Y y] = L^{-1} [G g]; then

    P_t = Z - Y'Y,   s_t = C'Qe + A's - Y'y

(G'H^{-1}G = Y'Y, so P_t needs only the forward solve); off that chain the back
solve [K k] = L'^{-1} [Y y] gives the gains of the forward pass du = k - K dx,
dx+ = A dx + B du.

Every matrix product is a sum of rows scaled by scalars (row i of P A is
sum_l P_il A_l), accumulated in a local row of fixed length at the compiled sizes and
stored once, and the symmetric Z and P are formed whole. The earlier form accumulated
each product through the work array and updated only the upper triangle of P
(``for j = i..nx``); with those variable bounds and stores the compiler emitted scalar
code. The new loops compile to 256-bit FMAs on register accumulators (12 = 3 vectors),
although the whole Z and P cost about a quarter more multiply-adds, and run the whole
:func:`~ilc_opt.laws.riccati.noilc_riccati` call in well under half the time of the
earlier loops (an order of magnitude below the NumPy sweep). That is still well below
the FMA peak; blocking two rows at a time, explicit unroll pragmas, software prefetch,
and moving P A and Z after the Cholesky factorisation (off the chain P -> P B -> H -> L)
measured no better. The timings: docs/performance.md, "Timings behind the code's
comments".
"""

from __future__ import annotations

import ctypes
from collections.abc import Callable
from functools import lru_cache
from typing import cast

import numpy as np

from .._codegen import NATIVE_FLAGS, c_source, load_compiled

__all__ = ["kernel", "riccati_c", "source"]

_vp = ctypes.c_void_p
_i = ctypes.c_int


@lru_cache(maxsize=4)
def _open(path: str) -> Callable[..., int]:
    fun = ctypes.CDLL(path).ilc_noilc_riccati
    fun.restype = _i
    fun.argtypes = [_i, _i, _i, _i, *([_vp] * 11)]
    return cast("Callable[..., int]", fun)


def source(nx: int = 0, nu: int = 0, ny: int = 0) -> str:
    """The C source with the sizes ``(nx, nu, ny)`` fixed at compile time (0: none)."""
    return (f"#define NXC {int(nx)}\n#define NUC {int(nu)}\n#define NYC {int(ny)}\n"
            + c_source("ilc_opt.laws", "noilc_riccati.c"))


def kernel(nx: int = 0, nu: int = 0, ny: int = 0) -> Callable[..., int] | None:
    """The compiled sweep, specialised for ``(nx, nu, ny)`` (every other size runs too, at
    run-time sizes; one library per size and machine, built on first use, then loaded from
    the disk cache), or None without a working compiler."""
    return load_compiled("ilc_noilc_riccati", source(nx, nu, ny), _open, flags=NATIVE_FLAGS,
                         libs=("-lm",), what="the NOILC Riccati sweep in C "
                         + (f"for nx={nx}, nu={nu}, ny={ny}" if nx or nu or ny else "(any size)"))


def _ptr(a: np.ndarray) -> int:
    return int(a.ctypes.data)


def riccati_c(fun: Callable[..., int], A: np.ndarray, B: np.ndarray, C: np.ndarray,
              D: np.ndarray, Q: np.ndarray, R: np.ndarray, S: np.ndarray | None,
              e: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, int]:
    """Run the compiled sweep ``fun`` on checked time-major arrays (see the C source).

    Returns ``(du, t_bad)``: the input change ``(N, nu)`` and -1, or the first sample at
    which H_t was not positive definite (du is then undefined)."""
    N, nx, nu = B.shape
    ny = C.shape[1]
    arrs = [np.ascontiguousarray(a, dtype=float) for a in (A, B, C, D, Q, R, e, u)]
    Sc = None if S is None else np.ascontiguousarray(S, dtype=float)
    du = np.empty((N, nu))
    work = np.empty(N * nu * (nx + 1) + 3 * nx * nx + nx * nu + ny * (nx + nu + 1)
                    + nu * (nu + nx + 2) + 4 * nx)
    pa = [_ptr(a) for a in arrs]
    t_bad = fun(nx, nu, ny, N, *pa[:6], None if Sc is None else _ptr(Sc), pa[6], pa[7],
                _ptr(du), _ptr(work))
    return du, int(t_bad)
