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
# # Interactive constraints: what the constrained update does, and what happens if you tighten it
#
# A constrained ILC update is a quadratic programme (QP): the norm-optimal cost of the
# next trial, subject to the constraint groups on the *predicted* next trial. This
# notebook opens it up on the default inspection flight (`problems/opl_inspection.py`):
#
# 1. **build** the problem and fly trial 0 on the simulated plant,
# 2. **linearise** the model along the measured trial and **solve** the update,
# 3. **inspect** the active set (which rows of which group sit at a bound, at which
#    samples), the multipliers (how much the cost would drop if a bound moved by one unit)
#    and the warnings,
# 4. **tighten** the conductor tube and the rotor-speed limit and **re-solve** the same
#    update -- the QP is refilled, not rebuilt, because only values changed,
# 5. fly the tightened update and **compare** the predicted and the measured next trial.
#
# With `ipywidgets` installed the tightening is a pair of sliders; otherwise the same
# function runs once with fixed values.
#
# **Settings used**: the problem file's defaults (plant mass +10 %, inertia +15 %, thrust
# coefficient −5 %, wind and gusts, 1 cm position noise, 1 Hz filter, HPIPM) on a
# `dt = 0.04 s` grid (900 samples) in both modes; `ILC_OPT_NOTEBOOK_SIZE=small` flies
# two trials at the end instead of four.

# %%
import numpy as np
import pandas as pd
from IPython.display import display

from ilc_opt.commands.notebook import notebook_size, repo_root, show
from ilc_opt.core.constraints import group_violation
from ilc_opt.io.metrics import signal_lookup
from ilc_opt.learning.learn import learn_step
from ilc_opt.plots import new_figure, style_axes
from ilc_opt.plots.constraints import display_offset, group_rows, plot_constraints
from ilc_opt.problems.problem import build_problem

SMALL = notebook_size() == "small"
problem = build_problem(repo_root() / "problems" / "opl_inspection.py", dt=0.04)
law = problem.law
N, nu = problem.reference.N, problem.model.nu
display(problem)

# %% [markdown]
# ## 1-2. Fly trial 0, linearise along it, solve the update
#
# `learn_step` is the step `run_trials` takes after every trial: the error the law
# learns from (after the output filter), the exact linearisation of the closed-loop model
# along the *measured* trial (an `LTV`), then the QP under the safeguards (trust region,
# back-off).

# %%
u0 = np.zeros((N, nu))
meas0 = problem.plant.run(u0, 0)
step = learn_step(law, problem.reference, u0, meas0, model=problem.model, x0=problem.x0,
                  model_exog=problem.model_exog, output_filter=problem.output_filter)
print(step.ltv)
print({k: f"{v:.2f} s" for k, v in step.timings.items()})
update = step.update
display(update)  # the update's groups: active rows and predicted violation

# %% [markdown]
# ## 3. The active set, the multipliers, the warnings
#
# `update.introspection` holds the solution (`du`, the predicted state change `dx`, the
# slacks), the scaled KKT residuals and, per group, a `GroupActivity`: the predicted rows
# `H s` of the next trial, the bounds imposed on them (after back-off), which rows are
# active and their multipliers `-dJ/db` (in cost per unit of the row; non-zero only on
# active rows). The trust region appears as the group `trust_region`.

# %%
intro = update.introspection
print(intro)
print(f"{'group':>16} {'unit':>8} {'samples':>8} {'active':>7} {'at samples':>22} "
      f"{'max |dual|':>11}")
for name, g in intro.groups.items():
    smp = g.active_samples
    where = f"{smp.min()}..{smp.max()} ({smp.size})" if smp.size else "-"
    print(f"{name:>16} {g.unit:>8} {g.samples.size:8d} {g.n_active:7d} {where:>22} "
          f"{np.abs(g.dual).max():11.3g}")
print("warnings:", intro.warnings or "none")


# %%
def plot_duals(intro, names, dt):
    """Multipliers per sample (largest over a group's rows), active samples marked."""
    fig = new_figure(1.2 + 1.5 * len(names))
    axes = np.atleast_1d(fig.subplots(len(names), 1, sharex=True, squeeze=False)).ravel()
    for ax, name in zip(axes, names, strict=True):
        g = intro.groups[name]
        d = np.abs(g.dual).max(axis=1)
        ax.vlines(g.samples * dt, 0.0, d, color="C0", linewidth=1.0)
        act = np.any(g.active, axis=1)
        ax.plot(g.samples[act] * dt, d[act], "x", color="crimson", markersize=4)
        ax.set_ylabel("|dual|")
        ax.set_title(f"{name}: {g.n_active} active rows", fontsize=9.5)
        ax.grid(True, alpha=0.3)
        style_axes(ax)
    axes[-1].set_xlabel("time [s]")
    style_axes(axes[-1])
    return fig


show(plot_duals(intro, list(intro.groups), problem.dt), "duals_trial0", prefix="06_")

# %% [markdown]
# ## 4. Tighten the tube and the rotor limit, re-solve
#
# `law.set_constraint(name, **fields)` replaces fields of a group (any dataclass field:
# `lower`, `upper`, `max_rate`, `soft`, ...), and `law.resolve()` solves the last update
# again on the same data and safeguards. Only values change, so the QP and its solver are
# kept alive: `law.builds` stays where it was and `info["rebuilt"]` is False.
#
# The tube group holds parallel plane pairs around the conductor (`lower <= H p <=
# upper`), so shrinking it to a fraction of its half-width about its centre tightens the
# tube; the rotor group bounds squared rotor speeds, so a cap of `omega_max` rad/s is
# `upper = omega_max**2` (its `omega_max` field reports violations in rad/s).

# %%
tube0 = next(g for g in law.constraints if g.name.startswith("cable"))
rotor0 = next(g for g in law.constraints if g.name == "rotor_limits")
centre, half = (tube0.lower + tube0.upper) / 2, (tube0.upper - tube0.lower) / 2


def resolve_with(tube_fraction=0.4, omega_max=470.0):
    """Tighten the tube to ``tube_fraction`` of its width and cap the rotors at
    ``omega_max`` rad/s, re-solve the update of trial 0 and report it."""
    law.set_constraint(tube0.name, lower=centre - tube_fraction * half,
                       upper=centre + tube_fraction * half)
    law.set_constraint(rotor0.name, upper=np.full(4, float(omega_max) ** 2),
                       omega_max=float(omega_max))
    builds = law.builds
    upd = law.resolve()
    radius = problem.settings["tube"] * tube_fraction
    print(f"tube x{tube_fraction:.2f} ({100 * radius:.1f} cm), rotor cap "
          f"{omega_max:.0f} rad/s: QP rebuilt: {upd.info['rebuilt'] or law.builds != builds}")
    print("  active rows: " + ", ".join(f"{k} {v}" for k, v in upd.active_rows.items()))
    print("  predicted violation: " + ", ".join(
        f"{k} {v:.2g}" for k, v in upd.violation_pred.items()))
    print(f"  predicted tracked error {np.linalg.norm(upd.e_pred):.4f} "
          f"(now {np.linalg.norm(problem.reference.error(meas0.y)):.4f})")
    for w in upd.warnings:
        print("  warning:", w)
    return upd


try:
    import ipywidgets as widgets
except ImportError:
    widgets = None
if widgets is not None:
    widgets.interact(resolve_with,
                     tube_fraction=widgets.FloatSlider(value=0.4, min=0.1, max=1.0,
                                                       step=0.05),
                     omega_max=widgets.FloatSlider(value=470.0, min=430.0, max=700.0,
                                                   step=5.0))

# %% [markdown]
# The plain-cell version (and the values the rest of the notebook flies):

# %%
tight = resolve_with(tube_fraction=0.4, omega_max=470.0)
show(plot_duals(tight.introspection, [tube0.name, rotor0.name], problem.dt),
     "duals_tightened", prefix="06_")

# %% [markdown]
# ## 5. Fly the tightened update: predicted against measured
#
# The update predicted the next trial's signals from the linearisation
# (`tight.signals_pred`, `tight.y_pred`); the plant flies it with its own mass, inertia,
# wind and noise. The rows of both groups, predicted (dotted) and measured (solid), in
# each group's units:

# %%
meas1 = problem.plant.run(tight.u_next, 1)
labels = {**{lab: meas1.x[:N, i] for i, lab in enumerate(problem.model.state_labels)},
          **{lab: meas1.signals[:, i] for i, lab in enumerate(problem.model.signal_labels)}}
measured = labels.__getitem__
predicted = tight.signals_pred.__getitem__
display(pd.DataFrame({"unit": {g.name: g.unit for g in law.constraints},
                      "predicted violation": tight.violation_pred,
                      "measured violation": {g.name: group_violation(g, measured, N)
                                             for g in law.constraints}}))
e1 = problem.reference.error(meas1.y)
print(f"tracked error: predicted {np.linalg.norm(tight.e_pred):.4f}, measured "
      f"{np.linalg.norm(e1):.4f} (trial 0: {np.linalg.norm(problem.reference.error(meas0.y)):.4f})")

# %% [markdown]
# The rows follow the prediction where the linearisation is good; where the plant differs
# (mass, thrust coefficient, wind) the measured rows leave the predicted ones, and a bound
# the prediction just met can be exceeded on the plant. That prediction error is what the
# back-off of the next update learns from (`record.safety.margins_group` of a run).

# %%
groups = {g.name: g for g in law.constraints}  # the tightened groups
fig = new_figure(4.2)
axes = fig.subplots(2, 1, sharex=True)
for ax, g in zip(axes, [groups[tube0.name], groups[rotor0.name]], strict=True):
    smp, rows_m, lo, hi = group_rows(g, measured, N)
    _, rows_p, _, _ = group_rows(g, predicted, N)
    offset, what = display_offset(lo, hi)  # a tube's plane pairs: offset from each centre
    if offset is not None:
        rows_m, rows_p, lo, hi = rows_m - offset, rows_p - offset, lo - offset, hi - offset
    style = dict(marker="o", markersize=3, linestyle="none") if smp.size < N // 3 else {}
    for i in range(rows_m.shape[1]):
        ax.plot(smp * problem.dt, rows_m[:, i], color=f"C{i}", **style)
        ax.plot(smp * problem.dt, rows_p[:, i], color=f"C{i}", linestyle=":")
    for b in (lo, hi):
        for level in np.unique(b[np.isfinite(b)]):
            ax.axhline(level, color="crimson", linestyle="--", linewidth=1.0)
    ax.set_title(f"{g.name}{' - ' + what if what else ''}: measured (solid/dots) and "
                 "predicted (dotted)", fontsize=9.5)
    ax.set_ylabel(f"[{g.unit}]")
    ax.grid(True, alpha=0.3)
    style_axes(ax)
axes[-1].set_xlabel("time [s]")
style_axes(axes[-1])
show(fig, "predicted_vs_measured", prefix="06_")

# %% [markdown]
# ## The same in a run
#
# `problem.run` takes the same steps trial after trial (with the tightened groups, since
# the law is the same object). The history shows itself as a table of the error, the
# solver, the active rows and the measured violation per group; `history.to_pandas()` is
# the same as a DataFrame, `history.to_xarray()` the trajectories (here: the largest rotor
# speed each trial commanded, against the 470 rad/s cap). The constraint view draws every
# input and group against its bounds, the last update's prediction and its active samples.

# %%
history = problem.run(2 if SMALL else 4)
display(history)
ds = history.to_xarray(problem.model, units=problem.signal_units())
omega = problem.domain.rotors.rotor_speeds(ds.signals.sel(signal=["U1", "U2", "U3", "U4"]))
table = history.to_pandas()
table["rotor max [rad/s]"] = omega.max(axis=(1, 2))
table[["error_norm", "solver", "active_rotor_limits", "rotor max [rad/s]"]]

# %%
show(plot_constraints(history, law.constraints, lambda rec: signal_lookup(problem, rec),
                      problem.dt, input_labels=problem.model.input_labels,
                      units=problem.signal_units(), title="tightened tube and rotor cap"),
     "constraints", prefix="06_")

# %% [markdown]
# ## Carry a re-solved update into the next trials
#
# After the run, `law.resolve()` re-solves the update of its last trial, here with the
# tube tightened further. Passed on with the history, `problem.run(K, history=history,
# resolved=update)` makes it that trial's update: the next trial flies exactly its
# `u_next`, and the next update judges its prediction (the trust region's reduction ratio,
# the back-off) as if the run had computed it.

# %%
law.set_constraint(tube0.name, lower=centre - 0.3 * half, upper=centre + 0.3 * half)
retightened = law.resolve()
print(retightened)
history = problem.run(len(history) + 1, history=history, resolved=retightened)
print(history)
print("the last trial flew the re-solved update:",
      bool(np.array_equal(history[-1].u, retightened.u_next)))
