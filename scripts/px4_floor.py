"""The floor of a PX4 run's errors: fly one stored trial's input again, K times, on SITL.

An ILC can only remove what repeats. The non-repeating part of an error ("its floor") is
measured by flying the same setpoints more than once: with the errors ``e_a``, ``e_b`` of two
flights, the floor of the error norm is ``||(e_a - e_b) / 2||`` (what one flight differs from
the mean of both), on PX4's estimate and on the truth. With K flights the floor is the RMS of
that over the K (K - 1) / 2 pairs (each pair is printed too): two flights of SIH that start
their trial at nearby vehicle times share part of their noise (it is a function of SIH's
clock), so one pair can understate it. The floor of a task metric (a waypoint's or a span's
largest deviation, the dock's position error and speed) is that metric of the
half-difference of two flights' true positions and velocities laid on the task's own path
(the metric of ``p_ref + (p_a - p_b) / 2``, whose path meets every target exactly), RMS over
the pairs: ``true_floor_<metric>``. The domain's metrics of every flight are printed beside.

Usage (PX4 SITL's ``run-sitl`` from ``ILC_OPT_PX4_SITL``)::

    python scripts/px4_floor.py RESULT_DIR TRIAL [--flights K] [--set key=value ...]

flies the input of trial ``TRIAL`` of the run in ``RESULT_DIR`` ``K`` times (default 2; its
problem file and settings read from its ``summary.json``; ``--set`` overrides them, e.g.
``speed=2``); ``--save NPZ`` keeps the flights' outputs.
"""

from __future__ import annotations

import argparse
import itertools
import json
from pathlib import Path

import numpy as np

from ilc_opt._vec import norm
from ilc_opt.domains.quadrotor.tasks.metrics import task_metrics
from ilc_opt.io.metrics import trial_metrics
from ilc_opt.io.results import ResultStore
from ilc_opt.learning.runner import TrialRecord
from ilc_opt.problems.problem import build_problem, parse_settings


def _record(problem, u: np.ndarray, meas, trial: int) -> TrialRecord:
    ref = problem.reference
    y = np.asarray(meas.y, float)
    e = ref.error(y)
    tracked = np.abs(e[ref.mask])
    return TrialRecord(trial=trial, u=u, y=y, e=e, error_norm=norm(e),
                       channel_norms=ref.channel_norms(e),
                       p2p_error_max=float(tracked.max()) if tracked.size else 0.0,
                       x=meas.x, signals=meas.signals, extras=dict(meas.extras),
                       true_error_norm=(norm(ref.error(np.asarray(meas.y_true, float)))
                                        if meas.y_true is not None else None))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("result_dir")
    ap.add_argument("trial", type=int)
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    ap.add_argument("--flights", type=int, default=2, metavar="K",
                    help="how many times to fly the input (at least 2)")
    ap.add_argument("--save", metavar="NPZ", help="also write the flights' outputs here")
    args = ap.parse_args()
    if args.flights < 2:
        ap.error(f"--flights {args.flights}: a floor needs at least 2 flights")
    store = ResultStore(args.result_dir)
    summary = store.summary()
    settings = dict(summary["settings"])
    settings.update(parse_settings(args.set))
    problem = build_problem(Path(summary["problem_file"]), **settings)
    u = store.load_record(args.trial).u
    ref = problem.reference
    flights = [problem.plant.run(u, j) for j in range(args.flights)]
    recs = [_record(problem, u, m, j) for j, m in enumerate(flights)]
    pairs = list(itertools.combinations(range(len(flights)), 2))

    def rms(values: list[float]) -> float:
        return float(np.sqrt(np.mean(np.square(values))))

    est = [norm((recs[a].e - recs[b].e) / 2) for a, b in pairs]
    out: dict[str, object] = {"trial": args.trial, "pairs": pairs,
                              "error_norm": [r.error_norm for r in recs],
                              "error_norm_floor": rms(est), "error_norm_floor_pairs": est}
    et = [ref.error(np.asarray(m.y_true, float)) for m in flights]
    true = [norm((et[a] - et[b]) / 2) for a, b in pairs]
    out.update(true_error_norm=[r.true_error_norm for r in recs],
               true_error_norm_floor=rms(true), true_error_norm_floor_pairs=true)
    task = problem.domain.task
    col = [task.state_labels.index(c) for c in ("x", "y", "z", "dx", "dy", "dz")]
    ref_p, ref_v = task.nominal_states[:, col[:3]], task.nominal_states[:, col[3:]]
    exact = task_metrics(task.metrics_spec, ref_p, ref_v)
    if any(np.isfinite(v) and v > 1e-9 for v in exact.values()):
        raise SystemExit(f"px4_floor: the task's own path misses its targets: {exact}")
    N = ref_p.shape[0]
    tp = [np.column_stack([m.extras[f"true_{c}"][:N] for c in ("x", "y", "z")])
          for m in flights]
    tv = [np.column_stack([m.extras[f"true_d{c}"][:N] for c in ("x", "y", "z")])
          for m in flights]
    per_pair = [task_metrics(task.metrics_spec, ref_p + (tp[a] - tp[b]) / 2,
                             ref_v + (tv[a] - tv[b]) / 2) for a, b in pairs]
    for key in per_pair[0]:
        out[f"true_floor_{key}"] = rms([m[key] for m in per_pair])
    rows = [trial_metrics(problem, r) for r in recs]
    for key in rows[0]:
        if all(isinstance(r.get(key), float) for r in rows):
            out[key] = [r[key] for r in rows]
    if args.save:
        np.savez(args.save, y=np.stack([r.y for r in recs]), u=u,
                 y_true=np.stack([np.asarray(m.y_true, float) for m in flights]))
    print(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
