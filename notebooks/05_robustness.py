# ---
# jupyter:
#   jupytext:
#     formats: ipynb,py:percent
#     text_representation:
#       extension: .py
#       format_name: percent
#   kernelspec:
#     display_name: Python 3 (ipykernel)
#     language: python
#     name: python3
# ---

# %% [markdown]
# # Robustness of the inspection flight: model mismatch, gusts and noise
#
# How much does the learned inspection flight of `problems/opl_inspection.py` suffer
# when the model is wrong or the weather does not repeat? We sweep, one factor at a time,
#
# * the **model mismatch** of the plant against the learning model: mass, inertia and
#   thrust-coefficient scale (plant / model; 1 = exact model),
# * the **gust intensity** σ of the non-repeating wind gusts [N],
# * the **position measurement noise** σ [m],
#
# for two learning laws on the same task: **NOILC** (point-to-point norm-optimal ILC,
# Riccati update, no constraints) and **constrained p2p NOILC** (the same cost as a sparse
# QP with the rotor-speed limits, the 0.1 m conductor tube and docking at rest). Each
# (value, law) is run for several noise seeds; every run is a complete `ilc-opt run`
# executed as a Dask task by `ilc_opt.sweep.run_sweep` on a local cluster (one
# single-threaded worker process per core).
#
# **Settings used.** Everything not swept stays at the problem file's defaults: `dt =
# 0.02 s`, `T = 36 s`, LQR about hover in the loop, plant mass +10 %, inertia +15 %,
# thrust coefficient −5 %, steady wind (0.15, −0.10) N, gusts σ = 0.03 N (τ = 2 s),
# position noise 1 cm, the law learns from the cross-trial estimate (β = 0.3) of the
# 1 Hz-filtered error and predicts its constraint rows from 1 Hz-smoothed outputs,
# Q = (1, 1, 1, 0.1), R = 1e-3, the `auto` QP solver (HPIPM). So the mass sweep, for
# example, keeps the +15 % inertia and −5 % thrust mismatch and the default gusts.
# Full mode: 10 trials, 3 seeds (0, 1, 2) per point.
# `ILC_OPT_NOTEBOOK_SIZE=small` runs 2 trials, one seed, two values per factor on a 0.04 s
# grid (the task's times cannot be shrunk much: below `time_scale = 0.7` its moves become
# unflyable), so its numbers differ from those quoted in the text.
#
# The metric is the **final-trial error norm** at the tracked points (`final_error_norm`,
# the 2-norm over all point-to-point targets), reported as the median over seeds and the
# worst seed; the worst waypoint error [m] is shown alongside.

# %%
import time

from IPython.display import Markdown, display

from ilc_opt.commands.notebook import notebook_size, repo_root, show
from ilc_opt.sweep import format_table, local_client, plot_sweep, run_sweep

SIZE = notebook_size()
SMALL = SIZE == "small"


PROBLEM = repo_root() / "problems" / "opl_inspection.py"
LAWS = ["noilc", "constrained"]
if SMALL:
    FIXED = {"dt": 0.04}
    TRIALS, SEEDS, WORKERS = 2, 1, 2
    STUDIES = {
        "mass_scale": [1.0, 1.2],
        "inertia_scale": [1.0, 1.5],
        "thrust_scale": [0.9, 1.0],
        "gust_sigma": [0.0, 0.1],
        "position_noise": [0.0, 0.02],
    }
else:
    FIXED = {}
    TRIALS, SEEDS, WORKERS = 10, 3, None  # None: one worker per core
    STUDIES = {
        "mass_scale": [0.8, 0.9, 1.0, 1.1, 1.2, 1.3],
        "inertia_scale": [0.7, 1.0, 1.15, 1.3, 1.6, 2.0],
        "thrust_scale": [0.85, 0.9, 0.95, 1.0, 1.05, 1.1],
        "gust_sigma": [0.0, 0.03, 0.06, 0.1, 0.2],
        "position_noise": [0.0, 0.005, 0.01, 0.02, 0.04],
    }
runs = sum(len(v) for v in STUDIES.values()) * len(LAWS) * SEEDS
print(f"mode {SIZE!r}: {PROBLEM.name}, fixed {FIXED or 'defaults'}, {TRIALS} trials, "
      f"{SEEDS} seed(s); {runs} runs in {len(STUDIES)} sweeps")

# %% [markdown]
# ## The sweeps
#
# One `run_sweep` per factor: the grid is *factor × law*, times the seeds. All five share
# one local cluster (`local_client`: one single-threaded worker process per core), so the
# workers start and warm up once; `run_sweep(..., workers=W)` alone would start its own
# cluster, and `scheduler="tcp://host:port"` would use a running one. Without
# `out=` nothing is written to disk; give `out="results/robustness/<factor>"` (and
# `resume=True` after an interruption) to keep the rows, the report and the plots. Rows
# whose run raised (e.g. an infeasible QP) are kept with `status="failed"` and their
# message, and the sweep goes on.

# %%
results = {}
started = time.perf_counter()
with local_client(WORKERS) as client:
    for factor, values in STUDIES.items():
        t0 = time.perf_counter()
        res = run_sweep(PROBLEM, {factor: values, "law": LAWS}, seeds=SEEDS, trials=TRIALS,
                        scheduler=client, settings=FIXED, progress=False)
        results[factor] = res
        status = {s: sum(r["status"] == s for r in res.rows)
                  for s in ("completed", "diverged", "failed")}
        print(f"{factor:>15}: {len(res.rows)} runs in {time.perf_counter() - t0:5.1f} s  "
              f"{status}")
        for row in res.failed:
            print(f"{'':>17}failed {row['id']}: {row['error'][:150]}")
print(f"all sweeps: {time.perf_counter() - started:.1f} s")

# %% [markdown]
# ## Final error against each factor
#
# Solid lines: median over the seeds; dashed: the worst seed; dots: the single runs.
# The vertical scale is logarithmic when the errors span more than a decade.

# %%
for factor, res in results.items():
    show(plot_sweep(res, metric="final_error_norm", params=[factor])[factor])

# %% [markdown]
# The worst waypoint error (over the two insulator holds, the junction and the dock) is
# what an inspection cares about in metres:

# %%
for factor in ("mass_scale", "gust_sigma"):
    show(plot_sweep(results[factor], metric="final_waypoint_error_max", params=[factor])[factor])

# %% [markdown]
# ## Tables
#
# Median and worst over the seeds of the final error norm, the final worst waypoint error
# [m] and the final violation of each constraint group (rotor limits in rad/s, tube in m,
# dock in m and m/s; measured on the plant). Labels and units come from the problem's
# metric registry (`res.metrics`).

# %%
for factor, res in results.items():
    shown = [res.metrics["error_norm"], res.metrics["waypoint_error_max"],
             *res.metrics.of_kind("violation")]
    display(Markdown(f"**{factor}**\n\n" + format_table(res.aggregate, metrics=shown,
                                                         markdown=True)))

# %% [markdown]
# ## Sensitivity summary
#
# For each factor and law: the final error (median over seeds) at the best and the worst
# value of the swept range, their ratio, and the first-trial error for scale (the error
# ILC starts from).

# %%
lines = ["| factor | law | best final | worst final | worst / best | first trial (median) |",
         "|---|---|---|---|---|---|"]
for factor, res in results.items():
    for law in LAWS:
        agg = [a for a in res.aggregate if a["law"] == law
               and a["final_error_norm_median"] is not None]
        if not agg:
            lines.append(f"| {factor} | {law} | – | – | – | – |")
            continue
        meds = [a["final_error_norm_median"] for a in agg]
        first = sorted(r["first_error_norm"] for r in res.rows
                       if r["law"] == law and r["first_error_norm"] is not None)
        lo, hi = min(meds), max(meds)
        lines.append(f"| {factor} | {law} | {lo:.3f} | {hi:.3f} | {hi / lo:.1f} | "
                     f"{first[len(first) // 2]:.3f} |")
display(Markdown("\n".join(lines)))

# %% [markdown]
# Which constraint does each law violate? The final violation per constraint group
# (median over seeds) along the mass sweep, each in its group's unit. Both laws are judged
# against the same groups (the rotor limits and the task's), whether the law imposes them
# or not.

# %%
res = results["mass_scale"]
viol = res.metrics.of_kind("violation")
lines = ["| mass_scale | law | " + " | ".join(m.header for m in viol) + " |",
         "|---|---|" + "---|" * len(viol)]
for a in res.aggregate:
    meds = [a.get(f"final_{m.name}_median") for m in viol]
    cells = [f"{v:.4g}" if v is not None else "–" for v in meds]
    lines.append(f"| {a['mass_scale']} | {a['law']} | " + " | ".join(cells) + " |")
display(Markdown("\n".join(lines)))

# %% [markdown]
# ## Comparison with the thesis
#
# The thesis claims, qualitatively, that model-based (NO)ILC with the LQR in the loop
# copes with model uncertainty, that relaxing the task to point-to-point targets with the
# task constraints embedded gives more robust inspection flights, and that non-repeating
# disturbances (gusts, noise) are what learning cannot remove. Measured here (full mode,
# 10 trials, 3 seeds, 168 runs, with the former defaults: the 1 Hz filter on the learned
# error and OSQP): model mismatch hardly matters — over mass 0.8–1.3,
# inertia 0.7–2.0 and thrust 0.85–1.1 the final error norm stays within 0.22–0.25 (from
# 0.9–0.97 in trial 1) for both laws, and the worst waypoint error within 1.7–4.8 cm —
# which supports the first claim. The non-repeating inputs dominate: gusts from 0 to
# 0.2 N raise the final error 3.7× (worst waypoint error 1.2 → 9.7 cm), and position
# noise from 0 to 4 cm raises it 7× — although that norm is of the noisy measurement
# itself; the true waypoint error only grows from 1.8 to 3.0 cm, thanks to the output
# filter and the averaging of the NOILC update. Both laws track the targets equally well
# (within ~1 %); the difference is the task constraints: the constrained law keeps the
# docking-at-rest violation at ~0.005–0.015 over the whole mass range while unconstrained
# NOILC's grows from 0.05 to 0.12 with the mass mismatch (and to 0.10 at thrust 0.85),
# so the constrained point-to-point flight is the robust one in the sense the thesis
# means. One exception: at 4 cm noise one constrained seed overshot the rotor-speed limit
# (the QP bounds the *predicted* next trial, and the noise in the learned error makes
# the measured one differ).

# %% [markdown]
# ## The error learned from: output filter and cross-trial estimate under noise
#
# Sensor noise does not repeat, and learning cannot remove it; what a law *learns from*
# decides how much of it comes back in the next trial. Two robustness measures, alone and
# together, for the constrained law: a zero-phase **output filter** on the learned error
# (`output_filter`: `off`; `lowpass`, a fixed cut-off `filter_hz = 1` Hz that also smooths
# what it must not, plant behaviour above 1 Hz; or `noise`, a cut-off per output where
# its noise outweighs its motion, found from the trial's own spectrum), and the
# **cross-trial estimate** of the repeating error (`trial_gain` β: learn from
# `e_hat + β (e - e_hat)`, where `e_hat` is the error the previous update predicted; with
# a perfect model it feeds back β/(2-β) of the noise variance and removes nothing that
# repeats). The problem's defaults are `output_filter = noise`, `trial_gain = 0.3`; the
# outputs the constraint rows start from are smoothed at 1 Hz in any case
# (`rows_filter_hz = 1`). Judged by the **true** error (the plant's noise-free outputs)
# and by the measured one, over position-noise levels.

# %%
FILTERS = {"output_filter": ["off", "lowpass", "noise"], "trial_gain": [1.0, 0.3]}
NOISE = [0.01] if SMALL else [0.005, 0.01, 0.02]
with local_client(WORKERS) as client:
    filt = run_sweep(PROBLEM, {"position_noise": NOISE, **FILTERS, "law": ["constrained"]},
                     seeds=SEEDS, trials=TRIALS, scheduler=client, settings=FIXED,
                     progress=False)
print(f"{len(filt.rows)} runs, status "
      f"{ {s: sum(r['status'] == s for r in filt.rows) for s in ('completed', 'failed')} }")
lines = ["| noise [m] | output filter | β | final true error (median) | final measured error "
         "(median) | worst waypoint [m] |", "|---|---|---|---|---|---|"]
for a in filt.aggregate:
    cells = [a.get(f"final_{k}_median") for k in ("true_error_norm", "error_norm",
                                                   "waypoint_error_max")]
    lines.append(f"| {a['position_noise']} | {a['output_filter']} | {a['trial_gain']} | "
                 + " | ".join(f"{v:.4f}" if v is not None else "–" for v in cells) + " |")
display(Markdown("\n".join(lines)))

# %% [markdown]
# Measured (the default study at 1 cm noise, 10 trials, seeds 0–4, one run each), final
# measured and true error:
#
# | output filter | β | measured | true |
# |---|---|---|---|
# | 1 Hz low-pass (the former default) | 1 | 0.213–0.251 | 0.096–0.152 |
# | 1 Hz low-pass | 0.3 | 0.202–0.223 | 0.076–0.104 |
# | off | 0.3 | 0.205–0.225 | 0.083–0.109 |
# | noise-matched (the default) | 0.3 | 0.200–0.221 | 0.073–0.101 |
#
# The noise-matched filter is lower than the 1 Hz one on every seed, in both errors: it
# cuts the positions at about 1.5 Hz (where their spectrum meets three times the noise
# floor) and leaves the noise-free yaw alone. Without any filter the measured error is
# higher, and in the heavy study (mass +20 %, 30 % faster) one seed of five commanded a
# rotor speed below 0 on one trial; with either filter none did. The rows keep their own
# smoothing because they are predicted from the measurement itself: without it the 1 cm
# noise makes rest rows look violated and the recovery steps wild (a dock held at rest:
# rotor speeds down to −121 rad/s in a trial). On an independent simulator (RotorPy:
# different airframe, drag, motor lag), where the 1 Hz filter alone stalled the waypoint
# error at a 9x reduction, the estimate with the 1 Hz filter reached 12.5x by trial 9 and
# with the noise-matched filter 14.2x (seed 0; true error 0.035 against 0.026).
