/* The NOILC Riccati sweep of ilc_opt.laws._riccati_c (the Python binding; the recursion
   and the form of its loops are stated in that module's docstring). Compiled by
   ilc_opt._codegen.shared_library from the text _riccati_c.source() returns: this file
   with NXC, NUC and NYC defined ahead of it (the sizes fixed at compile time; 0: none). */

#include <math.h>
#include <stddef.h>
#include <string.h>

#ifndef NXC
#define NXC 0
#define NUC 0
#define NYC 0
#endif

/* Returns -1 on success, else the sample t at which H_t is not positive definite.
   S may be NULL (S = 0). work: N nu (nx + 1) + 3 nx nx + nx nu + ny (nx + nu + 1)
   + nu (nu + nx + 2) + 4 nx doubles.
   Every product is a sum of rows scaled by scalars, accumulated in a local row (a
   fixed-length array at the compiled sizes, held in vector registers) and stored once:
   no loop has a variable bound or accumulates through memory. */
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
    double *restrict Z = PA + nx * nx, *restrict PB = Z + nx * nx;
    double *restrict QC = PB + nx * nu, *restrict QD = QC + ny * nx;
    double *restrict Qe = QD + ny * nu, *restrict H = Qe + ny;
    double *restrict G = H + nu * nu, *restrict g = G + nu * nx, *restrict di = g + nu;
    double *restrict s = di + nu, *restrict sn = s + nx;
    double *restrict dx = sn + nx, *restrict dxn = dx + nx;
    memset(P, 0, sizeof(double) * nx * nx);
    memset(s, 0, sizeof(double) * nx);
    for (int t = N - 1; t >= 0; --t) {
        const double *At = A + (size_t)t * nx * nx, *Bt = B + (size_t)t * nx * nu;
        const double *Ct = C + (size_t)t * ny * nx, *Dt = D + (size_t)t * ny * nu;
        const double *Qt = Q + (size_t)t * ny * ny, *Rt = R + (size_t)t * nu * nu;
        const double *et = e + (size_t)t * ny, *ut = u + (size_t)t * nu;
        double *Kt = K + (size_t)t * nu * nx, *kt = k + (size_t)t * nu;
        /* QC = Q C, QD = Q D, Qe = Q e (independent of P) */
        for (int i = 0; i < ny; ++i) {
            double qc[nx], qd[nu], qe = 0.0;
            for (int j = 0; j < nx; ++j) qc[j] = 0.0;
            for (int j = 0; j < nu; ++j) qd[j] = 0.0;
            for (int l = 0; l < ny; ++l) {
                double q = Qt[i * ny + l];
                for (int j = 0; j < nx; ++j) qc[j] += q * Ct[l * nx + j];
                for (int j = 0; j < nu; ++j) qd[j] += q * Dt[l * nu + j];
                qe += q * et[l];
            }
            for (int j = 0; j < nx; ++j) QC[i * nx + j] = qc[j];
            for (int j = 0; j < nu; ++j) QD[i * nu + j] = qd[j];
            Qe[i] = qe;
        }
        /* PA = P A, PB = P B (P = P_{t+1}): row i is sum_l P_il (row l of [A B]) */
        for (int i = 0; i < nx; ++i) {
            double pa[nx], pb[nu];
            for (int j = 0; j < nx; ++j) pa[j] = 0.0;
            for (int j = 0; j < nu; ++j) pb[j] = 0.0;
            for (int l = 0; l < nx; ++l) {
                double p = P[i * nx + l];
                for (int j = 0; j < nx; ++j) pa[j] += p * At[l * nx + j];
                for (int j = 0; j < nu; ++j) pb[j] += p * Bt[l * nu + j];
            }
            for (int j = 0; j < nx; ++j) PA[i * nx + j] = pa[j];
            for (int j = 0; j < nu; ++j) PB[i * nu + j] = pb[j];
        }
        /* Z = C'QC + A'PA, all of it (the triangle's variable bounds cost more than the
           flops they save) */
        for (int i = 0; i < nx; ++i) {
            double z[nx];
            for (int j = 0; j < nx; ++j) z[j] = 0.0;
            for (int l = 0; l < ny; ++l) {
                double c = Ct[l * nx + i];
                for (int j = 0; j < nx; ++j) z[j] += c * QC[l * nx + j];
            }
            for (int l = 0; l < nx; ++l) {
                double a = At[l * nx + i];
                for (int j = 0; j < nx; ++j) z[j] += a * PA[l * nx + j];
            }
            for (int j = 0; j < nx; ++j) Z[i * nx + j] = z[j];
        }
        /* H = D'QD + R + S + B'PB, G = D'QC + B'PA, g = D'Qe - S u + B's */
        for (int i = 0; i < nu; ++i) {
            double gr[nx], h[nu], gi = 0.0;
            for (int j = 0; j < nx; ++j) gr[j] = 0.0;
            for (int j = 0; j < nu; ++j) h[j] = Rt[i * nu + j];
            if (S) {
                const double *St = S + (size_t)t * nu * nu;
                for (int j = 0; j < nu; ++j) {
                    h[j] += St[i * nu + j];
                    gi -= St[i * nu + j] * ut[j];
                }
            }
            for (int l = 0; l < ny; ++l) {
                double d = Dt[l * nu + i];
                for (int j = 0; j < nx; ++j) gr[j] += d * QC[l * nx + j];
                for (int j = 0; j < nu; ++j) h[j] += d * QD[l * nu + j];
                gi += d * Qe[l];
            }
            for (int l = 0; l < nx; ++l) {
                double b = Bt[l * nu + i];
                for (int j = 0; j < nx; ++j) gr[j] += b * PA[l * nx + j];
                for (int j = 0; j < nu; ++j) h[j] += b * PB[l * nu + j];
                gi += b * s[l];
            }
            for (int j = 0; j < nx; ++j) G[i * nx + j] = gr[j];
            for (int j = 0; j < nu; ++j) H[i * nu + j] = h[j];
            g[i] = gi;
        }
        /* sn = C'Qe + A's */
        {
            double v[nx];
            for (int j = 0; j < nx; ++j) v[j] = 0.0;
            for (int l = 0; l < ny; ++l)
                for (int j = 0; j < nx; ++j) v[j] += Qe[l] * Ct[l * nx + j];
            for (int l = 0; l < nx; ++l)
                for (int j = 0; j < nx; ++j) v[j] += s[l] * At[l * nx + j];
            for (int j = 0; j < nx; ++j) sn[j] = v[j];
        }
        /* H = L L' (Cholesky, lower triangle in place; di = 1 / diag L) */
        for (int j = 0; j < nu; ++j) {
            double d = H[j * nu + j];
            for (int l = 0; l < j; ++l) d -= H[j * nu + l] * H[j * nu + l];
            if (!(d > 0.0)) return t;
            di[j] = 1.0 / sqrt(d);
            for (int i = j + 1; i < nu; ++i) {
                double v = H[i * nu + j];
                for (int l = 0; l < j; ++l) v -= H[i * nu + l] * H[j * nu + l];
                H[i * nu + j] = v * di[j];
            }
        }
        /* [Y y] = L^{-1} [G g], in place of [G g] */
        for (int i = 0; i < nu; ++i) {
            double y[nx], yi = g[i];
            for (int j = 0; j < nx; ++j) y[j] = G[i * nx + j];
            for (int l = 0; l < i; ++l) {
                double h = H[i * nu + l];
                for (int j = 0; j < nx; ++j) y[j] -= h * G[l * nx + j];
                yi -= h * g[l];
            }
            for (int j = 0; j < nx; ++j) G[i * nx + j] = y[j] * di[i];
            g[i] = yi * di[i];
        }
        /* P_t = Z - Y'Y, s_t = sn - Y'y (G'K = G'H^{-1}G = Y'Y, G'k = Y'y) */
        for (int i = 0; i < nx; ++i) {
            double p[nx];
            for (int j = 0; j < nx; ++j) p[j] = Z[i * nx + j];
            for (int l = 0; l < nu; ++l) {
                double y = G[l * nx + i];
                for (int j = 0; j < nx; ++j) p[j] -= y * G[l * nx + j];
            }
            for (int j = 0; j < nx; ++j) P[i * nx + j] = p[j];
        }
        {
            double v[nx];
            for (int j = 0; j < nx; ++j) v[j] = sn[j];
            for (int l = 0; l < nu; ++l)
                for (int j = 0; j < nx; ++j) v[j] -= g[l] * G[l * nx + j];
            for (int j = 0; j < nx; ++j) s[j] = v[j];
        }
        /* [K k] = L'^{-1} [Y y] (only the forward pass needs it, not P_t) */
        for (int i = nu - 1; i >= 0; --i) {
            double kr[nx], ki = g[i];
            for (int j = 0; j < nx; ++j) kr[j] = G[i * nx + j];
            for (int l = i + 1; l < nu; ++l) {
                double h = H[l * nu + i];
                for (int j = 0; j < nx; ++j) kr[j] -= h * Kt[l * nx + j];
                ki -= h * kt[l];
            }
            for (int j = 0; j < nx; ++j) Kt[i * nx + j] = kr[j] * di[i];
            kt[i] = ki * di[i];
        }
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
