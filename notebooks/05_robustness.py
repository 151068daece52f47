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
# `ILC_OPT_NOTEBOOK_SIZE=small` runs 2 trials, one seed, two values of two factors (the
# mass mismatch and the gusts; the noise is swept in the filter study at the end) on a
# 0.04 s grid (the task's times cannot be shrunk much: below `time_scale = 0.7` its moves
# become unflyable), so its numbers differ from those quoted in the text.
#
# The metric is the **final-trial error norm** at the tracked points (`final_error_norm`,
# the 2-norm over all point-to-point targets), reported as the median over seeds and the
# worst seed; the worst waypoint error [m] is shown alongside.

# %%
import time
from contextlib import ExitStack

import pandas as pd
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
    STUDIES = {"mass_scale": [1.0, 1.2], "gust_sigma": [0.0, 0.1]}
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
# One `run_sweep` per factor: the grid is *factor × law*, times the seeds. All of them,
# and the filter study at the end, share one local cluster (`local_client`: one
# single-threaded worker process per core; opened here, closed in the last cell), so the
# workers start and warm up once; `run_sweep(..., workers=W)` alone would start its own
# cluster, and `scheduler="tcp://host:port"` would use a running one. Without
# `out=` nothing is written to disk; give `out="results/robustness/<factor>"` (and
# `resume=True` after an interruption) to keep the rows, the report and the plots. Rows
# whose run raised (e.g. an infeasible QP) are kept with `status="failed"` and their
# message, and the sweep goes on. Each sweep's rows are a pandas `DataFrame`
# (`res.to_pandas()`: one row per run, one typed column per swept setting, the first- and
# final-trial metrics, their units in `df.attrs["units"]`).

# %%
cluster = ExitStack()
client = cluster.enter_context(local_client(WORKERS))
results, rows = {}, {}
started = time.perf_counter()
for factor, values in STUDIES.items():
    t0 = time.perf_counter()
    res = run_sweep(PROBLEM, {factor: values, "law": LAWS}, seeds=SEEDS, trials=TRIALS,
                    scheduler=client, settings=FIXED, progress=False)
    results[factor], rows[factor] = res, res.to_pandas()
    print(f"{factor:>15}: {len(res.rows)} runs in {time.perf_counter() - t0:5.1f} s")
print(f"all sweeps: {time.perf_counter() - started:.1f} s")
runs = pd.concat(rows, names=["factor", "run"])
display(runs.groupby("factor")["status"].value_counts().unstack(fill_value=0))
failed = runs[runs["status"] == "failed"]
if len(failed):
    display(failed[["id", "error"]])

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
def sensitivity(df: pd.DataFrame, factor: str) -> pd.DataFrame:
    """Best and worst median final error over the values of ``factor``, per law."""
    per_value = df.groupby(["law", factor])["final_error_norm"].median().groupby("law")
    return pd.DataFrame({"best final": per_value.min(), "worst final": per_value.max(),
                         "worst / best": per_value.max() / per_value.min(),
                         "first trial (median)":
                             df.groupby("law")["first_error_norm"].median()})


pd.concat({factor: sensitivity(df, factor) for factor, df in rows.items()},
          names=["factor"]).round(3)

# %% [markdown]
# Which constraint does each law violate? The final violation per constraint group
# (median over seeds) along the mass sweep, each in its group's unit. Both laws are judged
# against the same groups (the rotor limits and the task's), whether the law imposes them
# or not.

# %%
viol = {f"final_{m.name}": m.header for m in results["mass_scale"].metrics.of_kind("violation")}
(rows["mass_scale"].groupby(["mass_scale", "law"])[list(viol)].median()
 .rename(columns=viol))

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
filt = run_sweep(PROBLEM, {"position_noise": NOISE, **FILTERS, "law": ["constrained"]},
                 seeds=SEEDS, trials=TRIALS, scheduler=client, settings=FIXED,
                 progress=False)
filtered = filt.to_pandas()
print(f"{len(filtered)} runs, status {filtered['status'].value_counts().to_dict()}")
(filtered.groupby(["position_noise", "output_filter", "trial_gain"])
 [["final_true_error_norm", "final_error_norm", "final_waypoint_error_max"]].median()
 .rename(columns={"final_true_error_norm": "final true error (median)",
                  "final_error_norm": "final measured error (median)",
                  "final_waypoint_error_max": "worst waypoint [m] (median)"}).round(4))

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

# %%
cluster.close()  # the local cluster of every sweep above
