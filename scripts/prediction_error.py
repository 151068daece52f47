"""One-trial-ahead prediction error of a quadrotor run's trials, with several models.

Each update predicts the next trial from the model's linearisation along the measured trial
``j`` driven by the input change: ``y_{j+1} ~ y_j + C dx + D du`` with ``dx_{t+1} = A dx_t +
B du_t``, ``du = u_{j+1} - u_j`` (:func:`ilc_opt.learning.learn.linearize_trial`; the rotor
rows likewise from the signals ``U1..U4`` through the plant's rotor allocation). This script
replays that prediction for every pair of consecutive trials of a stored run, against the
*true* outputs (the stored states, noise-free on a simulator), with

* ``nominal``: the problem's model at its nominal parameters (built with the drag terms,
  which at 0 fly as the drag-free model to rounding);
* ``m,I fit``: the mass and inertias refitted to trials ``j - 1, j`` without drag terms;
* ``estimate``: the run's own estimate after trial ``j`` (when it ran with estimation);
* ``rotorpy``: RotorPy's Hummingbird mass, inertias and :func:`rotorpy_drag` (``--rotorpy``).

It prints, per pair, the RMS of the position error [mm], the RMS yaw error [mrad] and the
largest rotor-row error [rad^2/s^2], then their means. A run with ``--set force=on`` is
replayed with the steady-force terms too (``nominal`` and ``m,I fit`` with the force at 0).
The update's prediction is one of *changes*: a steady force the model lacks cancels from
it (its linearisation has no force term). ``--free`` prints instead what a simulation
of the model needs (``prelearn``, a new task): the RMS position error [mm] of trial
``j + 1`` simulated by the model from ``x0`` with trial ``j + 1``'s input, against its
true outputs.

Usage::

    python scripts/prediction_error.py RESULT_DIR [--rotorpy] [--free]
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from ilc_opt.core.model import Model
from ilc_opt.core.plants import Measurement
from ilc_opt.domains.quadrotor.problem import airframe_estimation
from ilc_opt.domains.quadrotor.rotorpy_plant import rotorpy_drag, rotorpy_hummingbird
from ilc_opt.estimation import fit_parameters, fit_trial
from ilc_opt.learning.learn import linearize_trial
from ilc_opt.problems.problem import build_problem

_DROPPED = ("time_scale", "model_from", "prelearn")


def _predict(model: Model, a: Any, b: Any, x0: np.ndarray, exog: Any, Minv: np.ndarray
             ) -> tuple[float, float, float]:
    """Position RMS [m], yaw RMS [rad] and largest rotor-row error of trial ``b`` predicted
    from trial ``a``."""
    lin = linearize_trial(model, a["u"], Measurement(y=a["y"], x=a["x"], signals=a["signals"],
                                                     u=a["u"]), x0, exog)
    du = b["u"] - a["u"]
    N = du.shape[0]
    DX = np.zeros((N, model.nx))
    dy = np.empty((N, model.ny))
    for t in range(N):
        dy[t] = lin.C[t] @ DX[t] + lin.D[t] @ du[t]
        if t + 1 < N:
            DX[t + 1] = lin.A[t] @ DX[t] + lin.B[t] @ du[t]
    sigs = [lin.signal(f"U{i}") for i in range(1, 5)]
    ds = np.stack([np.einsum("ti,ti->t", s.Cx, DX) + np.einsum("ti,ti->t", s.Du, du)
                   for s in sigs], axis=1)
    cols = model.state_index(["x", "y", "z", "psi"])
    ey = b["x"][:N, cols] - (a["x"][:N, cols] + dy)
    U = [model.signal_labels.index(f"U{i}") for i in range(1, 5)]
    er = (b["signals"][:, U] - (a["signals"][:, U] + ds)) @ Minv.T
    return (float(np.sqrt(np.mean(np.sum(ey[:, :3] ** 2, axis=1)))),
            float(np.sqrt(np.mean(ey[:, 3] ** 2))), float(np.abs(er).max()))


def _free_run(model: Model, b: Any, x0: np.ndarray, exog: Any) -> float:
    """RMS position error [m] of trial ``b`` simulated by ``model`` with ``b``'s input."""
    cols = model.state_index(["x", "y", "z"])
    x = model.simulate(x0, b["u"], w=exog).x
    N = b["u"].shape[0]
    return float(np.sqrt(np.mean(np.sum((b["x"][:N, cols] - x[:N, cols]) ** 2, axis=1))))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("run", type=Path, help="result directory of a quadrotor run")
    ap.add_argument("--rotorpy", action="store_true",
                    help="add the model with RotorPy's Hummingbird values")
    ap.add_argument("--free", action="store_true",
                    help="the free-run simulation error of each next trial instead")
    args = ap.parse_args()
    summary = json.loads((args.run / "summary.json").read_text())
    settings = {k: v for k, v in summary["settings"].items() if k not in _DROPPED}
    problem = build_problem(summary["problem_file"],
                            **{**settings, "drag": "on", "estimate": "off"})
    model, x0, exog = problem.model, problem.x0, problem.model_exog
    rows = summary["trials"]
    trials = [np.load(args.run / f"trial_{j:03d}.npz") for j in range(len(rows))]
    Minv = problem.domain.rotors.mixing_inv()
    fits = [fit_trial(model, t["u"], t["y"], x0=x0, w=model.exog(exog, len(t["u"])), x=t["x"])
            for t in trials]
    inertial = airframe_estimation(problem.domain.vehicle.physical)
    models: dict[str, Callable[[int], Model]] = {
        "nominal": lambda j: model,
        "m,I fit": lambda j: model.with_params(
            fit_parameters(model, fits[max(0, j - 1):j + 1], inertial).as_dict()),
    }
    if rows and rows[0].get("estimate"):
        models["estimate"] = lambda j: model.with_params(
            {k: v["value"] for k, v in rows[j]["estimate"]["parameters"].items()})
    if args.rotorpy:
        hb = rotorpy_hummingbird()
        truth = {"m": hb["mass"], "Ixx": hb["Ixx"], "Iyy": hb["Iyy"], "Izz": hb["Izz"],
                 **rotorpy_drag(hb)}
        models["rotorpy"] = lambda j: model.with_params(truth)
    if args.free:
        print("trial pair   " + "   ".join(f"{n}: free-run pos mm" for n in models))
        free: dict[str, list[float]] = {n: [] for n in models}
        for j in range(len(trials) - 1):
            for name, make in models.items():
                free[name].append(_free_run(make(j), trials[j + 1], x0, exog))
            print(f"{j} -> {j + 1}       " + "   ".join(f"{1e3 * free[n][-1]:.2f}"
                                                      for n in models))
        for name, errs in free.items():
            print(f"mean {name}: free-run position {1e3 * np.mean(errs):.2f} mm")
        return
    print("trial pair   " + "   ".join(f"{n}: pos mm / yaw mrad / rows" for n in models))
    res: dict[str, list[tuple[float, float, float]]] = {n: [] for n in models}
    for j in range(len(trials) - 1):
        parts = []
        for name, make in models.items():
            p, yaw, rr = _predict(make(j), trials[j], trials[j + 1], x0, exog, Minv)
            res[name].append((p, yaw, rr))
            parts.append(f"{1e3 * p:.2f} / {1e3 * yaw:.2f} / {rr:.3g}")
        print(f"{j} -> {j + 1}       " + "   ".join(parts))
    for name, values in res.items():
        v = np.array(values).reshape(-1, 3)
        print(f"mean {name}: position {1e3 * v[:, 0].mean():.2f} mm, yaw "
              f"{1e3 * v[:, 1].mean():.2f} mrad, rotor rows {v[:, 2].mean():.3g}")


if __name__ == "__main__":
    main()
