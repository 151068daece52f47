"""Benchmark of the NOILC Riccati sweep (SPEC section 9): prints seconds per update.

Random stable-ish LTV system with nx = 12, nu = 4, ny = 4 (the quadrotor's sizes),
N in {800, 3200, 8000}; best of 5 runs. Run: ``.venv/bin/python bench/bench_riccati.py``.
"""

from __future__ import annotations

import time

import numpy as np

from ilc_opt.laws.riccati import noilc_feedforward, noilc_riccati, riccati_gains
from ilc_opt.ltv import LTV
from ilc_opt.weights import expand_weight

__all__ = ["main"]


def random_ltv(N: int, nx: int, nu: int, ny: int, seed: int = 0) -> LTV:
    rng = np.random.default_rng(seed)
    A = np.eye(nx) + 0.05 * rng.standard_normal((N, nx, nx)) / np.sqrt(nx)
    B = rng.standard_normal((N, nx, nu))
    C = rng.standard_normal((N, ny, nx))
    D = 0.1 * rng.standard_normal((N, ny, nu))
    return LTV(A, B, C, D)


def best_of(fn, repeat: int = 5) -> float:
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)


def main() -> None:
    nx, nu, ny = 12, 4, 4
    print(f"Riccati NOILC sweep, nx={nx}, nu={nu}, ny={ny} (best of 5)")
    print(f"{'N':>6} {'full sweep [s]':>15} {'gains [s]':>10} {'feed-forward [s]':>17}")
    for N in (800, 3200, 8000):
        ltv = random_ltv(N, nx, nu, ny)
        rng = np.random.default_rng(1)
        e = rng.standard_normal((N, ny))
        u = rng.standard_normal((N, nu))
        Q = expand_weight("Q", 1.0, N, ny)
        R = expand_weight("R", 1e-3, N, nu)
        S = expand_weight("S", 1e-4, N, nu)
        t_full = best_of(lambda: noilc_riccati(ltv, e, u, Q, R, S))  # noqa: B023
        t_gain = best_of(lambda: riccati_gains(ltv, Q, R, S))  # noqa: B023
        gains = riccati_gains(ltv, Q, R, S)
        t_ff = best_of(lambda: noilc_feedforward(gains, e, u))  # noqa: B023
        print(f"{N:>6} {t_full:>15.4f} {t_gain:>10.4f} {t_ff:>17.4f}")


if __name__ == "__main__":
    main()
