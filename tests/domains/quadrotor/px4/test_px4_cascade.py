"""PX4's control cascade + SIH as a CasADi model (ilc_opt.domains.quadrotor.px4.cascade).

The checks fail against the mathematics, not against stored numbers: the hover equilibrium
at SIH's hover thrust (and the integrator value that PX4's MPC_THR_HOVER needs), the exact
linearisation against central differences of the simulation, the tilt and velocity
limits in a large step, a position step settling with the integrators removing the
steady-state error.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from ilc_opt.domains.quadrotor.px4 import (
    PX4_SIGNAL_LABELS,
    PX4_STATE_LABELS,
    SETPOINT_LABELS,
    PX4Params,
    px4_closed_loop,
    px4_hover_state,
    px4_initial_state,
)
from ilc_opt.errors import ValueRangeError

G = 9.80665


@pytest.fixture(scope="module")
def params() -> PX4Params:
    return PX4Params()


@pytest.fixture(scope="module")
def model(params):
    m = px4_closed_loop(params)
    m.codegen = False  # short trials: the interpreter, no compile
    return m


def _ref(N: int, **vals: float | np.ndarray) -> dict[str, np.ndarray]:
    out = {f"ref_{lab}": np.zeros(N) for lab in SETPOINT_LABELS}
    for k, v in vals.items():
        out[f"ref_{k}"] = np.broadcast_to(np.asarray(v, dtype=float), (N,)).copy()
    return out


def _sig(model, traj, label: str) -> np.ndarray:
    return traj.signals[:, model.signal_labels.index(label)]


def _st(model, traj, label: str) -> np.ndarray:
    return traj.x[:, model.state_index(label)[0]]


def test_labels_and_sizes(model):
    assert model.state_labels == PX4_STATE_LABELS
    assert model.input_labels == tuple(f"v_{lab}" for lab in SETPOINT_LABELS)
    assert model.exog_labels == tuple(f"ref_{lab}" for lab in SETPOINT_LABELS)
    assert model.output_labels == ("x", "y", "z", "psi")
    assert model.signal_labels == PX4_SIGNAL_LABELS
    for lab in ("phi", "theta", "psi", "x", "y", "z", "dx", "dy", "dz", "p", "q", "r"):
        assert lab in model.state_labels
    assert {"SIH_MASS", "SIH_T_MAX", "MPC_THR_HOVER"} <= set(model.param_labels)


def test_from_parameters_reads_names():
    P = PX4Params.from_parameters({"MPC_XY_P": 1.5, "SIH_MASS": 1.3, "SIH_T_MAX": 6.0,
                                   "MC_ROLLRATE_P": 0.2, "NOT_A_PARAMETER": 7.0})
    assert (P.MPC_XY_P, P.SIH_MASS, P.SIH_T_MAX, P.MC_ROLLRATE_P) == (1.5, 1.3, 6.0, 0.2)
    assert P.MPC_Z_P == PX4Params().MPC_Z_P  # untouched -> default
    assert P.hover_thrust() == pytest.approx(1.3 * P.gravity() / 24.0)
    m = px4_closed_loop(P)
    pv = dict(zip(m.param_labels, m.p_values, strict=True))
    assert pv["SIH_MASS"] == 1.3 and pv["SIH_T_MAX"] == 6.0
    with pytest.raises(ValueRangeError, match="MPC_XY_P"):
        PX4Params.from_parameters({"MPC_XY_P": float("nan")})


def test_from_ulog_names_the_file(tmp_path):
    missing = tmp_path / "none.ulg"
    with pytest.raises(ValueRangeError, match="none.ulg"):
        PX4Params.from_ulog(missing)
    bad = tmp_path / "bad.ulg"
    bad.write_bytes(b"not a ulog at all" * 10)
    with pytest.raises(ValueRangeError, match="bad.ulg"):
        PX4Params.from_ulog(bad)


def test_sih_gravity_and_hover_thrust(params):
    # Somigliana at 47.3977 deg, SIH's default location
    assert params.gravity() == pytest.approx(9.80837, abs=1e-5)
    assert params.hover_thrust() == pytest.approx(params.gravity() / 20.0)


def test_hover_is_an_equilibrium(model, params):
    """SIH hovers at u = m g / (4 T_MAX) = 0.4904, PX4's MPC_THR_HOVER is 0.5: the
    equilibrium holds the vertical integrator at g (1 - 0.4904 / 0.5)."""
    x0 = px4_hover_state(params, (1.0, -2.0, -3.0), yaw=0.4)
    iz = x0[model.state_index("vel_int_z")[0]]
    assert iz == pytest.approx(G * (1 - params.hover_thrust() / params.MPC_THR_HOVER))
    N = 100
    tr = model.simulate(x0, np.zeros((N, 10)), _ref(N, x=1.0, y=-2.0, z=-3.0, yaw=0.4))
    assert np.max(np.abs(tr.x - x0)) < 1e-9
    for i in range(1, 5):
        assert np.allclose(_sig(model, tr, f"m{i}"), params.hover_thrust(), atol=1e-12)
    assert np.allclose(_sig(model, tr, "thrust_sp"), params.hover_thrust(), atol=1e-12)


def test_integrator_removes_the_hover_thrust_offset(model, params):
    """From a zero integrator PX4 commands MPC_THR_HOVER, more than SIH needs: the vehicle
    climbs, then the integrator settles at g (1 - hover_thrust / MPC_THR_HOVER) and the
    altitude error -> 0."""
    x0 = px4_hover_state(params, (0.0, 0.0, -3.0))
    x0[model.state_index("vel_int_z")[0]] = 0.0
    x0[model.state_index(["u1", "u2", "u3", "u4"])] = params.MPC_THR_HOVER
    N = 750  # 15 s
    tr = model.simulate(x0, np.zeros((N, 10)), _ref(N, z=-3.0))
    z = _st(model, tr, "z")
    assert z.min() < -3.0 - 1e-3                        # the offset lifts it first
    iz = _st(model, tr, "vel_int_z")[-1]
    assert iz == pytest.approx(G * (1 - params.hover_thrust() / params.MPC_THR_HOVER),
                               abs=1e-4)
    assert abs(z[-1] + 3.0) < 1e-4


def test_position_step_settles(model, params):
    """A 1 m step in x, y, z and 0.5 rad in yaw: the tracking error decays to 0 (the
    velocity integrators, charged against SIH's drag on the way, unwind with a time
    constant of about 4 s: the error falls geometrically, no steady offset)."""
    x0 = px4_hover_state(params, (0.0, 0.0, -3.0))
    N = 1500  # 30 s
    tr = model.simulate(x0, np.zeros((N, 10)), _ref(N, x=1.0, y=-1.0, z=-4.0, yaw=0.5))
    err = np.abs(tr.y - np.array([1.0, -1.0, -4.0, 0.5])).max(axis=1)
    e10, e20, e30 = err[500], err[1000], err[-1]
    assert e30 < 2e-4
    assert e20 < e10 / 5 and e30 < e20 / 5
    assert np.abs(tr.y[:, :3] - x0[:3]).max() <= 1.5   # no runaway on the way


def test_tilt_and_velocity_limits_hold_in_a_large_step(model, params):
    """A 30 m step: the horizontal velocity setpoint is limited to MPC_XY_VEL_MAX and the
    thrust setpoint's tilt to MPC_TILTMAX_AIR, and both limits are reached."""
    x0 = px4_hover_state(params, (0.0, 0.0, -3.0))
    N = 300
    tr = model.simulate(x0, np.zeros((N, 10)), _ref(N, x=30.0, y=10.0, z=-3.0))
    tilt = _sig(model, tr, "tilt")
    tmax = math.radians(params.MPC_TILTMAX_AIR)
    assert tilt.max() <= tmax + 1e-9
    assert tilt.max() >= tmax - 1e-6
    assert np.allclose(np.cos(tilt), _sig(model, tr, "cos_tilt"), atol=1e-12)
    vxy = np.hypot(_sig(model, tr, "vel_sp_x"), _sig(model, tr, "vel_sp_y"))
    assert vxy.max() <= params.MPC_XY_VEL_MAX + 1e-9
    assert vxy.max() >= params.MPC_XY_VEL_MAX - 1e-9
    # the thrust vector never exceeds MPC_THR_MAX and never drops below MPC_THR_MIN
    th = _sig(model, tr, "thrust_sp")
    assert th.max() <= params.MPC_THR_MAX + 1e-12 and th.min() >= params.MPC_THR_MIN - 1e-12


def test_the_motor_demand_is_the_output_until_it_saturates(model, params):
    """A yaw step of 3 rad: the allocator's demand ``md`` equals its output ``m`` wherever
    every demand lies in [0, 1]; while the yaw torque saturates, a demand leaves [0, 1],
    the desaturated outputs differ from it and stay within [0, 1] (so they no longer say
    how far beyond the plan asks; the demand does)."""
    x0 = px4_hover_state(params, (0.0, 0.0, -3.0))
    N = 60
    tr = model.simulate(x0, np.zeros((N, 10)), _ref(N, z=-3.0, yaw=3.0))
    md = np.stack([_sig(model, tr, f"md{i}") for i in range(1, 5)], axis=1)
    out = np.stack([_sig(model, tr, f"m{i}") for i in range(1, 5)], axis=1)
    inside = np.all((md >= 0) & (md <= 1), axis=1)
    assert inside[:3].all() and not inside[6:18].any() and inside[-30:].all()
    np.testing.assert_allclose(out[inside], md[inside], atol=1e-12)
    beyond = np.abs(md - np.clip(md, 0.0, 1.0))
    assert beyond.max() > 0.05 and np.all(np.abs(out - md).max(axis=1)[~inside] > 1e-3)
    assert np.all((out >= 0) & (out <= 1))
    # without the saturation the allocator passes the demand on: the same map until the
    # demand first leaves [0, 1] (within the sample before the first one starting outside),
    # the demand itself after
    lin = px4_closed_loop(params, motor_saturation=False)
    lin.codegen = False
    tl = lin.simulate(x0, np.zeros((N, 10)), _ref(N, z=-3.0, yaw=3.0))
    first = int(np.argmin(inside))
    np.testing.assert_allclose(tl.x[:first], tr.x[:first], atol=1e-12)
    for i in range(1, 5):
        np.testing.assert_array_equal(_sig(lin, tl, f"m{i}"), _sig(lin, tl, f"md{i}"))
    assert np.abs(tl.x[first + 2:] - tr.x[first + 2:]).max() > 1e-3


def test_linearization_matches_central_differences(model, params):
    """A_t, B_t and the signal Jacobians against central differences of model.simulate at
    three samples of a 3-D motion with position, velocity and acceleration setpoints."""
    N = 60
    t = np.arange(N) * model.dt
    w = 2.0
    ref = _ref(N, x=0.4 * np.sin(w * t), y=0.3 * (1 - np.cos(w * t)), z=-3 - 0.2 * np.sin(w * t),
               vx=0.4 * w * np.cos(w * t), vy=0.3 * w * np.sin(w * t),
               vz=-0.2 * w * np.cos(w * t), ax=-0.4 * w * w * np.sin(w * t),
               ay=0.3 * w * w * np.cos(w * t), az=0.2 * w * w * np.sin(w * t), yaw=0.3 * t)
    x0 = px4_initial_state(params, position=(0.05, -0.02, -2.9), velocity=(0.3, -0.1, 0.05),
                           euler=(0.05, -0.04, 0.1), rates=(0.2, -0.1, 0.15))
    rng = np.random.default_rng(3)
    U = 0.05 * rng.standard_normal((N, 10))
    tr = model.simulate(x0, U, ref)
    m = tr.signals[:, [model.signal_labels.index(f"m{i}") for i in range(1, 5)]]
    assert m.min() > 0.05 and m.max() < 0.95           # motor clip inactive
    ltv = model.linearize(tr)
    h = 1e-6
    for k in (5, 31, 58):
        xk, uk, wk = tr.x[k], tr.u[k:k + 1], tr.w[k:k + 1]

        def step(xv, uv, wk=wk):
            r = model.simulate(xv, uv, wk)
            return np.concatenate([r.x[1], r.signals[0]])

        Jx = np.column_stack([(step(xk + h * e, uk) - step(xk - h * e, uk)) / (2 * h)
                              for e in np.eye(model.nx)])
        Ju = np.column_stack([(step(xk, uk + h * e) - step(xk, uk - h * e)) / (2 * h)
                              for e in np.eye(model.nu)[:, None, :]])
        nx = model.nx
        Cs = np.stack([ltv.signals[lab].Cx[k] for lab in model.signal_labels])
        Ds = np.stack([ltv.signals[lab].Du[k] for lab in model.signal_labels])
        scale = 1.0 + np.abs(ltv.A[k]).max()
        assert np.abs(ltv.A[k] - Jx[:nx]).max() < 1e-5 * scale
        assert np.abs(ltv.B[k] - Ju[:nx]).max() < 1e-5 * scale
        assert np.abs(Cs - Jx[nx:]).max() < 1e-5 * (1 + np.abs(Cs).max())
        assert np.abs(Ds - Ju[nx:]).max() < 1e-5 * (1 + np.abs(Ds).max())
    # the outputs are states: C selects x, y, z, psi, D = 0
    assert np.all(ltv.D == 0.0)
    assert np.allclose(ltv.C[0][:, model.state_index(["x", "y", "z", "psi"])], np.eye(4))
