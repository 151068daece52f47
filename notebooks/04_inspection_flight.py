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
# # The power-line inspection flight (thesis ch. 5–6)
#
# The full inspection task of `problems/opl_inspection.py`: from a start point the
# quadrotor inspects two insulators (3 s holds at fixed position and heading), passes
# above the pylon/conductor junction, follows a 14.6 m conductor span 1 m above the line
# inside a 0.1 m tube, and docks **at rest** on a charger. The learning law is
# constrained point-to-point norm-optimal ILC (a sparse QP per trial) with three
# constraint groups: the rotor-speed limits `rotor_limits`, the conductor tube
# `cable:span_1` and the docking-at-rest condition `dock:charger`.
#
# We look at the learned 3-D flight, the task metrics per trial, the rotor speeds against
# their limits, and then at **what each constraint group does to the learning**, by
# running the same plant with groups removed (or tightened).
#
# **Settings used** (full mode): the problem file's defaults — `dt = 0.02 s`, `T = 36 s`
# (N = 1800), 10 trials, LQR about hover in the loop, plant mass +10 %, inertia +15 %,
# thrust coefficient −5 %, steady wind (0.15, −0.10) N, gusts σ = 0.03 N (τ = 2 s),
# position noise σ = 1 cm, learning from the cross-trial estimate (β = 0.3) of the
# 1 Hz-filtered error, Q = (1, 1, 1, 0.1)
# on (x, y, z, ψ) at the targets, R = 1e-3, the `auto` QP solver, seed 0 (figures quoted
# below were measured with the former defaults: β = 1, OSQP). Every variant sees the same
# seeded disturbances. With `ILC_OPT_NOTEBOOK_SIZE=small` it runs 3 trials on a 0.04 s
# grid (the task's times cannot be shrunk much: the moves would become unflyable), so the
# numbers differ from those quoted in the text.

# %%
import time

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.ticker import MaxNLocator

from ilc_opt.commands.notebook import notebook_size, repo_root, show
from ilc_opt.core.constraints import group_violation
from ilc_opt.domains.quadrotor import (
    plot_flight_path_3d,
    plot_rotor_speeds,
    rotor_speed_limits,
    task_scene,
)
from ilc_opt.io.metrics import signal_lookup, trial_metrics
from ilc_opt.laws.constrained import ConstrainedNormOptimal
from ilc_opt.plots import default_trials, plot_error_norms
from ilc_opt.problems.domain import ERROR_NORM
from ilc_opt.problems.problem import build_problem

SIZE = notebook_size()
SMALL = SIZE == "small"


PROBLEM = repo_root() / "problems" / "opl_inspection.py"
SETTINGS = {"trials": 3, "dt": 0.04} if SMALL else {"trials": 10}
print(f"mode {SIZE!r}: {PROBLEM.name} with {SETTINGS}")

# %% [markdown]
# ## Build and run the problem
#
# `build_problem` loads the problem file and calls its `build(**settings)`; the
# `Problem` holds the model, the plant, the reference, the law, the compiled task and the
# vehicle (for rotor speeds).

# %%
def run(problem):
    """Run a problem's trials; returns (history, metric rows, seconds)."""
    t0 = time.perf_counter()
    hist = problem.run()
    rows = [trial_metrics(problem, rec) for rec in hist.records]
    return hist, rows, time.perf_counter() - t0


problem = build_problem(PROBLEM, **SETTINGS)
print(problem.description)
print("constraint groups:", [g.name for g in problem.law.constraints])
print(f"N = {problem.reference.N}, dt = {problem.dt} s")
history, rows, seconds = run(problem)
print(f"{history.status} {history.message} in {seconds:.1f} s")

# %% [markdown]
# ## Task metrics per trial
#
# Measured on the plant: the largest waypoint error over the holds and the transition,
# the largest distance from the flight line over the conductor span (the tube radius is
# 0.1 m), the dock position error and speed at the dock sample, and the range of rotor
# speeds the total command (LQR + ILC) asks for (limits 0 and 700 rad/s).

# %%
COLUMNS = [("trial", "trial", "{:d}"), ("error_norm", "||e||", "{:.3f}"),
           ("waypoint_error_max", "waypoint [m]", "{:.3f}"),
           ("cable_deviation_max", "cable [m]", "{:.3f}"),
           ("dock_position_error", "dock pos [m]", "{:.3f}"),
           ("dock_speed", "dock speed [m/s]", "{:.3f}"),
           ("rotor_speed_min", "rotor min", "{:.0f}"), ("rotor_speed_max", "rotor max", "{:.0f}"),
           ("update_seconds", "update [s]", "{:.2f}")]


def print_table(rows, columns=COLUMNS):
    widths = [max(len(head), 7) for _, head, _ in columns]
    print("  ".join(h.rjust(w) for (_, h, _), w in zip(columns, widths, strict=True)))
    for row in rows:
        cells = []
        for (key, _, fmt), w in zip(columns, widths, strict=True):
            val = row.get(key)
            cells.append(("-" if val is None else fmt.format(val)).rjust(w))
        print("  ".join(cells))


print_table(rows)

# %%
task_specs = [m for m in problem.domain.metrics if m.unit in ("m", "m/s")]
show(plot_error_norms(rows, metrics=(ERROR_NORM, *task_specs),
                      ylabel="error [m, m/s]", title="Inspection task: metrics per trial"))

# %% [markdown]
# ## The flight in 3-D
#
# First, middle and last trial with the pylons, the flight line 1 m above the conductor
# (orange, with the 0.1 m tube), the waypoints and the dock. Altitude is `-z` (NED). At
# this scale the trials differ by centimetres, so two close-ups follow: the distance from
# the flight line along the span, and the distance to the dock and the speed during the
# approach (the vehicle should arrive at rest at the dock time and stay there).

# %%
model, task = problem.model, problem.domain.task
ix = [model.state_labels.index(c) for c in ("x", "y", "z")]
iU = [model.signal_labels.index(f"U{i}") for i in range(1, 5)]
N = problem.reference.N
shown = default_trials(len(history))
scene = task_scene(task)
show(plot_flight_path_3d(
    {history[j].trial: history[j].x[:N, ix] for j in shown},
    pylons=scene["pylons"], conductor=scene["flight_lines"], tube_radius=scene["tube_radius"],
    waypoints=scene["waypoints"], dock=scene["dock"],
    title="opl_inspection: learned flight paths"))

# %%
cable = task.metrics_spec.cables[0]
d = (cable.p1 - cable.p0) / np.linalg.norm(cable.p1 - cable.p0)
span = np.asarray(cable.samples)
fig = Figure(figsize=(7.0, 3.2), layout="constrained")
FigureCanvasAgg(fig)
ax = fig.add_subplot()
for j in shown:
    r = history[j].x[span][:, ix] - cable.p0
    dist = np.linalg.norm(r - np.outer(r @ d, d), axis=1)
    ax.plot(span * problem.dt, 100 * dist, linewidth=1.3, label=f"trial {history[j].trial}")
ax.axhline(100 * cable.tube, color="crimson", linestyle="--", linewidth=1.1,
           label=f"tube radius {cable.tube:g} m")
ax.set_xlabel("time [s]", fontsize=10)
ax.set_ylabel("distance from flight line [cm]", fontsize=10)
ax.set_title(f"Conductor span {cable.name}", fontsize=10)
ax.grid(True, alpha=0.3)
ax.legend(fontsize=9.5, ncols=4, loc="upper right")
show(fig)

# %%
k_dock = task.metrics_spec.docks[0].sample
iv = [model.state_labels.index(c) for c in ("dx", "dy", "dz")]
near = np.arange(int(round(30.0 / problem.dt)), N)
fig = Figure(figsize=(7.0, 4.2), layout="constrained")
FigureCanvasAgg(fig)
ax1, ax2 = fig.subplots(2, 1, sharex=True)
for j in shown:
    x = history[j].x
    ax1.semilogy(near * problem.dt, np.linalg.norm(x[near][:, ix] - scene["dock"], axis=1),
                 linewidth=1.3, label=f"trial {history[j].trial}")
    ax2.plot(near * problem.dt, np.linalg.norm(x[near][:, iv], axis=1), linewidth=1.3)
for ax in (ax1, ax2):
    ax.axvline(k_dock * problem.dt, color="k", linestyle=":", linewidth=1.0)
    ax.grid(True, alpha=0.3)
ax1.set_ylabel("distance to dock [m]", fontsize=10)
ax2.set_ylabel("speed [m/s]", fontsize=10)
ax2.set_xlabel("time [s] (dotted: dock time)", fontsize=10)
ax1.set_title("Approach to the dock", fontsize=10)
ax1.legend(fontsize=9.5, ncols=3)
fig.align_ylabels((ax1, ax2))
show(fig)

# %% [markdown]
# The docking group is imposed at the dock sample only: there the learned trials arrive
# within about a centimetre of the charger at almost zero speed. Afterwards nothing is
# tracked, and the LQR alone — with the heavier, weaker plant in the wind — settles a few
# centimetres off the charger. Tracking the dock position for a while after the dock time
# (a `Recharge` segment with `tol`) would hold it there.

# %% [markdown]
# ## Rotor speeds against their limits
#
# The speeds commanded in the first and the last trial. The rotor limits are imposed on
# the *predicted* next trial; the measured trial may differ slightly (model mismatch,
# gusts), which is why the metrics report the commanded speeds before actuator clipping.

# %%
t = np.arange(N) * problem.dt
vehicle = problem.domain.vehicle
show(plot_rotor_speeds(t, {history[j].trial: vehicle.rotor_speeds(history[j].signals[:, iU])
                           for j in (0, len(history) - 1)},
                       vehicle.omega_max))

# %% [markdown]
# ## What each constraint group does to the learning
#
# The same problem (same plant, same seeded disturbances) with different laws:
#
# * `noilc` — unconstrained point-to-point NOILC (Riccati sweep), `--set law=noilc`;
# * `constrained` — all three groups (the default);
# * `no dock` / `no tube` — the constrained law with that group removed from
#   `law.constraints` (filtered by name);
# * `tight tube` — the tube radius set to 3 cm (`--set tube=0.03`), with and without
#   constraints, so that the tube group has something to do;
# * `rotor cap 465` — the rotor limit lowered to 465 rad/s (derated motors), just above
#   what the LQR alone needs, so that the rotor group binds.
#
# Constraint violations are measured on the plant against the full set of groups of the
# variant's constrained law (for the tight-tube runs the 3 cm tube, for the capped run the
# 465 rad/s cap): rotor limits as the excess speed in rad/s, tube and dock in m and m/s.

# %%
def variant(drop=(), law="constrained", rotor_cap=None, **settings):
    """The problem with a law variant: groups whose name starts with ``drop`` removed,
    an optional lower rotor-speed cap."""
    p = build_problem(PROBLEM, **SETTINGS, law=law, **settings)
    if law == "constrained" and (drop or rotor_cap):
        groups = [g for g in p.law.constraints if not g.name.startswith(tuple(drop))]
        if rotor_cap:
            P = p.domain.vehicle.physical
            groups = [rotor_speed_limits(P.mixing(), rotor_cap, name="rotor_limits")
                      if g.name == "rotor_limits" else g for g in groups]
        p.law = ConstrainedNormOptimal(Q=p.law.Q, R=p.law.R, constraints=groups)
    return p


VARIANTS = {
    "noilc": dict(law="noilc"),
    "constrained": {},
    "no dock": dict(drop=("dock:",)),
    "no tube": dict(drop=("cable:",)),
    "tight tube, noilc": dict(law="noilc", tube=0.03),
    "tight tube": dict(tube=0.03),
    "rotor cap 465": dict(rotor_cap=465.0),
}
results = {}
for name, kw in VARIANTS.items():
    p = variant(**kw)
    hist, vrows, sec = run(p)
    # judge against every group of this variant's constrained law (its tube, its cap)
    judged = variant(**{k: v for k, v in kw.items() if k not in ("drop", "law")})
    values = signal_lookup(p, hist[-1])
    viol = {g.name: group_violation(g, values, N) for g in judged.law.constraints}
    cap = kw.get("rotor_cap", p.domain.vehicle.omega_max)
    viol["rotor_limits"] = max(0.0, vrows[-1]["rotor_speed_max"] - cap,
                               -vrows[-1]["rotor_speed_min"])  # in rad/s
    results[name] = dict(problem=p, history=hist, rows=vrows, seconds=sec, violation=viol)
    print(f"{name:18s} {hist.status:9s} {sec:5.1f} s")

# %% [markdown]
# Last trial of each variant (violations: largest measured violation of each group in that
# trial).

# %%
print(f"{'variant':18s} {'||e||':>6s} {'dock pos':>8s} {'dock v':>7s} {'cable':>6s} "
      f"{'rotor max':>9s} {'viol rotor':>10s} {'viol tube':>9s} {'viol dock':>9s}")
print(f"{'':18s} {'':6s} {'[m]':>8s} {'[m/s]':>7s} {'[m]':>6s} {'[rad/s]':>9s} {'[rad/s]':>10s} "
      f"{'[m]':>9s} {'[m, m/s]':>9s}")
for name, r in results.items():
    last, v = r["rows"][-1], r["violation"]
    print(f"{name:18s} {last['error_norm']:6.3f} {last['dock_position_error']:8.3f} "
          f"{last['dock_speed']:7.3f} {last['cable_deviation_max']:6.3f} "
          f"{last['rotor_speed_max']:9.0f} {v['rotor_limits']:10.1f} "
          f"{v['cable:span_1']:9.3f} {v['dock:charger']:9.3f}")


# %%
def compare(names, panels, title):
    """Metrics per trial for several variants, one panel per metric."""
    fig = Figure(figsize=(7.0, 1.0 + 2.1 * len(panels)), layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(len(panels), 1, sharex=True, squeeze=False)[:, 0]
    styles = ["-o", "-s", "--^", "--v", ":d", "-D", "-.p"]
    for ax, (key, label, limit) in zip(axes, panels, strict=True):
        for k, name in enumerate(names):
            rr = results[name]["rows"]
            ax.plot([r["trial"] for r in rr], [r[key] for r in rr], styles[k % len(styles)],
                    markersize=4, linewidth=1.3, label=name)
        if limit is not None:
            ax.axhline(limit, color="crimson", linestyle="--", linewidth=1.0)
        ax.set_ylabel(label, fontsize=10)
        ax.grid(True, alpha=0.3)
        ax.tick_params(labelsize=9.5)
    axes[-1].set_xlabel("trial $j$", fontsize=10)
    axes[-1].xaxis.set_major_locator(MaxNLocator(integer=True))
    fig.align_ylabels(axes)
    axes[0].set_title(title, fontsize=10)
    fig.legend(*axes[0].get_legend_handles_labels(), loc="outside upper center",
               ncols=min(len(names), 4), fontsize=9.5, frameon=False)
    return fig


show(compare(["noilc", "constrained", "no dock", "no tube"],
             [("dock_speed", "dock speed [m/s]", None),
              ("cable_deviation_max", "cable dev. [m]", 0.1),
              ("rotor_speed_max", "max rotor [rad/s]", None)],
             "Default task: which group changes the learning?"))

# %%
show(compare(["tight tube, noilc", "tight tube", "constrained", "rotor cap 465"],
             [("cable_deviation_max", "cable dev. [m]", 0.03),
              ("rotor_speed_max", "max rotor [rad/s]", 465.0)],
             "Binding groups: a 3 cm tube and a 465 rad/s rotor cap"))

# %% [markdown]
# The figures the findings below are based on:

# %%
def first_below(rows, key, level):
    """First trial whose ``key`` is below ``level`` (None if never)."""
    return next((r["trial"] for r in rows if r[key] < level), None)


R = {name: r["rows"] for name, r in results.items()}
print(f"error norm: {rows[0]['error_norm']:.2f} (trial 0) -> {rows[2]['error_norm']:.2f} "
      f"(trial 2) -> {rows[-1]['error_norm']:.2f} (last)")
print(f"waypoint error: {rows[0]['waypoint_error_max']:.3f} -> "
      f"{rows[-1]['waypoint_error_max']:.3f} m; cable deviation: "
      f"{rows[0]['cable_deviation_max']:.3f} -> {rows[-1]['cable_deviation_max']:.3f} m "
      "(tube 0.1 m)")
for name in ("noilc", "no dock", "constrained"):
    spd = [r["dock_speed"] for r in R[name]]
    print(f"dock speed, {name:11s}: trial 0 {spd[0]:.3f}, last {spd[-1]:.3f}, "
          f"mean over trials >= 2: {np.mean(spd[2:]) if len(spd) > 2 else np.nan:.3f} m/s; "
          f"first trial below 0.05 m/s: {first_below(R[name], 'dock_speed', 0.05)}")
print("rotor speeds commanded (all trials, constrained): "
      f"{min(r['rotor_speed_min'] for r in R['constrained']):.0f}.."
      f"{max(r['rotor_speed_max'] for r in R['constrained']):.0f} rad/s (limits 0..700)")
print("3 cm tube, cable deviation per trial: noilc "
      f"{[round(r['cable_deviation_max'], 3) for r in R['tight tube, noilc']][:4]}, "
      f"constrained {[round(r['cable_deviation_max'], 3) for r in R['tight tube']][:4]}")
print("465 rad/s cap, max commanded rotor speed per trial: "
      f"{[round(r['rotor_speed_max']) for r in R['rotor cap 465']]}")

# %% [markdown]
# ## Findings compared with the thesis
#
# Measured in full mode (10 trials; the cell above prints the figures): learning is fast
# in every variant — the error norm falls from about 0.9 to about 0.3 within two updates
# and then stays at the floor set by the non-repeating gusts and sensor noise, and the
# waypoint error falls from about 0.24 m to 2–3 cm. Of the three groups only **docking**
# changes the default flight: without it (`noilc`, `no dock`) the dock *position* is
# learned but the vehicle keeps arriving at about 0.07 m/s, with it the dock speed falls
# below 5 cm/s after one or two updates and stays around 1–2 cm/s. The default tube and
# rotor limits are never active — point-to-point tracking along the span already keeps the
# flight inside the 0.1 m tube (about 6 cm on trial 0, 1–2 cm later), and the commanded
# rotor speeds stay within about 300–500 rad/s of the 0–700 rad/s range — so removing
# them changes nothing. Made binding, they act as intended: a 3 cm tube makes the
# constrained law pull the path towards the line faster in the first updates (about
# 4 cm instead of 5 cm after one update), and a 465 rad/s cap pulls the commanded peak
# down from about 500 to the cap — on the plant 10–20 rad/s above it in the first updates
# and a few rad/s later, because the limit is imposed on the model's prediction. This
# matches the thesis' qualitative claims — model-based (constrained) NOILC converges
# within a handful of trials despite model mismatch and disturbances, and the constraints
# make the learned flight dock at rest and stay in the tube where the unconstrained update
# only tracks the targets. It adds two caveats: a constraint changes the learning only when it would
# otherwise be violated, and constraints on the prediction hold on the real plant only up
# to the model error (and the non-repeating disturbances).
