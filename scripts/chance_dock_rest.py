"""Dock at rest with a stated violation probability: the measured rate of replayed trials.

Runs ``problems/binding_dock_rest.py`` with ``--set dock_rest_p=P`` (and, for comparison,
without it), then flies the converged input (the last update's) again on the plant with
new gust and noise seeds and counts the replays that leave the 20 mm / 20 mm/s rest band
on the plant's true states (the study's ``violation_recharge_charger_rest`` metric). It
prints, per run: the replayed rate with its Clopper-Pearson 95 % interval beside the
binomial 95 % interval of the stated probability; the noise floor (the rate the same
replays would have with the repeating part of every rest row exactly at the band's
centre, the least any input can reach); and the learner's estimate of the velocity rows'
non-repeating std beside the replays' ``sqrt(2 / (2 - beta))`` times theirs (the
innovations' std, which the chance margin multiplies).

    PYTHONPATH=. python scripts/chance_dock_rest.py [--p 0.01] [--replays 2000] [--seeds 0]
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np
from scipy.stats import beta as beta_dist

from ilc_opt.core.safety import ChanceRate
from ilc_opt.problems.problem import build_problem

PROBLEM = Path(__file__).resolve().parents[1] / "problems" / "binding_dock_rest.py"
GROUP = "recharge:charger_rest"
FIRST_REPLAY = 100_000  # trial indices (noise seeds) far from those of the run


def clopper_pearson(k: int, n: int) -> tuple[float, float]:
    """The exact 95 % interval of a binomial rate ``k / n``."""
    lo = 0.0 if k == 0 else float(beta_dist.ppf(0.025, k, n - k + 1))
    hi = 1.0 if k == n else float(beta_dist.ppf(0.975, k + 1, n - k))
    return lo, hi


def measure(p: float, seed: int, replays: int) -> None:
    settings = {"seed": seed, **({"dock_rest_p": p} if p else {})}
    problem = build_problem(PROBLEM, **settings)
    group = next(g for g in problem.constraints if g.name == GROUP)
    t0 = time.perf_counter()
    hist = problem.run()
    last = hist.records[-1]
    labels = problem.model.state_labels
    cols = [labels.index(lab) for lab in group.labels]
    samples = np.asarray(group.samples)
    t1 = time.perf_counter()
    rows = np.array([problem.plant.run(last.u_next, FIRST_REPLAY + j).x[samples][:, cols]
                     @ group.H.T for j in range(replays)])
    t2 = time.perf_counter()
    centre = 0.5 * (group.lower + group.upper)
    half = 0.5 * (group.upper - group.lower)
    out = np.abs(rows - centre) > half + 1e-12
    k = int(out.any(axis=(1, 2)).sum())
    floor = int((np.abs(rows - rows.mean(axis=0)) > half + 1e-12).any(axis=(1, 2)).sum())
    lo, hi = clopper_pearson(k, replays)
    name = f"dock_rest_p={p:g}" if p else "never (no probability)"
    print(f"seed {seed}, {name}: run {hist.status}, {len(hist)} trials in {t1 - t0:.1f} s, "
          f"{replays} replays in {t2 - t1:.1f} s")
    print(f"  replayed rate {k}/{replays} = {k / replays:.2%} (95 % CI {lo:.2%}-{hi:.2%})")
    if p:
        ilo, ihi = ChanceRate(p, k, replays).interval()
        print(f"  binomial 95 % interval of the stated {p:g}: {ilo:.2%}-{ihi:.2%}: "
              f"{'outside' if ChanceRate(p, k, replays).outside() else 'within'}")
        saf = last.safety
        rate = saf.chance[GROUP]
        print(f"  the run's own count: {rate.violated} of the last {rate.trials} trials")
        gain = problem.trial_gain
        want = np.sqrt(2.0 / (2.0 - gain)) * (rows - rows.mean(axis=0)).std(axis=0).mean(0)
        for lab in ("dx", "dy", "dz"):
            i = group.labels.index(lab)
            print(f"  non-repeating std of {lab}: learner {1e3 * saf.noise_std[GROUP][i]:.2f} "
                  f"mm/s, replays x sqrt(2/(2-beta)) {1e3 * want[i]:.2f} mm/s")
    flo, fhi = clopper_pearson(floor, replays)
    print(f"  noise floor (rest rows at the band's centre) {floor}/{replays} = "
          f"{floor / replays:.2%} (95 % CI {flo:.2%}-{fhi:.2%})")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--p", type=float, default=0.01)
    ap.add_argument("--replays", type=int, default=2000)
    ap.add_argument("--seeds", type=int, nargs="+", default=[0])
    args = ap.parse_args()
    for seed in args.seeds:
        for p in (args.p, 0.0):
            measure(p, seed, args.replays)


if __name__ == "__main__":
    main()
