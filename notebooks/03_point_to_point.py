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
# # 03 - Point-to-point ILC: six roll targets, with and without LQR (thesis 6.2-6.3)
#
# Standard vs point-to-point gradient ILC and NOILC on `problems/p2p_six_points.py`: the
# roll angle of the 3-DOF attitude rig has to pass through
# `[0.18, 0.3, 0.3, 0, -0.3, -0.3]` rad at `t = {1.5, 2, 3, 4, 5, 6}` s. The results are a
# table in the shape of thesis table 6.1, the convergence at the points, the outputs, and
# the time x trial error surfaces of figs 6.8/6.9.
#
# **Settings** (the problem file's defaults; printed again below):
#
# - rig: `quadrotor("attitude")`, RK4, sample time dt = 0.02 s, T = 8 s (N = 400);
#   40 trials (small mode: 6);
# - feedback: hover LQR (Q = diag(1, 1, 1, 0.02, 0.02, 0.02), R = diag(2, 2, 2); roll
#   gains 0.61 N m/rad, 0.143 N m s/rad) with the ILC added to its torques, or none
#   (ILC torque straight into the double-integrator rig);
# - point-to-point laws track only the six samples (Q_t = 0 elsewhere); the standard laws
#   track the monotone cubic (PCHIP) interpolant of (0, 0), the six targets and (8 s, 0);
# - gradient: optimal step (5.60), zeta = 1e-6; NOILC: Q = 1, R = 0.1 (R/Q = 0.1);
# - plant: inertias +10 %, rotor-speed saturation, non-repeating normal input noise with
#   std 5 % of |u| (thesis 6.3.1) or 0, seed 0.
#
# The figure of merit is the norm of the roll error at the six points, ||e_phi||_points,
# for every law (the standard laws see more error entries, but they are scored on the same
# six points). `ILC_OPT_NOTEBOOK_SIZE=small` runs a quick version and
# `ILC_OPT_NOTEBOOK_FIGDIR=dir` saves the figures as PNG.

# %%
import dataclasses

import numpy as np

from ilc_opt.commands.notebook import notebook_size, repo_root, show
from ilc_opt.learning.analysis import gradient_beta_bound
from ilc_opt.plots import plot_error_norms, plot_error_surface, plot_outputs
from ilc_opt.problems.problem import build_problem, load_problem_module

ROOT = repo_root()
PROBLEM = ROOT / "problems" / "p2p_six_points.py"
P2P = load_problem_module(PROBLEM)
SIZE = notebook_size()
FULL = SIZE == "full"
TRIALS = 40 if FULL else 6


def run(**settings):
    """Build the six-point problem with ``settings`` and run it; (problem, history)."""
    problem = build_problem(PROBLEM, **{"trials": TRIALS, **settings})
    history = problem.run()
    return problem, history


def point_norms(problem, history):
    """||e_phi|| at the six target samples, per trial."""
    return np.array([np.linalg.norm(P2P.point_errors(r.y, problem.dt))
                     for r in history.records])


base = build_problem(PROBLEM)
print(f"size={SIZE}, trials={TRIALS}")
print("settings:", {k: v for k, v in base.settings.items() if k != "trials"})
print("targets:", list(zip(P2P.TARGET_TIMES, P2P.TARGETS, strict=True)))

# %% [markdown]
# ## Monotonicity bounds: 2/||G||^2 (standard) vs 2/||Phi G||^2 (point-to-point)

# %%
for fb in ("lqr", "none"):
    std = build_problem(PROBLEM, feedback=fb, law="gradient", points=False)
    pp = build_problem(PROBLEM, feedback=fb, law="gradient", points=True)
    N = std.reference.N
    nominal = std.model.simulate(std.x0, np.zeros((N, std.model.nu)),
                                 w=std.model.exog(std.model_exog, N))
    lin = std.model.linearize(nominal)
    print(f"feedback={fb:4s}: 2/||G||^2 = {gradient_beta_bound(lin, std.reference):.4g}, "
          f"2/||Phi G||^2 = {gradient_beta_bound(lin, pp.reference):.4g}")

# %% [markdown]
# ## Standard vs point-to-point with and without LQR and noise: the toolkit's fairer comparison
#
# In the shape of table 6.1; the thesis' own setting is the last section.

# %%
LAWS = {"Standard gradient": ("gradient", False), "Gradient p2p": ("gradient", True),
        "Standard NOILC": ("noilc", False), "NOILC p2p": ("noilc", True)}
CONFIGS = [("none", 0.0), ("none", 0.05), ("lqr", 0.0), ("lqr", 0.05)]
results = {}
for fb, noise in CONFIGS:
    for name, (law, points) in LAWS.items():
        problem, history = run(feedback=fb, noise=noise, law=law, points=points)
        results[name, fb, noise] = (problem, history, point_norms(problem, history))

AT = sorted({min(5, TRIALS), min(16, TRIALS), TRIALS})
heads = [f"{fb if fb == 'lqr' else 'no fb'}, noise {noise:.0%}" for fb, noise in CONFIGS]
print(f"||e_phi|| at the six points at trials {' / '.join(map(str, AT))} (trial 1: "
      f"{results['NOILC p2p', 'lqr', 0.0][2][0]:.3f} for every law)")
print(f"{'law':18s}" + "".join(f"{h:>26s}" for h in heads))
for name in LAWS:
    cells = ""
    for fb, noise in CONFIGS:
        pn = results[name, fb, noise][2]
        cells += f"{' / '.join(f'{pn[j - 1]:.4f}' for j in AT):>26s}"
    print(f"{name:18s}{cells}")
print()
print(f"full-trajectory error norm ||e||, trial {TRIALS} (what each law minimises)")
for name in LAWS:
    print(f"{name:18s}" + "".join(f"{results[name, fb, noise][1].error_norms[-1]:26.4f}"
                                  for fb, noise in CONFIGS))
print()
print("max |ILC input| [N m] at the last trial")
for name in LAWS:
    print(f"{name:18s}" + "".join(f"{np.abs(results[name, fb, noise][1].records[-1].u).max():26.4f}"
                                  for fb, noise in CONFIGS))


# %% [markdown]
# ## Convergence at the six points

# %%
def rows_of(series):
    """Summary rows {trial, <name>: value} for several per-trial series."""
    n = max(len(v) for v in series.values())
    return [{"trial": j, **{k: v[j] for k, v in series.items() if j < len(v)}}
            for j in range(n)]


for fb in ("lqr", "none"):
    series = {name: results[name, fb, 0.05][2] for name in LAWS}
    fig = plot_error_norms(rows_of(series), metrics=list(series),
                           ylabel=r"$\|e_\phi\|$ at the six points [rad]",
                           title=f"feedback = {fb}, 5 % input noise")
    show(fig, f"convergence_{fb}", prefix="03_")

# %% [markdown]
# ## Outputs: point-to-point NOILC with LQR, and the standard NOILC

# %%
prob, hist, _ = results["NOILC p2p", "lqr", 0.05]
SHOWN = sorted({0, TRIALS // 2, TRIALS - 1})
fig = plot_outputs(hist, prob.reference, prob.dt, channels=["phi"], trials=SHOWN)
(line,) = fig.axes[0].plot(np.arange(prob.reference.N) * prob.dt,
                           P2P.smooth_reference(prob.reference.N, prob.dt).values[:, 0],
                           color="gray", linewidth=0.9, linestyle=":")
fig.axes[0].legend([line], ["standard (PCHIP) reference"], fontsize=8, loc="lower left")
show(fig, "outputs_p2p_noilc", prefix="03_")

# %%
prob_s, hist_s, _ = results["Standard NOILC", "lqr", 0.05]
fig = plot_outputs(hist_s, prob_s.reference, prob_s.dt, channels=["phi"], trials=SHOWN)
show(fig, "outputs_standard_noilc", prefix="03_")

# %% [markdown]
# ## Time x trial error surfaces (figs 6.8/6.9)
#
# The point-to-point laws see an error only at the six samples. To show the whole trial,
# the surfaces plot the roll deviation from the standard (PCHIP) reference,
# |r_smooth(t) - phi_j(t)|. The standard law drives it down everywhere. The p2p laws
# drive it to zero only at the targets and leave the path free in between.


# %%
def deviation_history(problem, history):
    """Records whose error is the roll deviation from the standard reference."""
    smooth = P2P.smooth_reference(problem.reference.N, problem.dt)
    return [dataclasses.replace(r, e=smooth.error(r.y)) for r in history.records]


for name in ("Gradient p2p", "NOILC p2p", "Standard gradient"):
    prob, hist, _ = results[name, "lqr", 0.05]
    fig = plot_error_surface(deviation_history(prob, hist), prob.dt, channel=0,
                             labels=prob.model.output_labels, unit="rad")
    fig.axes[0].set_title(f"{name} + LQR, 5 % input noise: |r_smooth - phi|", fontsize=10)
    top = len(hist) - 0.5
    fig.axes[0].plot(P2P.TARGET_TIMES, [top] * len(P2P.TARGET_TIMES), linestyle="none",
                     marker="v", markersize=7, color="tab:blue", clip_on=False)
    show(fig, "surface_" + name.lower().replace(" ", "_"), prefix="03_")

# %% [markdown]
# ## Comparison with the thesis (the fairer comparison)
#
# Measured in the full run (40 trials, dt = 0.02 s, scored at the six points). Without
# feedback and with 5 % input noise, we agree with the thesis: the point-to-point laws
# end with a much lower error at the points than the standard laws after the same
# number of trials. p2p NOILC is at 0.017 rad at trial 5 and 0.005 at trial 40. Standard
# NOILC, disturbed by the noise on its larger open-loop input, is at 0.091 and 0.015 and
# wanders up to 0.13 in between. Gradient p2p reaches 0.25 and 0.18 against 0.54 and
# 0.22 for standard gradient. Without noise the gradient gap closes by trial 40 (0.09 vs
# 0.10), and both NOILC variants reach zero. So what we reproduce of table 6.1's "no
# feedback" columns is their direction, with a gap of 1.2-5x, not 60x. With LQR in the
# loop we disagree with the thesis' large gap (1.24 vs 0.008). Every law reaches the same
# noise floor at the points (~0.007 rad with 5 % noise). Without noise, standard NOILC is
# even faster at the points (1e-4 at trial 5 vs 0.027 for p2p NOILC, which has only six
# error entries to weigh against the same R). The reason is that our standard reference
# is a smooth interpolant through the targets, which the stabilised loop tracks easily.
# The thesis' standard reference is the non-smooth sine/step of fig. 6.1, whose values do
# not pass through the targets, so its standard law is handicapped. The advantages of p2p
# that we do measure with LQR are a monotonicity bound 2/||Phi G||^2 = 15.9 against
# 2/||G||^2 = 0.75 for standard gradient ILC, and the freedom between the targets. The
# error surfaces show the p2p roll path leaving the interpolant between the points while
# it converges at them. That freedom costs ILC torque here (max 0.26 vs 0.20 N m),
# because the zero-reference LQR resists the excursions.

# %% [markdown]
# ## Table 6.1 in the thesis' setting
#
# Everything above is the toolkit's **fairer comparison**: every law is scored on the
# same six roll points, and the standard law gets a reference through the targets.
# `problems/thesis_p2p.py` sets table 6.1 up as the thesis does:
#
# - phi, theta and psi are all tracked;
# - the standard gradient law tracks the whole-trajectory references of fig. 6.1 (the
#   sine on phi and theta, the 0.35 rad step on psi), which do not pass through the
#   targets. It is scored by its whole-trajectory norm per channel;
# - the p2p gradient law tracks the six targets on each channel and is scored at its
#   points;
# - 1000 trials, reported at trials 500 and 1000;
# - feedback none or LQR; 5 % input noise in the thesis' "with disturbance" columns;
# - optimal step (5.60) for both laws.
#
# Not stated in the thesis, so chosen: dt = 0.02 s, the LQR weights above, and the step
# rule. Trial 1000 is the thesis' last of 1000 trials (index 999 of the run). A fixed
# step of half the monotone bound is shown as the sensitivity case.

# %%
THESIS_P2P = ROOT / "problems" / "thesis_p2p.py"
TT = 1000 if FULL else 6
AT_T = [TT // 2, TT]
T61_CONFIGS = [("none", 0.0), ("none", 0.05), ("lqr", 0.0), ("lqr", 0.05)]


def t61(points, feedback, noise, **kw):
    """Per-trial channel norms (phi, theta, psi) of one table 6.1 run, (trials, 3)."""
    h = build_problem(THESIS_P2P, trials=TT, points=points, feedback=feedback, noise=noise,
                      **kw).run()
    assert h.status == "completed", h.message
    return np.array([r.channel_norms for r in h.records])


t61_runs = {(pts, fb, nz): t61(pts, fb, nz) for fb, nz in T61_CONFIGS for pts in (False, True)}
CH = ("phi", "theta", "psi")
print(f"trials {AT_T[0]} / {AT_T[1]}; standard: whole-trajectory norm, p2p: norm at its points")
print(f"{'law':12s} {'ch':6s}" + "".join(
    f"{(fb if fb == 'lqr' else 'no fb') + f', noise {nz:.0%}':>24s}" for fb, nz in T61_CONFIGS))
for pts in (False, True):
    for c, ch in enumerate(CH):
        cells = "".join(f"{' / '.join(f'{t61_runs[pts, fb, nz][j - 1, c]:.5f}' for j in AT_T):>24s}"
                        for fb, nz in T61_CONFIGS)
        print(f"{'p2p' if pts else 'standard':12s} {ch:6s}{cells}")

# %%
THESIS_61 = {  # (law, channel): {column: (trial 500 value, trial 1000 value)}
    ("standard", "phi"): {("none", 0.0): (1.048, 0.4928), ("lqr", 0.05): (1.2372, 1.2372)},
    ("standard", "theta"): {("none", 0.0): (1.051, 0.49846), ("lqr", 0.05): (1.2333, 1.2333)},
    ("standard", "psi"): {("none", 0.0): (1.046, 1.0771), ("lqr", 0.05): (3.779, 3.7788)},
    ("p2p", "phi"): {("none", 0.0): (0.2609, 0.15634), ("lqr", 0.05): (0.01044, 0.00805)},
    ("p2p", "theta"): {("none", 0.0): (0.2432, 0.15799), ("lqr", 0.05): (0.01038, 0.00803)},
    ("p2p", "psi"): {("none", 0.0): (1.026, 0.9791), ("lqr", 0.05): (0.06559, 0.05005)},
}
print(f"table 6.1 at trial {TT}: thesis | toolkit (thesis' setting)")
print(f"{'law':9s} {'ch':6s} {'column':22s} {'thesis':>9s} {'toolkit':>9s}  verdict")
for (law, ch), cols in THESIS_61.items():
    for (fb, nz), (_, v1000) in cols.items():
        ours = t61_runs[law == "p2p", fb, nz][TT - 1, CH.index(ch)]
        col = f"{'no feedback' if fb == 'none' else 'LQR'}, noise {nz:.0%}"
        ratio = ours / v1000
        word = ("same order (within 3x)" if 1 / 3 <= ratio <= 3 else
                f"toolkit {'lower' if ratio < 1 else 'higher'} ({ratio:.2g}x)")
        print(f"{law:9s} {ch:6s} {col:22s} {v1000:9.5f} {ours:9.5f}  {word}")

THESIS_FACTOR = 0.4928 / 0.00805
std_nofb = t61_runs[False, "none", 0.0][TT - 1, 0]
print(f"\nthe thesis' factor: 0.4928 / 0.00805 = {THESIS_FACTOR:.1f} (standard, no feedback / "
      "p2p, LQR with noise)")
for fb, nz in T61_CONFIGS:
    std = t61_runs[False, fb, nz][TT - 1, 0]
    p2p = t61_runs[True, fb, nz][TT - 1, 0]
    print(f"  ||e_phi|| standard / p2p, {fb:4s} noise {nz:.0%} at trial {TT}: "
          f"{std:.4g} / {p2p:.4g} = {std / p2p:8.1f}x")
tail = slice(TT - max(1, TT // 10), TT)   # the noisy columns: mean of the last 10 %
for fb in ("none", "lqr"):
    std, p2p = (t61_runs[pts, fb, 0.05][tail, 0].mean() for pts in (False, True))
    print(f"  noise 5 %, {fb:4s}, mean over trials {tail.start + 1}-{TT}: {std:.4g} / "
          f"{p2p:.4g} = {std / p2p:.1f}x")
lead = std_nofb / t61_runs[True, "none", 0.0][TT - 1, 0]
print(f"  no-feedback column: p2p below the standard law by >= {THESIS_FACTOR:.0f}x: "
      f"{'yes' if lead >= THESIS_FACTOR else 'no'} ({lead:.0f}x)")
cross = std_nofb / t61_runs[True, "lqr", 0.05][TT - 1, 0]
print(f"  the thesis' cross-column ratio (standard no fb / p2p LQR 5 %): {cross:.1f}x")

# %% [markdown]
# ### Sensitivity: a fixed step of half the monotone bound 2/||Phi G||^2, the LQR weight, dt
#
# The fixed step is beta = 0.5 x 2/||G||^2 for the standard law and
# 0.5 x 2/||Phi G||^2 for p2p, on the nominal linearisation.

# %%
if FULL:
    for fb, nz in (("none", 0.0), ("lqr", 0.05)):
        for pts in (False, True):
            p = build_problem(THESIS_P2P, trials=1, points=pts, feedback=fb)
            nom = p.model.simulate(p.x0, np.zeros((p.reference.N, p.model.nu)),
                                   w=p.model.exog(p.model_exog, p.reference.N))
            bound = gradient_beta_bound(p.model.linearize(nom), p.reference)
            cnf = t61(pts, fb, nz, beta=0.5 * bound)
            print(f"{'p2p' if pts else 'standard':9s} {fb:4s} noise {nz:.0%}: beta = "
                  f"{0.5 * bound:.3g}, ||e_phi|| at trials {AT_T}: "
                  + " / ".join(f"{cnf[j - 1, 0]:.4f}" for j in AT_T))
    for label, kw in (("LQR R x 0.25", {"lqr_r_scale": 0.25}), ("LQR R x 4", {"lqr_r_scale": 4.0}),
                      ("dt = 0.01 s, no feedback, no noise", {"dt": 0.01})):
        fb, nz = ("none", 0.0) if "dt" in kw else ("lqr", 0.05)
        std, p2p = (t61(pts, fb, nz, **kw)[TT - 1, 0] for pts in (False, True))
        print(f"{label:36s}: ||e_phi|| standard {std:.4f}, p2p {p2p:.5f} ({std / p2p:.0f}x)")

# %%
for fb, nz in (("none", 0.0), ("lqr", 0.05)):
    series = {f"standard, {ch} (whole trajectory)": t61_runs[False, fb, nz][:, c]
              for c, ch in enumerate(CH[:2])}
    series.update({f"p2p, {ch} (at the points)": t61_runs[True, fb, nz][:, c]
                   for c, ch in enumerate(CH[:2])})
    fig = plot_error_norms(rows_of(series), metrics=list(series), ylabel="error norm [rad]",
                           title=f"table 6.1 setting: feedback {fb}, noise {nz:.0%}")
    show(fig, f"table61_{fb}", prefix="03_")

# %% [markdown]
# **Comparison with the thesis (full run, 1000 trials).** In the thesis' no-feedback,
# noise-free column the p2p law's error at the points ends more than 60x below the
# standard law's whole-trajectory error. This is the thesis' direction, with a larger
# factor: with the optimal step the p2p law converges to ~4e-5 rad, and the thesis' p2p
# stalls at 0.156. The standard law ends at 0.13 rad on phi against the thesis' 0.49;
# with the fixed step of half the bound it ends at 0.63, close to the thesis. With LQR
# and 5 % input noise, p2p reaches the noise floor (0.017 rad vs the thesis' 0.008).
# The standard law with LQR converges far better than the thesis' 1.24 (0.14 rad). Its
# yaw step stays near 0.47, the analogue of the thesis' large psi error. So the thesis'
# cross-column 60x (standard without feedback vs p2p with LQR and noise) is ~8x here.
# With noise and no feedback the standard law is also disturbed by 5 % of its larger
# open-loop input, and the p2p lead is ~12x. The p2p law also learns the yaw targets
# (8e-4 rad without feedback), which the thesis' does not (0.98). Sensitivity: a four
# times lighter or heavier LQR input weight gives a p2p lead of 11x or 6x with noise;
# at dt = 0.01 s the noise-free no-feedback lead grows to ~10^4.
