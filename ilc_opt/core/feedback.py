"""Feedback controllers composed symbolically with a model (docs/theory/models.rst).

:func:`closed_loop` builds the discrete closed-loop map of a plant model and a sampled
controller whose input is the ILC signal ``v``:

* ``injection="input"`` (parallel / feed-forward): ``u_t = k(x_t, z_t, r_t) + v_t``;
* ``injection="reference"`` (serial): ``u_t = k(x_t, z_t, r_t + E v_t)``, ``v`` corrects
  the controller reference of the channels ``correct``.

The controller reference ``r_t`` enters as exogenous inputs ``ref_<label>`` of the
closed-loop model (before the plant's own exogenous inputs), controller states ``z`` are
appended to the plant state, and the total plant input is exposed as auxiliary signals
with the plant's input labels (``U1``..``U4`` for a quadrotor), so constraint groups can
bound it. The closed-loop Jacobians are the exact closed-loop LTV system; in the LTI case
this is G -> (I + G K)^{-1} G (thesis fig. 4.1).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Protocol

import casadi as ca
import numpy as np
import scipy.linalg

from .._validate import as_array, label_indices
from ..errors import ModelError, ValueRangeError
from .model import Model

__all__ = ["Controller", "StateFeedback", "PID", "lqr", "lqr_hover", "closed_loop"]


class Controller(Protocol):
    """What :func:`closed_loop` needs of a controller (StateFeedback, PID, or a domain's).

    ``reference_labels(model)`` names the controller reference (exogenous inputs
    ``ref_<label>``); ``build(model, r)`` returns the control expression in the model's
    state and the reference symbol ``r``, the controller state symbol ``z`` and its
    update ``z+`` (empty for a static law).
    """

    def reference_labels(self, model: Model) -> tuple[str, ...]: ...

    def build(self, model: Model, r: ca.SX) -> tuple[ca.SX, ca.SX, ca.SX]: ...


@dataclass(frozen=True)
class StateFeedback:
    """Static state feedback ``u = u_trim + K T(psi) (r - x[labels])`` (e.g. an LQR).

    ``K`` is ``(nu, len(labels))``; ``labels`` are the fed-back states (default all).
    With ``heading_frame = (x, y, dx, dy, psi)``, the labels of the horizontal position,
    velocity and heading states (a multirotor's), T(psi) rotates the horizontal position
    and velocity errors from the world frame into the frame of the current heading psi,

        [e_x', e_y'] = [[cos psi, sin psi], [-sin psi, cos psi]] [e_x, e_y],

    so a gain designed at psi = 0 stays valid at any heading (gain scheduling on yaw);
    without it a hover LQR goes unstable once the vehicle has turned by ~90 degrees.
    """

    K: np.ndarray
    u_trim: np.ndarray
    labels: tuple[str, ...] = ()
    heading_frame: tuple[str, str, str, str, str] | None = None

    def reference_labels(self, model: Model) -> tuple[str, ...]:
        return self.labels or model.state_labels

    def build(self, model: Model, r: ca.SX) -> tuple[ca.SX, ca.SX, ca.SX]:
        """(u expression, controller state symbol, controller state update)."""
        labels = self.reference_labels(model)
        idx = label_indices("state", model.state_labels, labels)
        K = as_array("K", self.K, (model.nu, len(labels)))
        ut = as_array("u_trim", self.u_trim, (model.nu,))
        xs = ca.vertcat(*[model.x[i] for i in idx])
        err = r - xs
        if self.heading_frame is not None:
            px, py, vx, vy, yaw = label_indices("heading_frame", labels, self.heading_frame)
            psi = xs[yaw]
            c, s = ca.cos(psi), ca.sin(psi)
            parts = [err[i] for i in range(len(labels))]
            for a, b in ((px, py), (vx, vy)):
                ea, eb = err[a], err[b]
                parts[a], parts[b] = c * ea + s * eb, -s * ea + c * eb
            err = ca.vertcat(*parts)
        z = ca.SX.sym("z", 0)
        return ca.DM(ut) + ca.mtimes(ca.DM(K), err), z, ca.SX(0, 1)


@dataclass(frozen=True)
class PID:
    """Discrete PID on measured states: for each channel i,

        u_i = u_trim_i + kp_i e_i + ki_i z_i - kd_i rate_i,   z_i+ = z_i + dt e_i,

    with ``e_i = r_i - x[labels[i]]`` and ``rate_i = x[rates[i]]`` (derivative on the
    measurement, no derivative kick). ``inputs`` names the driven model inputs (one per
    channel); other inputs get their trim value. Thesis 5.5.3 uses this on the 3-DOF rig.
    """

    labels: tuple[str, ...]
    rates: tuple[str, ...]
    inputs: tuple[str, ...]
    kp: Sequence[float]
    ki: Sequence[float]
    kd: Sequence[float]
    u_trim: np.ndarray | None = None

    def reference_labels(self, model: Model) -> tuple[str, ...]:
        return tuple(self.labels)

    def build(self, model: Model, r: ca.SX) -> tuple[ca.SX, ca.SX, ca.SX]:
        n = len(self.labels)
        if not (len(self.rates) == len(self.inputs) == n):
            raise ValueRangeError("PID: labels, rates and inputs must have the same length")
        gains = [as_array(k, np.broadcast_to(getattr(self, k), (n,)), (n,))
                 for k in ("kp", "ki", "kd")]
        xi = label_indices("state", model.state_labels, self.labels)
        ri = label_indices("state", model.state_labels, self.rates)
        ui = label_indices("input", model.input_labels, self.inputs)
        ut = np.zeros(model.nu) if self.u_trim is None else as_array(
            "u_trim", self.u_trim, (model.nu,))
        z = ca.SX.sym("z", n)
        e = r - ca.vertcat(*[model.x[i] for i in xi])
        rate = ca.vertcat(*[model.x[i] for i in ri])
        out = [ca.SX(v) for v in ut]
        for k, i in enumerate(ui):
            out[i] = out[i] + gains[0][k] * e[k] + gains[1][k] * z[k] - gains[2][k] * rate[k]
        return ca.vertcat(*out), z, z + model.dt * e


def lqr(A: np.ndarray, B: np.ndarray, Q: np.ndarray, R: np.ndarray) -> np.ndarray:
    """Discrete LQR gain K (u = -K x) from the discrete algebraic Riccati equation."""
    try:
        P = scipy.linalg.solve_discrete_are(A, B, Q, R)
    except (np.linalg.LinAlgError, ValueError) as exc:
        raise ModelError(f"lqr: no stabilising solution of the Riccati equation ({exc})") from None
    return np.linalg.solve(R + B.T @ P @ B, B.T @ P @ A)


def lqr_hover(
    model: Model,
    x_trim: np.ndarray,
    u_trim: np.ndarray,
    Q: Sequence[float] | np.ndarray,
    R: Sequence[float] | np.ndarray,
    heading_frame: tuple[str, str, str, str, str] | None = None,
) -> StateFeedback:
    """LQR about a trim point of ``model`` (discrete linearisation at the trim).

    ``Q``, ``R``: diagonals (vectors) or full matrices of the state and input weights.
    ``heading_frame``: the (x, y, dx, dy, psi) state labels whose horizontal errors are
    rotated into the heading frame (see :class:`StateFeedback`); None: no rotation.
    """
    x_trim = as_array("x_trim", x_trim, (model.nx,))
    u_trim = as_array("u_trim", u_trim, (model.nu,))
    p = model.params()
    w0 = np.zeros(model.nw)
    A = np.asarray(ca.Function("lqrA", [model.x, model.u, model.w, model.p],
                               [ca.jacobian(model.x_next, model.x)])(x_trim, u_trim, w0, p))
    B = np.asarray(ca.Function("lqrB", [model.x, model.u, model.w, model.p],
                               [ca.jacobian(model.x_next, model.u)])(x_trim, u_trim, w0, p))
    Qm = np.diag(Q) if np.ndim(Q) == 1 else np.asarray(Q, dtype=float)
    Rm = np.diag(R) if np.ndim(R) == 1 else np.asarray(R, dtype=float)
    as_array("Q", Qm, (model.nx, model.nx))
    as_array("R", Rm, (model.nu, model.nu))
    return StateFeedback(K=lqr(A, B, Qm, Rm), u_trim=u_trim, labels=model.state_labels,
                         heading_frame=heading_frame)


def closed_loop(
    model: Model,
    controller: Controller,
    injection: str = "input",
    correct: Sequence[str] | None = None,
) -> Model:
    """Compose ``controller`` with ``model``; see the module docstring.

    Parameters
    ----------
    model : the plant model (its parameters stay symbolic, so a plant with mismatched
        parameters uses the same closed-loop structure).
    controller : StateFeedback, PID or any :class:`Controller`.
    injection : "input" or "reference".
    correct : reference labels the ILC signal corrects (``injection="reference"``);
        default all controller reference labels.

    Examples
    --------
    A PD state feedback around a double integrator; the closed loop's input is the ILC
    signal ``v_force``, its exogenous inputs the controller reference, and the total force
    is an auxiliary signal that constraints can bound:

    >>> import numpy as np
    >>> from ilc_opt import LinearModel, StateFeedback, closed_loop
    >>> plant = LinearModel([[1.0, 0.1], [0.0, 1.0]], [[0.005], [0.1]], [[1.0, 0.0]],
    ...                     dt=0.1, input_labels=("force",))
    >>> cl = closed_loop(plant, StateFeedback(K=[[4.0, 2.0]], u_trim=[0.0]))
    >>> cl.input_labels, cl.exog_labels, cl.signal_labels
    (('v_force',), ('ref_x0', 'ref_x1'), ('force',))
    >>> traj = cl.simulate([0.0, 0.0], np.zeros((50, 1)), w={"ref_x0": np.ones(50)})
    >>> round(float(traj.y[-1, 0]), 2)                # the PD settles at the reference
    1.01
    >>> cl.linearize(traj).signal("force").Cx.shape   # exact closed-loop Jacobians
    (50, 2)
    """
    ref_labels = controller.reference_labels(model)
    r = ca.SX.sym("r", len(ref_labels))
    if injection == "input":
        v = ca.SX.sym("v", model.nu)
        u_ctrl, z, z_next = controller.build(model, r)
        u_tot = u_ctrl + v
        v_labels = tuple(f"v_{lab}" for lab in model.input_labels)
    elif injection == "reference":
        correct = tuple(correct) if correct is not None else tuple(ref_labels)
        ci = label_indices("controller reference", ref_labels, correct)
        v = ca.SX.sym("v", len(correct))
        E = np.zeros((len(ref_labels), len(correct)))
        E[ci, range(len(correct))] = 1.0
        u_tot, z, z_next = controller.build(model, r + ca.mtimes(ca.DM(E), v))
        z_next = ca.substitute(z_next, r, r + ca.mtimes(ca.DM(E), v))
        v_labels = tuple(f"v_ref_{lab}" for lab in correct)
    else:
        raise ValueRangeError(f"injection: expected 'input' or 'reference', got {injection!r}")
    x_cl = ca.vertcat(model.x, z)
    x_next = ca.vertcat(ca.substitute(model.x_next, model.u, u_tot), z_next)
    y = ca.substitute(model.y, model.u, u_tot)
    signals = {lab: u_tot[i] for i, lab in enumerate(model.input_labels)}
    for lab, expr in zip(model.signal_labels, ca.vertsplit(model.signal_expr), strict=True):
        signals[lab] = ca.substitute(expr, model.u, u_tot)
    w_cl = ca.vertcat(r, model.w)
    return Model(
        x_cl, v, x_next, y, dt=model.dt, w=w_cl, p=model.p, p_values=model.p_values,
        state_labels=(*model.state_labels, *[f"ctrl_z{i}" for i in range(z.numel())]),
        input_labels=v_labels, output_labels=model.output_labels,
        exog_labels=(*[f"ref_{lab}" for lab in ref_labels], *model.exog_labels),
        param_labels=model.param_labels, signals=signals,
        name=f"{model.name}+{type(controller).__name__.lower()}",
    )
