"""Linear time-varying (LTV) trial models: the exact linearisation along one trial.

An :class:`LTV` holds stacked matrices of the discrete-time system

    dx_{t+1} = A_t dx_t + B_t du_t,        dy_t = C_t dx_t + D_t du_t,

for t = 0..N-1 with dx_0 = 0, time-major: ``A`` is ``(N, nx, nx)``, ``B`` ``(N, nx, nu)``,
``C`` ``(N, ny, nx)``, ``D`` ``(N, ny, nu)``. It optionally carries the trajectory it was
linearised along (``x`` ``(N+1, nx)``, ``u`` ``(N, nu)``, ``y`` ``(N, ny)``), the labels,
and named auxiliary *signals* s_t = value_t + Cs_t dx_t + Ds_t du_t (for instance the total
plant input when a feedback controller is in the loop), so constraint builders can ask for
the predicted value of any labelled quantity.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .._validate import as_array
from ..errors import LabelError, ShapeError

__all__ = ["LTV", "Signal"]


@dataclass(frozen=True)
class Signal:
    """Affine prediction of a labelled scalar signal along a trial.

    ``s_t(du) = value[t] + Cx[t] @ dx_t + Du[t] @ du_t`` with ``value`` ``(N,)``,
    ``Cx`` ``(N, nx)`` and ``Du`` ``(N, nu)``.
    """

    value: np.ndarray
    Cx: np.ndarray
    Du: np.ndarray


@dataclass(frozen=True)
class LTV:
    """Stacked LTV matrices of one trial; see the module docstring for the semantics.

    ``dt`` is the sample time [s] of the model the trial was linearised from (None when
    the matrices come without one, e.g. :meth:`from_lti` without ``dt``).

    Examples
    --------
    The lifted operator and its adjoint by O(N) recursions, checked against the dense G
    and the adjoint identity <G v, w> = <v, G^T w>:

    >>> import numpy as np
    >>> from ilc_opt import LTV
    >>> ltv = LTV.random(N=40, nx=3, nu=2, ny=2, seed=1)
    >>> rng = np.random.default_rng(0)
    >>> v, w = rng.standard_normal((40, 2)), rng.standard_normal((40, 2))
    >>> bool(np.isclose(np.vdot(ltv.apply(v), w), np.vdot(v, ltv.apply_adjoint(w))))
    True
    >>> G = ltv.dense()
    >>> G.shape, bool(np.allclose(G @ v.ravel(), ltv.apply(v).ravel()))
    ((80, 80), True)
    >>> bool(np.isclose(ltv.norm_estimate(iterations=500), np.linalg.norm(G, 2), rtol=1e-4))
    True
    """

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    dt: float | None = None
    x: np.ndarray | None = None
    u: np.ndarray | None = None
    y: np.ndarray | None = None
    state_labels: tuple[str, ...] = ()
    input_labels: tuple[str, ...] = ()
    output_labels: tuple[str, ...] = ()
    signals: dict[str, Signal] = field(default_factory=dict)

    def __post_init__(self) -> None:
        A = as_array("A", self.A, (None, None, None))
        N, nx, nx2 = A.shape
        if nx != nx2:
            raise ShapeError(f"A: expected shape (N, nx, nx), got {A.shape}")
        B = as_array("B", self.B, (N, nx, None))
        nu = B.shape[2]
        C = as_array("C", self.C, (N, None, nx))
        ny = C.shape[1]
        D = as_array("D", self.D, (N, ny, nu))
        for name, arr in (("A", A), ("B", B), ("C", C), ("D", D)):
            object.__setattr__(self, name, arr)
        if self.x is not None:
            object.__setattr__(self, "x", as_array("x", self.x, (N + 1, nx)))
        if self.u is not None:
            object.__setattr__(self, "u", as_array("u", self.u, (N, nu)))
        if self.y is not None:
            object.__setattr__(self, "y", as_array("y", self.y, (N, ny)))
        for kind, labels, n in (
            ("state_labels", self.state_labels, nx),
            ("input_labels", self.input_labels, nu),
            ("output_labels", self.output_labels, ny),
        ):
            if labels and len(labels) != n:
                raise ShapeError(f"{kind}: expected {n} labels, got {len(labels)}")
            object.__setattr__(self, kind, tuple(labels))

    # ------------------------------------------------------------------ sizes
    @property
    def N(self) -> int:
        """Number of samples in the trial."""
        return self.A.shape[0]

    @property
    def nx(self) -> int:
        return self.A.shape[1]

    @property
    def nu(self) -> int:
        return self.B.shape[2]

    @property
    def ny(self) -> int:
        return self.C.shape[1]

    def __repr__(self) -> str:
        """Sizes, sample time, the trajectory it carries and its signals, no arrays."""
        traj = [n for n in ("x", "u", "y") if getattr(self, n) is not None]
        sig = list(self.signals)
        shown = ", ".join(sig[:6]) + (f", ... ({len(sig)})" if len(sig) > 6 else "")
        return (f"LTV(N={self.N}, nx={self.nx}, nu={self.nu}, ny={self.ny}"
                + (f", dt={self.dt:g}" if self.dt is not None else "")
                + (f", along {'/'.join(traj)}" if traj else "")
                + (f", signals [{shown}]" if sig else "") + ")")

    @classmethod
    def from_lti(
        cls,
        A: np.ndarray,
        B: np.ndarray,
        C: np.ndarray,
        D: np.ndarray | None,
        N: int,
        dt: float | None = None,
        **labels: Any,
    ) -> LTV:
        """Tile constant matrices over a horizon of ``N`` samples."""
        A = np.atleast_2d(np.asarray(A, dtype=float))
        B = np.atleast_2d(np.asarray(B, dtype=float))
        C = np.atleast_2d(np.asarray(C, dtype=float))
        D = np.zeros((C.shape[0], B.shape[1])) if D is None else np.atleast_2d(D)
        tile = lambda M: np.broadcast_to(M, (N, *M.shape)).copy()  # noqa: E731
        return cls(tile(A), tile(B), tile(C), tile(D), dt=dt, **labels)


    @classmethod
    def random(
        cls,
        N: int,
        nx: int,
        nu: int,
        ny: int,
        *,
        with_d: bool = True,
        diagonal: float = 0.9,
        spread: float = 0.15,
        seed: int = 0,
        labelled: bool = False,
    ) -> LTV:
        """A random LTV system for tests and experiments:
        A_t = diagonal I + spread * randn, B_t, C_t, D_t = randn (D = 0 unless ``with_d``).

        ``labelled`` names states ``s0..``, inputs ``u0..`` and outputs ``y0..``.
        """
        rng = np.random.default_rng(seed)
        A = diagonal * np.eye(nx) + spread * rng.standard_normal((N, nx, nx))
        B = rng.standard_normal((N, nx, nu))
        C = rng.standard_normal((N, ny, nx))
        D = rng.standard_normal((N, ny, nu)) if with_d else np.zeros((N, ny, nu))
        labels: dict[str, Any] = {}
        if labelled:
            labels = dict(state_labels=tuple(f"s{i}" for i in range(nx)),
                          input_labels=tuple(f"u{i}" for i in range(nu)),
                          output_labels=tuple(f"y{i}" for i in range(ny)))
        return cls(A, B, C, D, **labels)

    # -------------------------------------------------------- lifted operator
    def apply(self, v: np.ndarray) -> np.ndarray:
        """Return ``G v`` (lifted map of input changes to output changes), ``(N, ny)``.

        Forward recursion: dx_0 = 0, dy_t = C_t dx_t + D_t v_t, dx_{t+1} = A_t dx_t + B_t v_t.
        """
        v = as_array("v", v, (self.N, self.nu))
        y = np.einsum("tij,tj->ti", self.D, v)
        dx = np.zeros(self.nx)
        A, B, C = self.A, self.B, self.C
        for t in range(self.N):
            y[t] += C[t] @ dx
            dx = A[t] @ dx + B[t] @ v[t]
        return y

    def apply_adjoint(self, w: np.ndarray) -> np.ndarray:
        """Return ``G^T w``, ``(N, nu)``, by the backward (adjoint) recursion.

        lam_N = 0, (G^T w)_t = D_t^T w_t + B_t^T lam_{t+1}, lam_t = C_t^T w_t + A_t^T lam_{t+1}.
        """
        w = as_array("w", w, (self.N, self.ny))
        out = np.einsum("tji,tj->ti", self.D, w)
        lam = np.zeros(self.nx)
        A, B, C = self.A, self.B, self.C
        for t in range(self.N - 1, -1, -1):
            out[t] += B[t].T @ lam
            lam = C[t].T @ w[t] + A[t].T @ lam
        return out

    def dense(self, max_size: int = 4000) -> np.ndarray:
        """The lifted matrix G, ``(N*ny, N*nu)``, block (t, s) = C_t Phi(t, s+1) B_s.

        Only for small N (tests and analysis): memory is O(N^2). Rows/columns are
        stage-ordered, i.e. ``G @ v.ravel() == apply(v).ravel()``.
        """
        N, nu, ny = self.N, self.nu, self.ny
        if N * max(nu, ny) > max_size:
            raise ShapeError(
                f"dense(): N*max(nu, ny) = {N * max(nu, ny)} exceeds max_size={max_size}; "
                "use apply()/apply_adjoint() for long trials"
            )
        G = np.zeros((N * ny, N * nu))
        for s in range(N):
            G[s * ny:(s + 1) * ny, s * nu:(s + 1) * nu] = self.D[s]
            X = self.B[s]  # state response at t = s+1 to a unit input at s
            for t in range(s + 1, N):
                G[t * ny:(t + 1) * ny, s * nu:(s + 1) * nu] = self.C[t] @ X
                X = self.A[t] @ X
        return G

    def norm_estimate(
        self,
        iterations: int = 100,
        tol: float = 1e-10,
        seed: int = 0,
        output_mask: np.ndarray | None = None,
    ) -> float:
        """Estimate the operator 2-norm ||G|| (or ||Phi G|| for a boolean ``output_mask``
        ``(N, ny)`` of selected outputs) by power iteration on G^T Phi^T Phi G.

        Power iteration approaches the norm from below; ``tol`` is the relative change at
        which it stops.
        """
        sel = None
        if output_mask is not None:
            sel = np.asarray(output_mask, dtype=bool)
            if sel.shape != (self.N, self.ny):
                raise ShapeError(f"output_mask: expected shape ({self.N}, {self.ny}), "
                                 f"got {sel.shape}")
        rng = np.random.default_rng(seed)
        v = rng.standard_normal((self.N, self.nu))
        v /= np.linalg.norm(v)
        sigma = 0.0
        for _ in range(iterations):
            y = self.apply(v)
            w = self.apply_adjoint(y if sel is None else np.where(sel, y, 0.0))
            nw = float(np.linalg.norm(w))
            if nw == 0.0:
                return 0.0
            new_sigma = float(np.sqrt(nw))
            v = w / nw
            if abs(new_sigma - sigma) <= tol * new_sigma:
                return new_sigma
            sigma = new_sigma
        return sigma

    # ------------------------------------------------------------- signals
    def signal(self, label: str) -> Signal:
        """Affine prediction of a labelled input, state, output or auxiliary signal.

        Outputs: ``y_t + C_t dx_t + D_t du_t``; states: ``x_t + dx_t``; inputs:
        ``u_t + du_t``; auxiliary signals as stored in ``signals``. The nominal values
        need the trajectory (``x``, ``u``, ``y``); zeros are used when it is absent.
        """
        N, nx, nu = self.N, self.nx, self.nu
        if label in self.signals:
            return self.signals[label]
        if label in self.output_labels:
            i = self.output_labels.index(label)
            val = self.y[:, i] if self.y is not None else np.zeros(N)
            return Signal(val, self.C[:, i, :], self.D[:, i, :])
        if label in self.state_labels:
            i = self.state_labels.index(label)
            val = self.x[:N, i] if self.x is not None else np.zeros(N)
            Cx = np.zeros((N, nx))
            Cx[:, i] = 1.0
            return Signal(val, Cx, np.zeros((N, nu)))
        if label in self.input_labels:
            i = self.input_labels.index(label)
            val = self.u[:, i] if self.u is not None else np.zeros(N)
            Du = np.zeros((N, nu))
            Du[:, i] = 1.0
            return Signal(val, np.zeros((N, nx)), Du)
        known = [*self.output_labels, *self.state_labels, *self.input_labels, *self.signals]
        raise LabelError(f"unknown signal label {label!r}; known: {known}")
