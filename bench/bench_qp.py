"""Benchmark of the constrained NOILC update as a sparse QP (SPEC sections 6 and 9).

Prints, for N in {800, 3200, 8000}, the time to build the sparsity pattern, to refill the
values for a new trial, the OSQP setup (first trial: symbolic + numeric factorisation),
the OSQP update (new values, refactorisation) and the solve, plus an interior-point solve
for reference, and the dense condensed QP at N = 800 for comparison.

Model: the ``ilc_opt.quadrotor`` euler model (12 states, 4 inputs) with an LQR in the
loop, linearised along a simulated trial (the total rotor input U1..U4 is an auxiliary
signal); falls back to a random stable 12-state/4-input LTV if that module is missing.
Constraints: rotor-speed polytope on the total input at every sample, an altitude floor,
a cable tube over a third of the trial and docking at rest at the end.

Run: ``.venv/bin/python bench/bench_qp.py [--sizes 800 3200 8000] [--no-dense]``.
"""

from __future__ import annotations

import argparse
import importlib.util
import time

import numpy as np
import scipy.sparse as sp

from ilc_opt.constraints import SignalBounds, samples_in
from ilc_opt.domains.quadrotor import (
    HEADING_FRAME,
    cable_line,
    cable_tube,
    docking,
    rotor_speed_limits,
)
from ilc_opt.ltv import LTV, Signal
from ilc_opt.qp import NormOptimalQP, QPSolver, build_condensed
from ilc_opt.reference import Reference
from ilc_opt.weights import expand_weight, masked_output_weight


def quad_trial(N: int, dt: float = 0.01, seed: int = 0):
    """(ltv, reference, mixing, omega_max) of a closed-loop quadrotor trial."""
    if importlib.util.find_spec("ilc_opt.quadrotor") and importlib.util.find_spec(
        "ilc_opt.feedback"
    ):
        from ilc_opt.domains.quadrotor import quadrotor
        from ilc_opt.feedback import closed_loop, lqr_hover

        quad = quadrotor(dt=dt)
        x0 = quad.hover_state([0.0, 0.0, -1.0])
        fb = lqr_hover(quad, x0, quad.hover_input(),
                       Q=[10, 10, 1, 5, 5, 5, 1, 1, 1, 2, 2, 2], R=[1, 50, 50, 50],
                       heading_frame=HEADING_FRAME)
        cl = closed_loop(quad, fb)
        t = np.arange(N) * dt
        s = np.clip(t / (0.8 * N * dt), 0, 1)
        s = 10 * s**3 - 15 * s**4 + 6 * s**5
        pos = np.outer(s, [4.0, 3.0, -1.5]) + [0.0, 0.0, -1.0]
        exog = {f"ref_{lab}": np.full(N, x0[i]) for i, lab in enumerate(quad.state_labels)}
        exog.update({f"ref_{c}": pos[:, i] for i, c in enumerate("xyz")})
        traj = cl.simulate(x0, np.zeros((N, cl.nu)), w=exog)
        ltv = cl.linearize(traj)
        ref = Reference.full(np.c_[pos + [0.3, 0.2, -0.2], np.zeros(N)], cl.output_labels)
        return ltv, ref, quad.mixing(), 0.9 * quad.omega_max, "quadrotor+LQR"
    # fallback: random stable LTV with a quadrotor-like sparsity (12 states, 4 inputs)
    rng = np.random.default_rng(seed)
    A0 = np.eye(12) + dt * np.diag(np.ones(6), 6) + 0.01 * rng.standard_normal((12, 12))
    A0 *= 0.999 / max(abs(np.linalg.eigvals(A0)))
    B0 = np.zeros((12, 4))
    B0[6:] = dt * rng.standard_normal((6, 4))
    A = np.broadcast_to(A0, (N, 12, 12)) * (1 + 1e-3 * rng.standard_normal((N, 1, 1)))
    C = np.zeros((N, 4, 12))
    C[:, [0, 1, 2, 3], [3, 4, 5, 2]] = 1.0
    labels = ("phi", "theta", "psi", "x", "y", "z", "dphi", "dtheta", "dpsi", "dx", "dy", "dz")
    K = 0.1 * rng.standard_normal((4, 12))
    sig = {f"U{i + 1}": Signal(np.full(N, 1.3 if i == 0 else 0.0), np.broadcast_to(
        -K[i], (N, 12)).copy(), np.broadcast_to(np.eye(4)[i], (N, 4)).copy()) for i in range(4)}
    ltv = LTV(A, np.broadcast_to(B0, (N, 12, 4)).copy(), C, np.zeros((N, 4, 4)), dt=dt,
              x=np.zeros((N + 1, 12)), u=np.zeros((N, 4)), y=np.zeros((N, 4)),
              state_labels=labels, input_labels=("v1", "v2", "v3", "v4"),
              output_labels=("x", "y", "z", "psi"), signals=sig)
    ref = Reference.full(rng.standard_normal((N, 4)) * 0.1, ltv.output_labels)
    b, lb, d = 9.19e-6, 0.168 * 9.19e-6, 0.0245 * 9.19e-6
    M = np.array([[b, b, b, b], [0, lb, 0, -lb], [lb, 0, -lb, 0], [-d, d, -d, d]])
    return ltv, ref, M, 630.0, "random LTV"


def groups_for(ltv: LTV, mixing: np.ndarray, omega_max: float, every: int = 1):
    N, dt = ltv.N, ltv.dt
    T = N * dt
    p0, p1 = ltv.x[int(0.3 * N), 3:6], ltv.x[int(0.6 * N), 3:6]
    if np.linalg.norm(p1 - p0) < 1e-3:
        p0, p1 = np.zeros(3), np.array([1.0, 0.5, -0.3])
    smp = samples_in(0.35 * T, 0.55 * T, dt, N, every=every)
    return [
        rotor_speed_limits(mixing, omega_max, omega_min=50.0, name="rotors"),
        SignalBounds("floor", labels=("z",), upper=-0.3),
        cable_tube(p0, p1, 0.05, smp, name="cable_tube"),
        docking(N - 1, ltv.x[N - 1, 3:6], name="dock"),
    ], (p0, p1, smp)


def bench(N: int, dense: bool, osqp_dense: bool = False) -> None:
    t0 = time.perf_counter()
    ltv, ref, M, om, what = quad_trial(N)
    t_model = time.perf_counter() - t0
    Qm = masked_output_weight(expand_weight("Q", [1.0, 1.0, 1.0, 0.1], N, 4), ref.mask)
    R, S = 1e-3, 0.0
    e = ref.error(ltv.y)
    u = np.zeros((N, ltv.nu))
    groups, (p0, p1, smp) = groups_for(ltv, M, om)
    tracked = Qm.any(axis=(1, 2))

    t0 = time.perf_counter()
    qp = NormOptimalQP(ltv, groups, tracked)
    t_pattern = time.perf_counter() - t0
    t0 = time.perf_counter()
    qp.fill(ltv, e, u, Qm, R, S)
    t_fill = time.perf_counter() - t0
    print(f"\nN = {N} ({what}; model+linearisation {t_model:.2f} s): n = {qp.n} variables, "
          f"m = {qp.m} rows, nnz(P) = {qp.P.nnz}, nnz(A) = {qp.A.nnz}")
    print(f"  pattern build       {t_pattern:8.3f} s")
    print(f"  refill (values)     {t_fill:8.3f} s")

    solver = QPSolver("osqp", fallback=True, eps_abs=1e-5, eps_rel=1e-5)
    r1 = solver.solve(qp)
    rec = r1.record
    print(f"  OSQP trial 1: setup {rec.setup_time:.3f} s, solve {rec.solve_time:.3f} s, "
          f"{rec.iterations} it, status {rec.status!r}, by {rec.solver}, "
          f"viol {rec.max_violation:.1e}  [eps_abs = eps_rel = 1e-5, polish]")
    for a in rec.attempts:
        print(f"      rejected {a['solver']}: {a['status']} ({a['reason']}), "
              f"{a['iterations']} it, {a['setup_time'] + a['solve_time']:.3f} s")
    # trial 2: perturbed values on the same structure (new linearisation + error)
    rng = np.random.default_rng(1)
    ltv2 = LTV(ltv.A * (1 + 1e-3 * rng.standard_normal(ltv.A.shape)), ltv.B, ltv.C, ltv.D,
               dt=ltv.dt, x=ltv.x, u=ltv.u, y=ltv.y, state_labels=ltv.state_labels,
               input_labels=ltv.input_labels, output_labels=ltv.output_labels,
               signals=ltv.signals)
    if r1.ok:
        u2 = u + qp.split(r1.x).du
    else:
        u2 = u
    t0 = time.perf_counter()
    qp.fill(ltv2, 0.5 * e, u2, Qm, R, S)
    t_fill2 = time.perf_counter() - t0
    r2 = solver.solve(qp)
    rec2 = r2.record
    print(f"  OSQP trial 2: refill {t_fill2:.3f} s, update {rec2.update_time:.3f} s, solve "
          f"{rec2.solve_time:.3f} s, {rec2.iterations} it, status {rec2.status!r}, "
          f"by {rec2.solver}, viol {rec2.max_violation:.1e}")
    for name in ("clarabel", "piqp"):
        try:
            ri = QPSolver(name, fallback=False).solve(qp).record
        except Exception as exc:  # noqa: BLE001 - a benchmark reports and goes on
            print(f"  {name}: failed ({exc})")
            continue
        gap = abs(ri.objective - rec2.objective) / max(1.0, abs(ri.objective))
        print(f"  {name:9s}     setup {ri.setup_time:.3f} s, solve {ri.solve_time:.3f} s, "
              f"{ri.iterations} it, status {ri.status!r}, rel. objective gap to OSQP "
              f"{gap:.1e}")
    # every-sample cable *equality* (the ADMM stress case) vs sub-sampled imposition
    if N <= 3200:
        for every in (1, 10):
            g_eq = [cable_line(p0, p1, samples_in(smp[0] * ltv.dt, smp[-1] * ltv.dt, ltv.dt,
                                                  N, every=every), name="cable"),
                    groups[0]]
            qe = NormOptimalQP(ltv, g_eq, tracked)
            qe.fill(ltv, e, u, Qm, R, S)
            re = QPSolver("osqp", fallback=True).solve(qe).record
            tried = ", ".join(f"{a['solver']}: {a['status']}" for a in re.attempts)
            print(f"  cable equality every {every:2d}: {re.solver} {re.status!r} "
                  f"{re.iterations} it, {re.setup_time + re.solve_time:.3f} s"
                  + (f" (after {tried})" if tried else ""))
    if dense and N <= 800:
        t0 = time.perf_counter()
        cq = build_condensed(qp, ltv2, max_size=20000)
        t_cond = time.perf_counter() - t0
        cond = np.linalg.cond(cq.H[: N * ltv.nu, : N * ltv.nu])
        print(f"  dense condensed QP: build {t_cond:.2f} s ({cq.H.shape[0]} vars, "
              f"{cq.G.shape[0]} rows, H {cq.H.nbytes / 1e6:.0f} MB, G {cq.G.nbytes / 1e6:.0f} MB,"
              f" cond(H) {cond:.1e})")
        if importlib.util.find_spec("piqp"):
            import piqp

            s = piqp.DenseSolver()
            s.settings.verbose = False
            t0 = time.perf_counter()
            s.setup(cq.H, cq.f, None, None, cq.G, cq.l, cq.u)
            st = s.solve()
            t_pd = time.perf_counter() - t0
            obj = 0.5 * s.result.x @ cq.H @ s.result.x + cq.f @ s.result.x
            gap = abs(obj - rec2.objective) / max(1.0, abs(obj))
            print(f"  dense condensed QP: PIQP dense {t_pd:.2f} s, {s.result.info.iter} it, "
                  f"{st.name}, rel. objective gap to sparse OSQP {gap:.1e}")
        if osqp_dense:
            dq = _Dense(cq)
            t0 = time.perf_counter()
            rd = QPSolver("osqp", fallback=False).solve(dq).record
            print(f"  dense condensed QP: OSQP setup {rd.setup_time:.2f} s + solve "
                  f"{rd.solve_time:.2f} s, {rd.iterations} it, status {rd.status!r}")


class _Dense:
    """Condensed QP in the OSQP-form protocol (dense matrices stored as CSC)."""

    def __init__(self, cq) -> None:
        self.P = sp.csc_matrix(np.triu(cq.H))
        self.q = cq.f
        self.A = sp.csc_matrix(cq.G)
        self.l, self.u = cq.l, cq.u
        self.pattern = object()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="*", default=[800, 3200, 8000])
    ap.add_argument("--no-dense", action="store_true")
    ap.add_argument("--osqp-dense", action="store_true",
                    help="also run OSQP on the condensed QP (minutes: dense KKT)")
    args = ap.parse_args()
    print("constrained NOILC QP benchmark (OSQP eps_abs = eps_rel = 1e-5, polish on; "
          "Clarabel/PIQP defaults of ilc_opt.qp)")
    for N in args.sizes:
        bench(N, dense=not args.no_dense, osqp_dense=args.osqp_dense)


if __name__ == "__main__":
    main()
