"""Symbolic discrete-time models: CasADi SX dynamics with labels, simulation, linearisation.

A :class:`Model` is the discrete map and output of a sampled system

    x_{t+1} = F(x_t, u_t, w_t, p),        y_t = h(x_t, u_t, w_t, p),

with state ``x`` (nx), learning input ``u`` (nu), exogenous input ``w`` (nw: disturbance
torques, wind forces, a feedback controller's reference, ...), parameters ``p`` (np) and
output ``y`` (ny), plus optional named auxiliary signals ``s(x, u, w, p)`` (e.g. the total
plant input when a controller is in the loop). Everything is a CasADi SX expression, so
the Jacobians used by the learning laws are exact (algorithmic differentiation).

A trial of N samples is simulated with one mapped CasADi call (``mapaccum``) and
linearised with one mapped Jacobian call; see :meth:`Model.simulate` and
:meth:`Model.linearize`.
"""

from __future__ import annotations

import copy
import hashlib
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, Self

import casadi as ca
import numpy as np

from .._validate import as_array, check_positive, label_indices
from ..errors import LabelError, ModelError, ShapeError, ValueRangeError
from .integrators import discretize
from .ltv import LTV, Signal

__all__ = ["Model", "Trajectory"]

ArrayLike = np.ndarray | Sequence[float] | float


@dataclass(frozen=True)
class Trajectory:
    """One simulated (or measured) trial, time-major.

    ``x`` is ``(N+1, nx)`` (x_0..x_N), ``u`` ``(N, nu)``, ``w`` ``(N, nw)``, ``y`` ``(N, ny)``
    and ``signals`` ``(N, ns)`` (auxiliary signals, in ``model.signal_labels`` order);
    ``p`` is the parameter vector used.
    """

    x: np.ndarray
    u: np.ndarray
    w: np.ndarray
    y: np.ndarray
    p: np.ndarray
    signals: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))

    @property
    def N(self) -> int:
        return self.u.shape[0]


#: the per-sample linearisations built in this process (:func:`_linearization`), by the
#: hash of the serialised step function ``(x, u, w, p) -> [F; h; s]`` and ``(nx, ny)``
#: (the serialisation holds every operation and constant): building one
#: differentiates the step and eliminates its common subexpressions (about 6 s for the
#: closed loop of PX4's cascade, 41 states), which a model built again from the same
#: equations would otherwise repeat; the oldest is dropped beyond
#: :data:`_LINEARIZATIONS_KEPT`
_LINEARIZATIONS: dict[tuple[str, int, int], ca.Function] = {}
_LINEARIZATIONS_KEPT = 16


def _linearization(args: list[ca.SX], out: ca.SX, nx: int, ny: int) -> ca.Function:
    """The per-sample Jacobian of ``out = [F; h; s]`` (functions of ``args = [x, u, w, p]``)
    w.r.t. ``[x; u]`` as the blocks A, B, C, D, Cs, Ds (see :meth:`Model._lin_function`):
    forward- and reverse-mode AD, common subexpressions eliminated, the variant with fewer
    instructions."""
    inp = ca.vertcat(args[0], args[1])
    cse = getattr(ca, "cse", lambda e: e)
    candidates = [
        ca.densify(ca.jacobian(out, inp)).T,
        ca.densify(ca.jtimes(out, inp, ca.DM.eye(out.numel()), True)),
    ]
    funs = []
    for Jt in candidates:
        Jt = ca.reshape(cse(ca.vec(Jt)), Jt.shape)  # J_t' (nx + nu, nx + ny + ns)
        blocks = [Jt[:nx, :nx], Jt[nx:, :nx], Jt[:nx, nx:nx + ny], Jt[nx:, nx:nx + ny],
                  Jt[:nx, nx + ny:], Jt[nx:, nx + ny:]]
        funs.append(ca.Function("linearization", args, [ca.vec(b) for b in blocks],
                                ["x", "u", "w", "p"], ["A", "B", "C", "D", "Cs", "Ds"]))
    return min(funs, key=lambda f: f.n_instructions())


def _evaluate_into(fun: ca.Function, ins: Sequence[np.ndarray],
                   outs: Sequence[np.ndarray]) -> None:
    """Evaluate ``fun`` reading the contiguous arrays ``ins`` and writing into ``outs`` in
    place (CasADi's FunctionBuffer: no copies; empty arrays are skipped)."""
    # (casadi's stub wants a byte size that the binding reads from the view)
    buf, evaluate = fun.buffer()
    for i, a in enumerate(ins):
        if a.size:
            buf.set_arg(i, a.reshape(-1).data)  # type: ignore[call-arg]
    for i, a in enumerate(outs):
        if a.size:
            buf.set_res(i, a.reshape(-1).data)  # type: ignore[call-arg]
    evaluate()


def _labels(kind: str, labels: Sequence[str] | None, n: int, prefix: str) -> tuple[str, ...]:
    if labels is None:
        return tuple(f"{prefix}{i}" for i in range(n))
    labels = tuple(str(s) for s in labels)
    if len(labels) != n:
        raise ShapeError(f"{kind}: expected {n} labels, got {len(labels)}")
    if len(set(labels)) != n:
        raise ModelError(f"{kind}: labels must be unique, got {labels}")
    return labels


class Model:
    """A labelled discrete-time CasADi model; see the module docstring.

    Parameters
    ----------
    x, u : SX
        State and learning-input symbols (column vectors).
    x_next : SX
        Discrete map F(x, u, w, p) as an expression of the symbols.
    y : SX
        Output h(x, u, w, p).
    dt : float
        Sample time [s].
    w, p : SX, optional
        Exogenous-input and parameter symbols.
    p_values : array or mapping, optional
        Nominal parameter values (default zeros).
    state_labels, input_labels, output_labels, exog_labels, param_labels : sequences of str
    signals : mapping of label -> SX, optional
        Auxiliary scalar signals of (x, u, w, p).
    name : str
    ode : SX, optional
        The continuous dynamics the map was discretised from (kept for reference).

    Examples
    --------
    A damped pendulum written in CasADi, discretised by RK4, simulated over one trial and
    linearised exactly along it:

    >>> import casadi as ca
    >>> import numpy as np
    >>> from ilc_opt import Model
    >>> x, u = ca.SX.sym("x", 2), ca.SX.sym("u")
    >>> ode = ca.vertcat(x[1], -9.81 * ca.sin(x[0]) - 0.5 * x[1] + u)
    >>> pendulum = Model.from_ode(x, u, ode, x[0], dt=0.05, state_labels=("q", "dq"),
    ...                           input_labels=("tau",), output_labels=("q",),
    ...                           name="pendulum")
    >>> pendulum
    Model('pendulum', nx=2, nu=1, ny=1, nw=0, npar=0, dt=0.05)
    >>> traj = pendulum.simulate([0.3, 0.0], np.zeros((40, 1)))
    >>> traj.x.shape, traj.u.shape, traj.y.shape      # x_0..x_N, u_0..u_{N-1}, y_0..y_{N-1}
    ((41, 2), (40, 1), (40, 1))
    >>> ltv = pendulum.linearize(traj)
    >>> ltv.A.shape, ltv.B.shape, ltv.C.shape, ltv.D.shape
    ((40, 2, 2), (40, 2, 1), (40, 1, 2), (40, 1, 1))
    >>> bool(np.all(ltv.D == 0.0))                    # y_t = q_t: no feed-through
    True
    """

    def __init__(
        self,
        x: ca.SX,
        u: ca.SX,
        x_next: ca.SX,
        y: ca.SX,
        *,
        dt: float,
        w: ca.SX | None = None,
        p: ca.SX | None = None,
        p_values: ArrayLike | Mapping[str, float] | None = None,
        state_labels: Sequence[str] | None = None,
        input_labels: Sequence[str] | None = None,
        output_labels: Sequence[str] | None = None,
        exog_labels: Sequence[str] | None = None,
        param_labels: Sequence[str] | None = None,
        signals: Mapping[str, ca.SX] | None = None,
        name: str = "model",
        ode: ca.SX | None = None,
    ) -> None:
        self.dt = check_positive("dt", dt)
        self.name = str(name)
        w = ca.SX.sym("w", 0) if w is None else w
        p = ca.SX.sym("p", 0) if p is None else p
        for sym_name, sym in (("x", x), ("u", u), ("w", w), ("p", p)):
            if not isinstance(sym, ca.SX) or not sym.is_column() and sym.numel() > 0:
                raise ModelError(f"{sym_name}: expected a CasADi SX column vector")
            if sym.numel() > 0 and not sym.is_valid_input():
                raise ModelError(f"{sym_name}: must be purely symbolic (ca.SX.sym)")
        x_next = ca.SX(x_next)
        y = ca.SX(y)
        if x_next.shape != (x.numel(), 1):
            raise ShapeError(f"x_next: expected shape ({x.numel()}, 1), got {x_next.shape}")
        if y.size2() != 1:
            raise ShapeError(f"y: expected a column vector, got shape {y.shape}")
        self.x, self.u, self.w, self.p = x, u, w, p
        self.x_next, self.y = x_next, y
        self.ode = ode
        self.state_labels = _labels("state_labels", state_labels, x.numel(), "x")
        self.input_labels = _labels("input_labels", input_labels, u.numel(), "u")
        self.output_labels = _labels("output_labels", output_labels, y.numel(), "y")
        self.exog_labels = _labels("exog_labels", exog_labels, w.numel(), "w")
        self.param_labels = _labels("param_labels", param_labels, p.numel(), "p")
        signals = dict(signals or {})
        self.signal_labels = tuple(signals)
        self.signal_expr = ca.vertcat(*[ca.SX(s) for s in signals.values()]) if signals \
            else ca.SX(0, 1)
        if self.signal_expr.numel() != len(self.signal_labels):
            raise ShapeError("signals: every auxiliary signal must be a scalar expression")
        self.p_values = self.params(p_values) if p_values is not None else np.zeros(self.npar)
        args = [x, u, w, p]
        names = ["x", "u", "w", "p"]
        try:
            self.F = ca.Function("F", args, [x_next], names, ["x_next"])
            self.h = ca.Function("h", args, [y, self.signal_expr], names, ["y", "s"])
        except RuntimeError as exc:  # free symbols and the like
            raise ModelError(f"model {self.name!r}: cannot build CasADi functions: {exc}") from None
        self._sim: dict[tuple[int, bool], Callable[..., tuple]] = {}
        self._lin: dict[int | tuple[int, bool], ca.Function] = {}
        self._fn: dict[str, ca.Function] = {}
        #: compiled simulate/linearise functions: None follows ``ILC_OPT_CODEGEN``
        #: (default: from 1000 samples on, see :mod:`ilc_opt._codegen`), True/False force
        self.codegen: bool | None = None

    # ------------------------------------------------------------ builders
    @classmethod
    def from_ode(
        cls,
        x: ca.SX,
        u: ca.SX,
        ode: ca.SX,
        y: ca.SX,
        *,
        dt: float,
        method: str = "rk4",
        substeps: int = 1,
        w: ca.SX | None = None,
        p: ca.SX | None = None,
        **kwargs: Any,
    ) -> Self:
        """Discretise continuous dynamics ``dx/dt = ode(x, u, w, p)`` (RK4 or Euler, ZOH)."""
        ode = ca.SX(ode)
        if ode.shape != (x.numel(), 1):
            raise ShapeError(f"ode: expected shape ({x.numel()}, 1), got {ode.shape}")
        dt = check_positive("dt", dt)
        x_next = discretize(lambda xk: ca.substitute(ode, x, xk), x, dt, method, substeps)
        return cls(x, u, x_next, y, dt=dt, w=w, p=p, ode=ode, **kwargs)

    @classmethod
    def from_callables(
        cls,
        nx: int,
        nu: int,
        h: Callable[..., object],
        *,
        dt: float,
        f: Callable[..., object] | None = None,
        F: Callable[..., object] | None = None,
        nw: int = 0,
        p_values: Mapping[str, float] | ArrayLike | None = None,
        param_labels: Sequence[str] | None = None,
        method: str = "rk4",
        substeps: int = 1,
        **kwargs: Any,
    ) -> Self:
        """Wrap user Python functions of CasADi symbols ``(x, u, w, p)``.

        Give exactly one of ``f`` (continuous dynamics dx/dt) or ``F`` (discrete map);
        ``h`` is the output map. Each is called once with SX symbols and must return an
        SX/DM-compatible column (lists are vertically concatenated).
        """
        if (f is None) == (F is None):
            raise ModelError("from_callables: give exactly one of f (continuous) or F (discrete)")
        n_p = len(param_labels) if param_labels is not None else (
            len(p_values) if isinstance(p_values, Mapping) else np.size(p_values or [])
        )
        if isinstance(p_values, Mapping) and param_labels is None:
            param_labels = list(p_values)
        x, u = ca.SX.sym("x", nx), ca.SX.sym("u", nu)
        w, p = ca.SX.sym("w", nw), ca.SX.sym("p", int(n_p))

        def call(fun: Callable[..., object], what: str) -> ca.SX:
            try:
                out: Any = fun(x, u, w, p)
            except Exception as exc:  # user code: report which callable failed
                raise ModelError(f"from_callables: {what}(x, u, w, p) raised {exc!r}") from exc
            return ca.SX(ca.vertcat(*out) if isinstance(out, list | tuple) else out)

        yexpr = call(h, "h")
        common: dict[str, Any] = dict(dt=dt, w=w, p=p, p_values=p_values,
                                      param_labels=param_labels, **kwargs)
        if f is not None:
            return cls.from_ode(x, u, call(f, "f"), yexpr, method=method, substeps=substeps,
                                **common)
        assert F is not None  # exactly one of f, F (checked above)
        return cls(x, u, call(F, "F"), yexpr, **common)

    # --------------------------------------------------------------- sizes
    nx = property(lambda self: self.x.numel(), doc="number of states")
    nu = property(lambda self: self.u.numel(), doc="number of learning inputs")
    ny = property(lambda self: self.y.numel(), doc="number of outputs")
    nw = property(lambda self: self.w.numel(), doc="number of exogenous inputs")
    npar = property(lambda self: self.p.numel(), doc="number of parameters")

    def __repr__(self) -> str:
        return (f"Model({self.name!r}, nx={self.nx}, nu={self.nu}, ny={self.ny}, "
                f"nw={self.nw}, npar={self.npar}, dt={self.dt})")

    # ------------------------------------------------------- label helpers
    @property
    def input_signal_labels(self) -> tuple[str, ...]:
        """The auxiliary signals that depend on no state: functions of the input, the
        exogenous inputs and the parameters only, so a trial's input gives them exactly
        (a setpoint ``ref + v``), measured or not."""
        return tuple(lab for i, lab in enumerate(self.signal_labels)
                     if not ca.depends_on(self.signal_expr[i], self.x))

    def with_signals(self, signals: Mapping[str, ca.SX]) -> Model:
        """This model with the auxiliary ``signals`` (label -> scalar SX of its symbols
        ``x, u, w, p``) appended to its own.

        A plant that measures a state but reports no state vector (a flight stack's log:
        the model's internal states are not measured) reports it as a signal; constraint
        groups on that label are then predicted from the measured values.

        Raises
        ------
        ModelError
            If a label is already a signal of the model.
        """
        clash = sorted(set(signals) & set(self.signal_labels))
        if clash:
            raise ModelError(f"model {self.name!r}: signals {clash} exist already")
        own = {lab: self.signal_expr[i] for i, lab in enumerate(self.signal_labels)}
        out = type(self).__new__(type(self))
        Model.__init__(out, self.x, self.u, self.x_next, self.y, dt=self.dt, w=self.w,
                       p=self.p, p_values=self.p_values, state_labels=self.state_labels,
                       input_labels=self.input_labels, output_labels=self.output_labels,
                       exog_labels=self.exog_labels, param_labels=self.param_labels,
                       signals={**own, **signals}, name=self.name, ode=self.ode)
        out.codegen = self.codegen
        return out

    def state_index(self, labels: Sequence[str] | str) -> list[int]:
        return label_indices("state", self.state_labels, labels)

    def input_index(self, labels: Sequence[str] | str) -> list[int]:
        return label_indices("input", self.input_labels, labels)

    def output_index(self, labels: Sequence[str] | str) -> list[int]:
        return label_indices("output", self.output_labels, labels)

    def exog_index(self, labels: Sequence[str] | str) -> list[int]:
        return label_indices("exogenous input", self.exog_labels, labels)

    def params(self, values: ArrayLike | Mapping[str, float] | None = None) -> np.ndarray:
        """Parameter vector: nominal values overridden by a mapping ``{label: value}``,
        or a full ``(np,)`` array."""
        base = getattr(self, "p_values", np.zeros(self.npar)).copy()
        if values is None:
            return base
        if isinstance(values, Mapping):
            for key, val in values.items():
                if key not in self.param_labels:
                    raise LabelError(
                        f"unknown parameter {key!r}; known: {list(self.param_labels)}")
                base[self.param_labels.index(key)] = float(val)
            return as_array("p", base, (self.npar,))
        return as_array("p", values, (self.npar,))

    def with_params(self, values: Mapping[str, float]) -> Self:
        """A copy of the model with other nominal parameter values ``{label: value}``.

        The copy shares the CasADi functions and compiled caches (parameters are an
        argument of every one of them), so it costs nothing to build; the original is
        unchanged (a plant built on it keeps its own values).
        """
        other = copy.copy(self)
        other.p_values = self.params(values)
        return other

    def exog(self, w: np.ndarray | Mapping[str, np.ndarray | float] | None, N: int) -> np.ndarray:
        """Exogenous input trajectory ``(N, nw)`` from an array, a mapping
        ``{label: (N,) array or scalar}`` (missing labels are 0) or None (all 0)."""
        if w is None:
            return np.zeros((N, self.nw))
        if isinstance(w, Mapping):
            # checked as a whole, not label by label (faster with many labels; the
            # timing in docs/performance.md)
            out = np.zeros((N, self.nw))
            keys = list(w)
            idx = self.exog_index(keys)
            for i, key in zip(idx, keys, strict=True):
                val = w[key]
                try:
                    v = np.asarray(val, dtype=float)
                except (TypeError, ValueError) as exc:
                    raise ShapeError(f"w[{key!r}]: cannot be converted to a float array "
                                     f"({exc})") from None
                if v.shape not in ((), (1,), (N,)):
                    raise ShapeError(f"w[{key!r}]: expected a scalar or shape ({N},), "
                                     f"got {v.shape}")
                out[:, i] = v
            if not np.all(np.isfinite(out)):
                t, i = np.argwhere(~np.isfinite(out))[0]
                key = keys[idx.index(int(i))]
                raise ValueRangeError(f"w[{key!r}]: non-finite value at index ({int(t)},)")
            return out
        return as_array("w", w, (N, self.nw))

    # ---------------------------------------------------------- simulation
    def step_function(self) -> ca.Function:
        """The per-sample step ``(x, u, w, p) -> (x_next, y, s)`` (cached)."""
        if "step" not in self._fn:
            self._fn["step"] = ca.Function("step", [self.x, self.u, self.w, self.p],
                                           [self.x_next, self.y, self.signal_expr])
        return self._fn["step"]

    def linearization_function(self) -> ca.Function:
        """The per-sample linearisation ``(x, u, w, p) -> (A, B, C, D, Cs, Ds)``, each
        Jacobian block vectorised row-major (see :meth:`linearize`)."""
        return self._lin_function(0)

    def _codegen(self, N: int) -> bool:
        """Whether trials of N samples use compiled functions (the ``codegen`` setting,
        else :func:`~ilc_opt._codegen.use_codegen`)."""
        from .._codegen import use_codegen

        return use_codegen(N, self.codegen)

    def _compiled(self, key: str, fun: ca.Function) -> ca.Function:
        """``fun`` (a function of a whole trial: the mapped step or linearisation) as
        compiled C, cached on disk by the hash of its generated code, or ``fun`` itself
        where no compiler works. The loop over the samples is then C too, faster than the
        CasADi map of the compiled per-sample function (timings: docs/performance.md)."""
        from .._codegen import compiled

        if key not in self._fn:
            self._fn[key] = compiled(fun)
        return self._fn[key]

    def _sim_function(self, N: int) -> Callable[..., tuple[np.ndarray, np.ndarray, np.ndarray]]:
        """Trial simulator for N samples: ``(x0, U', W', p) -> (X' (nx, N+1), Y', S')``.

        One CasADi ``mapaccum`` of the step ``(x, u, w, p) -> (F, h, s)``: the state is
        accumulated and the output and signals, evaluated at x_t, are mapped, so F and h
        share their common subexpressions (the feedback law, the rotor inputs) and the
        trial is a single pass. Evaluated through CasADi's zero-copy ``FunctionBuffer``
        into preallocated NumPy arrays (a plain call converting DM <-> NumPy costs as much
        as the simulation itself at N = 8000); the results are returned as transposed views.
        """
        want = self._codegen(N)
        if (N, want) not in self._sim:
            nx, ny, ns, npar = self.nx, self.ny, len(self.signal_labels), self.npar
            acc = self.step_function().mapaccum("simulate", N)  # input/output 0 accumulated
            if want:
                acc = self._compiled(f"simulate_{N}", acc)

            # the parameters repeated per sample, kept for the next trial with the same ones
            # (the plant's or the model's: two vectors alternate)
            repeated: dict[bytes, np.ndarray] = {}

            def simulate_n(x0: np.ndarray, Ut: np.ndarray, Wt: np.ndarray,
                           p: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
                x0 = np.ascontiguousarray(x0, dtype=float).reshape(nx)
                # (n, N) transposed views of time-major arrays -> contiguous (N, n) = the
                # column-major (n, N) layout CasADi reads
                U = np.ascontiguousarray(np.asarray(Ut, dtype=float).T)
                W = np.ascontiguousarray(np.asarray(Wt, dtype=float).T)
                pv = np.asarray(p, dtype=float).reshape(npar)
                P = repeated.get(pv.tobytes())
                if P is None:
                    if len(repeated) >= 4:
                        repeated.clear()
                    P = repeated[pv.tobytes()] = np.ascontiguousarray(
                        np.broadcast_to(pv, (N, npar)))
                X = np.empty((N + 1, nx))
                X[0] = x0
                Y = np.empty((N, ny))
                S = np.empty((N, ns))
                if not hasattr(acc, "buffer"):  # CasADi < 3.6.x without FunctionBuffer
                    Xd, Yd, Sd = acc(x0, U.T, W.T, P.T)
                    X[1:] = np.asarray(Xd).T.reshape(N, nx)
                    Y[:] = np.asarray(Yd).T.reshape(N, ny)
                    S[:] = np.asarray(Sd).T.reshape(N, ns)
                    return X.T, Y.T, S.T
                _evaluate_into(acc, (x0, U, W, P), (X[1:], Y, S))
                return X.T, Y.T, S.T

            self._sim[(N, want)] = simulate_n
        return self._sim[(N, want)]

    def simulate(
        self,
        x0: ArrayLike,
        U: np.ndarray,
        w: np.ndarray | Mapping[str, np.ndarray | float] | None = None,
        p: ArrayLike | Mapping[str, float] | None = None,
    ) -> Trajectory:
        """Simulate one trial from ``x0`` with inputs ``U`` ``(N, nu)`` in one CasADi call.

        Returns a :class:`Trajectory` with x_0..x_N, outputs y_0..y_{N-1} and signals.
        """
        U = as_array("U", U, (None, self.nu))
        N = U.shape[0]
        if N < 1:
            raise ShapeError("U: need at least one sample, got shape (0, nu)")
        x0 = as_array("x0", x0, (self.nx,))
        W = self.exog(w, N)
        pv = self.params(p)
        Xall, Y, S = self._sim_function(N)(x0, U.T, W.T, pv)
        X = np.asarray(Xall).T
        if not np.all(np.isfinite(X)):
            bad = int(np.argmax(~np.all(np.isfinite(X), axis=1)))
            raise ModelError(f"simulate: state became non-finite at sample {bad} "
                             "(unstable trial or invalid input)")
        return Trajectory(x=X, u=U, w=W, y=np.asarray(Y).T.reshape(N, self.ny), p=pv,
                          signals=np.asarray(S).T.reshape(N, len(self.signal_labels)))

    # ------------------------------------------------------- linearisation
    def _lin_function(self, N: int) -> ca.Function:
        """Mapped Jacobian of ``[F; h; s]`` w.r.t. ``[x; u]`` over N samples.

        The per-sample function returns the blocks A = dF/dx, B = dF/du, C = dh/dx,
        D = dh/du, Cs = ds/dx, Ds = ds/du, each as one column holding the block row by
        row (the columns of the transposed Jacobian J_t'), so the mapped outputs, read
        time-major, are the ``(N, rows, cols)`` arrays of the LTV without a copy. Both
        forward- and reverse-mode AD are built, common subexpressions are eliminated and
        the variant with fewer instructions is kept (reverse mode for the closed-loop
        quadrotor: ~30 % fewer than CasADi's default). The base function is cached under
        key 0, and in the process by the serialised step function (a model built again
        from the same equations, e.g. each run of a sweep, reuses it); the map runs on up
        to 4 threads.
        """
        if 0 not in self._lin:
            args = [self.x, self.u, self.w, self.p]
            out = ca.vertcat(self.x_next, self.y, self.signal_expr)
            step = ca.Function("step", args, [out]).serialize().encode()
            key = (hashlib.sha256(step).hexdigest(), self.nx, self.ny)
            if key not in _LINEARIZATIONS:
                if len(_LINEARIZATIONS) >= _LINEARIZATIONS_KEPT:
                    del _LINEARIZATIONS[next(iter(_LINEARIZATIONS))]  # the oldest
                _LINEARIZATIONS[key] = _linearization(args, out, self.nx, self.ny)
            self._lin[0] = _LINEARIZATIONS[key]
        if N == 0:
            return self._lin[0]
        want = self._codegen(N)
        if (N, want) not in self._lin:
            import os

            try:
                cores = len(os.sched_getaffinity(0))
            except AttributeError:  # not on Linux
                cores = os.cpu_count() or 1
            threads = min(cores, 4) if N >= 64 else 1
            J = self._lin[0]
            if not want:
                fun = J.map(N, "thread", threads) if threads > 1 else J.map(N)
            elif threads > 1 and N % threads == 0:
                # compiled blocks of N / threads samples, run on the threads
                K = N // threads
                fun = self._compiled(f"linearize_{K}", J.map(K)).map(threads, "thread",
                                                                      threads)
            else:
                fun = self._compiled(f"linearize_{N}", J.map(N))
            self._lin[(N, want)] = fun
        return self._lin[(N, want)]

    def linearize(self, traj: Trajectory) -> LTV:
        """Exact LTV linearisation along a trajectory (one mapped Jacobian call).

        A_t = dF/dx, B_t = dF/du, C_t = dh/dx, D_t = dh/du at (x_t, u_t, w_t, p),
        t = 0..N-1, plus the Jacobians of the auxiliary signals. The returned LTV carries
        the trajectory and labels, so ``ltv.signal(label)`` predicts any labelled quantity.
        """
        N = traj.N
        x = as_array("traj.x", traj.x, (N + 1, self.nx))
        u = as_array("traj.u", traj.u, (N, self.nu))
        w = as_array("traj.w", traj.w, (N, self.nw))
        p = as_array("traj.p", traj.p, (self.npar,))
        nx, nu, ny, ns = self.nx, self.nu, self.ny, len(self.signal_labels)
        fun = self._lin_function(N)
        A, B = np.empty((N, nx, nx)), np.empty((N, nx, nu))
        C, D = np.empty((N, ny, nx)), np.empty((N, ny, nu))
        Cs, Ds = np.empty((N, ns, nx)), np.empty((N, ns, nu))
        outs = (A, B, C, D, Cs, Ds)
        ins = [np.ascontiguousarray(x[:N], dtype=float), np.ascontiguousarray(u, dtype=float),
               np.ascontiguousarray(w, dtype=float),
               np.ascontiguousarray(np.broadcast_to(p, (N, self.npar)), dtype=float)]
        if hasattr(fun, "buffer"):  # zero-copy evaluation into the LTV's arrays
            _evaluate_into(fun, ins, outs)
        else:  # CasADi without FunctionBuffer
            for a, r in zip(outs, fun(*(a.T for a in ins)), strict=True):
                a[:] = np.asarray(r).T.reshape(a.shape)
        y = traj.y if traj.y.shape == (N, ny) else None
        sig = {}
        if ns:
            sval = traj.signals if traj.signals.shape == (N, ns) else np.zeros((N, ns))
            sig = {lab: Signal(sval[:, i], Cs[:, i, :], Ds[:, i, :])
                   for i, lab in enumerate(self.signal_labels)}
        return LTV(
            A, B, C, D,
            dt=self.dt, x=x, u=u, y=y, state_labels=self.state_labels,
            input_labels=self.input_labels, output_labels=self.output_labels, signals=sig,
        )
