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

from ilc_opt.commands.notebook import notebook_size, repo_root, show
from ilc_opt.learning.analysis import gradient_beta_bound
from ilc_opt.plots import plot_error_norms, plot_outputs
from ilc_opt.problems.problem import build_problem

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
# ## Comparison with the thesis (the toolkit's own setting)
#
# Measured in the full run (16 trials, total norm over phi, theta, psi); the thesis'
# setting follows in the next section. As in the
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

# %% [markdown]
# ## The thesis' setting (tables 5.4-5.7)
#
# `problems/thesis_attitude.py` sets the study up as the thesis states it: **one**
# reference on both phi and theta (the thesis' phi and theta norms agree in every row),
# by default the single-period sine; gradient beta = 0.1, NOILC Q = 0.1; P- and D-type
# gains 0.2 (the thesis tries 0.01-0.2); the disturbance exp(-0.1 t)(sin t, cos t, 0)
# in the thesis' input units (its loop (5.32) sees the rig as 1/(0.0732 s^2), one of its
# units is Ixx/0.0732 = 0.146 N m here); trials 1, 3, 6/7, 10, 16 as in its tables.
# Not stated there, so chosen: dt = 0.02 s, NOILC R = 1 (the thesis' p2p NOILC uses
# R = I), the damped PID of this notebook, backstepping gains (c1, c2, lam) = (6, 6, 4).
# The thesis' figures are quoted beside ours; "rel." is the error divided by the first
# trial's, which does not depend on the unstated scaling. Trial numbers in the tables are
# the thesis' (trial 1 = the first flight, trial 0 of the plots and of the run history).

# %%
THESIS = ROOT / "problems" / "thesis_attitude.py"
T_TRIALS = 16 if FULL else 4
T_SHOW = [j for j in (1, 3, 6, 7, 10, 16) if j <= T_TRIALS]


def trun(**settings):
    """Run the thesis-setting attitude problem; its history."""
    with np.errstate(over="ignore", invalid="ignore"):
        return build_problem(THESIS, **{"trials": T_TRIALS, **settings}).run()


def cn(h, j):
    """(||e_theta||, ||e_phi||) of trial j (1-based); NaN past the end of the run."""
    return tuple(h.records[j - 1].channel_norms[[1, 0]]) if j <= len(h) else (np.nan,) * 2


def verdict(ok):
    return "agrees" if ok else "differs"


tb = build_problem(THESIS)
print("thesis-setting defaults:", {k: v for k, v in tb.settings.items() if k != "trials"})

# %% [markdown]
# ### Table 5.4: the baselines (PID with the thesis' gains, our PID, backstepping)
#
# The thesis' PID (Kp = 5.3, Ki = 0.18, Kd = 0.01 on 1/(0.0732 s^2)) has a damping ratio
# of 0.008. Sampled at dt = 0.02 s or 0.005 s it is unstable on the rig: the
# spectral radius of the closed loop at rest is above one. We therefore learn on the
# damped PID, and compare it with the backstepping controller, without and with the
# disturbance.

# %%
def loop_radius(**settings):
    """Spectral radius of the closed loop's linearisation at rest (model)."""
    p = build_problem(THESIS, trials=1, **settings)
    w = p.model.exog(p.model_exog, p.reference.N)
    tr = p.model.simulate(p.x0, np.zeros((3, p.model.nu)), w=w[:3])
    return float(np.abs(np.linalg.eigvals(p.model.linearize(tr).A[0])).max())


for kp in (5.3, 9.2):
    for dt in (0.02, 0.005):
        print(f"thesis PID Kp = {kp}, dt = {dt}: spectral radius "
              f"{loop_radius(feedback='pid_thesis', thesis_kp=kp, dt=dt):.5f}")
print(f"our PID: {loop_radius(feedback='pid'):.5f}, backstepping: "
      f"{loop_radius(feedback='bct'):.5f}")
base_rows = {}
for fb in ("pid", "bct"):
    for ref in ("sine", "step"):
        for dist in ("off", "on"):
            h = trun(feedback=fb, reference=ref, disturbance=dist, law="none", trials=1)
            base_rows[fb, ref, dist] = cn(h, 1)
print("\nBaselines without learning: ||e_theta|| / ||e_phi|| (rad)")
print(f"{'controller':12s} {'reference':9s} {'no disturbance':>16s} {'disturbance':>16s}")
for fb in ("pid", "bct"):
    for ref in ("sine", "step"):
        a, b = base_rows[fb, ref, "off"], base_rows[fb, ref, "on"]
        print(f"{fb:12s} {ref:9s} {a[0]:8.3f}/{a[1]:.3f} {b[0]:8.3f}/{b[1]:.3f}")
for gains in ((10.0, 10.0, 6.0),):   # a stiffer tuning, as the thesis' second one
    a, b = (cn(trun(feedback="bct", bct_gains=gains, disturbance=d, law="none", trials=1), 1)
            for d in ("off", "on"))
    print(f"bct {gains} sine {a[0]:8.3f}/{a[1]:.3f} {b[0]:8.3f}/{b[1]:.3f}")
print("\nthesis | toolkit | verdict")
bct_better_sine = base_rows["bct", "sine", "off"][1] < base_rows["pid", "sine", "off"][1]
print(f"table 5.4: BCT below PID (3.82 vs 4.21, 2.33 vs 2.82) | BCT "
      f"{base_rows['bct', 'sine', 'off'][1]:.3f} vs PID {base_rows['pid', 'sine', 'off'][1]:.3f}"
      f" (sine, no disturbance) | {verdict(bct_better_sine)}")
bct_worse_dist = base_rows["bct", "sine", "on"][0] > base_rows["pid", "sine", "on"][0]
print(f"table 5.7: BCT above PID on theta with the disturbance (7.18 vs 3.39) | BCT "
      f"{base_rows['bct', 'sine', 'on'][0]:.3f} vs PID {base_rows['pid', 'sine', 'on'][0]:.3f}"
      f" | {verdict(bct_worse_dist)}")

# %% [markdown]
# Backstepping feeds the reference's rate and acceleration forward and cancels the
# Euler-rate coupling, so it tracks the smooth sine an order of magnitude better than
# the PID. Its integral action is weaker than the PID's (c2 lam Ixx = 0.26 vs
# 0.30 N m/(rad s), proportional 0.44 vs 0.685 N m/rad), so the disturbance deflects it
# more, which is the thesis' table 5.7 ordering. That ordering depends on the tuning:
# the stiffer backstepping (10, 10, 6) is deflected less than the PID (0.74 vs 1.24).
# On the step, its feed-forward is a one-sample rate pulse and an acceleration doublet
# that saturate the rotors, which is the thesis' "little efficiency in the case of step
# response".

# %% [markdown]
# ### Tables 5.5-5.7: all laws in the thesis' setting
#
# Table 5.5 is without the disturbance, tables 5.6 and 5.7 with it. P-, D-, PD- and
# PID-type use no model. Gradient, NOILC and Newton learn on the closed loop's exact
# linearisation along each trial.

# %%
T_LAWS = {
    "P-ILC": {"law": "ptype"},
    "D-ILC": {"law": "dtype"},
    "PD-ILC": {"law": "pdtype"},
    "PID-ILC": {"law": "pidtype"},
    "G-ILC": {"law": "gradient"},
    "G-ILC opt": {"law": "gradient_optimal"},
    "NOILC": {"law": "noilc"},
}
truns = {(name, dist): trun(disturbance=dist, **kw)
         for dist in ("off", "on") for name, kw in T_LAWS.items()}
truns["PID", "on"] = trun(disturbance="on", law="none")
truns["BCT", "on"] = trun(disturbance="on", law="none", feedback="bct")
print(f"{'law':10s} {'dist':4s}" + "".join(f"{'trial ' + str(j):>16s}" for j in T_SHOW))
for (name, dist), h in truns.items():
    print(f"{name:10s} {dist:4s}" + "".join(
        f"{cn(h, j)[0]:8.3f}/{cn(h, j)[1]:<7.3f}" for j in T_SHOW) + f" {h.status}")

# %%
fig = plot_error_norms(rows_of({k: truns[k, "on"] for k in (*T_LAWS, "PID", "BCT")}),
                       metrics=[*T_LAWS, "PID", "BCT"], ylabel=r"$\|e_j\|_2$ [rad]",
                       title="thesis' setting (sine on phi and theta, disturbance)")
show(fig, "thesis_convergence", prefix="02_")

# %%
THESIS_55 = {"G-ILC": {1: 1.92, 3: 1.38, 6: 0.532, 16: 0.309},
             "NOILC": {1: 1.92, 3: 1.24, 6: 0.476, 16: 0.121}}
THESIS_57 = {"PID": {1: 3.392, 10: 3.392}, "BCT": {1: 7.178, 10: 7.178},
             "P-ILC": {1: 1.205, 3: 1.250, 7: 2.796, 10: 4.933},
             "D-ILC": {1: 1.315, 3: 0.941, 7: 1.571, 10: 0.631},
             "G-ILC": {1: 1.277, 3: 0.920, 7: 0.612, 10: 0.534},
             "NOILC": {1: 1.143, 3: 0.761, 7: 0.540, 10: 0.478}}


def compare(title, thesis, dist):
    """thesis value | toolkit value | rel. to trial 1, both, for ||e_theta||."""
    print(title)
    print(f"{'law':8s} {'trial':>5s} {'thesis':>8s} {'toolkit':>8s} {'thesis rel.':>12s} "
          f"{'toolkit rel.':>13s}")
    for name, vals in thesis.items():
        h = truns[name, dist]
        for j, v in vals.items():
            if j > T_TRIALS:
                continue
            ours = cn(h, j)[0]
            print(f"{name:8s} {j:5d} {v:8.3f} {ours:8.3f} {v / vals[1]:12.3f} "
                  f"{ours / cn(h, 1)[0]:13.3f}")
    print()


compare("Table 5.5 (no disturbance), ||e_theta|| (||e_phi|| is equal in both)", THESIS_55,
        "off")
compare("Table 5.7 (disturbance), ||e_theta||", THESIS_57, "on")
# table 5.6 (experiment, disturbance): its second column is headed e_psi; with yaw tracked
# at 0 on the rig we compare its e_theta column
compare("Table 5.6 (disturbance), ||e_theta||",
        {"G-ILC": {1: 1.277, 3: 0.920, 7: 0.612, 10: 0.574},
         "NOILC": {1: 1.283, 3: 0.926, 7: 0.562, 10: 0.434}}, "on")


def final(name, dist="on"):
    return truns[name, dist].error_norms[-1]


def rising(name, dist="on"):
    e = truns[name, dist].error_norms
    return bool(e[-1] > 1.05 * e.min())


claims = [
    ("NOILC ends below G-ILC (tables 5.5-5.7)", final("NOILC") < final("G-ILC")),
    ("G-ILC and NOILC end below the PID baseline", max(final("NOILC"), final("G-ILC"))
     < final("PID")),
    ("G-ILC, NOILC monotone without disturbance (5.68, 4.27)",
     all(np.all(np.diff(truns[n, "off"].error_norms) < 0) for n in ("G-ILC", "NOILC"))),
    ("P-ILC: error grows again (tables 5.7, fig. 5.13)", rising("P-ILC")),
    ("D-ILC: erratic, not monotone (table 5.7)",
     not bool(np.all(np.diff(truns["D-ILC", "on"].error_norms) < 0))),
]
print("thesis claim | toolkit | verdict")
for text, ok in claims:
    print(f"{text:58s} | {'yes' if ok else 'no':3s} | {verdict(ok)}")

# %% [markdown]
# D-type over the thesis' gain range 0.01-0.2 and beyond (disturbance on):

# %%
ALPHAS = (0.01, 0.2, 1.0, 3.0, 10.0) if FULL else (0.2, 10.0)
for a in ALPHAS:
    h = trun(law="dtype", alpha=a)
    mono = bool(np.all(np.diff(h.error_norms) < 0))
    print(f"D-ILC alpha = {a:5g}: ||e|| " + " ".join(f"{v:.3f}" for v in h.error_norms)
          + f"  monotone: {mono}")

# %% [markdown]
# **Differences, explained.** With beta = 0.1 the gradient law is monotone but slow here:
# beta = 0.1 is about 0.12 of this loop's bound 2/||G||^2 = 0.82, and ||G|| grows as
# the sample time shrinks, so the same beta means a different step at the thesis'
# (unstated) rate. With Q = 0.1 and R = 1, NOILC contracts each singular mode by
# 1/(1 + 0.1 sigma^2), which for the large singular values of this loop is far more than
# the gradient step's 1 - 0.1 sigma^2 can do stably. So NOILC ends well below G-ILC here
# (0.27 vs 1.03 at trial 10 with the disturbance), where the thesis' two are close (0.478
# vs 0.534); the ordering agrees. The thesis' P-type diverges within ten trials;
# ours (gain 0.2, no lead) falls, then grows slowly. The lifted I - gamma G has unit
# diagonal, so it cannot converge, but the PID keeps the growth slow. D-type with
# alpha <= 0.2 barely moves on the PID loop: the forward error difference of a 0.02 s
# grid is small, so we see no erratic behaviour in the thesis' gain range. The gain must
# be 50 times larger (alpha = 10) before the error grows and falls back, the erratic
# pattern of table 5.7. Absolute values differ because the
# thesis' first-trial errors (1.1-1.9 with 16 ILC trials, 3.4-4.2 for its baselines)
# belong to its own loop and scaling. The "rel." columns are comparable.

# %% [markdown]
# ### Sensitivity to the unstated values: dt, NOILC R, the reference, disturbance units

# %%
SENS = [("dt = 0.01 s", {"dt": 0.01}), ("R = 0.1", {"r_input": 0.1}),
        ("R = 10", {"r_input": 10.0}), ("reference step", {"reference": "step"}),
        ("disturbance in N m", {"disturbance_units": "N m"})]
if not FULL:
    SENS = SENS[1:3]
print(f"{'variant':22s} {'G-ILC first -> last':>22s} {'NOILC first -> last':>22s}")
for label, kw in [("default", {}), *SENS]:
    g = truns["G-ILC", "on"] if "r_input" in kw or not kw else trun(law="gradient", **kw)
    n = truns["NOILC", "on"] if not kw else trun(law="noilc", **kw)
    print(f"{label:22s} {g.error_norms[0]:10.3f} -> {g.error_norms[-1]:<9.3f} "
          f"{n.error_norms[0]:10.3f} -> {n.error_norms[-1]:<9.3f}")

# %% [markdown]
# ### Newton ILC: undamped vs damped
#
# Newton ILC solves G eps = e each trial (least squares, LSMR) and applies
# u + s eps. On the smooth sine it converges in two or three trials. On the step
# (`reference="step"`) the undamped form (lambda = 0, s = 1) does not converge. The step
# asks for an instantaneous jump of a double integrator, and the minimum-norm inverse of
# G puts impulses of several N m at the jumps, far beyond the rotors' authority. The
# saturated plant does not respond, so the same error is inverted again every trial:
# the ILC input grows by about 10 N m per trial while the error stalls. The damped form
# (Levenberg lambda > 0) inverts a singular mode sigma as sigma/(sigma^2 + lambda).
# It leaves the unreachable high-frequency part alone, keeps the input bounded and
# converges to the reachable error.

# %%
N_TRIALS = 8 if FULL else 3
newton_runs = {}
for label, kw in (("undamped", {"levenberg": 0.0}), ("Levenberg 0.1", {"levenberg": 0.1})):
    for ref in ("sine", "step"):
        newton_runs[label, ref] = trun(law="newton", reference=ref, trials=N_TRIALS, **kw)
for (label, ref), h in newton_runs.items():
    umax = [np.abs(r.u).max() for r in h.records]
    print(f"Newton {label:14s} {ref:5s} ||e||: " + " ".join(f"{v:.3f}" for v in h.error_norms)
          + "   max|u_ILC| [N m]: " + " ".join(f"{v:.2f}" for v in umax))

# %% [markdown]
# ### Motor dynamics (5.29) and gyroscopic torque
#
# The identified motor response (1.763 s + 4.67)/(s^2 + 24 s + 4.62) has a DC gain of 1
# but passes only 7 % between 2.6 and 24 rad/s, where the attitude loop crosses over.
# With it the PID of this notebook is unstable (error norm ~200). With four times its
# derivative gain (kd = 0.48) it is stable but slow. The gyroscopic torque of the rotors
# (Jp = 47e-6 kg m^2) barely matters on the rig. NOILC learns on the model with the
# same actuator options.

# %%
M_TRIALS = 8 if FULL else 3
for label, kw in (("kd = 0.48, no motors", {"pid_kd": 0.48}),
                  ("kd = 0.48, motors (5.29)", {"pid_kd": 0.48, "motor_dynamics": "on"}),
                  ("kd = 0.48, motors + gyroscopic", {"pid_kd": 0.48, "motor_dynamics": "on",
                                                      "gyroscopic": True}),
                  ("kd = 0.12, gyroscopic", {"gyroscopic": True})):
    h = trun(law="noilc", trials=M_TRIALS, **kw)
    print(f"NOILC {label:32s} ||e||: " + " ".join(f"{v:.3f}" for v in h.error_norms))
