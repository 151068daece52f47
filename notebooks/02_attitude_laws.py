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
# # 02 - Learning laws on the 3-DOF attitude rig (thesis 5.7-5.9)
#
# P-type, D-type, gradient (fixed and optimal step), norm-optimal ILC (NOILC) and the
# PID baseline on the attitude study `problems/attitude_sine_step.py`, with and without
# the thesis disturbance torque; error-norm tables in the shape of thesis tables 5.5-5.7,
# convergence plots, a step-size sweep (fig. 5.19) and a Q-weight sweep (fig. 5.25).
#
# **Settings** (the problem file's defaults unless stated; printed again below):
#
# - rig: `quadrotor("attitude")`, RK4, sample time dt = 0.02 s, T = 8 s (N = 400), 16 trials;
# - references (fig. 5.11): roll phi = 0.35 sin(2 pi t / 8), pitch theta = 0.35 rad step on
#   [1 s, 7 s), yaw psi = 0; all three tracked;
# - PID in the loop on each angle (derivative on the measurement), roll/pitch gains
#   kp = 0.685 N m/rad, ki = 0.30 N m/(rad s), kd = 0.12 N m s/rad (wn = 8 rad/s,
#   zeta = 0.7), yaw gains scaled by Izz/Ixx; ILC added to the PID torques;
# - plant: inertias +10 %, rotor speeds clipped to [0, 700] rad/s; disturbance
#   0.13 exp(-0.1 t)(sin t, cos t, 0) N m for t in (2, 6) s (off for table 5.5);
# - laws: P-type gamma = 0.2 (no lead), D-type alpha = 1.0, gradient beta = 0.5 (fixed) or
#   optimal (zeta = 1e-6), NOILC Q = 1, R = 0.1; noise-free unless stated (5 % input noise,
#   seed 0, in one extra row);
# - sweeps: beta in {0.1, 0.25, 0.5, 0.9, 1.2, 1.5} x 2/||G||^2 plus the optimal step;
#   NOILC Q = rho I for rho in {0.01, 0.1, 1, 10, 100} with R = 0.1, disturbance on.
#
# Set the environment variable `ILC_OPT_NOTEBOOK_SIZE=small` for a quick run (6 trials,
# coarser sweeps); `ILC_OPT_NOTEBOOK_FIGDIR=dir` also saves every figure as PNG there.

# %%
import numpy as np

from ilc_opt.analysis import gradient_beta_bound
from ilc_opt.notebook import notebook_size, repo_root, show
from ilc_opt.plots import plot_error_norms, plot_outputs
from ilc_opt.problem import build_problem

ROOT = repo_root()
PROBLEM = ROOT / "problems" / "attitude_sine_step.py"
SIZE = notebook_size()
FULL = SIZE == "full"
TRIALS = 16 if FULL else 6


def run(**settings):
    """Build the attitude problem with ``settings`` and run it; (problem, history)."""
    problem = build_problem(PROBLEM, **{"trials": TRIALS, **settings})
    history = problem.run()
    return problem, history


base = build_problem(PROBLEM)
print(f"size={SIZE}, trials={TRIALS}")
print("settings:", {k: v for k, v in base.settings.items() if k != "trials"})

# %% [markdown]
# ## Monotonicity bound of fixed-step gradient ILC
#
# 2/||G||^2 on the linearisation of the closed loop (model, zero ILC input) along the
# nominal trial; it sets the fixed-beta range of the sweep below.

# %%
N = base.reference.N
nominal = base.model.simulate(base.x0, np.zeros((N, base.model.nu)),
                              w=base.model.exog(base.model_exog, N))
BOUND = gradient_beta_bound(base.model.linearize(nominal))
print(f"2/||G||^2 = {BOUND:.3f}  (||G|| = {np.sqrt(2 / BOUND):.3f})")

# %% [markdown]
# ## All laws, with and without the disturbance

# %%
LAWS = {
    "PID": {"law": "none"},
    "P-ILC": {"law": "ptype"},
    "D-ILC": {"law": "dtype"},
    "G-ILC": {"law": "gradient"},
    "G-ILC opt": {"law": "gradient_optimal"},
    "NOILC": {"law": "noilc"},
}
runs = {}
for dist in ("off", "on"):
    for name, kw in LAWS.items():
        runs[name, dist] = run(disturbance=dist, **kw)[1]
runs["NOILC 5% noise", "on"] = run(disturbance="on", law="noilc", noise=0.05)[1]
for (name, dist), h in runs.items():
    print(f"{name:15s} disturbance {dist:3s}: {h.status}, {len(h)} trials")

# %%
SHOW = [j for j in (1, 3, 5, 7, 10, 16) if j <= TRIALS]
THETA, PHI = 1, 0   # channel indices of (phi, theta, psi)


def norms(h, j):
    """(||e_theta||, ||e_phi||) of trial j (1-based), NaN if the run stopped earlier."""
    if j > len(h):
        return (np.nan, np.nan)
    cn = h.records[j - 1].channel_norms
    return (cn[THETA], cn[PHI])


def table_by_pass(title, names, dist):
    """Thesis table 5.5 shape: one row per (law, pass), columns ||e_theta||, ||e_phi||."""
    print(title)
    print(f"{'ILC approach':18s} {'pass':>5s} {'||e_theta||':>12s} {'||e_phi||':>12s}")
    for name in names:
        for j in SHOW:
            th, ph = norms(runs[name, dist], j)
            print(f"{name:18s} {j:5d} {th:12.4f} {ph:12.4f}")
    print()


def table_by_trial(title, names, dist):
    """Thesis tables 5.6/5.7 shape: one row per law, (||e_theta||, ||e_phi||) per trial."""
    print(title)
    head = "".join(f"{'trial ' + str(j):>17s}" for j in SHOW)
    sub = "".join(f"{'e_theta':>9s}{'e_phi':>8s}" for _ in SHOW)
    print(f"{'':15s}{head}\n{'method':15s}{sub}")
    for name in names:
        cells = "".join(f"{th:9.3f}{ph:8.3f}" for th, ph in (norms(runs[name, dist], j)
                                                              for j in SHOW))
        print(f"{name:15s}{cells}")
    print()


table_by_pass("Table 5.5 shape: simulation, no disturbance", ["G-ILC", "G-ILC opt", "NOILC"],
              "off")
table_by_trial("Table 5.6 shape: gradient vs NOILC with the disturbance torque",
               ["G-ILC", "G-ILC opt", "NOILC", "NOILC 5% noise"], "on")
table_by_trial("Table 5.7 shape: all methods, with the disturbance torque", list(LAWS), "on")
table_by_trial("All methods, no disturbance", list(LAWS), "off")

# %%
print("total error norm ||e|| (phi, theta, psi) per trial")
print(f"{'method':15s} {'dist':4s}" + "".join(f"{j:>8d}" for j in SHOW))
for (name, dist), h in runs.items():
    vals = "".join(f"{h.error_norms[j - 1]:8.3f}" if j <= len(h) else f"{'-':>8s}"
                   for j in SHOW)
    mono = bool(np.all(np.diff(h.error_norms) < 0))
    print(f"{name:15s} {dist:4s}{vals}   monotone: {mono}")


# %% [markdown]
# ## Convergence (log error norm vs trial)

# %%
def rows_of(histories):
    """Summary rows {trial, <name>: error norm} for several runs (one series each)."""
    n = max(len(h) for h in histories.values())
    return [{"trial": j, **{k: h.error_norms[j] for k, h in histories.items() if j < len(h)}}
            for j in range(n)]


fig = plot_error_norms(rows_of({k: runs[k, "on"] for k in LAWS}), metrics=list(LAWS),
                       ylabel=r"$\|e_j\|_2$ [rad]",
                       title="attitude rig with disturbance: error norm per trial")
show(fig, "convergence_disturbance", prefix="02_")

# %%
fig = plot_error_norms(rows_of({k: runs[k, "off"] for k in LAWS}), metrics=list(LAWS),
                       ylabel=r"$\|e_j\|_2$ [rad]",
                       title="attitude rig without disturbance: error norm per trial")
show(fig, "convergence_no_disturbance", prefix="02_")

# %%
noilc_on = runs["NOILC", "on"]
fig = plot_outputs(noilc_on, base.reference, base.dt,
                   trials=sorted({0, min(4, TRIALS - 1), TRIALS - 1}))
show(fig, "noilc_outputs", prefix="02_")

# %% [markdown]
# ## Step-size sweep of gradient ILC (fig. 5.19)
#
# Fixed beta as a fraction of the bound 2/||G||^2, and the optimal step (5.60). Runs that
# blow up are stopped by the runner's divergence check (error > 1000 x the first trial).

# %%
FRACTIONS = (0.1, 0.25, 0.5, 0.9, 1.2, 1.5) if FULL else (0.25, 0.9, 1.5)
beta_runs = {}
for f in FRACTIONS:
    with np.errstate(over="ignore", invalid="ignore"):  # the divergent runs overflow
        h = run(law="gradient", beta=f * BOUND)[1]
    beta_runs[f"beta={f * BOUND:.3g} ({f:g}x bound)"] = h
beta_runs["optimal beta (5.60)"] = run(law="gradient_optimal")[1]
for k, h in beta_runs.items():
    print(f"{k:28s} {h.status:9s} " + " ".join(f"{v:9.3g}" for v in h.error_norms[:8]))
    if h.status != "completed":
        print(f"{'':28s} stopped: {h.message}")
fig = plot_error_norms(rows_of(beta_runs), metrics=list(beta_runs),
                       ylabel=r"$\|e_j\|_2$ [rad]", title="gradient ILC: effect of beta")
show(fig, "beta_sweep", prefix="02_")

# %% [markdown]
# ## Q-weight sweep of NOILC (fig. 5.25), R = 0.1, with the disturbance

# %%
RHOS = (0.01, 0.1, 1.0, 10.0, 100.0) if FULL else (0.1, 10.0, 100.0)
q_runs = {f"Q={rho:g} I": run(law="noilc", q_weight=rho)[1] for rho in RHOS}
for k, h in q_runs.items():
    mono = bool(np.all(np.diff(h.error_norms) < 0))
    print(f"{k:10s} final {h.error_norms[-1]:.4f}  min {h.error_norms.min():.4f}  "
          f"monotone {mono}")
fig = plot_error_norms(rows_of(q_runs), metrics=list(q_runs), ylabel=r"$\|e_j\|_2$ [rad]",
                       title="NOILC: effect of the weight Q (R = 0.1)")
show(fig, "q_sweep", prefix="02_")

# %% [markdown]
# ## Comparison with the thesis
#
# Measured in the full run (16 trials, total norm over phi, theta, psi). As in the
# thesis, the model-based laws dominate and the ordering NOILC < gradient < PID of
# tables 5.5-5.7 holds. NOILC (Q = 1, R = 0.1) converges monotonically and fastest: from
# the PID baseline's 2.07 (1.48 without the disturbance) to 0.35 at trial 5 and 0.31 at
# trial 16. Optimal-step gradient ILC ends at 0.42 and fixed-step gradient (beta = 0.5)
# at 0.45; both are monotone, and all three beat PID from the second trial on.
#
# P-type with the thesis gain 0.2 and no lead first falls to 1.35 at trial 5, then grows
# to 1.97 at trial 16 and ~4.8 at trial 40. The lifted I - gamma G has unit diagonal, so
# it cannot converge for any gain. D-type (alpha = 1) barely improves before it drifts
# upwards (2.52 at trial 16). This matches the thesis' qualitative claim (5.7.1, table
# 5.7) that the simple laws fail. Here they diverge slowly, though; we see no loss of
# control within a few trials.
#
# In the beta sweep (fig. 5.19), 2/||G||^2 = 0.82 on the linearisation. Steps up to 0.9x
# the bound converge monotonically and faster with larger beta. At 1.2x and 1.5x the
# bound the error grows until the rotors saturate. The optimal step (5.60) is monotone
# and slightly the best, as the thesis claims.
#
# In the Q sweep (fig. 5.25), raising Q from 0.01 to 1 speeds NOILC up, as in the
# thesis. At Q = 10 the first trials are faster but the error stalls at 0.33-0.34 and is
# no longer monotone. At Q = 100 the commanded torques exceed the rotors' authority and
# the error stalls at 0.61. This is the thesis' "too large rho diverges", caused here by
# actuator saturation against the unsaturated learning model.
#
# Two differences from the thesis. First, the residual error is almost all the
# non-smooth pitch step: the roll sine is tracked to 0.005 rad. Second, the repeating
# disturbance is learned away, so the final norms with and without it are nearly equal,
# and 5 % non-repeating input noise costs NOILC little (0.317 vs 0.309) but breaks strict
# monotonicity. The thesis' experiments show a smaller NOILC advantage. Absolute values
# are not comparable: the thesis' sample time and scaling are not stated.
