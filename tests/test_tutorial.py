"""The tutorial "your own nonlinear system with constraints" (docs/tutorial_arm.rst) runs:
a CasADi 2-link arm under PD feedback learns a swing-up with constrained NOILC, and the
torque bound and the torque-rate limit hold on the plant's *measured* torques."""

from __future__ import annotations

from pathlib import Path
from types import ModuleType

import numpy as np
import pytest


@pytest.fixture(scope="module")
def tutorial(example) -> ModuleType:
    return example("two_link_arm")


def test_arm_learns_within_the_limits_on_the_plant(tutorial: ModuleType, tmp_path: Path
                                                   ) -> None:
    res = tutorial.main(N=150, trials=12, plot=str(tmp_path / "arm.png"))
    assert res.status == "completed"
    # the error falls: by 10x over 12 trials, and never rises by more than 5 % between trials
    assert res.error_norms[-1] < 0.1 * res.error_norms[0]
    assert np.all(res.error_norms[1:] <= 1.05 * res.error_norms[:-1])
    # the limits hold on the plant's measured total torques in every trial
    assert np.all(res.torque_excess == 0.0), res.torque_excess
    assert np.all(res.rate_excess == 0.0), res.rate_excess
    assert np.all(res.max_torque <= tutorial.TAU_MAX)
    assert np.all(res.max_rate <= tutorial.RATE_MAX)
    # ... and they matter: the constrained law runs close to the rate limit, and the
    # unconstrained law (same plant, same trials) exceeds it
    assert res.max_rate.max() > 0.85 * tutorial.RATE_MAX
    assert res.free_max_rate.max() > tutorial.RATE_MAX
    assert (tmp_path / "arm.png").stat().st_size > 10_000


def test_arm_model_is_the_textbook_two_link_arm(tutorial: ModuleType) -> None:
    """At rest the dynamics reduce to M(q) ddq = tau - g(q): check one point by hand."""
    arm = tutorial.arm_model(dt=0.01)
    import casadi as ca

    f = ca.Function("f", [arm.x, arm.u, arm.p], [arm.ode])
    q1, q2 = -0.4, 0.7
    tau = np.array([1.0, 0.3])
    p = tutorial.NOMINAL
    m1, m2, l1, l2, g = p["m1"], p["m2"], p["l1"], p["l2"], p["g"]
    M = np.array([[(m1 + m2) * l1**2 + m2 * l2**2 + 2 * m2 * l1 * l2 * np.cos(q2),
                   m2 * l2**2 + m2 * l1 * l2 * np.cos(q2)],
                  [m2 * l2**2 + m2 * l1 * l2 * np.cos(q2), m2 * l2**2]])
    grav = np.array([(m1 + m2) * g * l1 * np.cos(q1) + m2 * g * l2 * np.cos(q1 + q2),
                     m2 * g * l2 * np.cos(q1 + q2)])
    xdot = np.asarray(f([q1, q2, 0.0, 0.0], tau, arm.params())).ravel()
    np.testing.assert_allclose(xdot[:2], 0.0)
    np.testing.assert_allclose(xdot[2:], np.linalg.solve(M, tau - grav), rtol=1e-12)
