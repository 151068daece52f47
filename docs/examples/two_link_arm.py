"""Tutorial: your own nonlinear system with constraints -- a 2-link arm.

A planar two-link arm swinging up in the vertical plane is written as a CasADi ODE,
discretised with :meth:`ilc_opt.Model.from_ode`, put under a PD joint controller with
:func:`ilc_opt.closed_loop` (the ILC signal is added to the PD torques), and learned with
constrained norm-optimal ILC: the *total* joint torques (PD + ILC, an auxiliary signal of
the closed loop) must stay within a torque bound and a torque-rate limit. The plant carries
a 30 % heavier payload and more joint friction than the model.

Run it with ``python docs/examples/two_link_arm.py`` (``--plot FILE`` writes a figure);
``docs/tutorial_arm.rst`` walks through it and the test suite runs :func:`main` with a short
horizon.
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass

import casadi as ca
import numpy as np

from ilc_opt import (
    PID,
    Model,
    NormOptimal,
    Reference,
    SimulatedPlant,
    TrialHistory,
    closed_loop,
    run_trials,
)
from ilc_opt.core.constraints import InputRate, SignalBounds, group_violation
from ilc_opt.laws.constrained import ConstrainedNormOptimal

# link masses [kg] (m2 includes the payload), lengths [m], joint friction [N m s/rad]
NOMINAL = {"m1": 0.4, "m2": 0.2, "l1": 0.4, "l2": 0.4, "b": 0.05, "g": 9.81}
PLANT = {**NOMINAL, "m2": 0.26, "b": 0.08}  # the real arm: payload +30 %, more friction
TAU_MAX = 3.0  # joint torque bound [N m]
RATE_MAX = 0.25  # torque-rate limit [N m per sample]
MARGIN = 0.1  # the law keeps 10 % of each limit in reserve for the model mismatch
Q_END = (-0.8, 1.2)  # final joint angles [rad] (the swing starts hanging down)
REACH = 0.4  # ... reached at this fraction of the trial, then held
WEIGHTS = {"Q": 100.0, "R": 1.0}  # NOILC weights on the error and the input change


def arm_model(dt: float) -> Model:
    """The arm as a labelled CasADi model: states (q1, q2, dq1, dq2), inputs the joint
    torques (tau1, tau2), outputs the joint angles; parameters as in ``NOMINAL``.

    Point masses at the link ends; q1 is the shoulder angle from the horizontal, q2 the
    elbow angle relative to the first link: M(q) ddq + c(q, dq) + g(q) + b dq = tau.
    """
    q1, q2, dq1, dq2 = (ca.SX.sym(n) for n in ("q1", "q2", "dq1", "dq2"))
    tau = ca.SX.sym("tau", 2)
    names = list(NOMINAL)
    p = ca.SX.sym("p", len(names))
    m1, m2, l1, l2, b, g = (p[i] for i in range(len(names)))
    c2, s2 = ca.cos(q2), ca.sin(q2)
    M = ca.vertcat(
        ca.horzcat((m1 + m2) * l1**2 + m2 * l2**2 + 2 * m2 * l1 * l2 * c2,
                   m2 * l2**2 + m2 * l1 * l2 * c2),
        ca.horzcat(m2 * l2**2 + m2 * l1 * l2 * c2, m2 * l2**2),
    )
    coriolis = ca.vertcat(-m2 * l1 * l2 * s2 * (2 * dq1 * dq2 + dq2**2),
                          m2 * l1 * l2 * s2 * dq1**2)
    gravity = ca.vertcat((m1 + m2) * g * l1 * ca.cos(q1) + m2 * g * l2 * ca.cos(q1 + q2),
                         m2 * g * l2 * ca.cos(q1 + q2))
    dq = ca.vertcat(dq1, dq2)
    ddq = ca.solve(M, tau - coriolis - gravity - b * dq)
    x = ca.vertcat(q1, q2, dq1, dq2)
    return Model.from_ode(
        x, tau, ca.vertcat(dq, ddq), ca.vertcat(q1, q2), dt=dt, p=p, p_values=NOMINAL,
        param_labels=names, state_labels=("q1", "q2", "dq1", "dq2"),
        input_labels=("tau1", "tau2"), output_labels=("q1", "q2"), name="two_link_arm",
    )


@dataclass
class Result:
    """What :func:`main` measured: per trial the error norm and, on the plant's measured
    total torques, the largest excess over the torque bound and over the rate limit."""

    error_norms: np.ndarray
    torque_excess: np.ndarray  # [N m], 0 when the bound holds
    rate_excess: np.ndarray  # [N m per sample], 0 when the limit holds
    max_torque: np.ndarray  # max |tau| on the plant [N m]
    max_rate: np.ndarray  # max |tau(t+1) - tau(t)| on the plant [N m per sample]
    status: str
    free_error_norms: np.ndarray  # the same trials with unconstrained NOILC, for comparison
    free_max_torque: np.ndarray
    free_max_rate: np.ndarray


def main(N: int = 150, trials: int = 12, dt: float = 0.02, plot: str | None = None) -> Result:
    """Learn the swing-up over ``trials`` trials of ``N`` samples and return the figures."""
    arm = arm_model(dt)
    # PD on the joint angles; the ILC signal v_tau1, v_tau2 is added to its torques
    pd = PID(labels=("q1", "q2"), rates=("dq1", "dq2"), inputs=("tau1", "tau2"),
             kp=(8.0, 4.0), ki=(0.0, 0.0), kd=(1.0, 0.5))
    model = closed_loop(arm, pd, injection="input")
    # the reference: a minimum-jerk swing from hanging down (q1 = -pi/2) to Q_END,
    # reached at REACH of the trial and held
    t = np.arange(N) * dt
    T = N * dt
    tau = np.clip(t / (REACH * T), 0.0, 1.0)
    s = tau**3 * (10.0 - 15.0 * tau + 6.0 * tau**2)  # minimum-jerk profile 0 -> 1
    q_start, q_end = np.array([-np.pi / 2, 0.0]), np.array(Q_END)
    r = q_start + s[:, None] * (q_end - q_start)
    exog = {"ref_q1": r[:, 0], "ref_q2": r[:, 1]}  # the PD's reference
    reference = Reference.full(r, labels=model.output_labels)
    x0 = np.zeros(model.nx)  # arm at rest, then the PD's (unused) integrator states
    x0[:2] = q_start
    plant = SimulatedPlant(model, x0=x0, params=PLANT, exog=exog)

    limit = (1.0 - MARGIN) * TAU_MAX
    groups = [
        SignalBounds("torque", labels=("tau1", "tau2"), lower=-limit, upper=limit),
        InputRate("torque_rate", labels=("tau1", "tau2"), max_rate=(1.0 - MARGIN) * RATE_MAX),
    ]
    law = ConstrainedNormOptimal(**WEIGHTS, constraints=groups)
    history = run_trials(model, plant, reference, law, trials=trials, x0=x0, model_exog=exog)

    # for comparison: the same trials with the unconstrained NOILC (Riccati sweep)
    free = run_trials(model, plant, reference, NormOptimal(**WEIGHTS), trials=trials, x0=x0,
                      model_exog=exog)

    labels = model.signal_labels
    bound = SignalBounds("torque", labels=("tau1", "tau2"), lower=-TAU_MAX, upper=TAU_MAX)
    rate = InputRate("torque_rate", labels=("tau1", "tau2"), max_rate=RATE_MAX)
    tq_x, rt_x, tq, rt = [], [], [], []
    for rec in history.records:
        sig = rec.signals  # the plant's measured total torques, (N, 2)

        def values(label: str, sig: np.ndarray = sig) -> np.ndarray:
            return sig[:, labels.index(label)]

        tq_x.append(group_violation(bound, values, N))
        rt_x.append(group_violation(rate, values, N))
        tq.append(float(np.abs(sig).max()))
        rt.append(float(np.abs(np.diff(sig, axis=0)).max()))
    result = Result(
        history.error_norms, np.array(tq_x), np.array(rt_x), np.array(tq), np.array(rt),
        history.status, free.error_norms,
        np.array([np.abs(rec.signals).max() for rec in free.records]),
        np.array([np.abs(np.diff(rec.signals, axis=0)).max() for rec in free.records]),
    )
    if plot:
        _plot(history, free, reference, labels, dt, plot)
    return result


def _plot(history: TrialHistory, free: TrialHistory, reference: Reference,
          labels: tuple[str, ...], dt: float, path: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(1, 3, figsize=(13, 3.6))
    ax[0].semilogy(history.error_norms, "o-", label="constrained NOILC")
    ax[0].semilogy(free.error_norms, "s--", color="gray", label="unconstrained (violates)")
    ax[0].legend()
    ax[0].set(xlabel="trial", ylabel="||e|| [rad]", title="tracking error")
    last = history.records[-1]
    t = np.arange(reference.N) * dt
    for i, lab in enumerate(("q1", "q2")):
        ax[1].plot(t, reference.values[:, i], "k--", lw=1)
        ax[1].plot(t, last.y[:, i], label=f"{lab} (last trial)")
    ax[1].set(xlabel="t [s]", ylabel="angle [rad]", title="joint angles")
    ax[1].legend()
    for i, lab in enumerate(labels):
        ax[2].plot(t, last.signals[:, i], label=lab)
    for sgn in (-1, 1):
        ax[2].axhline(sgn * TAU_MAX, color="r", lw=1, ls=":",
                      label="bound" if sgn > 0 else None)
        ax[2].axhline(sgn * (1 - MARGIN) * TAU_MAX, color="r", lw=0.8, ls="--",
                      label="law's limit" if sgn > 0 else None)
    ax[2].set(xlabel="t [s]", ylabel="total torque [N m]", title="plant torques (last trial)")
    ax[2].legend()
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--N", type=int, default=150)
    ap.add_argument("--trials", type=int, default=12)
    ap.add_argument("--plot", default=None, help="write a figure to this file")
    args = ap.parse_args()
    res = main(N=args.N, trials=args.trials, plot=args.plot)
    print(f"status: {res.status}; limits |tau| <= {TAU_MAX} N m, |dtau| <= {RATE_MAX} "
          "N m/sample, measured on the plant")
    print("       constrained NOILC                 unconstrained NOILC")
    print("trial  ||e||   max|tau|  max|dtau|       ||e||   max|tau|  max|dtau|")
    for j, e in enumerate(res.error_norms):
        print(f"{j:5d}  {e:6.3f}  {res.max_torque[j]:8.3f}  {res.max_rate[j]:9.4f}       "
              f"{res.free_error_norms[j]:6.3f}  {res.free_max_torque[j]:8.3f}  "
              f"{res.free_max_rate[j]:9.4f}")
