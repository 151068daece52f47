/* The Riccati-based interior point of ilc_opt.qp.riccati_ipm (the Python binding; the
   algorithm and its conventions are stated in that module's docstring). Compiled by
   ilc_opt._codegen.shared_library from the text riccati_ipm.source() returns: this file
   with NXC and NUC defined ahead of it.

   The data are the flat column-major stage buffers of ilc_opt.qp.ocp_data.OcpBuffers
   (HPIPM's OCP QP form), addressed through per-stage pointers built once by ripm_create.
   NXC, NUC fix the most common stage size at compile time (the stage kernels are
   specialised for it, every other stage takes the generic path; 0: no specialisation).

   The factorisation forms the stage matrix whole and column by column, each column a sum
   of scaled columns accumulated in 4-wide vector registers (GCC's vector extension where
   nu + nx is a multiple of 4, plain loops otherwise): W' = [B A]' Lp from the rows of
   [B A] (transposed once per stage, ahead of their use), M = H + sum d_i g_i g_i' + W'W
   two columns at a time, then a right-looking Cholesky on whole columns (the rows above
   the diagonal zeroed by a mask). The general rows [D_j C_j] are gathered into contiguous
   rows at each start, so every row product is a contiguous fixed-length loop; running
   maxima avoid fmax (a libm call per entry at these flags); the backward and forward
   sweeps prefetch the next stage's data. The earlier form updated the lower triangle with
   variable loop bounds and strided rows, which compiled to scalar code, and GCC's loop
   vectoriser turned some outer loops into shuffles (W' took several times the cycles it
   takes now): the specialised stage kernels are compiled without it (KERNEL) and
   vectorise as straight-line code. Against the earlier form the iterates are the same to
   rounding (solutions within 7e-12 relative, the same iterations on the bench and binding
   studies); at large N about half of each pass is memory traffic (the stages are out of
   cache). The measurements behind these choices: docs/performance.md, "Timings behind
   the code's comments". */

#ifndef NXC
#define NXC 0
#define NUC 0
#endif

#include <math.h>
#include <stdlib.h>
#include <string.h>

#define INLINE static inline __attribute__((always_inline))

typedef struct {
    int nx, nu, nx1, nbu, nbx, ng, ns, nr;      /* nr = nbu + nbx + ng rows */
    const double *A, *B, *b, *Q, *S, *R, *q, *r, *C, *D;
    const int *idxbu, *idxbx, *idxs;              /* idxs: slack of each row, or -1 */
    const double *lbu, *ubu, *lbx, *ubx, *lg, *ug, *mlb, *mub, *mlg, *mug;
    const double *Zl, *Zu, *zl, *zu, *lls, *lus;
    double *u, *x, *pi, *sl, *su, *lam_ls, *lam_us;       /* solution buffers */
    double *lam_lb, *lam_ub, *lam_lg, *lam_ug;
    /* step (one contiguous block over all stages, so refinement can save it) */
    double *du, *dx, *dpi, *dll, *dlh, *dtl, *dth, *dsl, *dsu, *dlsl, *dlsu, *dtsl, *dtsu;
    /* row-wise (nr): bounds, sides present (1/0), equality (1 hard, 2 softened, 0 not;
       its multiplier nu is kept in ll, its step in dll, its residual in rtl),
       multipliers, slacks, residuals, and the terms ql/qh of the reduced system (alpha_l,
       alpha_h; for an equality its de and rho); for a solve on a guessed active set
       (ripm_eqp) each row's role (-1 lower side active, 1 upper, 2 equality, 0 inactive)
       and its sides (bit 1 lower, bit 2 upper) */
    double *lo, *hi, *al, *ah, *ae, *ll, *lh, *tl, *th, *rtl, *rth, *rcl, *rch, *ql, *qh;
    double *role, *sides;
    /* slack-wise (ns) */
    double *tsl, *tsu, *rsl, *rsu, *rtsl, *rtsu, *rcsl, *rcsu, *bl, *bh, *Wl, *Wh;
    /* stage residuals; the factor M = [L 0; G Lx] of the stage matrix (inputs first,
       lower triangle, its upper triangle zero; Lx Lx' is the cost-to-go P_k), p_k,
       lr = L^-1 w_u; the general rows' coefficients [D_j C_j] contiguous, row after row
       (ng x (nu + nx), gathered from D and C at each start) */
    double *ru, *rx, *rpi, *p, *lr, *M, *G;
} stage_t;

/* eqp: solving on a guessed active set (every slack held at its bound, so the slack
   terms drop out of every pass) */
/* pivot_eps: a state pivot below this fraction of its diagonal before elimination is
   taken as 0 (its column zeroed) */
typedef struct {
    int N, eqp; size_t ndir; double delta, pivot_eps; stage_t *st; double *mem, *dir, *tmp;
} ripm_t;

/* the slack of row i and the number of slacks the passes see */
/* max(a, b) for a running maximum a (never NaN): b when b > a, so a NaN b is skipped as
   fmax skips it; fmax itself is a libm call per entry at these flags */
#define MAXR(a, b) ((b) > (a) ? (b) : (a))
/* a local row of fixed length at the compiled sizes (held in vector registers) */
#define LOCAL(name, len) double name[(len) > 0 ? (len) : 1]
/* the stage kernels at the compiled sizes: their fixed-length inner loops are unrolled
   and vectorised as straight-line code (SLP); GCC's loop vectoriser instead vectorised
   some outer loops across the columns, with shuffles (W' = [B A]' Lp took several times
   the cycles it takes without it) */
#if defined(__GNUC__) && !defined(__clang__)
#define KERNEL __attribute__((optimize("no-tree-loop-vectorize")))
#else
#define KERNEL
#endif
#define SLACK(w, s, i) ((w)->eqp ? -1 : (s)->idxs[i])
#define NSL(w, s) ((w)->eqp ? 0 : (s)->ns)

enum { P_A, P_B, P_b, P_Q, P_S, P_R, P_q, P_r, P_lbx, P_ubx, P_lbu, P_ubu, P_C, P_D, P_lg,
       P_ug, P_Zl, P_Zu, P_zl, P_zu, P_lls, P_lus, P_idxbx, P_idxbu, P_idxs, P_mlb, P_mub,
       P_mlg, P_mug, P_u, P_x, P_sl, P_su, P_pi, P_lamlb, P_lamub, P_lamlg, P_lamug,
       P_lamls, P_lamus, P_COUNT };

int ripm_nptrs(void) { return P_COUNT; }

static size_t dir_doubles(int nx, int nu, int nx1, int nr, int ns)
{
    return (size_t)nu + nx + nx1 + 4 * (size_t)nr + 6 * (size_t)ns;
}

static size_t stage_doubles(int nx, int nu, int nx1, int nr, int ng, int ns)
{
    size_t n = (size_t)nx + nu;
    return 17 * (size_t)nr + 12 * (size_t)ns + n + nx1 + nx + nu + n * n + (size_t)ng * n;
}

/* dims: nx, nu, nbx, nbu, ng, ns, each N + 1 ints; ptrs: P_COUNT buffer addresses */
void *ripm_create(int N, const int *dims, void **ptrs)
{
    const int *nx = dims, *nu = dims + (N + 1), *nbx = dims + 2 * (N + 1);
    const int *nbu = dims + 3 * (N + 1), *ng = dims + 4 * (N + 1), *ns = dims + 5 * (N + 1);
    ripm_t *w = calloc(1, sizeof(ripm_t));
    if (!w) return NULL;
    w->N = N;
    w->st = calloc((size_t)N + 1, sizeof(stage_t));
    size_t nd = 0, ndir = 0;
    int maxn = 1, maxr = 1;
    for (int k = 0; k <= N; ++k) {
        int nx1 = k < N ? nx[k + 1] : 0, n = nx[k] + nu[k], nr = nbu[k] + nbx[k] + ng[k];
        if (n > maxn) maxn = n;
        if (nx1 > maxn) maxn = nx1;
        if (nr > maxr) maxr = nr;
        nd += stage_doubles(nx[k], nu[k], nx1, nr, ng[k], ns[k]);
        ndir += dir_doubles(nx[k], nu[k], nx1, nr, ns[k]);
    }
    w->ndir = ndir;
    w->mem = calloc(nd + 2 * ndir + 4 * (size_t)maxn * maxn + 4 * (size_t)maxn + maxr,
                    sizeof(double));
    if (!w->st || !w->mem) { free(w->st); free(w->mem); free(w); return NULL; }
    double *m = w->mem, *d = w->mem + nd;
    w->dir = d;
    w->tmp = d + 2 * ndir;  /* after the step and its saved copy */
#define TAKE(f, cnt) do { s->f = m; m += (cnt); } while (0)
#define TAKED(f, cnt) do { s->f = d; d += (cnt); } while (0)
#define WALK(f, T, idx, cnt) do { s->f = (T)ptrs[idx] + off[idx]; off[idx] += (cnt); } while (0)
    size_t off[P_COUNT] = {0};
    for (int k = 0; k <= N; ++k) {
        stage_t *s = &w->st[k];
        s->nx = nx[k]; s->nu = nu[k]; s->nx1 = k < N ? nx[k + 1] : 0;
        s->nbu = nbu[k]; s->nbx = nbx[k]; s->ng = ng[k]; s->ns = ns[k];
        s->nr = nbu[k] + nbx[k] + ng[k];
        int n = s->nx + s->nu, nr = s->nr, nsk = s->ns, nb = s->nbu + s->nbx;
        WALK(A, const double *, P_A, (size_t)s->nx1 * s->nx);
        WALK(B, const double *, P_B, (size_t)s->nx1 * s->nu);
        WALK(b, const double *, P_b, s->nx1);
        WALK(Q, const double *, P_Q, (size_t)s->nx * s->nx);
        WALK(S, const double *, P_S, (size_t)s->nu * s->nx);
        WALK(R, const double *, P_R, (size_t)s->nu * s->nu);
        WALK(q, const double *, P_q, s->nx);
        WALK(r, const double *, P_r, s->nu);
        WALK(C, const double *, P_C, (size_t)s->ng * s->nx);
        WALK(D, const double *, P_D, (size_t)s->ng * s->nu);
        WALK(idxbu, const int *, P_idxbu, s->nbu);
        WALK(idxbx, const int *, P_idxbx, s->nbx);
        WALK(idxs, const int *, P_idxs, nr);
        WALK(lbu, const double *, P_lbu, s->nbu);
        WALK(ubu, const double *, P_ubu, s->nbu);
        WALK(lbx, const double *, P_lbx, s->nbx);
        WALK(ubx, const double *, P_ubx, s->nbx);
        WALK(lg, const double *, P_lg, s->ng);
        WALK(ug, const double *, P_ug, s->ng);
        WALK(mlb, const double *, P_mlb, nb);
        WALK(mub, const double *, P_mub, nb);
        WALK(mlg, const double *, P_mlg, s->ng);
        WALK(mug, const double *, P_mug, s->ng);
        WALK(Zl, const double *, P_Zl, nsk);
        WALK(Zu, const double *, P_Zu, nsk);
        WALK(zl, const double *, P_zl, nsk);
        WALK(zu, const double *, P_zu, nsk);
        WALK(lls, const double *, P_lls, nsk);
        WALK(lus, const double *, P_lus, nsk);
        WALK(u, double *, P_u, s->nu);
        WALK(x, double *, P_x, s->nx);
        WALK(pi, double *, P_pi, s->nx1);
        WALK(sl, double *, P_sl, nsk);
        WALK(su, double *, P_su, nsk);
        WALK(lam_ls, double *, P_lamls, nsk);
        WALK(lam_us, double *, P_lamus, nsk);
        WALK(lam_lb, double *, P_lamlb, nb);
        WALK(lam_ub, double *, P_lamub, nb);
        WALK(lam_lg, double *, P_lamlg, s->ng);
        WALK(lam_ug, double *, P_lamug, s->ng);
        TAKED(du, s->nu); TAKED(dx, s->nx); TAKED(dpi, s->nx1);
        TAKED(dll, nr); TAKED(dlh, nr); TAKED(dtl, nr); TAKED(dth, nr);
        TAKED(dsl, nsk); TAKED(dsu, nsk); TAKED(dlsl, nsk); TAKED(dlsu, nsk);
        TAKED(dtsl, nsk); TAKED(dtsu, nsk);
        TAKE(lo, nr); TAKE(hi, nr); TAKE(al, nr); TAKE(ah, nr); TAKE(ae, nr);
        TAKE(ll, nr); TAKE(lh, nr);
        TAKE(tl, nr); TAKE(th, nr); TAKE(rtl, nr); TAKE(rth, nr); TAKE(rcl, nr);
        TAKE(rch, nr); TAKE(ql, nr); TAKE(qh, nr); TAKE(role, nr); TAKE(sides, nr);
        TAKE(tsl, nsk); TAKE(tsu, nsk); TAKE(rsl, nsk); TAKE(rsu, nsk); TAKE(rtsl, nsk);
        TAKE(rtsu, nsk); TAKE(rcsl, nsk); TAKE(rcsu, nsk); TAKE(bl, nsk); TAKE(bh, nsk);
        TAKE(Wl, nsk); TAKE(Wh, nsk);
        TAKE(ru, s->nu); TAKE(rx, s->nx); TAKE(rpi, s->nx1);
        TAKE(p, s->nx); TAKE(lr, s->nu); TAKE(M, (size_t)n * n);
        TAKE(G, (size_t)s->ng * n);
    }
#undef TAKE
#undef TAKED
#undef WALK
    return w;
}

void ripm_free(void *ws)
{
    ripm_t *w = ws;
    if (!w) return;
    free(w->mem); free(w->st); free(w);
}

/* stage k has the specialised sizes, and so has stage k + 1's input (whose factor's
   trailing block is P_{k+1}) */
static int specialised(const ripm_t *w, int k)
{
    const stage_t *s = &w->st[k];
    return NXC > 0 && k < w->N && s->nx == NXC && s->nu == NUC && s->nx1 == NXC
        && w->st[k + 1].nu == NUC;
}

/* ------------------------------------------------------------------ row algebra */
/* general row i's coefficients [D_j C_j] (length nu + nx, contiguous) */
#define GROW(s, i, n) ((s)->G + (size_t)((i) - (s)->nbu - (s)->nbx) * (size_t)(n))

INLINE double row_dot(const stage_t *s, int i, const int nu, const int nx, const double *u,
                      const double *x)
{
    if (i < s->nbu) return u[s->idxbu[i]];
    if (i < s->nbu + s->nbx) return x[s->idxbx[i - s->nbu]];
    const double *g = GROW(s, i, nu + nx);
    double v = 0.0;
    for (int c = 0; c < nu; ++c) v += g[c] * u[c];
    for (int c = 0; c < nx; ++c) v += g[nu + c] * x[c];
    return v;
}

INLINE void row_axpy(const stage_t *s, int i, const int nu, const int nx, double a,
                     double *gu, double *gx)
{
    if (a == 0.0) return;
    if (i < s->nbu) { gu[s->idxbu[i]] += a; return; }
    if (i < s->nbu + s->nbx) { gx[s->idxbx[i - s->nbu]] += a; return; }
    const double *g = GROW(s, i, nu + nx);
    for (int c = 0; c < nu; ++c) gu[c] += a * g[c];
    for (int c = 0; c < nx; ++c) gx[c] += a * g[nu + c];
}

/* row i's weight d in the stage matrix (its term d g g'): a box's on the diagonal dd, a
   general row's in dr (added when the matrix is formed) */
INLINE void row_weight(const stage_t *s, int i, int nu, double d, double *dr, double *dd)
{
    if (i < s->nbu) dd[s->idxbu[i]] += d;
    else if (i < s->nbu + s->nbx) dd[nu + s->idxbx[i - s->nbu]] += d;
    else dr[i - s->nbu - s->nbx] = d;
}

/* every stage's general rows as contiguous rows [D_j C_j] (D and C are column-major
   ng x nu, ng x nx: a row is strided there) */
static void gather_rows(ripm_t *w)
{
    for (int k = 0; k <= w->N; ++k) {
        stage_t *s = &w->st[k];
        const int ng = s->ng, nu = s->nu, nx = s->nx, n = nu + nx;
        for (int j = 0; j < ng; ++j) {
            double *g = s->G + (size_t)j * n;
            for (int c = 0; c < nu; ++c) g[c] = s->D[j + c * ng];
            for (int c = 0; c < nx; ++c) g[nu + c] = s->C[j + c * ng];
        }
    }
}

/* ------------------------------------------------------------------ prefetch */
/* Software prefetch of a stage's data a pass will read: the stage's buffers are a few
   dozen separate streams to the hardware prefetcher (and the backward sweep walks them
   downwards); n doubles from p */
INLINE void prefetch(const double *p, size_t n)
{
    const char *c = (const char *)p, *e = (const char *)(p + n);
    for (; c < e; c += 64) __builtin_prefetch(c, 0, 3);
}

#define PF_AHEAD 1  /* stages ahead (2 measured no better) */

/* stage k's own workspace block (rows, slacks, residuals, factor, general rows) */
INLINE void prefetch_work(const stage_t *s)
{
    prefetch(s->lo, (size_t)(s->G + (size_t)s->ng * (s->nu + s->nx) - s->lo));
}

/* what the sweeps read of stage q: its workspace block and dynamics, with cost its cost
   matrices too (measured at N = 8000: the backward factorisation and the forward pass
   faster with it; the residual passes, which the hardware prefetcher serves better, no
   faster) */
INLINE void prefetch_stage(const stage_t *q, int cost)
{
    prefetch_work(q);
    prefetch(q->A, (size_t)q->nx1 * q->nx); prefetch(q->B, (size_t)q->nx1 * q->nu);
    if (cost) {
        prefetch(q->Q, (size_t)q->nx * q->nx); prefetch(q->S, (size_t)q->nu * q->nx);
        prefetch(q->R, (size_t)q->nu * q->nu);
    }
}

/* ------------------------------------------------------------------ start */
/* the start point u = x = pi = 0 and a zero step */
static void zero_primal(ripm_t *w)
{
    memset(w->dir, 0, sizeof(double) * w->ndir);
    for (int k = 0; k <= w->N; ++k) {
        stage_t *s = &w->st[k];
        memset(s->u, 0, sizeof(double) * s->nu);
        memset(s->x, 0, sizeof(double) * s->nx);
        memset(s->pi, 0, sizeof(double) * s->nx1);
    }
}

/* row i's bounds and which of its sides exist */
INLINE void row_bounds(const stage_t *s, int i, double *lo, double *hi, int *hl, int *hh)
{
    int nb = s->nbu + s->nbx;
    if (i < s->nbu) { *lo = s->lbu[i]; *hi = s->ubu[i]; }
    else if (i < nb) { *lo = s->lbx[i - s->nbu]; *hi = s->ubx[i - s->nbu]; }
    else { *lo = s->lg[i - nb]; *hi = s->ug[i - nb]; }
    *hl = (i < nb ? s->mlb[i] : s->mlg[i - nb]) != 0.0;
    *hh = (i < nb ? s->mub[i] : s->mug[i - nb]) != 0.0;
}

static void start(ripm_t *w, double mu0, double thr)
{
    zero_primal(w);
    gather_rows(w);
    for (int k = 0; k <= w->N; ++k) {
        stage_t *s = &w->st[k];
        /* a slack starts with the multiplier that balances its cost (lambda = z: an
           exact penalty's weight is what the multiplier converges to wherever the row
           is met) at max(mu0 / lambda, thr) from its bound (measured on the test and
           default-study QPs: 143 iterations in all, against 184 from lambda = mu0 at 1
           and 162 from lambda t = mu0) */
        for (int j = 0; j < s->ns; ++j) {
            s->lam_ls[j] = fmax(s->zl[j], mu0); s->lam_us[j] = fmax(s->zu[j], mu0);
            s->tsl[j] = fmax(mu0 / s->lam_ls[j], thr); s->tsu[j] = fmax(mu0 / s->lam_us[j], thr);
            s->sl[j] = s->lls[j] + s->tsl[j]; s->su[j] = s->lus[j] + s->tsu[j];
        }
        for (int i = 0; i < s->nr; ++i) {
            int hl, hh;
            row_bounds(s, i, &s->lo[i], &s->hi[i], &hl, &hh);
            s->al[i] = hl; s->ah[i] = hh;
            int j = s->idxs[i];
            /* a row with lo = hi is an equality (1; softened: g - lo + sl - su = 0, 2), not
               two opposite inequalities (whose slacks would be driven to 0 together and
               their weights to infinity) */
            int eq = s->al[i] != 0.0 && s->ah[i] != 0.0 && s->lo[i] == s->hi[i];
            s->ae[i] = eq ? (j < 0 ? 1.0 : 2.0) : 0.0;
            if (s->ae[i] != 0.0) {
                s->al[i] = 0.0; s->ah[i] = 0.0;
                s->tl[i] = s->th[i] = 1.0; s->ll[i] = s->lh[i] = 0.0;
                continue;
            }
            /* the row's value at the start point u = x = 0 is 0 */
            double tl = -s->lo[i] + (j >= 0 ? s->sl[j] : 0.0);
            double th = s->hi[i] + (j >= 0 ? s->su[j] : 0.0);
            s->tl[i] = s->al[i] != 0.0 ? fmax(tl, thr) : 1.0;
            s->th[i] = s->ah[i] != 0.0 ? fmax(th, thr) : 1.0;
            s->ll[i] = s->al[i] != 0.0 ? mu0 / s->tl[i] : 0.0;
            s->lh[i] = s->ah[i] != 0.0 ? mu0 / s->th[i] : 0.0;
        }
    }
}

/* ------------------------------------------------------------------ stage products */
/* ru += R u + S x + B' pi, rx += Q x + S' u + A' pi - pim: the stage's part of the
   Lagrangian's gradient without its rows (contiguous columns throughout: R and Q are
   stored symmetric, R[i, c] = R[c, i]) */
INLINE void lagrangian_grad(const stage_t *s, const int nx, const int nu, const int nx1,
                            const double *u, const double *x, const double *pi,
                            const double *pim, double *ru, double *rx)
{
    for (int i = 0; i < nu; ++i) {
        double v = ru[i];
        for (int c = 0; c < nu; ++c) v += s->R[c + i * nu] * u[c];
        for (int l = 0; l < nx1; ++l) v += s->B[l + i * nx1] * pi[l];
        ru[i] = v;
    }
    for (int c = 0; c < nx; ++c) {
        double a = x[c];
        for (int i = 0; i < nu; ++i) ru[i] += s->S[i + c * nu] * a;
    }
    for (int i = 0; i < nx; ++i) {
        double v = rx[i] - pim[i];
        for (int c = 0; c < nx; ++c) v += s->Q[c + i * nx] * x[c];
        for (int c = 0; c < nu; ++c) v += s->S[c + i * nu] * u[c];
        for (int l = 0; l < nx1; ++l) v += s->A[l + i * nx1] * pi[l];
        rx[i] = v;
    }
}

/* y += A x + B u (nx1 rows) */
INLINE void dynamics_add(const stage_t *s, const int nx, const int nu, const int nx1,
                         const double *x, const double *u, double *y)
{
    for (int c = 0; c < nx; ++c) {
        double a = x[c];
        for (int l = 0; l < nx1; ++l) y[l] += s->A[l + c * nx1] * a;
    }
    for (int c = 0; c < nu; ++c) {
        double a = u[c];
        for (int l = 0; l < nx1; ++l) y[l] += s->B[l + c * nx1] * a;
    }
}

/* ------------------------------------------------------------------ residuals */
typedef struct { double stat, eq, ineq, comp, sum; long nc; } res_t;

INLINE void res_stage(ripm_t *w, int k, const int nx, const int nu, const int nx1,
                      res_t *o)
{
    stage_t *s = &w->st[k];
    const double *pim = k > 0 ? w->st[k - 1].pi : NULL;  /* stage 0 has no state */
    memcpy(s->ru, s->r, sizeof(double) * nu);
    memcpy(s->rx, s->q, sizeof(double) * nx);
    lagrangian_grad(s, nx, nu, nx1, s->u, s->x, s->pi, pim, s->ru, s->rx);
    for (int j = 0; j < NSL(w, s); ++j) {
        s->rsl[j] = s->Zl[j] * s->sl[j] + s->zl[j] - s->lam_ls[j];
        s->rsu[j] = s->Zu[j] * s->su[j] + s->zu[j] - s->lam_us[j];
        s->rtsl[j] = s->tsl[j] - (s->sl[j] - s->lls[j]);
        s->rtsu[j] = s->tsu[j] - (s->su[j] - s->lus[j]);
        o->ineq = MAXR(MAXR(o->ineq, fabs(s->rtsl[j])), fabs(s->rtsu[j]));
        double cl = s->lam_ls[j] * s->tsl[j], cu = s->lam_us[j] * s->tsu[j];
        o->comp = MAXR(MAXR(o->comp, cl), cu); o->sum += cl + cu; o->nc += 2;
    }
    for (int i = 0; i < s->nr; ++i) {
        int j = SLACK(w, s, i);
        double g = row_dot(s, i, nu, nx, s->u, s->x);
        s->rtl[i] = 0.0; s->rth[i] = 0.0;
        if (s->ae[i] == 3.0) {
            /* (guessed set) a side whose slack is free: ls = c - g (lower) or us = g - c,
               its multiplier Z s + z */
            int js = s->idxs[i];
            if (s->role[i] < 0.0) {
                s->ll[i] = s->Zl[js] * (s->lo[i] - g) + s->zl[js];
                row_axpy(s, i, nu, nx, -s->ll[i], s->ru, s->rx);
            } else {
                s->lh[i] = s->Zu[js] * (g - s->lo[i]) + s->zu[js];
                row_axpy(s, i, nu, nx, s->lh[i], s->ru, s->rx);
            }
            continue;
        }
        if (s->ae[i] != 0.0) {
            s->rtl[i] = g - s->lo[i];
            if (s->ae[i] == 2.0) {
                s->rtl[i] += s->sl[j] - s->su[j];
                s->rsl[j] += s->ll[i];
                s->rsu[j] -= s->ll[i];
            }
            o->ineq = MAXR(o->ineq, fabs(s->rtl[i]));
            row_axpy(s, i, nu, nx, s->ll[i], s->ru, s->rx);
            continue;
        }
        if (s->al[i] != 0.0) {
            s->rtl[i] = s->tl[i] - (g - s->lo[i] + (j >= 0 ? s->sl[j] : 0.0));
            o->ineq = MAXR(o->ineq, fabs(s->rtl[i]));
            double c = s->ll[i] * s->tl[i];
            o->comp = MAXR(o->comp, c); o->sum += c; ++o->nc;
            if (j >= 0) s->rsl[j] -= s->ll[i];
        }
        if (s->ah[i] != 0.0) {
            s->rth[i] = s->th[i] - (s->hi[i] - g + (j >= 0 ? s->su[j] : 0.0));
            o->ineq = MAXR(o->ineq, fabs(s->rth[i]));
            double c = s->lh[i] * s->th[i];
            o->comp = MAXR(o->comp, c); o->sum += c; ++o->nc;
            if (j >= 0) s->rsu[j] -= s->lh[i];
        }
        row_axpy(s, i, nu, nx, s->lh[i] - s->ll[i], s->ru, s->rx);
    }
    for (int i = 0; i < nu; ++i) o->stat = MAXR(o->stat, fabs(s->ru[i]));
    for (int i = 0; i < nx; ++i) o->stat = MAXR(o->stat, fabs(s->rx[i]));
    for (int j = 0; j < NSL(w, s); ++j)
        o->stat = MAXR(MAXR(o->stat, fabs(s->rsl[j])), fabs(s->rsu[j]));
    if (k < w->N) {
        const double *xn = w->st[k + 1].x;
        double *rp = s->rpi;
        for (int l = 0; l < nx1; ++l) rp[l] = s->b[l] - xn[l];
        dynamics_add(s, nx, nu, nx1, s->x, s->u, rp);
        for (int l = 0; l < nx1; ++l) o->eq = MAXR(o->eq, fabs(rp[l]));
    }
}

KERNEL static void res_c(ripm_t *w, int k, res_t *o) { res_stage(w, k, NXC, NUC, NXC, o); }
static void res_g(ripm_t *w, int k, res_t *o)
{
    stage_t *s = &w->st[k];
    res_stage(w, k, s->nx, s->nu, s->nx1, o);
}

/* res: max |stationarity|, max |dynamics|, max |inequality|, max lambda t, mean lambda t */
static void residuals(ripm_t *w, double *res)
{
    res_t o = {0.0, 0.0, 0.0, 0.0, 0.0, 0};
    for (int k = 0; k <= w->N; ++k) {
        if (specialised(w, k)) res_c(w, k, &o); else res_g(w, k, &o);
    }
    res[0] = o.stat; res[1] = o.eq; res[2] = o.ineq; res[3] = o.comp;
    res[4] = o.nc ? o.sum / o.nc : 0.0;
}

/* complementarity residuals lambda t (+ the affine step's dt dlambda) - sigma mu */
static void comp_rhs(ripm_t *w, int corr, double smu)
{
    for (int k = 0; k <= w->N; ++k) {
        stage_t *s = &w->st[k];
        for (int i = 0; i < s->nr; ++i) {
            s->rcl[i] = s->al[i] != 0.0
                ? s->ll[i] * s->tl[i] + (corr ? s->dll[i] * s->dtl[i] : 0.0) - smu : 0.0;
            s->rch[i] = s->ah[i] != 0.0
                ? s->lh[i] * s->th[i] + (corr ? s->dlh[i] * s->dth[i] : 0.0) - smu : 0.0;
        }
        for (int j = 0; j < NSL(w, s); ++j) {
            s->rcsl[j] = s->lam_ls[j] * s->tsl[j] + (corr ? s->dlsl[j] * s->dtsl[j] : 0.0) - smu;
            s->rcsu[j] = s->lam_us[j] * s->tsu[j] + (corr ? s->dlsu[j] * s->dtsu[j] : 0.0) - smu;
        }
    }
}

/* ------------------------------------------------------------------ Newton step */
/* One stage of the backward Riccati sweep of the reduced system; factor = 0 reuses the
   factor (new right-hand side). Returns -1, or k if the input block is not positive
   definite.
   Every product is a sum of scaled columns accumulated in a local column of fixed length
   at the compiled sizes (vector registers), stored once: W' = [B A]' Lp as the columns of
   Lp scaling the rows of [B A] (transposed into tmp once), the stage matrix column by
   column (H, the rows' weights d g g', W'W) and at once its Cholesky column
   (left-looking: the same subtractions in the same order as the right-looking
   elimination), and the substitution L^-1 w by columns of L. */
/* y += a x and y = a x s (entrywise) over n entries: in 4-wide vectors (GCC's vector
   extension, also Clang's) when n is a multiple of 4 (GCC 12 left these loops scalar at
   the compiled sizes) */
typedef double v4d __attribute__((vector_size(32), aligned(8), may_alias));
#define NVMAX 8  /* vector paths up to n = 32 */

INLINE void vaxpy(double *y, double a, const double *x, const int n)
{
    if (n % 4 == 0) {
        for (int r = 0; r < n; r += 4) *(v4d *)(y + r) += a * *(const v4d *)(x + r);
    } else {
        for (int r = 0; r < n; ++r) y[r] += a * x[r];
    }
}

INLINE void vmul3(double *y, const double *x, double a, const double *s, const int n)
{
    if (n % 4 == 0) {
        for (int r = 0; r < n; r += 4)
            *(v4d *)(y + r) = *(const v4d *)(x + r) * a * *(const v4d *)(s + r);
    } else {
        for (int r = 0; r < n; ++r) y[r] = x[r] * a * s[r];
    }
}

#define MAXSTEP 64
/* STEP + MAXSTEP - c: the mask (r >= c), r < n <= MAXSTEP */
static const double STEP[2 * MAXSTEP] = {[MAXSTEP ... 2 * MAXSTEP - 1] = 1.0};

/* The Cholesky factor [L 0; G Lx] (lower, Lx Lx' = P_k) of the stage matrix M (n x n,
   inputs first) in place, right-looking, whole columns (the zeros above the diagonal of
   column c leave the rows above c of the later columns alone; their upper parts are
   zeroed when they are scaled). The QP is convex: an input pivot lost to rounding (huge
   d_i on active rows) is floored at the rounding level of its diagonal m0 (a
   non-positive diagonal fails: returns 1); a state pivot that vanishes (a state without
   cost; below pivot_eps of its diagonal) zeroes its column. */
INLINE int chol_stage(double *M, const double *m0, double pivot_eps, const int n,
                      const int nu)
{
    for (int c = 0; c < n; ++c) {
        double *col = M + (size_t)c * n, d = col[c];
        if (c < nu) {
            if (!(m0[c] > 0.0)) return 1;
            if (!(d > 1e-15 * m0[c])) d = 1e-15 * m0[c];
        } else if (!(d > pivot_eps * m0[c])) {
            for (int r = 0; r < n; ++r) col[r] = 0.0;
            continue;
        }
        d = sqrt(d);
        double inv = 1.0 / d;
        /* the scaled column, its rows above c zeroed by a multiplication by the mask
           (r >= c) (a select on r < c did not vectorise) */
        if (n <= MAXSTEP) vmul3(col, col, inv, STEP + MAXSTEP - c, n);
        else for (int r = 0; r < n; ++r) col[r] = r < c ? 0.0 : col[r] * inv;
        for (int jj = c + 1; jj < n; ++jj) vaxpy(M + (size_t)jj * n, -col[jj], col, n);
        col[c] = d;
    }
    return 0;
}

/* (a function of its own: with the loop vectoriser it was slower than as scalar code
   (KERNEL), and in vectors faster than both) */
KERNEL static __attribute__((noinline)) int chol_c(double *M, const double *m0, double pivot_eps)
{
    return chol_stage(M, m0, pivot_eps, NXC + NUC, NUC);
}

static __attribute__((noinline)) int chol_g(double *M, const double *m0, double pivot_eps,
                                            int n, int nu)
{
    return chol_stage(M, m0, pivot_eps, n, nu);
}

/* columns j .. j + cnt - 1 (cnt 1 or 2: two share the loads) of the stage matrix
   M = H + sum_i d_i g_i g_i' + W'W, whole columns (Hf: H whole with the boxes' weights on
   its diagonal, n x n; dr the general rows' weights; Wt = W', n x nxw), and their
   diagonal entries m0 */
INLINE void stage_cols(const stage_t *s, const int n, const int nxw, int j, const int cnt,
                       const double *Hf, const double *dr, const double *Wt, double *M,
                       double *m0)
{
    const double *h0 = Hf + (size_t)j * n, *h1 = h0 + n;
    double *c0 = M + (size_t)j * n, *c1 = c0 + n;
    if (n % 4 == 0 && n <= 4 * NVMAX) {
        /* 4-wide vectors held in registers at the compiled sizes */
        const int nv = n / 4;
        v4d acc0[NVMAX], acc1[NVMAX], ww0[NVMAX], ww1[NVMAX];
        for (int v = 0; v < nv; ++v) {
            acc0[v] = *(const v4d *)(h0 + 4 * v);
            acc1[v] = cnt > 1 ? *(const v4d *)(h1 + 4 * v) : acc0[v];
            ww0[v] = ww1[v] = (v4d){0.0, 0.0, 0.0, 0.0};
        }
        for (int m = 0; m < s->ng; ++m) {
            if (dr[m] == 0.0) continue;
            const double *g = s->G + (size_t)m * n;
            double a0 = dr[m] * g[j], a1 = cnt > 1 ? dr[m] * g[j + 1] : 0.0;
            for (int v = 0; v < nv; ++v) {
                v4d gv = *(const v4d *)(g + 4 * v);
                acc0[v] += a0 * gv;
                if (cnt > 1) acc1[v] += a1 * gv;
            }
        }
        for (int l = 0; l < nxw; ++l) {
            const double *wl = Wt + (size_t)l * n;
            double a0 = wl[j], a1 = cnt > 1 ? wl[j + 1] : 0.0;
            for (int v = 0; v < nv; ++v) {
                v4d x = *(const v4d *)(wl + 4 * v);
                ww0[v] += a0 * x;
                if (cnt > 1) ww1[v] += a1 * x;
            }
        }
        for (int v = 0; v < nv; ++v) {
            *(v4d *)(c0 + 4 * v) = acc0[v] + ww0[v];
            if (cnt > 1) *(v4d *)(c1 + 4 * v) = acc1[v] + ww1[v];
        }
    } else {
        for (int q = 0; q < cnt; ++q) {
            const double *h = q ? h1 : h0;
            double *col = q ? c1 : c0;
            int jq = j + q;
            for (int c = 0; c < n; ++c) col[c] = h[c];
            for (int m = 0; m < s->ng; ++m) {
                if (dr[m] == 0.0) continue;
                const double *g = s->G + (size_t)m * n;
                double a = dr[m] * g[jq];
                for (int c = 0; c < n; ++c) col[c] += a * g[c];
            }
            LOCAL(ww, n);
            for (int c = 0; c < n; ++c) ww[c] = 0.0;
            for (int l = 0; l < nxw; ++l) {
                const double *wl = Wt + (size_t)l * n;
                double a = wl[jq];
                for (int c = 0; c < n; ++c) ww[c] += a * wl[c];
            }
            for (int c = 0; c < n; ++c) col[c] += ww[c];
        }
    }
    m0[j] = c0[j];
    if (cnt > 1) m0[j + 1] = c1[j + 1];
}

INLINE int back_stage(ripm_t *w, int k, int factor, const int nx, const int nu,
                      const int nx1, const int nu1)
{
    stage_t *s = &w->st[k];
    const int n = nu + nx, ng = s->ng;
    double *M = s->M;
    /* tmp: the right-hand side wv (n), the boxes' weights dd (n, on the diagonal), the
       general rows' weights dr (ng), [B A]' and W' (n x nx1 each) */
    double *wv = w->tmp, *dd = wv + n, *dr = dd + n, *BAt = dr + ng, *Wt = BAt + (size_t)n * nx1;
    double *m0 = Wt + (size_t)n * nx1, *Hf = m0 + n;
    if (factor) {
        /* [B A]' (column i: row i of [B A]) and H whole (its columns: [R; S] and [S'; Q]),
           written first: read back as vectors only after the rows' pass, once the scalar
           stores have left the store buffer (read at once, every load waited for them) */
        for (int i = 0; i < nx1 && k < w->N; ++i) {
            double *col = BAt + (size_t)i * n;
            for (int c = 0; c < nu; ++c) col[c] = s->B[i + c * nx1];
            for (int c = 0; c < nx; ++c) col[nu + c] = s->A[i + c * nx1];
        }
        for (int j = 0; j < nu; ++j) {
            double *col = Hf + (size_t)j * n;
            for (int c = 0; c < nu; ++c) col[c] = s->R[c + j * nu];
            for (int c = 0; c < nx; ++c) col[nu + c] = s->S[j + c * nu];
        }
        for (int j = 0; j < nx; ++j) {
            double *col = Hf + (size_t)(nu + j) * n;
            for (int c = 0; c < nu; ++c) col[c] = s->S[c + j * nu];
            for (int c = 0; c < nx; ++c) col[nu + c] = s->Q[c + j * nx];
        }
    }
    for (int c = 0; c < nu; ++c) wv[c] = s->ru[c];
    for (int c = 0; c < nx; ++c) wv[nu + c] = s->rx[c];
    if (factor) for (int c = 0; c < n; ++c) dd[c] = 0.0;
    for (int i = 0; i < s->nr; ++i) {
        int j = SLACK(w, s, i);
        double Dl = 0.0, Dh = 0.0, al = 0.0, ah = 0.0;
        if (s->ae[i] == 3.0) {
            /* a free slack's penalty: Hessian Z g g' (its gradient is in the residual) */
            int js = s->idxs[i];
            s->ql[i] = s->qh[i] = 0.0;
            if (factor)
                row_weight(s, i, nu, s->role[i] < 0.0 ? s->Zl[js] : s->Zu[js], dr, dd);
            continue;
        }
        if (s->ae[i] != 0.0) {
            /* regularised equality g'dv (+ dsl - dsu) - delta dnu = -r: with the slacks
               eliminated, dnu = (g'dv + rho) / de, de = delta (+ 1 / Wl + 1 / Wh) */
            double de = w->delta, rho = s->rtl[i];
            if (s->ae[i] == 2.0) {
                double Dsl = s->lam_ls[j] / s->tsl[j], Dsu = s->lam_us[j] / s->tsu[j];
                double Wl = s->Zl[j] + Dsl, Wh = s->Zu[j] + Dsu;
                double bl = -s->rcsl[j] / s->tsl[j] + Dsl * s->rtsl[j];
                double bh = -s->rcsu[j] / s->tsu[j] + Dsu * s->rtsu[j];
                s->Wl[j] = Wl; s->Wh[j] = Wh; s->bl[j] = bl; s->bh[j] = bh;
                de += 1.0 / Wl + 1.0 / Wh;
                rho += (bl - s->rsl[j]) / Wl - (bh - s->rsu[j]) / Wh;
            }
            s->ql[i] = de; s->qh[i] = rho;
            if (factor) row_weight(s, i, nu, 1.0 / de, dr, dd);
            row_axpy(s, i, nu, nx, rho / de, wv, wv + nu);
            continue;
        }
        if (s->al[i] != 0.0) {
            Dl = s->ll[i] / s->tl[i];
            al = -s->rcl[i] / s->tl[i] + Dl * s->rtl[i];
        }
        if (s->ah[i] != 0.0) {
            Dh = s->lh[i] / s->th[i];
            ah = -s->rch[i] / s->th[i] + Dh * s->rth[i];
        }
        s->ql[i] = al; s->qh[i] = ah;
        double Dle = Dl, Dhe = Dh, ale = al, ahe = ah;
        if (j >= 0) {
            double Ds = s->lam_ls[j] / s->tsl[j];
            double bl = -s->rcsl[j] / s->tsl[j] + Ds * s->rtsl[j];
            /* eliminating the slack: d_eff = d (Z + d_s) / W, written without the
               cancellation of d (1 - d / W) when d >> Z + d_s */
            double W = s->Zl[j] + Dl + Ds;
            s->bl[j] = bl; s->Wl[j] = W;
            ale = (al * (s->Zl[j] + Ds) - Dl * (bl - s->rsl[j])) / W;
            Dle = Dl * ((s->Zl[j] + Ds) / W);
            Ds = s->lam_us[j] / s->tsu[j];
            double bh = -s->rcsu[j] / s->tsu[j] + Ds * s->rtsu[j];
            W = s->Zu[j] + Dh + Ds;
            s->bh[j] = bh; s->Wh[j] = W;
            ahe = (ah * (s->Zu[j] + Ds) - Dh * (bh - s->rsu[j])) / W;
            Dhe = Dh * ((s->Zu[j] + Ds) / W);
        }
        if (factor) row_weight(s, i, nu, Dle + Dhe, dr, dd);
        row_axpy(s, i, nu, nx, ahe - ale, wv, wv + nu);
    }
    /* the boxes' weights first, then the general rows', then W'W: the order of the sums
       the stage matrix had before (added last, the box weights took a test QP's
       specialised and generic libraries to 24 and 21 iterations) */
    if (factor) for (int j = 0; j < n; ++j) Hf[j + (size_t)j * n] += dd[j];
    if (k < w->N) {
        /* P_{k+1} = Lp Lp', Lp the trailing block of the next stage's factor (its upper
           part is zero) */
        const stage_t *s1 = &w->st[k + 1];
        const int n1 = nu1 + nx1;
        const double *Lp = s1->M + nu1 + (size_t)nu1 * n1, *f = s1->p;
        /* Fb = P_{k+1} r_dyn + p_{k+1} = Lp (Lp' r_dyn) + p_{k+1}; w += [B A]' Fb */
        LOCAL(t, nx1);
        LOCAL(fb, nx1);
        for (int j = 0; j < nx1; ++j) {
            double v = 0.0;
            for (int i = 0; i < nx1; ++i) v += Lp[i + j * n1] * s->rpi[i];
            t[j] = v;
        }
        for (int i = 0; i < nx1; ++i) fb[i] = f[i];
        for (int j = 0; j < nx1; ++j) {
            double a = t[j];
            for (int i = 0; i < nx1; ++i) fb[i] += Lp[i + j * n1] * a;
        }
        for (int c = 0; c < nu; ++c) {
            double v = 0.0;
            for (int l = 0; l < nx1; ++l) v += s->B[l + c * nx1] * fb[l];
            wv[c] += v;
        }
        for (int c = 0; c < nx; ++c) {
            double v = 0.0;
            for (int l = 0; l < nx1; ++l) v += s->A[l + c * nx1] * fb[l];
            wv[nu + c] += v;
        }
        if (factor) {
            /* W' = [B A]' Lp (n x nx1): column l is the sum of the rows i >= l of [B A]
               scaled by Lp[i, l] */
            for (int l = 0; l < nx1; ++l) {
                LOCAL(acc, n);
                for (int c = 0; c < n; ++c) acc[c] = 0.0;
                for (int i = l; i < nx1; ++i) {
                    double a = Lp[i + l * n1];
                    for (int c = 0; c < n; ++c) acc[c] += a * BAt[c + (size_t)i * n];
                }
                for (int c = 0; c < n; ++c) Wt[c + (size_t)l * n] = acc[c];
            }
        }
    }
    if (factor) {
        /* M = H + sum_i d_i g_i g_i' + W'W, whole, two columns at a time (independent
           of each other: no chain of latencies) */
        const int nxw = k < w->N ? nx1 : 0;
        int j = 0;
        for (; j + 1 < n; j += 2) stage_cols(s, n, nxw, j, 2, Hf, dr, Wt, M, m0);
        if (j < n) stage_cols(s, n, nxw, j, 1, Hf, dr, Wt, M, m0);
        /* and its Cholesky factor in place */
        int bad = NXC > 0 && n == NUC + NXC && nu == NUC ? chol_c(M, m0, w->pivot_eps)
                                                            : chol_g(M, m0, w->pivot_eps, n, nu);
        if (bad) return k;
    }
    {
        /* lr = L^-1 w_u, p = w_x - G lr: the columns of L subtracted in turn */
        LOCAL(y, n);
        for (int r = 0; r < n; ++r) y[r] = wv[r];
        for (int c = 0; c < nu; ++c) {
            double l = y[c] / M[c + c * n];
            s->lr[c] = l;
            for (int r = 0; r < n; ++r) y[r] -= l * M[r + c * n];
        }
        for (int i = 0; i < nx; ++i) s->p[i] = y[nu + i];
    }
    return -1;
}

KERNEL static int back_c(ripm_t *w, int k, int f)
{
    return back_stage(w, k, f, NXC, NUC, NXC, NUC);
}
static int back_g(ripm_t *w, int k, int f)
{
    stage_t *s = &w->st[k];
    return back_stage(w, k, f, s->nx, s->nu, s->nx1, k < w->N ? w->st[k + 1].nu : 0);
}

static int backward(ripm_t *w, int factor)
{
    for (int k = w->N; k >= 0; --k) {
        if (k - PF_AHEAD >= 0) prefetch_stage(&w->st[k - PF_AHEAD], factor);
        int bad = specialised(w, k) ? back_c(w, k, factor) : back_g(w, k, factor);
        if (bad >= 0) return bad;
    }
    return -1;
}

/* One stage of the forward pass: steps of u, x_{k+1}, pi_k, then of the rows' t and
   lambda and of the slacks. */
INLINE void fwd_stage(ripm_t *w, int k, const int nx, const int nu, const int nx1,
                      const int nu1)
{
    stage_t *s = &w->st[k];
    const int n = nu + nx;
    const double *Lm = s->M;
    double *y = w->tmp;
    for (int c = 0; c < nu; ++c) {
        double v = s->lr[c];
        for (int i = 0; i < nx; ++i) v += Lm[nu + i + c * n] * s->dx[i];
        y[c] = v;
    }
    for (int r = nu - 1; r >= 0; --r) {
        double v = y[r];
        for (int c = r + 1; c < nu; ++c) v -= Lm[c + r * n] * y[c];
        y[r] = v / Lm[r + r * n];
    }
    for (int c = 0; c < nu; ++c) s->du[c] = -y[c];
    if (k < w->N) {
        stage_t *t = &w->st[k + 1];
        const int n1 = nu1 + nx1;
        const double *Lp = t->M + nu1 + (size_t)nu1 * n1;
        double *dxn = t->dx, *z = y + n;
        for (int l = 0; l < nx1; ++l) dxn[l] = s->rpi[l];
        dynamics_add(s, nx, nu, nx1, s->dx, s->du, dxn);
        /* dpi = P_{k+1} dx_{k+1} + p_{k+1} = Lp (Lp' dx_{k+1}) + p_{k+1} */
        for (int j = 0; j < nx1; ++j) {
            double v = 0.0;
            for (int i = 0; i < nx1; ++i) v += Lp[i + j * n1] * dxn[i];
            z[j] = v;
        }
        for (int i = 0; i < nx1; ++i) s->dpi[i] = t->p[i];
        for (int j = 0; j < nx1; ++j) {
            double a = z[j];
            for (int i = 0; i < nx1; ++i) s->dpi[i] += Lp[i + j * n1] * a;
        }
    }
    for (int i = 0; i < s->nr; ++i) {
        int j = SLACK(w, s, i);
        double dg = row_dot(s, i, nu, nx, s->du, s->dx);
        if (s->ae[i] == 3.0) { s->dll[i] = s->dlh[i] = 0.0; continue; }  /* from g */
        if (s->ae[i] != 0.0) {
            double dnu = (dg + s->qh[i]) / s->ql[i];
            s->dll[i] = dnu;
            if (s->ae[i] == 2.0) {
                double dsl = (s->bl[j] - s->rsl[j] - dnu) / s->Wl[j];
                double dsu = (s->bh[j] - s->rsu[j] + dnu) / s->Wh[j];
                s->dsl[j] = dsl; s->dsu[j] = dsu;
                s->dlsl[j] = s->bl[j] - s->lam_ls[j] / s->tsl[j] * dsl;
                s->dlsu[j] = s->bh[j] - s->lam_us[j] / s->tsu[j] * dsu;
                s->dtsl[j] = dsl - s->rtsl[j];
                s->dtsu[j] = dsu - s->rtsu[j];
            }
            continue;
        }
        double Dl = s->al[i] != 0.0 ? s->ll[i] / s->tl[i] : 0.0;
        double Dh = s->ah[i] != 0.0 ? s->lh[i] / s->th[i] : 0.0;
        double dsl = 0.0, dsu = 0.0;
        if (j >= 0) {
            dsl = (-s->rsl[j] + s->ql[i] + s->bl[j] - Dl * dg) / s->Wl[j];
            dsu = (-s->rsu[j] + s->qh[i] + s->bh[j] + Dh * dg) / s->Wh[j];
            s->dsl[j] = dsl; s->dsu[j] = dsu;
            s->dlsl[j] = s->bl[j] - s->lam_ls[j] / s->tsl[j] * dsl;
            s->dlsu[j] = s->bh[j] - s->lam_us[j] / s->tsu[j] * dsu;
            s->dtsl[j] = dsl - s->rtsl[j];
            s->dtsu[j] = dsu - s->rtsu[j];
        }
        s->dll[i] = 0.0; s->dtl[i] = 0.0; s->dlh[i] = 0.0; s->dth[i] = 0.0;
        if (s->al[i] != 0.0) {
            s->dll[i] = s->ql[i] - Dl * dg - Dl * dsl;
            s->dtl[i] = -s->rtl[i] + dg + dsl;
        }
        if (s->ah[i] != 0.0) {
            s->dlh[i] = s->qh[i] + Dh * dg - Dh * dsu;
            s->dth[i] = -s->rth[i] - dg + dsu;
        }
    }
}

KERNEL static void fwd_c(ripm_t *w, int k) { fwd_stage(w, k, NXC, NUC, NXC, NUC); }
static void fwd_g(ripm_t *w, int k)
{
    stage_t *s = &w->st[k];
    fwd_stage(w, k, s->nx, s->nu, s->nx1, k < w->N ? w->st[k + 1].nu : 0);
}

static void forward(ripm_t *w)
{
    for (int k = 0; k <= w->N; ++k) {
        if (k + PF_AHEAD <= w->N) prefetch_stage(&w->st[k + PF_AHEAD], 0);
        if (specialised(w, k)) fwd_c(w, k); else fwd_g(w, k);
    }
}

/* Iterative refinement. Every residual r += J e for a step e (so r becomes the residual
   r + J step of the Newton system); returns the largest |entry| of the updated residuals. */
INLINE double jres_stage(ripm_t *w, int k, const int nx, const int nu, const int nx1)
{
    stage_t *s = &w->st[k];
    double m = 0.0;
    const double *dpim = k > 0 ? w->st[k - 1].dpi : NULL;
    lagrangian_grad(s, nx, nu, nx1, s->du, s->dx, s->dpi, dpim, s->ru, s->rx);
    for (int j = 0; j < NSL(w, s); ++j) {
        s->rsl[j] += s->Zl[j] * s->dsl[j] - s->dlsl[j];
        s->rsu[j] += s->Zu[j] * s->dsu[j] - s->dlsu[j];
        s->rtsl[j] += s->dtsl[j] - s->dsl[j];
        s->rtsu[j] += s->dtsu[j] - s->dsu[j];
        s->rcsl[j] += s->lam_ls[j] * s->dtsl[j] + s->tsl[j] * s->dlsl[j];
        s->rcsu[j] += s->lam_us[j] * s->dtsu[j] + s->tsu[j] * s->dlsu[j];
        m = MAXR(MAXR(m, fabs(s->rtsl[j])), fabs(s->rtsu[j]));
        m = MAXR(MAXR(m, fabs(s->rcsl[j])), fabs(s->rcsu[j]));
    }
    for (int i = 0; i < s->nr; ++i) {
        int j = SLACK(w, s, i);
        double dg = row_dot(s, i, nu, nx, s->du, s->dx);
        if (s->ae[i] != 0.0) {
            s->rtl[i] += dg - w->delta * s->dll[i];
            if (s->ae[i] == 2.0) {
                s->rtl[i] += s->dsl[j] - s->dsu[j];
                s->rsl[j] += s->dll[i];
                s->rsu[j] -= s->dll[i];
            }
            row_axpy(s, i, nu, nx, s->dll[i], s->ru, s->rx);
            m = MAXR(m, fabs(s->rtl[i]));
            continue;
        }
        if (s->al[i] != 0.0) {
            s->rtl[i] += s->dtl[i] - dg - (j >= 0 ? s->dsl[j] : 0.0);
            s->rcl[i] += s->ll[i] * s->dtl[i] + s->tl[i] * s->dll[i];
            if (j >= 0) s->rsl[j] -= s->dll[i];
            m = MAXR(MAXR(m, fabs(s->rtl[i])), fabs(s->rcl[i]));
        }
        if (s->ah[i] != 0.0) {
            s->rth[i] += s->dth[i] + dg - (j >= 0 ? s->dsu[j] : 0.0);
            s->rch[i] += s->lh[i] * s->dth[i] + s->th[i] * s->dlh[i];
            if (j >= 0) s->rsu[j] -= s->dlh[i];
            m = MAXR(MAXR(m, fabs(s->rth[i])), fabs(s->rch[i]));
        }
        row_axpy(s, i, nu, nx, s->dlh[i] - s->dll[i], s->ru, s->rx);
    }
    for (int j = 0; j < NSL(w, s); ++j) m = MAXR(MAXR(m, fabs(s->rsl[j])), fabs(s->rsu[j]));
    for (int i = 0; i < nu; ++i) m = MAXR(m, fabs(s->ru[i]));
    for (int i = 0; i < nx; ++i) m = MAXR(m, fabs(s->rx[i]));
    if (k < w->N) {
        const double *dxn = w->st[k + 1].dx;
        double *rp = s->rpi;
        for (int l = 0; l < nx1; ++l) rp[l] -= dxn[l];
        dynamics_add(s, nx, nu, nx1, s->dx, s->du, rp);
        for (int l = 0; l < nx1; ++l) m = MAXR(m, fabs(rp[l]));
    }
    return m;
}

KERNEL static double jres_c(ripm_t *w, int k) { return jres_stage(w, k, NXC, NUC, NXC); }
static double jres_g(ripm_t *w, int k)
{
    stage_t *s = &w->st[k];
    return jres_stage(w, k, s->nx, s->nu, s->nx1);
}

static double newton_residuals(ripm_t *w)
{
    double m = 0.0;
    for (int k = 0; k <= w->N; ++k)
        m = MAXR(m, specialised(w, k) ? jres_c(w, k) : jres_g(w, k));
    return m;
}

/* Up to `rounds` corrections of the step in w->dir by the same factor while its Newton
   residual exceeds `good`: solve J e = -(r + J step), keep step + e only while that lowers
   the Newton residual (a correction computed from a factor spoilt by rounding can raise
   it). */
static void refine(ripm_t *w, int rounds, double good)
{
    double *saved = w->dir + w->ndir;
    if (rounds <= 0) return;
    double res = newton_residuals(w);
    for (int it = 0; it < rounds && res > good; ++it) {
        memcpy(saved, w->dir, sizeof(double) * w->ndir);
        backward(w, 0);
        forward(w);
        double res1 = newton_residuals(w);  /* r + J (step + e) */
        for (size_t i = 0; i < w->ndir; ++i) w->dir[i] += saved[i];
        if (!(res1 < res)) { memcpy(w->dir, saved, sizeof(double) * w->ndir); break; }
        res = res1;
    }
}

/* ------------------------------------------------------------------ step */
static double max_step(const double *v, const double *dv, const double *on, int n, double a)
{
    for (int i = 0; i < n; ++i)
        if ((on == NULL || on[i] != 0.0) && dv[i] < 0.0 && -v[i] / dv[i] < a) a = -v[i] / dv[i];
    return a;
}

/* largest step keeping every t and lambda positive (1e300 if none limits it) */
static double step_length(ripm_t *w)
{
    double a = 1e300;
    for (int k = 0; k <= w->N; ++k) {
        stage_t *s = &w->st[k];
        a = max_step(s->tl, s->dtl, s->al, s->nr, a);
        a = max_step(s->ll, s->dll, s->al, s->nr, a);
        a = max_step(s->th, s->dth, s->ah, s->nr, a);
        a = max_step(s->lh, s->dlh, s->ah, s->nr, a);
        a = max_step(s->tsl, s->dtsl, NULL, NSL(w, s), a);
        a = max_step(s->lam_ls, s->dlsl, NULL, NSL(w, s), a);
        a = max_step(s->tsu, s->dtsu, NULL, NSL(w, s), a);
        a = max_step(s->lam_us, s->dlsu, NULL, NSL(w, s), a);
    }
    return a;
}

/* mean lambda t after a step a (for Mehrotra's centring) */
static double mu_after(ripm_t *w, double a)
{
    double sum = 0.0;
    long nc = 0;
    for (int k = 0; k <= w->N; ++k) {
        stage_t *s = &w->st[k];
        for (int i = 0; i < s->nr; ++i) {
            if (s->al[i] != 0.0) {
                sum += (s->ll[i] + a * s->dll[i]) * (s->tl[i] + a * s->dtl[i]); ++nc;
            }
            if (s->ah[i] != 0.0) {
                sum += (s->lh[i] + a * s->dlh[i]) * (s->th[i] + a * s->dth[i]); ++nc;
            }
        }
        for (int j = 0; j < NSL(w, s); ++j) {
            sum += (s->lam_ls[j] + a * s->dlsl[j]) * (s->tsl[j] + a * s->dtsl[j]);
            sum += (s->lam_us[j] + a * s->dlsu[j]) * (s->tsu[j] + a * s->dtsu[j]);
            nc += 2;
        }
    }
    return nc ? sum / nc : 0.0;
}

static void axpy(double *v, const double *dv, int n, double a)
{
    for (int i = 0; i < n; ++i) v[i] += a * dv[i];
}

static void take_step(ripm_t *w, double a)
{
    for (int k = 0; k <= w->N; ++k) {
        stage_t *s = &w->st[k];
        axpy(s->u, s->du, s->nu, a); axpy(s->x, s->dx, s->nx, a);
        axpy(s->pi, s->dpi, s->nx1, a);
        axpy(s->tl, s->dtl, s->nr, a); axpy(s->ll, s->dll, s->nr, a);
        axpy(s->th, s->dth, s->nr, a); axpy(s->lh, s->dlh, s->nr, a);
        axpy(s->sl, s->dsl, NSL(w, s), a); axpy(s->su, s->dsu, NSL(w, s), a);
        axpy(s->tsl, s->dtsl, NSL(w, s), a); axpy(s->lam_ls, s->dlsl, NSL(w, s), a);
        axpy(s->tsu, s->dtsu, NSL(w, s), a); axpy(s->lam_us, s->dlsu, NSL(w, s), a);
    }
}

static void write_duals(ripm_t *w)
{
    for (int k = 0; k <= w->N; ++k) {
        stage_t *s = &w->st[k];
        int nb = s->nbu + s->nbx;
        for (int i = 0; i < s->nr; ++i) {
            double l = s->al[i] != 0.0 ? s->ll[i] : 0.0, h = s->ah[i] != 0.0 ? s->lh[i] : 0.0;
            if (s->ae[i] != 0.0) { l = fmax(-s->ll[i], 0.0); h = fmax(s->ll[i], 0.0); }
            if (i < nb) { s->lam_lb[i] = l; s->lam_ub[i] = h; }
            else { s->lam_lg[i - nb] = l; s->lam_ug[i - nb] = h; }
        }
    }
}

/* arg: tol_stat, tol_eq, tol_ineq, tol_comp, mu0, thr (start slack floor), tau (fraction
   to the boundary), alpha_min, the regularisation delta of equality rows, refinement
   rounds, mu below which to refine;
   out: iterations, res_stat, res_eq, res_ineq, res_comp, last step, stage of a failed
   factorisation (-1).
   Returns 0 solved, 1 iteration cap, 2 minimum step, 3 not finite, 4 factorisation. */
int ripm_solve(void *ws, int iter_max, const double *arg, double *out)
{
    ripm_t *w = ws;
    double res[5] = {0.0, 0.0, 0.0, 0.0, 0.0}, a = 0.0;
    int it = 0, status = 1, bad = -1;
    w->delta = arg[8];
    start(w, arg[4], arg[5]);
    for (;;) {
        residuals(w, res);
        if (!(isfinite(res[0]) && isfinite(res[1]) && isfinite(res[2]) && isfinite(res[3]))) {
            status = 3; break;
        }
        if (res[0] <= arg[0] && res[1] <= arg[1] && res[2] <= arg[2] && res[3] <= arg[3]) {
            status = 0; break;
        }
        if (it >= iter_max) { status = 1; break; }
        double mu = res[4];
        comp_rhs(w, 0, 0.0);
        bad = backward(w, 1);
        if (bad >= 0) { status = 4; break; }
        forward(w);
        double aa = fmin(1.0, step_length(w));
        double sigma = mu > 0.0 ? pow(mu_after(w, aa) / mu, 3.0) : 0.0;
        if (sigma > 1.0) sigma = 1.0;
        /* never aim below a tenth of the complementarity tolerance: beyond it the
           weights lambda / t of active rows only cost accuracy */
        double smu = fmax(sigma * mu, 0.1 * arg[3]);
        comp_rhs(w, 1, smu);
        backward(w, 0);
        forward(w);
        double ac = step_length(w);
        if (ac < 0.5 * aa) {
            /* the second-order term spoilt the step (on a nearly flat input between
               the two sides of its box it flips the input from side to side): try
               the centred step without it and keep the longer one */
            double *saved = w->dir + w->ndir;
            memcpy(saved, w->dir, sizeof(double) * w->ndir);
            comp_rhs(w, 0, smu);
            backward(w, 0);
            forward(w);
            double ap = step_length(w);
            if (ap > ac) ac = ap;
            else memcpy(w->dir, saved, sizeof(double) * w->ndir);
        }
        if (mu < arg[10]) {
            refine(w, (int)arg[9], fmin(arg[0], fmin(arg[1], arg[2])));
            ac = step_length(w);
        }
        a = fmin(1.0, fmax(arg[6], 1.0 - mu) * ac);
        take_step(w, a);
        ++it;
        if (a < arg[7]) { residuals(w, res); status = 2; break; }
    }
    write_duals(w);
    out[0] = it; out[1] = res[0]; out[2] = res[1]; out[3] = res[2]; out[4] = res[3];
    out[5] = a; out[6] = bad;
    return status;
}

/* ------------------------------------------------------------------ guessed active set */
/* The rows of each stage in order, stages in order; act[r] for a row's side: -1 / 1 lower /
   upper side active with its slack (if any) at its bound, -3 / 3 active with the slack free
   (a soft row missed by ls > lls or us > lus), 0 inactive. Roles: -1, 1 and 2 (an equality
   row, or a softened one met with both slacks at their bounds) are equalities g = target
   (lg - lls, ug + lus, lg - lls + lus); -3 / 3 keep the slack's penalty as a function of g,
   ls = c - g or us = g - c (c in lo); inactive rows are left out. */
static void start_eqp(ripm_t *w, const signed char *act)
{
    size_t r = 0;
    zero_primal(w);
    gather_rows(w);
    for (int k = 0; k <= w->N; ++k) {
        stage_t *s = &w->st[k];
        for (int i = 0; i < s->nr; ++i, ++r) {
            double lo, hi;
            int hl, hh;
            row_bounds(s, i, &lo, &hi, &hl, &hh);
            int j = s->idxs[i], eq = hl && hh && lo == hi, a = act[r];
            double sl0 = j >= 0 ? s->lls[j] : 0.0, su0 = j >= 0 ? s->lus[j] : 0.0;
            double role = 0.0, c = lo;
            if (eq && j >= 0 && a == -3) { role = -3.0; c = lo + su0; }
            else if (eq && j >= 0 && a == 3) { role = 3.0; c = lo - sl0; }
            else if (eq) { role = 2.0; c = lo - sl0 + su0; }
            else if (a == -1 && hl) { role = -1.0; c = lo - sl0; }
            else if (a == 1 && hh) { role = 1.0; c = hi + su0; }
            else if (a == -3 && hl && j >= 0) role = -3.0;
            else if (a == 3 && hh && j >= 0) { role = 3.0; c = hi; }
            s->role[i] = role; s->sides[i] = hl + 2 * hh + 4 * eq;
            s->lo[i] = role != 0.0 ? c : lo; s->hi[i] = hi;
            s->ae[i] = role == 0.0 ? 0.0 : fabs(role) == 3.0 ? 3.0 : 1.0;
            s->al[i] = s->ah[i] = 0.0;
            s->ll[i] = s->lh[i] = 0.0; s->tl[i] = s->th[i] = 1.0;
        }
    }
}

/* A row's solution on the guessed set at the iterate (g: its value): the multipliers of
   its sides and, for a soft row, its slacks and their bounds' multipliers in the
   interior point's conventions (a softened equality g - lg + ls - us = 0 has one
   multiplier nu on both slacks, its sides max(-nu, 0), max(nu, 0)). */
typedef struct { double lam_l, lam_h, sl, su, mls, mus; } rowsol_t;

INLINE rowsol_t row_solution(const stage_t *s, int i, double g)
{
    rowsol_t o = {0.0, 0.0, 0.0, 0.0, 0.0, 0.0};
    int j = s->idxs[i], eq = ((int)s->sides[i] & 4) != 0;
    double role = s->role[i], nu = s->ll[i];
    if (role == -1.0) o.lam_l = -nu;
    else if (role == 1.0) o.lam_h = nu;
    else if (role == 2.0) { o.lam_l = fmax(-nu, 0.0); o.lam_h = fmax(nu, 0.0); }
    if (j < 0) return o;
    o.sl = s->lls[j]; o.su = s->lus[j];
    if (role == -3.0) {
        o.sl = s->lo[i] - g; o.lam_l = s->Zl[j] * o.sl + s->zl[j]; nu = -o.lam_l;
    } else if (role == 3.0) {
        o.su = g - s->lo[i]; o.lam_h = s->Zu[j] * o.su + s->zu[j]; nu = o.lam_h;
    }
    if (eq) {
        o.mls = s->Zl[j] * o.sl + s->zl[j] + nu;
        o.mus = s->Zu[j] * o.su + s->zu[j] - nu;
        o.lam_l = fmax(-nu, 0.0); o.lam_h = fmax(nu, 0.0);
    } else {
        o.mls = s->Zl[j] * o.sl + s->zl[j] - o.lam_l;
        o.mus = s->Zu[j] * o.su + s->zu[j] - o.lam_h;
    }
    return o;
}

/* Is the solution on the guessed set the QP's optimum? Every left-out side met and every
   free slack above its bound (within tol_ineq), every active side's multiplier and every
   slack bound's multiplier >= 0 (within tol_dual). Returns the number of rows that fail;
   *kbad the first one's stage. With act, each failing row's entry becomes the guess an
   active-set step makes: a violated side active, a side with the wrong multiplier left
   out, a held slack with a negative multiplier free, a free slack below its bound held. */
static long check_eqp(ripm_t *w, double tol_ineq, double tol_dual, int *kbad,
                      signed char *act)
{
    long nbad = 0;
    size_t r = 0;
    for (int k = 0; k <= w->N; ++k) {
        stage_t *s = &w->st[k];
        for (int i = 0; i < s->nr; ++i, ++r) {
            int j = s->idxs[i], sd = (int)s->sides[i], ok = 1;
            double role = s->role[i], g = row_dot(s, i, s->nu, s->nx, s->u, s->x);
            rowsol_t o = row_solution(s, i, g);
            signed char a = act ? act[r] : 0;
            if (role == 0.0) {
                double sl0 = j >= 0 ? s->lls[j] : 0.0, su0 = j >= 0 ? s->lus[j] : 0.0;
                if ((sd & 1) && g - s->lo[i] + sl0 < -tol_ineq) { ok = 0; a = -1; }
                else if ((sd & 2) && s->hi[i] - g + su0 < -tol_ineq) { ok = 0; a = 1; }
            }
            if (o.lam_l < -tol_dual || o.lam_h < -tol_dual) { ok = 0; a = 0; }
            else if (j >= 0) {
                int eq = (sd & 4) != 0;
                if (o.sl < s->lls[j] - tol_ineq || o.su < s->lus[j] - tol_ineq) {
                    ok = 0; a = eq ? 0 : role < 0.0 ? -1 : 1;
                } else if (o.mls < -tol_dual) { ok = 0; a = -3; }
                else if (o.mus < -tol_dual) { ok = 0; a = 3; }
            }
            if (!ok) {
                if (!nbad) *kbad = k;
                ++nbad;
                if (act) act[r] = a;
            }
        }
    }
    return nbad;
}

static void write_eqp(ripm_t *w)
{
    for (int k = 0; k <= w->N; ++k) {
        stage_t *s = &w->st[k];
        int nb = s->nbu + s->nbx;
        for (int i = 0; i < s->nr; ++i) {
            int j = s->idxs[i];
            rowsol_t o = row_solution(s, i, row_dot(s, i, s->nu, s->nx, s->u, s->x));
            double l = fmax(o.lam_l, 0.0), h = fmax(o.lam_h, 0.0);
            if (i < nb) { s->lam_lb[i] = l; s->lam_ub[i] = h; }
            else { s->lam_lg[i - nb] = l; s->lam_ug[i - nb] = h; }
            if (j >= 0) {
                s->sl[j] = o.sl; s->su[j] = o.su;
                s->lam_ls[j] = fmax(o.mls, 0.0); s->lam_us[j] = fmax(o.mus, 0.0);
            }
        }
    }
}

/* Solve the QP on the guessed set act: Newton steps on that equality-constrained QP (its
   matrix does not depend on the iterate, so one factorisation; the later steps correct
   the regularisation delta of the equality rows), then the optimality check; while it
   fails and rounds remain, the next guess is act corrected row by row (check_eqp) and act
   holds the last set tried. arg and out as ripm_solve (out[7]: rows failing the last
   check, out[8]: the corrections made). Returns 0 solved and optimal, 5 solved on the
   guess but not the QP's optimum, else as ripm_solve. */
static int eqp_round(ripm_t *w, signed char *act, int correct, int iter_max,
                     const double *arg, double *res, int *it, int *bad, int *kbad, long *nbad);

int ripm_eqp(void *ws, signed char *act, int rounds, int iter_max, const double *arg,
             double *out)
{
    ripm_t *w = ws;
    double res[5] = {0.0, 0.0, 0.0, 0.0, 0.0};
    int it = 0, status = 1, bad = -1, kbad = -1, round = 0;
    long nbad = 0;
    w->delta = arg[8];
    w->pivot_eps = 1e-13;  /* see eqp_round */
    w->eqp = 1;
    for (;; ++round) {
        status = eqp_round(w, act, round < rounds, iter_max, arg, res, &it, &bad, &kbad,
                           &nbad);
        if (status != 5 || round >= rounds) break;
    }
    if (status == 0) write_eqp(w);
    w->eqp = 0;
    w->pivot_eps = 0.0;
    out[0] = it; out[1] = res[0]; out[2] = res[1]; out[3] = res[2]; out[4] = res[3];
    out[5] = 1.0; out[6] = bad >= 0 ? bad : kbad; out[7] = (double)nbad; out[8] = round;
    return status;
}

/* One guess: its Newton steps (added to *it) and check; correct: let the check write the
   next guess into act. */
static int eqp_round(ripm_t *w, signed char *act, int correct, int iter_max,
                     const double *arg, double *res, int *it, int *bad, int *kbad, long *nbad)
{
    int status = 1, steps = 0;
    signed char *fix = correct ? act : NULL;
    /* (pivot_eps = 1e-13: a pivot below ~50 n eps_mach of its diagonal is rounding; taken
       as real, 1 / sqrt(pivot) amplifies the noise: measured on the bench QP's docking
       equalities, the steps stalled at rates 0.5-0.9 with the test at 0, at 1e-13 they
       take 1-3 steps; the interior point keeps 0: 1e-13 ended a test QP at the minimum
       step) */
    start_eqp(w, act);
    *bad = -1;
    for (;;) {
        residuals(w, res);
        if (!(isfinite(res[0]) && isfinite(res[1]) && isfinite(res[2]))) { status = 3; break; }
        if (res[0] <= arg[0] && res[1] <= arg[1] && res[2] <= arg[2]) {
            *nbad = check_eqp(w, arg[2], arg[0], kbad, fix);
            status = *nbad ? 5 : 0;
            break;
        }
        /* after the first step the iterate is within ~delta |nu| of the guess's optimum:
           a row failing by more than 1e-5 stays failed (a wrong guess costs one step) */
        if (steps == 1 && (*nbad = check_eqp(w, fmax(arg[2], 1e-5), fmax(arg[0], 1e-5), kbad,
                                             fix))) {
            status = 5; break;
        }
        if (steps >= iter_max) { status = 1; break; }
        *bad = backward(w, steps == 0);
        if (*bad >= 0) { status = 4; break; }
        forward(w);
        take_step(w, 1.0);
        ++steps; ++*it;
    }
    return status;
}

/* The active set at the last ripm_solve's iterate, as act of ripm_eqp: a side is active
   where its multiplier exceeds its t, its slack free where the slack's t exceeds its
   bound's multiplier; equality rows 0 (always equalities), a softened equality -3 / 3
   where a slack is free. */
void ripm_active(void *ws, signed char *act)
{
    ripm_t *w = ws;
    size_t r = 0;
    for (int k = 0; k <= w->N; ++k) {
        const stage_t *s = &w->st[k];
        for (int i = 0; i < s->nr; ++i, ++r) {
            int j = s->idxs[i];
            int freel = j >= 0 && s->tsl[j] > s->lam_ls[j];
            int freeh = j >= 0 && s->tsu[j] > s->lam_us[j];
            signed char a = 0;
            if (s->ae[i] == 2.0) a = freel ? -3 : freeh ? 3 : 0;
            else if (s->ae[i] != 0.0) a = 0;
            else if (s->al[i] != 0.0 && s->ll[i] > s->tl[i]) a = freel ? -3 : -1;
            else if (s->ah[i] != 0.0 && s->lh[i] > s->th[i]) a = freeh ? 3 : 1;
            act[r] = a;
        }
    }
}
