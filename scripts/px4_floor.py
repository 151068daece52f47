"""The floor of a PX4 run's errors: fly one stored trial's input twice on SITL.

An ILC can only remove what repeats. The non-repeating part of an error ("its floor") is
measured by flying the same setpoints twice: with the errors ``e_a``, ``e_b`` of the two
flights, the floor of the error norm is ``||(e_a - e_b) / 2||`` (what one flight differs from
the mean of both), on PX4's estimate and on the truth; the domain's metrics of both flights
are printed beside it. The floor of a task metric (a waypoint's or a span's largest
deviation, the dock's position error and speed) is that metric of the half-difference of
the two flights' true positions and velocities laid on the task's own path (the metric of
``p_ref + (p_a - p_b) / 2``, whose path meets every target exactly): ``true_floor_<metric>``.

Usage (PX4 SITL's ``run-sitl`` from ``ILC_OPT_PX4_SITL``)::

    python scripts/px4_floor.py RESULT_DIR TRIAL [--set key=value ...]

flies the input of trial ``TRIAL`` of the run in ``RESULT_DIR`` (its problem file and
settings read from its ``summary.json``; ``--set`` overrides them, e.g. ``speed=2``);
``--save NPZ`` keeps both flights' outputs.
"""

from __future__ import annotations

import argparse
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
    ap.add_argument("--save", metavar="NPZ", help="also write both flights' outputs here")
    args = ap.parse_args()
    store = ResultStore(args.result_dir)
    summary = store.summary()
    settings = dict(summary["settings"])
    settings.update(parse_settings(args.set))
    problem = build_problem(Path(summary["problem_file"]), **settings)
    u = store.load_record(args.trial).u
    ref = problem.reference
    flights = [problem.plant.run(u, j) for j in range(2)]
    recs = [_record(problem, u, m, j) for j, m in enumerate(flights)]
    half = (recs[0].e - recs[1].e) / 2
    out = {"trial": args.trial, "error_norm": [r.error_norm for r in recs],
           "error_norm_floor": norm(half)}
    if all(m.y_true is not None for m in flights):
        et = [ref.error(np.asarray(m.y_true, float)) for m in flights]
        out["true_error_norm"] = [r.true_error_norm for r in recs]
        out["true_error_norm_floor"] = norm((et[0] - et[1]) / 2)
    task = problem.domain.task
    col = [task.state_labels.index(c) for c in ("x", "y", "z", "dx", "dy", "dz")]
    ref_p, ref_v = task.nominal_states[:, col[:3]], task.nominal_states[:, col[3:]]
    exact = task_metrics(task.metrics_spec, ref_p, ref_v)
    if any(np.isfinite(v) and v > 1e-9 for v in exact.values()):
        raise SystemExit(f"px4_floor: the task's own path misses its targets: {exact}")
    tp = [np.column_stack([m.extras[f"true_{c}"] for c in ("x", "y", "z")]) for m in flights]
    tv = [np.column_stack([m.extras[f"true_d{c}"] for c in ("x", "y", "z")]) for m in flights]
    N = ref_p.shape[0]
    floors = task_metrics(task.metrics_spec, ref_p + (tp[0][:N] - tp[1][:N]) / 2,
                          ref_v + (tv[0][:N] - tv[1][:N]) / 2)
    out.update({f"true_floor_{k}": v for k, v in floors.items()})
    rows = [trial_metrics(problem, r) for r in recs]
    for key in rows[0]:
        a, b = rows[0][key], rows[1].get(key)
        if isinstance(a, float) and isinstance(b, float):
            out[key] = [a, b, abs(a - b) / 2]
    if args.save:
        np.savez(args.save, y=np.stack([r.y for r in recs]), u=u,
                 y_true=np.stack([np.asarray(m.y_true, float) for m in flights]))
    print(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
