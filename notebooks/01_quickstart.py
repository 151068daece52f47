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
# # Quickstart: learn a hover-and-dock flight in ten trials
#
# Iterative learning control (ILC) repeats the same task over and over and uses the error
# of each trial to improve the input of the next one. `ilc_opt` does this *model-based*:
# after every trial it linearises a model along the measured trajectory and computes the
# next input with an optimisation (here norm-optimal ILC, thesis ch. 4–6).
#
# This notebook goes through the five objects of every study:
#
# 1. a **model** — a quadrotor with an LQR hover controller in the loop,
# 2. a **task** — hold a point, then dock at rest, compiled into point-to-point targets,
# 3. a **learning law** — (constrained) norm-optimal ILC,
# 4. a **plant** — the "real" vehicle: heavier, weaker motors, wind and sensor noise,
# 5. the **trials** — `run_trials`, then tables, trajectories and plots of what was learned.
#
# **Settings used** (full mode): `dt = 0.02 s`, `T = 8 s`, 10 trials, plant mass +10 %,
# inertia +15 %, thrust coefficient −5 %, steady wind (0.15, −0.10) N, gusts σ = 0.03 N,
# position noise σ = 1 cm, seed 0. With the environment variable
# `ILC_OPT_NOTEBOOK_SIZE=small` the notebook runs 4 trials instead of 10.

# %%
import numpy as np
from IPython.display import display

import ilc_opt
from ilc_opt import GustModel, SimulatedPlant, closed_loop, lqr_hover, run_trials
from ilc_opt.commands.notebook import notebook_size, repo_root, show
from ilc_opt.domains.quadrotor import (
    HEADING_FRAME,
    UNITS,
    WIND_FORCES,
    plot_rotor_speeds,
    quadrotor,
    rotor_speed_limits,
)
from ilc_opt.domains.quadrotor.tasks import Dock, Hold, Task, compile_task
from ilc_opt.laws.constrained import ConstrainedNormOptimal
from ilc_opt.plots import plot_outputs

SIZE = notebook_size()
SMALL = SIZE == "small"


ROOT = repo_root()
DT = 0.02
TRIALS = 4 if SMALL else 10
print(f"ilc_opt {ilc_opt.__version__}, mode {SIZE!r}: dt = {DT} s, {TRIALS} trials")

# %% [markdown]
# ## 1. The model: a quadrotor with an LQR in the loop
#
# `quadrotor("euler")` is the 12-state rigid-body model of an AscTec Hummingbird
# (positions in NED metres, so `z` is *down*; inputs are total thrust and three torques).
# An open-loop quadrotor is unstable, so ILC learns on the **closed loop**: an LQR about
# hover keeps the vehicle on a nominal trajectory, and the ILC signal `v` is added to the
# LQR's command. `closed_loop` composes the two symbolically; its inputs are `v_U1..v_U4`,
# and the LQR's reference enters as exogenous inputs `ref_<state>`.

# %%
quad = quadrotor("euler", dt=DT)
start = np.array([0.0, 0.0, -1.0])          # 1 m above the ground (NED: z is down)
x0 = quad.hover_state(start, yaw=0.0)
lqr = lqr_hover(quad, x0, quad.hover_input(),
                Q=[20, 20, 5, 300, 300, 300, 1, 1, 1, 8, 8, 8], R=[1, 40, 40, 40],
                heading_frame=HEADING_FRAME)
model = closed_loop(quad, lqr)
print("ILC inputs:", model.input_labels)
print("outputs:   ", model.output_labels)

# %% [markdown]
# ## 2. The task: hold a point, then dock at rest
#
# A `Task` is a list of named segments on the trial horizon. Here the vehicle holds
# position and heading at an inspection point for 1.5 s, then docks at a charger: it must
# *arrive there at rest* at t = 6.5 s. `compile_task` checks that the task is flyable and
# produces
#
# * a smooth nominal trajectory (minimum jerk) for the LQR to follow,
# * point-to-point targets (a `Reference` that only tracks the hold and the dock samples —
#   the path in between is left free for the learning),
# * named constraint groups (`dock:charger`: position = charger, velocity = 0).

# %%
task = Task(
    name="quickstart",
    T=8.0,
    start_position=start,
    start_yaw=0.0,
    segments=[
        Hold("inspect", position=[2.0, 1.0, -2.5], yaw=np.pi / 4, start=2.0, duration=1.5),
        Dock("charger", position=[3.5, -0.5, -1.0], yaw=0.0, time=6.5),
    ],
)
compiled = compile_task(task, DT)
reference = compiled.reference
print(f"N = {compiled.N} samples, {int(reference.mask.sum())} tracked entries")
print("constraint groups:", [g.name for g in compiled.constraints])
ref_exog = {f"ref_{lab}": compiled.nominal_states[:, i]
            for i, lab in enumerate(quad.state_labels)}

# %% [markdown]
# ## 3. The learning law: constrained norm-optimal ILC
#
# Norm-optimal ILC chooses the input change `du` that minimises
# `||e - G du||²_Q + ||du||²_R` for the linearised closed loop `G`. The constrained
# version solves this as a sparse QP (OSQP) subject to constraint groups on the *predicted*
# next trial: here the rotor speeds must stay within `[0, 700] rad/s` and the dock must be
# reached at rest. (`NormOptimal(Q, R)` is the unconstrained, Riccati-based variant.)

# %%
Q = np.array([1.0, 1.0, 1.0, 0.1])           # weights on x, y, z, psi errors at the targets
params = quad.physical
law = ConstrainedNormOptimal(
    Q=Q, R=1e-3,
    constraints=[rotor_speed_limits(params.mixing(), params.omega_max, name="rotor_limits"),
                 *compiled.constraints])

# %% [markdown]
# ## 4. The plant: the same loop on a different vehicle
#
# The trials run on a `SimulatedPlant`: the same LQR loop, but the vehicle is 10 % heavier,
# has 15 % more inertia and 5 % weaker thrust, rotor speeds saturate, gyroscopic effects
# act, a steady wind blows with random gusts, and positions are measured with 1 cm noise.
# The model knows none of this — learning has to make up for it.

# %%
plant_quad = quadrotor("euler", dt=DT, saturate=True, gyroscopic=True)
plant = SimulatedPlant(
    closed_loop(plant_quad, lqr), x0=x0,
    params={"m": 1.10 * params.m, "Ixx": 1.15 * params.Ixx, "Iyy": 1.15 * params.Iyy,
            "Izz": 1.15 * params.Izz, "thrust_scale": 0.95},
    exog={**ref_exog, "F_wind_x": 0.15, "F_wind_y": -0.10},
    gusts=GustModel(WIND_FORCES, sigma=0.03, tau=2.0),
    measurement_noise=np.array([0.01, 0.01, 0.01, 0.0]),
    seed=0,
)

# %% [markdown]
# ## 5. Run the trials
#
# `run_trials` applies the input, measures, linearises the model along the trial and
# updates — `TRIALS` times. It never loses finished trials: the history says how the run
# ended (`completed`, `diverged` or `failed`). In a notebook the history shows itself as
# a table of its trials: the error norms, the solver of each update, the active rows and
# the measured violation of every constraint group.

# %%
history = run_trials(model, plant, reference, law, trials=TRIALS, x0=x0, model_exog=ref_exog)
display(history)

# %% [markdown]
# The same rows as a pandas `DataFrame` (`history.to_pandas()`, with the `analysis`
# extra), ready for the usual selections and statistics:

# %%
table = history.to_pandas()
table[["error_norm", "p2p_error_max", "solver", "status"]]

# %% [markdown]
# The error norm over the tracked targets falls by an order of magnitude within a few
# trials and then levels out at the floor set by the measurement noise and the random
# gusts, which change from trial to trial and cannot be learned.

# %%
show(history.plot(point_to_point=True, ylabel="error [m, rad]",
                  title="Learning: error per trial"))

# %% [markdown]
# The outputs of the first, a middle and the last trial against the targets (circles).
# Trial 0 (the LQR alone) misses the hold and the dock — it sags below the targets
# (the plant is heavier and its thrust weaker) and drifts with the wind; the last trial
# meets them.

# %%
show(plot_outputs(history, reference, DT, labels=model.output_labels))

# %% [markdown]
# How well is the dock met? Position error and speed at the dock sample, measured on the
# plant, from the trajectories of every trial as one xarray `Dataset`
# (`history.to_xarray()`: dimensions trial x time x label, the model's labels and the
# domain's units as coordinates). Rotor speeds are those the total command (LQR + ILC)
# asks for.

# %%
ds = history.to_xarray(model, units=UNITS)
at_dock = ds.x.isel(state_time=compiled.metrics_spec.docks[0].sample)
dock = np.asarray(task.segments[-1].position)
omega = plant_quad.rotor_speeds(ds.signals.sel(signal=["U1", "U2", "U3", "U4"]).values)
table["dock error [m]"] = np.linalg.norm(at_dock.sel(state=["x", "y", "z"]) - dock, axis=1)
table["dock speed [m/s]"] = np.linalg.norm(at_dock.sel(state=["dx", "dy", "dz"]), axis=1)
table["rotor min [rad/s]"] = omega.min(axis=(1, 2))
table["rotor max [rad/s]"] = omega.max(axis=(1, 2))
table.iloc[:, -4:]

# %%
t = ds.time.values
show(plot_rotor_speeds(t, {0: omega[0], int(ds.trial[-1]): omega[-1]}, plant_quad.omega_max))

# %% [markdown]
# The learned input changes the rotor speeds most just before the dock: with the LQR
# pulling the vehicle back to its nominal path, the cheapest way to arrive *at rest* is a
# short braking correction shortly before the dock time.

# %% [markdown]
# ## Next steps
#
# * The same study as a problem file: `problems/docking.py` (run it with
#   `ilc-opt run problems/docking.py`), and the full inspection flight with a conductor
#   span in `problems/opl_inspection.py` — see `04_inspection_flight.ipynb`.
# * Try `NormOptimal(Q=Q, R=1e-3)` instead of the constrained law: without the docking
#   constraint the vehicle still reaches the dock, but is not required to be at rest.
# * Change the task: more `Hold`s, a `Transition`, or a `FollowConductor` span.
