"""Two-link planar arm: the tip follows a swing, torque and torque-rate limits, own metrics.

A second domain on the generic core, written as a user would: a nonlinear CasADi model of
a two-link arm hanging under gravity (point masses at the link ends, joint damping),
joint torques ``tau1``, ``tau2`` [N m] as the ILC inputs and the tip position ``xt``,
``yt`` [m] as outputs. The plant's second mass is 10 % heavier than the model's. The
constrained norm-optimal law bounds the torques (``|tau| <= tau_max``, unit N m) and
their change per sample (``|tau_{t+1} - tau_t| <= rate_max``, unit N m/sample). The
problem's :class:`ArmDomain` declares its own metrics (largest tip error [m], largest
joint speed [rad/s]); nothing of any other domain appears in its results. The setting
``protect_first=False`` gives the law's trust region an unbounded first step (the default
derives it from the limits): trial 1's update then reaches both limits, the case the
introspection tests read.
"""

from __future__ import annotations

from dataclasses import dataclass
from types import MappingProxyType
from typing import ClassVar

import casadi as ca
import numpy as np

from ilc_opt import (
    InputRate,
    MetricSpec,
    Model,
    PlotContext,
    Problem,
    Reference,
    SignalBounds,
    SimulatedPlant,
    apply_settings,
    make_law,
)
from ilc_opt.core.safety import TrustRegion

DEFAULTS = {
    "trials": 6,
    "dt": 0.02,
    "T": 3.0,
    "law": "constrained",
    "q_weight": 100.0,     # tip-error weight [1/m^2]
    "R": 1e-3,             # torque-change weight [1/(N m)^2]
    "tau_max": 3.0,        # torque limit [N m]
    "rate_max": 0.25,      # torque-rate limit [N m / sample]
    "m2_scale": 1.10,      # plant second mass / model second mass
    "protect_first": True,  # first trust radius from the limits (False: an unbounded first step)
}
L1 = L2 = 0.5   # link lengths [m]
M1 = M2 = 1.0   # point masses at the link ends [kg]
DAMPING = 0.5   # joint damping [N m s/rad]
G = 9.81

TIP_ERROR_MAX = MetricSpec("tip_error_max", "tip max", "m", brief=True, fmt=".4f")
JOINT_SPEED_MAX = MetricSpec("joint_speed_max", "joint speed", "rad/s")


def arm_model(dt: float) -> Model:
    """The arm with parameter ``m2``: ``M(q) q'' + c(q, q') + g(q) + b q' = tau``."""
    q1, q2, dq1, dq2 = (ca.SX.sym(n) for n in ("q1", "q2", "dq1", "dq2"))
    tau = ca.SX.sym("tau", 2)
    m2 = ca.SX.sym("m2")
    h = m2 * L1 * L2 * ca.sin(q2)
    Mq = ca.vertcat(
        ca.horzcat((M1 + m2) * L1**2 + m2 * L2**2 + 2 * m2 * L1 * L2 * ca.cos(q2),
                   m2 * L2**2 + m2 * L1 * L2 * ca.cos(q2)),
        ca.horzcat(m2 * L2**2 + m2 * L1 * L2 * ca.cos(q2), m2 * L2**2))
    c = ca.vertcat(-h * (2 * dq1 * dq2 + dq2**2), h * dq1**2)
    g = ca.vertcat((M1 + m2) * G * L1 * ca.sin(q1) + m2 * G * L2 * ca.sin(q1 + q2),
                   m2 * G * L2 * ca.sin(q1 + q2))
    dq = ca.vertcat(dq1, dq2)
    ddq = ca.solve(Mq, tau - c - g - DAMPING * dq)
    x = ca.vertcat(q1, q2, dq1, dq2)
    tip = ca.vertcat(L1 * ca.sin(q1) + L2 * ca.sin(q1 + q2),
                     -L1 * ca.cos(q1) - L2 * ca.cos(q1 + q2))
    return Model.from_ode(x, tau, ca.vertcat(dq, ddq), tip, dt=dt, p=m2, p_values=[M2],
                          param_labels=["m2"], state_labels=["q1", "q2", "dq1", "dq2"],
                          input_labels=["tau1", "tau2"], output_labels=["xt", "yt"],
                          name="two_link_arm")


@dataclass(frozen=True)
class ArmDomain:
    """Metrics of an arm trial: the largest tip error against ``target`` and the largest
    joint speed."""

    target: np.ndarray
    dt: float
    metrics: ClassVar[tuple[MetricSpec, ...]] = (TIP_ERROR_MAX, JOINT_SPEED_MAX)
    units: ClassVar = MappingProxyType({"q1": "rad", "q2": "rad", "dq1": "rad/s",
                                        "dq2": "rad/s", "tau1": "N m", "tau2": "N m",
                                        "xt": "m", "yt": "m"})
    plot_files: ClassVar[tuple[str, ...]] = ()

    def measure(self, record, values):
        tip = np.stack([values("xt"), values("yt")], axis=1)
        speed = np.stack([values("dq1"), values("dq2")], axis=1)
        return {TIP_ERROR_MAX.name: float(np.max(np.linalg.norm(tip - self.target, axis=1))),
                JOINT_SPEED_MAX.name: float(np.max(np.abs(speed)))}

    def draw_plots(self, ctx: PlotContext) -> None:
        """No plots beyond the core ones."""


def build(**overrides) -> Problem:
    s = apply_settings(DEFAULTS, overrides)
    model = arm_model(s["dt"])
    N = int(round(s["T"] / s["dt"]))
    t = np.arange(N) * s["dt"]
    bump = np.sin(np.pi * t / s["T"]) ** 2
    target = np.stack([0.15 * bump, -(L1 + L2) + 0.1 * bump], axis=1)
    x0 = np.zeros(4)
    groups = [
        SignalBounds("torque", labels=("tau1", "tau2"), lower=-s["tau_max"],
                     upper=s["tau_max"], unit="N m"),
        InputRate("torque_rate", labels=("tau1", "tau2"), max_rate=s["rate_max"],
                  unit="N m/sample"),
    ]
    return Problem(
        name="two_link_arm", model=model,
        plant=SimulatedPlant(model, x0=x0, params={"m2": M2 * s["m2_scale"]}),
        reference=Reference.full(target, model.output_labels),
        law=make_law(s["law"], Q=s["q_weight"], R=s["R"], constraints=groups,
                     trust_region=TrustRegion(protect_first=s["protect_first"])),
        trials=s["trials"], x0=x0, constraints=groups,
        domain=ArmDomain(target=target, dt=s["dt"]), settings=s,
    )
