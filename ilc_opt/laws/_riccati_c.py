"""The NOILC Riccati sweep in C: generated once, compiled with the machine's compiler.

The same recursion as :func:`ilc_opt.laws.riccati.noilc_riccati` (backward gains, forward
input change, docs/theory/riccati.rst), written as plain C loops over row-major stage
arrays with the dimensions as run-time arguments, so one library serves every model. It
is built by :func:`ilc_opt._codegen.shared_library` (``cc -O3 -march=native``, reassociation
allowed so the row updates vectorise; cached on disk by the hash of the source, flags and
CPU), with the model's sizes fixed at compile time (one library per size; other sizes
take the run-time path of the same library), and called through ctypes on the NumPy
buffers, without copies of the stage arrays. Per stage it forms P A, P B, H, G, g, a
Cholesky factorisation of H and the two triangular solves for [K k], then
P = C'QC + A'PA - G'K (its upper triangle, mirrored) and s = C'Qe + A's - G'k; the
forward pass is du = k - K dx, dx+ = A dx + B du.

Measured on the closed-loop quadrotor (nx = 12, nu = ny = 4) at N = 8000, one core of a
shared 2-core Xeon: 24 ms with run-time sizes and ``-O3`` (100-130 ms for the NumPy
sweep); 36 -> 27 ms (median, same process) with the sizes fixed and ``-march=native``.
The recursion is bound by its chain of dependent stages, not by its flops: other flags
(``-O2 -ftree-vectorize``, 512-bit vectors, no unrolling) all gave 22-26 ms.
"""

from __future__ import annotations

import ctypes
from collections.abc import Callable
from functools import lru_cache
from typing import cast

import numpy as np

from .._codegen import NATIVE_FLAGS, load_compiled

__all__ = ["SOURCE", "kernel", "riccati_c", "source"]

SOURCE = r"""
#include <math.h>
#include <stddef.h>
#include <string.h>

#ifndef NXC
#define NXC 0
#define NUC 0
#define NYC 0
#endif

/* Returns -1 on success, else the sample t at which H_t is not positive definite.
   S may be NULL (S = 0). work: N nu (nx + 1) + 2 nx nx + nx nu + ny (nx + nu + 1)
   + nu (nu + nx + 1) + 4 nx doubles. */
static inline __attribute__((always_inline)) int
sweep(const int nx, const int nu, const int ny, int N, const double *restrict A,
      const double *restrict B, const double *restrict C, const double *restrict D,
      const double *restrict Q, const double *restrict R, const double *restrict S,
      const double *restrict e, const double *restrict u, double *restrict du,
      double *restrict work)
{
    /* disjoint parts of work (restrict: the compiler may keep and vectorise them) */
    double *restrict K = work, *restrict k = K + (size_t)N * nu * nx;
    double *restrict P = k + (size_t)N * nu, *restrict PA = P + nx * nx;
    double *restrict PB = PA + nx * nx, *restrict QC = PB + nx * nu;
    double *restrict QD = QC + ny * nx, *restrict Qe = QD + ny * nu;
    double *restrict H = Qe + ny, *restrict G = H + nu * nu, *restrict g = G + nu * nx;
    double *restrict s = g + nu, *restrict sn = s + nx;
    double *restrict dx = sn + nx, *restrict dxn = dx + nx;
    memset(P, 0, sizeof(double) * nx * nx);
    memset(s, 0, sizeof(double) * nx);
    for (int t = N - 1; t >= 0; --t) {
        const double *At = A + (size_t)t * nx * nx, *Bt = B + (size_t)t * nx * nu;
        const double *Ct = C + (size_t)t * ny * nx, *Dt = D + (size_t)t * ny * nu;
        const double *Qt = Q + (size_t)t * ny * ny, *Rt = R + (size_t)t * nu * nu;
        const double *et = e + (size_t)t * ny, *ut = u + (size_t)t * nu;
        double *Kt = K + (size_t)t * nu * nx, *kt = k + (size_t)t * nu;
        /* QC = Q C, QD = Q D, Qe = Q e */
        for (int i = 0; i < ny; ++i) {
            for (int j = 0; j < nx; ++j) QC[i * nx + j] = 0.0;
            for (int j = 0; j < nu; ++j) QD[i * nu + j] = 0.0;
            Qe[i] = 0.0;
            for (int l = 0; l < ny; ++l) {
                double q = Qt[i * ny + l];
                for (int j = 0; j < nx; ++j) QC[i * nx + j] += q * Ct[l * nx + j];
                for (int j = 0; j < nu; ++j) QD[i * nu + j] += q * Dt[l * nu + j];
                Qe[i] += q * et[l];
            }
        }
        /* PA = P A, PB = P B (P = P_{t+1}) */
        for (int i = 0; i < nx; ++i) {
            for (int j = 0; j < nx; ++j) PA[i * nx + j] = 0.0;
            for (int j = 0; j < nu; ++j) PB[i * nu + j] = 0.0;
            for (int l = 0; l < nx; ++l) {
                double p = P[i * nx + l];
                for (int j = 0; j < nx; ++j) PA[i * nx + j] += p * At[l * nx + j];
                for (int j = 0; j < nu; ++j) PB[i * nu + j] += p * Bt[l * nu + j];
            }
        }
        /* H = D'QD + R + S + B'PB, G = D'QC + B'PA, g = D'Qe - S u + B's */
        for (int i = 0; i < nu; ++i) {
            for (int j = 0; j < nu; ++j) H[i * nu + j] = Rt[i * nu + j];
            for (int j = 0; j < nx; ++j) G[i * nx + j] = 0.0;
            g[i] = 0.0;
        }
        if (S) {
            const double *St = S + (size_t)t * nu * nu;
            for (int i = 0; i < nu; ++i)
                for (int j = 0; j < nu; ++j) {
                    H[i * nu + j] += St[i * nu + j];
                    g[i] -= St[i * nu + j] * ut[j];
                }
        }
        for (int l = 0; l < ny; ++l)
            for (int i = 0; i < nu; ++i) {
                double d = Dt[l * nu + i];
                for (int j = 0; j < nu; ++j) H[i * nu + j] += d * QD[l * nu + j];
                for (int j = 0; j < nx; ++j) G[i * nx + j] += d * QC[l * nx + j];
                g[i] += d * Qe[l];
            }
        for (int l = 0; l < nx; ++l)
            for (int i = 0; i < nu; ++i) {
                double b = Bt[l * nu + i];
                for (int j = 0; j < nu; ++j) H[i * nu + j] += b * PB[l * nu + j];
                for (int j = 0; j < nx; ++j) G[i * nx + j] += b * PA[l * nx + j];
                g[i] += b * s[l];
            }
        /* H = L L' (Cholesky, lower triangle in place) */
        for (int j = 0; j < nu; ++j) {
            double d = H[j * nu + j];
            for (int l = 0; l < j; ++l) d -= H[j * nu + l] * H[j * nu + l];
            if (!(d > 0.0)) return t;
            d = sqrt(d);
            H[j * nu + j] = d;
            for (int i = j + 1; i < nu; ++i) {
                double v = H[i * nu + j];
                for (int l = 0; l < j; ++l) v -= H[i * nu + l] * H[j * nu + l];
                H[i * nu + j] = v / d;
            }
        }
        /* [K k] = L'^{-1} L^{-1} [G g] */
        for (int i = 0; i < nu; ++i) {
            double inv = 1.0 / H[i * nu + i], v = g[i];
            for (int j = 0; j < nx; ++j) {
                double w = G[i * nx + j];
                for (int l = 0; l < i; ++l) w -= H[i * nu + l] * Kt[l * nx + j];
                Kt[i * nx + j] = w * inv;
            }
            for (int l = 0; l < i; ++l) v -= H[i * nu + l] * kt[l];
            kt[i] = v * inv;
        }
        for (int i = nu - 1; i >= 0; --i) {
            double inv = 1.0 / H[i * nu + i], v = kt[i];
            for (int j = 0; j < nx; ++j) {
                double w = Kt[i * nx + j];
                for (int l = i + 1; l < nu; ++l) w -= H[l * nu + i] * Kt[l * nx + j];
                Kt[i * nx + j] = w * inv;
            }
            for (int l = i + 1; l < nu; ++l) v -= H[l * nu + i] * kt[l];
            kt[i] = v * inv;
        }
        /* P_t = C'QC + A'PA - G'K, s_t = C'Qe + A's - G'k */
        memset(P, 0, sizeof(double) * nx * nx);
        memset(sn, 0, sizeof(double) * nx);
        for (int l = 0; l < ny; ++l)
            for (int i = 0; i < nx; ++i) {
                double c = Ct[l * nx + i];
                for (int j = i; j < nx; ++j) P[i * nx + j] += c * QC[l * nx + j];
                sn[i] += c * Qe[l];
            }
        for (int l = 0; l < nx; ++l)
            for (int i = 0; i < nx; ++i) {
                double a = At[l * nx + i];
                for (int j = i; j < nx; ++j) P[i * nx + j] += a * PA[l * nx + j];
                sn[i] += a * s[l];
            }
        for (int l = 0; l < nu; ++l)
            for (int i = 0; i < nx; ++i) {
                double c = G[l * nx + i];
                for (int j = i; j < nx; ++j) P[i * nx + j] -= c * Kt[l * nx + j];
                sn[i] -= c * kt[l];
            }
        for (int i = 0; i < nx; ++i)
            for (int j = 0; j < i; ++j) P[i * nx + j] = P[j * nx + i];
        memcpy(s, sn, sizeof(double) * nx);
    }
    /* forward: du_t = k_t - K_t dx_t, dx_{t+1} = A_t dx_t + B_t du_t, dx_0 = 0 */
    memset(dx, 0, sizeof(double) * nx);
    for (int t = 0; t < N; ++t) {
        const double *At = A + (size_t)t * nx * nx, *Bt = B + (size_t)t * nx * nu;
        const double *Kt = K + (size_t)t * nu * nx, *kt = k + (size_t)t * nu;
        double *dut = du + (size_t)t * nu;
        for (int i = 0; i < nu; ++i) {
            double v = kt[i];
            for (int j = 0; j < nx; ++j) v -= Kt[i * nx + j] * dx[j];
            dut[i] = v;
        }
        for (int i = 0; i < nx; ++i) {
            double v = 0.0;
            for (int j = 0; j < nx; ++j) v += At[i * nx + j] * dx[j];
            for (int j = 0; j < nu; ++j) v += Bt[i * nu + j] * dut[j];
            dxn[i] = v;
        }
        memcpy(dx, dxn, sizeof(double) * nx);
    }
    return -1;
}

/* the sizes NXC, NUC, NYC fixed at compile time (the loops unroll and vectorise), any
   other sizes at run time */
int ilc_noilc_riccati(int nx, int nu, int ny, int N, const double *A, const double *B,
                      const double *C, const double *D, const double *Q, const double *R,
                      const double *S, const double *e, const double *u, double *du,
                      double *work)
{
    if (NXC > 0 && nx == NXC && nu == NUC && ny == NYC)
        return sweep(NXC, NUC, NYC, N, A, B, C, D, Q, R, S, e, u, du, work);
    return sweep(nx, nu, ny, N, A, B, C, D, Q, R, S, e, u, du, work);
}
"""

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
    return f"#define NXC {int(nx)}\n#define NUC {int(nu)}\n#define NYC {int(ny)}\n" + SOURCE


def kernel(nx: int = 0, nu: int = 0, ny: int = 0) -> Callable[..., int] | None:
    """The compiled sweep, specialised for ``(nx, nu, ny)`` (every other size runs too, at
    run-time sizes; one library per size and machine, built on first use, then loaded from
    the disk cache), or None without a working compiler."""
    return load_compiled("ilc_noilc_riccati", source(nx, nu, ny), _open, flags=NATIVE_FLAGS,
                         libs=("-lm",))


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
    work = np.empty(N * nu * (nx + 1) + 2 * nx * nx + nx * nu + ny * (nx + nu + 1)
                    + nu * (nu + nx + 1) + 4 * nx)
    pa = [_ptr(a) for a in arrs]
    t_bad = fun(nx, nu, ny, N, *pa[:6], None if Sc is None else _ptr(Sc), pa[6], pa[7],
                _ptr(du), _ptr(work))
    return du, int(t_bad)
