"""Core: models, discretisation, exact linearisation, lifted operators, input checking."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest
import scipy.signal

from ilc_opt.core.linear_model import LinearModel
from ilc_opt.core.ltv import LTV
from ilc_opt.core.model import Model
from ilc_opt.domains.quadrotor import QuadrotorParams, quadrotor
from ilc_opt.errors import IlcError, LabelError, ShapeError, ValueRangeError

rng = np.random.default_rng(1234)


def central_fd(fun, z0, h=1e-6):
    """Central finite-difference Jacobian of fun at z0."""
    f0 = np.asarray(fun(z0)).ravel()
    J = np.zeros((f0.size, z0.size))
    for k in range(z0.size):
        dz = np.zeros_like(z0)
        dz[k] = h * max(1.0, abs(z0[k]))
        J[:, k] = (np.asarray(fun(z0 + dz)).ravel() - np.asarray(fun(z0 - dz)).ravel()) / (
            2 * dz[k])
    return J


def user_model() -> Model:
    """A user-written nonlinear CasADi model (Van der Pol with a parameter)."""
    def f(x, u, w, p):
        return [x[1], p[0] * (1 - x[0] ** 2) * x[1] - x[0] + u[0] + w[0]]

    return Model.from_callables(2, 1, h=lambda x, u, w, p: [x[0], x[0] * x[1] + 0.1 * u[0]],
                                f=f, nw=1, dt=0.05, p_values={"mu": 1.5},
                                state_labels=("q", "dq"), input_labels=("f",),
                                output_labels=("q", "qdq"))


MODELS = {
    "euler": lambda: quadrotor("euler", gyroscopic=True),
    "full": lambda: quadrotor("full", gyroscopic=True),
    "attitude": lambda: quadrotor("attitude"),
    "euler+motor": lambda: quadrotor("euler", motor_dynamics=True, substeps=2),
    "user": user_model,
}


@pytest.mark.parametrize("name", list(MODELS))
def test_jacobians_match_central_differences(name):
    model = MODELS[name]()
    N = 5
    x0 = np.zeros(model.nx)
    if hasattr(model, "hover_state"):
        x0 = model.hover_state([1.0, -2.0, -3.0], yaw=0.3)
        u0 = model.hover_input()
    else:
        x0 = np.array([0.5, -0.2])
        u0 = np.zeros(model.nu)
    # random states and inputs around a non-trivial operating point
    X = x0 + 0.2 * rng.standard_normal((N + 1, model.nx))
    U = u0 + 0.05 * rng.standard_normal((N, model.nu))
    W = 0.01 * rng.standard_normal((N, model.nw))
    traj = model.simulate(X[0], U, w=W)
    traj = type(traj)(x=X, u=U, w=W, y=traj.y, p=traj.p, signals=traj.signals)
    ltv = model.linearize(traj)
    p = model.params()
    for t in range(N):
        fx = lambda z, t=t: model.F(z, U[t], W[t], p)  # noqa: E731
        fu = lambda z, t=t: model.F(X[t], z, W[t], p)  # noqa: E731
        hx = lambda z, t=t: model.h(z, U[t], W[t], p)[0]  # noqa: E731
        hu = lambda z, t=t: model.h(X[t], z, W[t], p)[0]  # noqa: E731
        for exact, fun, z in ((ltv.A[t], fx, X[t]), (ltv.B[t], fu, U[t]),
                              (ltv.C[t], hx, X[t]), (ltv.D[t], hu, U[t])):
            fd = central_fd(fun, z.copy())
            scale = max(1.0, np.abs(exact).max())
            np.testing.assert_allclose(exact, fd, atol=1e-6 * scale, rtol=1e-6)


def test_hover_trim_and_structure():
    quad = quadrotor("euler", dt=0.01)
    x0 = quad.hover_state([0.0, 0.0, -2.0])
    u0 = quad.hover_input()
    p = quad.params()
    # continuous dynamics vanish at the trim
    ode = ca.Function("ode", [quad.x, quad.u, quad.w, quad.p], [quad.ode])
    np.testing.assert_allclose(np.asarray(ode(x0, u0, np.zeros(quad.nw), p)).ravel(), 0,
                               atol=1e-12)
    A = np.asarray(ca.Function("A", [quad.x, quad.u, quad.w, quad.p],
                               [ca.jacobian(quad.ode, quad.x)])(x0, u0, np.zeros(6), p))
    B = np.asarray(ca.Function("B", [quad.x, quad.u, quad.w, quad.p],
                               [ca.jacobian(quad.ode, quad.u)])(x0, u0, np.zeros(6), p))
    i = {lab: k for k, lab in enumerate(quad.state_labels)}
    g = QuadrotorParams().g
    # nose-down pitch (theta < 0) accelerates north: d(ddx)/d(theta) = -g
    assert A[i["dx"], i["theta"]] == pytest.approx(-g)
    # positive roll accelerates east: d(ddy)/d(phi) = +g
    assert A[i["dy"], i["phi"]] == pytest.approx(g)
    # thrust changes only the vertical acceleration (NED: more thrust = up = -z)
    thrust_col = B[:, 0]
    assert thrust_col[i["dz"]] == pytest.approx(-1 / QuadrotorParams().m)
    assert np.count_nonzero(np.abs(thrust_col) > 1e-12) == 1
    # torques drive only the angular accelerations
    np.testing.assert_allclose(B[[i["dphi"], i["dtheta"], i["dpsi"]], 1:],
                               np.diag(1 / np.array([10.7e-3, 10.7e-3, 18.4e-3])))


def test_mixing_and_rotor_limits_round_trip():
    P = QuadrotorParams()
    M, Minv = P.mixing(), P.mixing_inv()
    np.testing.assert_allclose(M @ Minv, np.eye(4), atol=1e-12)
    quad = quadrotor()
    om = rng.uniform(0, P.omega_max, (10, 4))
    U = (om**2) @ M.T
    np.testing.assert_allclose(quad.rotor_speeds(U), om, rtol=1e-10)
    assert 4 * P.b * P.omega_max**2 > 3 * P.m * P.g  # limits can lift ~3x the weight


def test_saturation_limits_the_applied_thrust():
    quad = quadrotor(saturate=True)
    x0 = quad.hover_state()
    P = quad.physical
    U = np.tile([100.0, 0, 0, 0], (20, 1))  # far beyond the limit
    traj = quad.simulate(x0, U)
    acc = (traj.x[-1, quad.state_index("dz")[0]] - traj.x[-2, quad.state_index("dz")[0]]) / quad.dt
    max_up = 4 * P.b * P.omega_max**2 / P.m - P.g
    assert acc == pytest.approx(-max_up, rel=1e-6)


def test_plant_parameters_override_nominal():
    quad = quadrotor()
    x0 = quad.hover_state()
    U = np.tile(quad.hover_input(), (50, 1))
    heavy = quad.simulate(x0, U, p={"m": 0.6})
    assert heavy.x[-1, quad.state_index("z")[0]] > 0.001  # sinks (NED: +z is down)
    with pytest.raises(LabelError, match="unknown parameter 'mass'"):
        quad.simulate(x0, U, p={"mass": 0.6})


def test_wind_exogenous_input_pushes_the_vehicle():
    quad = quadrotor()
    x0 = quad.hover_state()
    U = np.tile(quad.hover_input(), (50, 1))
    traj = quad.simulate(x0, U, w={"F_wind_y": 0.5})
    assert traj.x[-1, quad.state_index("y")[0]] > 0.0
    with pytest.raises(LabelError, match="exogenous"):
        quad.simulate(x0, U, w={"wind": 0.5})
    # a mapping of scalars and (N,) arrays equals the full array it stands for
    W = np.zeros((50, quad.nw))
    W[:, quad.exog_index(["F_wind_y"])[0]] = np.linspace(0.0, 0.5, 50)
    W[:, quad.exog_index(["F_wind_x"])[0]] = 0.2
    by_name = quad.simulate(x0, U, w={"F_wind_y": np.linspace(0.0, 0.5, 50), "F_wind_x": 0.2})
    np.testing.assert_array_equal(by_name.x, quad.simulate(x0, U, w=W).x)
    with pytest.raises(ShapeError, match=r"w\['F_wind_y'\]: expected a scalar or shape \(50,\)"):
        quad.simulate(x0, U, w={"F_wind_y": np.zeros(49)})
    bad = np.zeros(50)
    bad[7] = np.nan
    with pytest.raises(ValueRangeError, match=r"w\['F_wind_x'\]: non-finite value at index \(7,\)"):
        quad.simulate(x0, U, w={"F_wind_y": 0.1, "F_wind_x": bad})


def test_rk4_fourth_order_convergence():
    # harmonic oscillator, exact solution known
    x, u = ca.SX.sym("x", 2), ca.SX.sym("u", 1)
    T = 2.0
    errors = []
    for dt in (0.1, 0.05, 0.025):
        m = Model.from_ode(x, u, ca.vertcat(x[1], -x[0]), x[0], dt=dt)
        N = int(round(T / dt))
        traj = m.simulate([1.0, 0.0], np.zeros((N, 1)))
        errors.append(abs(traj.x[-1, 0] - np.cos(T)))
    ratios = [errors[0] / errors[1], errors[1] / errors[2]]
    assert all(14 < r < 18 for r in ratios), ratios
    # explicit Euler is first order
    m1 = Model.from_ode(x, u, ca.vertcat(x[1], -x[0]), x[0], dt=0.01, method="euler")
    m2 = Model.from_ode(x, u, ca.vertcat(x[1], -x[0]), x[0], dt=0.005, method="euler")
    e1 = abs(m1.simulate([1, 0], np.zeros((200, 1))).x[-1, 0] - np.cos(T))
    e2 = abs(m2.simulate([1, 0], np.zeros((400, 1))).x[-1, 0] - np.cos(T))
    assert 1.8 < e1 / e2 < 2.2


def random_ltv(N=25, with_D=True) -> LTV:
    return LTV.random(N, 4, 2, 3, with_d=with_D, spread=0.1)


@pytest.mark.parametrize("with_D", [True, False])
def test_lifted_apply_matches_dense_and_adjoint(with_D):
    ltv = random_ltv(with_D=with_D)
    G = ltv.dense()
    v = rng.standard_normal((ltv.N, ltv.nu))
    w = rng.standard_normal((ltv.N, ltv.ny))
    np.testing.assert_allclose(ltv.apply(v).ravel(), G @ v.ravel(), rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(ltv.apply_adjoint(w).ravel(), G.T @ w.ravel(), rtol=1e-12,
                               atol=1e-12)
    lhs = np.vdot(ltv.apply(v), w)
    rhs = np.vdot(v, ltv.apply_adjoint(w))
    assert abs(lhs - rhs) <= 1e-10 * max(1.0, abs(lhs))
    if not with_D:  # relative degree: y_0 does not depend on the input
        np.testing.assert_array_equal(G[: ltv.ny], 0.0)


def test_norm_estimate_matches_svd():
    ltv = random_ltv(N=20)
    sigma = np.linalg.svd(ltv.dense(), compute_uv=False)[0]
    assert ltv.norm_estimate(iterations=500, tol=1e-13) == pytest.approx(sigma, rel=1e-6)


def _toeplitz(h: np.ndarray) -> np.ndarray:
    """Block lower-triangular Toeplitz matrix of Markov parameters h (N, ny, nu)."""
    N, ny, nu = h.shape
    G = np.zeros((N * ny, N * nu))
    for t in range(N):
        for s in range(t + 1):
            G[t * ny:(t + 1) * ny, s * nu:(s + 1) * nu] = h[t - s]
    return G


def test_linear_model_lifted_equals_markov_toeplitz():
    sysc = (np.array([[0.0, 1.0], [-2.0, -0.5]]), np.array([[0.0], [1.0]]),
            np.array([[1.0, 0.0]]), np.array([[0.0]]))
    lm = LinearModel(*scipy.signal.cont2discrete(sysc, 0.1)[:4], dt=0.1)
    N = 30
    G = _toeplitz(lm.markov(N))
    np.testing.assert_allclose(lm.ltv(N).dense(), G, atol=1e-14)
    # and the CasADi linearisation of the same model gives the same matrices
    traj = lm.simulate(np.zeros(2), rng.standard_normal((N, 1)))
    np.testing.assert_allclose(lm.linearize(traj).dense(), G, atol=1e-14)
    # cont2discrete's 5-tuple output is accepted directly
    lm2 = LinearModel(*scipy.signal.cont2discrete(sysc, 0.1))
    assert lm2.dt == pytest.approx(0.1)


def test_simulation_equals_stepwise_map():
    quad = quadrotor("full", gyroscopic=True)
    x0 = quad.hover_state([0, 0, -1], 0.2)
    U = quad.hover_input() + 0.01 * rng.standard_normal((40, 4))
    traj = quad.simulate(x0, U)
    x = x0.copy()
    p = quad.params()
    for t in range(40):
        np.testing.assert_allclose(traj.x[t], x, atol=1e-12)
        x = np.asarray(quad.F(x, U[t], np.zeros(6), p)).ravel()


def _nan_input() -> np.ndarray:
    bad = np.zeros((10, 4))
    bad[3, 2] = np.nan
    return bad


# (case id, call that must fail, toolkit error type, message naming the argument)
BAD_INPUTS = [
    ("simulate-U-shape", lambda q: q.simulate(q.hover_state(), np.zeros((10, 3))), ShapeError,
     r"U: expected shape \(N, 4\), got \(10, 3\)"),
    ("simulate-x0-shape", lambda q: q.simulate(np.zeros(11), np.zeros((10, 4))), ShapeError,
     r"x0: expected shape \(12,\)"),
    ("simulate-U-nan", lambda q: q.simulate(q.hover_state(), _nan_input()), ValueRangeError,
     r"U: non-finite value at index \(3, 2\)"),
    ("quadrotor-dt", lambda q: quadrotor(dt=-0.01), ValueRangeError, "dt"),
    ("quadrotor-variant", lambda q: quadrotor("hexa"), ValueRangeError, "variant"),
    ("quadrotor-outputs", lambda q: quadrotor(outputs=("x", "altitude")), ValueRangeError,
     "outputs"),
    ("linear-model-B",
     lambda q: LinearModel(np.eye(2), np.ones((3, 1)), np.ones((1, 2)), dt=0.1),
     ShapeError, "B: expected shape"),
    ("ltv-apply-v", lambda q: random_ltv().apply(np.zeros((3, 3))), ShapeError,
     "v: expected shape"),
    ("state-label", lambda q: q.state_index(["x", "height"]), LabelError,
     "unknown state label"),
    ("params-mass", lambda q: QuadrotorParams(m=-1), ValueRangeError, "QuadrotorParams.m"),
]


@pytest.fixture(scope="module")
def quad():
    return quadrotor()


@pytest.mark.parametrize(("call", "error", "match"), [c[1:] for c in BAD_INPUTS],
                         ids=[c[0] for c in BAD_INPUTS])
def test_bad_input_names_the_argument(quad, call, error, match):
    with pytest.raises(error, match=match) as info:
        call(quad)
    assert isinstance(info.value, IlcError)
