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
# # 07 - Position control: gradient and norm-optimal ILC with a cascaded PID or an LQR (thesis 5.9)
#
# The thesis closes chapter 5 with a position-control study: gradient ILC (fig. 5.26) and
# norm-optimal ILC (fig. 5.27) on the position (x, y, z) of the quadrotor with a PID or an
# LQR feedback controller in the loop, with and without a disturbance, summarised in
# table 5.8 by the mean error norm per axis and its spread over repetitions. The study is
# `problems/thesis_position.py`; every (controller, law, disturbance, seed) is one run of
# it, executed as a Dask task by `ilc_opt.sweep.run_sweep` (Monte Carlo over the noise
# seeds).
#
# **Settings.** The thesis states none of the reference, trial count, gains, noise or
# number of repetitions of this study; the problem file documents the choices, which are:
#
# - Hummingbird `euler` model, RK4, dt = 0.02 s, T = 8 s (N = 400), 16 trials, plant = model
#   (the thesis' simulation) with rotor speeds clipped to [0, 700] rad/s;
# - reference from hover at the origin, at rest at both ends: x = y = sin²(πt/8) m (one
#   reference on both horizontal axes, as the thesis' equal x and y norms suggest) and
#   z = −0.5 sin²(πt/8) m (NED: a 0.5 m climb and descent); all three tracked;
# - PID: the cascaded position PID (position loop wn = 3 rad/s, ζ = 0.8, ki = 0.5; attitude
#   PID kp = 0.685 N m/rad, kd = 0.12 N m s/rad, ki = 0.3); LQR: the hover LQR of the
#   inspection problems; the ILC signal is added to the controller's wrench command;
# - laws: G-ILC with the optimal step (5.60) (the thesis' β_new), NOILC with Q = 0.1 I
#   (fig. 5.25) and R = 0.1 I;
# - disturbance: a non-repeating random force on each axis, std 5 % of the hover thrust
#   (the thesis' "5 % of the input"), correlation time 0.05 s, fresh every trial and seed;
# - repetitions: K = 10 seeds with the disturbance (one run without: it is deterministic).
#
# The sensitivity to the unstated values (noise level, NOILC R, the PID's bandwidth) is
# shown at the end. `ILC_OPT_NOTEBOOK_SIZE=small` runs 3 trials, 2 seeds and two-point
# sensitivity sweeps on a 0.04 s grid, so its numbers differ from those quoted in the text;
# `ILC_OPT_NOTEBOOK_FIGDIR=dir` also saves the figures there. The figures under
# `docs/figures/07_*.png` are the full-size run of
# `cd notebooks && ILC_OPT_NOTEBOOK_SIZE=full ILC_OPT_NOTEBOOK_FIGDIR=../docs/figures
# ../.venv/bin/jupyter execute 07_position_control.ipynb` (about 6 minutes on 2 cores).

# %%
import json
import time

import numpy as np
from IPython.display import Markdown, display
from matplotlib.figure import Figure

from ilc_opt.commands.notebook import notebook_size, repo_root, show
from ilc_opt.problems.problem import build_problem
from ilc_opt.sweep import local_client, run_sweep

SIZE = notebook_size()
SMALL = SIZE == "small"
PROBLEM = repo_root() / "problems" / "thesis_position.py"
FEEDBACK = ["pid", "lqr"]
LAWS = {"none": "feedback only", "gradient_optimal": "G-ILC", "noilc": "NOILC"}
AXES = ("x", "y", "z")
if SMALL:
    FIXED, TRIALS, SEEDS, WORKERS = {"dt": 0.04}, 3, 2, 2
    SENS = {"noise": [0.025, 0.1], "r_input": [0.01, 1.0], "pos_wn": [2.0, 4.0]}
else:
    FIXED, TRIALS, SEEDS, WORKERS = {}, 16, 10, None
    SENS = {"noise": [0.01, 0.025, 0.05, 0.1, 0.2], "r_input": [0.01, 0.1, 1.0],
            "pos_wn": [2.0, 3.0, 4.0]}
print(f"mode {SIZE!r}: {TRIALS} trials, K = {SEEDS} seeds, fixed {FIXED or 'defaults'}")

# %% [markdown]
# ## The Monte Carlo runs
#
# Two sweeps of the grid controller × law: without the disturbance (one seed) and with it
# (K seeds), on one local Dask cluster; then the sensitivity sweeps.

# %%
started = time.perf_counter()
grid = {"feedback": FEEDBACK, "law": list(LAWS)}
with local_client(WORKERS) as client:
    def sweep(extra=None, seeds=SEEDS, disturbance="on", laws=None, feedback=None):
        g = {**grid, **(extra or {})}
        if laws is not None:
            g["law"] = laws
        if feedback is not None:
            g["feedback"] = feedback
        res = run_sweep(PROBLEM, g, seeds=seeds, trials=TRIALS, scheduler=client,
                        settings={**FIXED, "disturbance": disturbance}, progress=False)
        for row in res.failed:
            print("failed", row["id"], row["error"][:150])
        return res

    clean = sweep(seeds=1, disturbance="off")
    noisy = sweep()
    sens = {"noise": sweep({"noise": SENS["noise"]}, laws=["gradient_optimal", "noilc"]),
            "r_input": sweep({"r_input": SENS["r_input"]}, laws=["noilc"]),
            "pos_wn": sweep({"pos_wn": SENS["pos_wn"]}, laws=["gradient_optimal", "noilc"],
                            feedback=["pid"])}
runs = len(clean.rows) + len(noisy.rows) + sum(len(r.rows) for r in sens.values())
print(f"{runs} runs in {time.perf_counter() - started:.1f} s")


# %%
def select(res, **match):
    return [r for r in res.rows if all(r[k] == v for k, v in match.items())]


def stats(rows, column):
    """Mean, SD (ddof 1) and SEM = SD / sqrt(K) of a column over the completed rows
    (seeds), and the number of rows that did not complete (diverged or failed)."""
    done = [r for r in rows if r["status"] == "completed" and r[column] is not None]
    v = np.array([r[column] for r in done], dtype=float)
    if not len(v):
        return float("nan"), float("nan"), float("nan"), len(rows)
    sd = float(v.std(ddof=1)) if len(v) > 1 else float("nan")
    return float(v.mean()), sd, sd / np.sqrt(len(v)), len(rows) - len(done)


def curves(rows):
    """Per-trial error norms (K, trials) of the rows."""
    return np.array([json.loads(r["error_norms"]) for r in rows], dtype=float)


# %% [markdown]
# ## Table 5.8: the baseline controllers, mean, SD and SEM of the error norm per axis
#
# The thesis' table 5.8 has, per controller, a row of error norms per axis labelled
# "SEM ‖e‖" (0.36, 0.35, 0.22 for the PID) and, with the disturbance only, SD rows
# (0.015, 0.015, 0.003). Values of 0.36 cannot be the SEM of a sample whose SD is 0.015
# (SEM = SD/√K < SD), so we read the first rows as the mean error norm over the
# repetitions and the SD rows as its standard deviation; we print the SEM as well. "Baseline
# feedback controllers" is read as the controller alone: trial 0 of every run (zero ILC
# input), here from the G-ILC runs. The thesis' absolute values depend on its unstated
# reference, so the verdict is on what the table shows qualitatively: which controller has
# the larger error, that the disturbance barely moves the mean, and which has the larger
# spread. (That z has the smallest error in both follows from the chosen reference, whose
# z amplitude is half the horizontal one, and is not compared.)

# %%
THESIS_58 = {  # the thesis' figures: (feedback, disturbance) -> per-axis mean and SD
    ("pid", "off"): ((0.3598, 0.3535, 0.2155), None),
    ("lqr", "off"): ((0.4278, 0.4275, 0.2486), None),
    ("pid", "on"): ((0.3599, 0.3535, 0.2159), (0.0147, 0.0145, 0.0032)),
    ("lqr", "on"): ((0.4279, 0.4276, 0.2488), (0.0033, 0.0035, 0.0009)),
}
base = {}
lines = ["| controller | disturbance | axis | thesis mean | toolkit mean | thesis SD | "
         "toolkit SD | toolkit SEM |", "|---|---|---|---|---|---|---|---|"]
for (fb, dist), (t_mean, t_sd) in THESIS_58.items():
    rows = select(clean if dist == "off" else noisy, feedback=fb, law="gradient_optimal")
    for i, ax in enumerate(AXES):
        mean, sd, sem, _ = stats(rows, f"first_error_norm_{ax}")
        base[fb, dist, ax] = (mean, sd)
        sd_t = "—" if t_sd is None else f"{t_sd[i]:.4f}"
        sd_k = "—" if dist == "off" else f"{sd:.4f}"
        sem_k = "—" if dist == "off" else f"{sem:.4f}"
        lines.append(f"| {fb.upper()} | {dist} | {ax} | {t_mean[i]:.4f} | {mean:.4f} | "
                     f"{sd_t} | {sd_k} | {sem_k} |")
display(Markdown("\n".join(lines)))


# %%
def verdict(ok):
    return "agrees" if ok else "differs"


pid_larger = all(base["pid", "off", a][0] > base["lqr", "off", a][0] for a in AXES)
shift = max(abs(base[fb, "on", a][0] - base[fb, "off", a][0]) / base[fb, "off", a][0]
            for fb in FEEDBACK for a in AXES)
pid_spread = all(base["pid", "on", a][1] > base["lqr", "on", a][1] for a in AXES)
checks = [
    ("larger baseline error", "LQR (0.43 vs 0.36 on x)",
     "PID" if pid_larger else "LQR", not pid_larger),
    ("disturbance shifts the mean by", "< 0.2 %", f"{100 * shift:.2f} %", shift < 0.01),
    ("larger spread (SD)", "PID (4x on x)", "PID" if pid_spread else "LQR", pid_spread),
]
display(Markdown("\n".join(
    ["| table 5.8 | thesis | toolkit | verdict |", "|---|---|---|---|"]
    + [f"| {a} | {b} | {c} | {verdict(ok)} |" for a, b, c, ok in checks])))

# %% [markdown]
# ## Figures 5.26 and 5.27: G-ILC and NOILC with PID and LQR feedback, with the disturbance
#
# Error norm ‖e‖ (all three axes) per trial: mean over the K seeds, with a band of ±1 SD
# and the SEM printed for the final trial; dashed, the same without the disturbance. Trial
# 0 is the controller alone.

# %%
final = {}
for law in ("gradient_optimal", "noilc"):
    fig = Figure(figsize=(7, 4))
    ax = fig.subplots()
    for fb, color in zip(FEEDBACK, ("C0", "C3"), strict=True):
        c = curves(select(noisy, feedback=fb, law=law))
        mean = c.mean(axis=0)
        sd = c.std(axis=0, ddof=1) if len(c) > 1 else np.zeros_like(mean)
        k = np.arange(c.shape[1])
        ax.plot(k, mean, "o-", color=color, label=f"{LAWS[law]} + {fb.upper()}")
        ax.fill_between(k, mean - sd, mean + sd, color=color, alpha=0.25)
        ax.plot(k, curves(select(clean, feedback=fb, law=law))[0], "--", color=color,
                label=f"{LAWS[law]} + {fb.upper()}, no disturbance")
        final[law, fb] = (mean[0], mean[-1], sd[-1], sd[-1] / np.sqrt(len(c)))
    ax.set_yscale("log")
    ax.set_xlabel("trial")
    ax.set_ylabel("error norm ||e|| [m]")
    fig_no = "5.26" if law == "gradient_optimal" else "5.27"
    ax.set_title(f"{LAWS[law]} with PID and LQR feedback, with disturbance "
                 f"(cf. thesis fig. {fig_no})\nmean ± SD over {len(c)} seeds", fontsize=10)
    ax.xaxis.get_major_locator().set_params(integer=True)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend()
    fig.tight_layout()
    show(fig, name=f"position_{law}", prefix="07_")

lines = ["| law | controller | trial 0 | final | final SD | final SEM | final / trial 0 |",
         "|---|---|---|---|---|---|---|"]
for (law, fb), (e0, e1, sd, sem) in final.items():
    lines.append(f"| {LAWS[law]} | {fb.upper()} | {e0:.4f} | {e1:.4f} | {sd:.4f} | "
                 f"{sem:.4f} | {e1 / e0:.3f} |")
display(Markdown("\n".join(lines)))

# %% [markdown]
# The thesis' figures show, without numbers in its text, that both laws reduce the
# position error with either controller and that NOILC converges faster than G-ILC (its
# section 5.10). The check, on the final-trial means with the disturbance:

# %%
both_learn = all(final[law, fb][1] < final[law, fb][0] for law in ("gradient_optimal", "noilc")
                 for fb in FEEDBACK)
noilc_faster = all(final["noilc", fb][1] <= final["gradient_optimal", fb][1] for fb in FEEDBACK)
display(Markdown("\n".join([
    "| figs. 5.26/5.27 | thesis | toolkit | verdict |", "|---|---|---|---|",
    f"| both laws reduce the error with PID and LQR | yes | "
    f"{'yes' if both_learn else 'no'} | {verdict(both_learn)} |",
    f"| NOILC ends below G-ILC | yes | {'yes' if noilc_faster else 'no'} | "
    f"{verdict(noilc_faster)} |"])))

# %% [markdown]
# ## Sensitivity to the values the thesis does not state
#
# Final error norm (mean ± SD over the completed seeds, with the disturbance) against the
# noise level, the NOILC input weight R (NOILC only) and the cascaded PID's position-loop
# bandwidth wn (PID only). A run that diverged (error above the runner's limit) or whose
# update failed is counted in the last column and left out of the statistics.

# %%
for key, res in sens.items():
    lines = [f"| {key} | controller | law | trial 0 ‖e‖ mean | final ‖e‖ mean | SD | SEM | "
             "not completed |", "|---|---|---|---|---|---|---|---|"]
    for value in res.grid[key]:
        for fb in FEEDBACK:
            for law in ("gradient_optimal", "noilc"):
                rows = select(res, feedback=fb, law=law, **{key: value})
                if not rows:
                    continue
                first = stats(rows, "first_error_norm")[0]
                mean, sd, sem, bad = stats(rows, "final_error_norm")
                lines.append(f"| {value} | {fb.upper()} | {LAWS[law]} | {first:.4f} | "
                             f"{mean:.4f} | {sd:.4f} | {sem:.4f} | {bad} of {len(rows)} |")
    display(Markdown("\n".join(lines)))

# %% [markdown]
# The thesis' G-ILC starts from a fixed step β = 0.1 chosen on its attitude rig (its
# ch. 5). A fixed step is scale-dependent: the monotone range 0 < β < 2/‖G‖² is set by the
# loop's gain, so β = 0.1 is a third of the PID loop's bound here and 1/80 of the LQR
# loop's. Run without the disturbance, one seed:

# %%
lines = ["| controller | 2/‖G‖² | ‖e‖ trial 0 | β = 0.1, final | optimal step (5.60), final |",
         "|---|---|---|---|---|"]
for fb in FEEDBACK:
    runs_fb = {}
    for law in ("gradient", "gradient_optimal"):
        problem = build_problem(PROBLEM, feedback=fb, law=law, beta=0.1, disturbance="off",
                                trials=TRIALS, **FIXED)
        runs_fb[law] = problem.run().error_norms
    N = problem.reference.N
    nominal = problem.model.simulate(problem.x0, np.zeros((N, problem.model.nu)),
                                     w=problem.model.exog(problem.model_exog, N))
    bound = 2.0 / problem.model.linearize(nominal).norm_estimate() ** 2
    lines.append(f"| {fb.upper()} | {bound:.3g} | {runs_fb['gradient'][0]:.4f} | "
                 f"{runs_fb['gradient'][-1]:.4f} | {runs_fb['gradient_optimal'][-1]:.4f} |")
display(Markdown("\n".join(lines)))

# %% [markdown]
# ## Comparison with the thesis, and why the numbers differ
#
# Measured in full mode (16 trials, K = 10 seeds, 386 runs, about 6 minutes on two busy
# cores), against the thesis' figures:
#
# - **Table 5.8, mean error norms.** The thesis' 0.36 / 0.35 / 0.22 m (PID) and 0.43 /
#   0.43 / 0.25 m (LQR) against 0.44 / 0.44 / 0.23 m and 0.43 / 0.43 / 0.07 m here without
#   the disturbance. The magnitudes are of the same order only because the chosen reference
#   happens to give them; the thesis' reference is unknown. The thesis' PID beats its LQR;
#   here the two are within 2 % on x and y and the LQR is better on z: the outcome is a
#   matter of the gains (with wn = 2 rad/s the PID's baseline error doubles, table above),
#   neither the thesis nor the toolkit has a controller that is better by design.
# - **Table 5.8, SD.** The PID's spread is the larger one, as in the thesis (here 0.067 vs
#   0.065 on x, 0.052 vs 0.016 on z at 5 % noise). The thesis' SDs (0.015 PID, 0.003 LQR)
#   and its almost unchanged means (+0.03 %) point to a much weaker disturbance than the
#   5 % force noise read from its chapter 6: at 1 % noise the SD of the final error is
#   0.011 (PID) and 0.005 to 0.006 (LQR), the thesis' size, while at 5 % the noise raises the
#   mean baseline error by up to 40 % (LQR, z).
# - **Figs. 5.26 / 5.27.** Both laws reduce the error with both controllers, and NOILC ends
#   below G-ILC (by 8 to 10 %), as the thesis says. The disturbance, not the law, sets the
#   final error: without it the same laws go down to 0.09 to 0.19 m after 16 trials (dashed
#   curves), with it they stall at 0.27 to 0.52 m, since non-repeating noise cannot be
#   learned. The LQR loop ends lower than the cascaded PID with both laws.
# - **Sensitivity.** The final error scales with the noise level (0.10 to 0.23 m at 1 %,
#   1.0 to 1.9 m at 20 %, where learning no longer helps); NOILC's R matters little for the
#   PID loop, but R = 1 slows NOILC on the LQR loop (0.52 vs 0.27 m), whose ||G||^2 is
#   about 30 times smaller (0.24 against 6.9 along the nominal trial); a position loop
#   at wn = 4 rad/s is too close to the attitude loop's 8 rad/s: G-ILC no longer helps and
#   NOILC diverges in 7 of 10 seeds. The thesis' fixed β = 0.1 learns slowly on both loops
#   (0.66 → 0.51 m with the PID, 0.61 → 0.60 m with the LQR in 16 trials): the optimal step
#   is the one that transfers between loops.
#
# The toolkit's fairer comparison is the noise-free one (the dashed curves): laws and
# controllers are then compared on what learning can remove.
