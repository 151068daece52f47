"""A learned input that collapses at the end of the trial, where it no longer acts.

Outputs lag inputs: the input of the last samples of a trial reaches the tracked outputs
only weakly before the trial ends (the very last sample not at all when ``D = 0``). A
learning law sees the tracked error only, so it leaves those samples nearly free, and
the learned input there drifts or collapses -- on hardware a torque or a thrust that
drops at the end of the trial.

How much input ``(t, i)`` can act is the norm of its column of the lifted map from the
input change to the tracked outputs, ``g_{t,i} = ||M G e_{t,i}||``, with ``M`` the tracked
entries of the reference. Along the LTV ``dx_{t+1} = A_t dx_t + B_t du_t``,
``dy_t = C_t dx_t + D_t du_t`` it is one backward sweep of the tracked observability
Gramian,

.. math::

    P_N = 0, \\qquad P_t = C_t^T M_t C_t + A_t^T P_{t+1} A_t, \\qquad
    g_{t,i}^2 = (B_t^T P_{t+1} B_t + D_t^T M_t D_t)_{ii}.

The trial is judged up to its last tracked sample ``n - 1`` (inputs after it act on no
tracked output by design: a reference that stops tracking early leaves them free on
purpose). The *weak tail* of input ``i`` is the run of the last of those samples whose
gain is below ``gain_share`` of its largest gain, ``k`` samples from ``s = n - k``; the
input *collapses* there when it departs from its value just before the tail,
``d = max_{s <= t < n} |u_t - u_{s-1}|``, faster than it changes anywhere before over as
many samples, ``d > max_{t + k < s} |u_{t+k} - u_t|``, and by more than
``departure_share`` of its range there (:func:`collapsed_inputs`). An input the law
leaves free at the end but which moves no more than the task makes it move elsewhere is
not reported, nor a weak tail longer than a tenth of the tracked trial: that is no lag of
the outputs but a reference that tracks little there (sparse points to pass). The remedy
holds it: an :class:`~ilc_opt.core.constraints.InputRate` group on those samples with
``max_rate = 0`` (a terminal hold) or a small ``max_rate`` (smoothness), or a trial longer
than the motion that matters (:func:`tail_warning` names them).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from ..core.ltv import LTV

__all__ = ["GAIN_SHARE", "DEPARTURE_SHARE", "MAX_SHARE", "InputTail", "input_gains",
           "collapsed_inputs", "tail_warning"]

#: a sample of the weak tail acts on the tracked outputs with less than this share of
#: the input's largest gain
GAIN_SHARE = 0.1
#: the input collapses when it departs over its weak tail by more than this share of its
#: range over the rest of the trial
DEPARTURE_SHARE = 0.25
#: the longest weak tail judged, as a share of the samples up to the last tracked one
MAX_SHARE = 0.1


@dataclass(frozen=True)
class InputTail:
    """The weak tail of one input channel and how far the input departs over it.

    Attributes
    ----------
    label : the input's label.
    start : the first sample of the tail (it runs to the last tracked sample).
    samples : its length.
    seconds : its duration ``samples * dt`` [s] (None without a sample time).
    gain : the largest gain in the tail as a share of the input's largest gain.
    departure : ``max_t |u_t - u_{start-1}|`` over the tail, in the input's units.
    span : ``max u - min u`` over samples ``0..start-1``.
    pace : the largest change of the input over ``samples`` samples within them.
    """

    label: str
    start: int
    samples: int
    seconds: float | None
    gain: float
    departure: float
    span: float
    pace: float


def input_gains(ltv: LTV, mask: np.ndarray) -> np.ndarray:
    """``g_{t,i}``, the norm of the lifted map's column of input ``(t, i)`` on the tracked
    entries ``mask`` ``(N, ny)`` (the module docstring), ``(N, nu)``."""
    N, nx, nu = ltv.N, ltv.nx, ltv.nu
    m = np.asarray(mask, dtype=float).reshape(N, ltv.ny)
    P = np.zeros((nx, nx))
    g2 = np.empty((N, nu))
    for t in range(N - 1, -1, -1):
        B, D, C, A = ltv.B[t], ltv.D[t], ltv.C[t], ltv.A[t]
        g2[t] = np.einsum("ji,jk,ki->i", B, P, B) + np.einsum("ji,j,ji->i", D, m[t], D)
        P = C.T @ (m[t][:, None] * C) + A.T @ P @ A
    return np.sqrt(np.maximum(g2, 0.0))


def collapsed_inputs(
    ltv: LTV, mask: np.ndarray, u: np.ndarray, *, labels: Sequence[str] = (),
    gain_share: float = GAIN_SHARE, departure_share: float = DEPARTURE_SHARE,
    max_share: float = MAX_SHARE,
) -> list[InputTail]:
    """The input channels of ``u`` ``(N, nu)`` that collapse over their weak tail (see the
    module docstring), judged on the LTV ``ltv`` with the tracked entries ``mask``.

    A channel whose weak tail is empty or longer than ``max_share`` of the samples up to
    the last tracked one, or whose input is constant before it (to rounding), is not
    reported.

    Examples
    --------
    A first-order lag, ``y_{t+1} = 0.5 y_t + u_t``: the last input acts on no output of
    the trial. An input that follows the task to its end is not reported; one that drops
    to zero at its last sample is:

    >>> import numpy as np
    >>> from ilc_opt import LinearModel
    >>> ltv = LinearModel([[0.5]], [[1.0]], [[1.0]], dt=0.1).ltv(50)
    >>> mask = np.ones((50, 1), dtype=bool)
    >>> u = np.linspace(0.0, 1.0, 50)[:, None]
    >>> collapsed_inputs(ltv, mask, u)
    []
    >>> u[-1] = 0.0
    >>> [(t.start, t.samples, round(t.departure, 3)) for t in collapsed_inputs(ltv, mask, u)]
    [(49, 1, 0.98)]
    """
    u = np.asarray(u, dtype=float)
    N, nu = u.shape
    tracked = np.flatnonzero(np.asarray(mask, dtype=bool).reshape(N, -1).any(axis=1))
    if tracked.size == 0:
        return []
    n = int(tracked[-1]) + 1
    gains = input_gains(ltv, mask)[:n]
    names = tuple(labels) or tuple(ltv.input_labels) or tuple(f"u{i}" for i in range(nu))
    out = []
    for i in range(nu):
        peak = float(gains[:, i].max())
        if not peak > 0.0:
            continue
        start = int(np.flatnonzero(gains[:, i] >= gain_share * peak)[-1]) + 1
        if start >= n or n - start > max_share * n:
            continue
        k, body = n - start, u[:start, i]
        span = float(body.max() - body.min())
        if span <= 1e-9 * max(1.0, float(np.abs(body).max())):
            continue  # constant before the tail
        pace = float(np.abs(body[k:] - body[:-k]).max())
        departure = float(np.abs(u[start:n, i] - u[start - 1, i]).max())
        if departure > max(pace, departure_share * span):
            out.append(InputTail(
                label=names[i], start=start, samples=k,
                seconds=None if ltv.dt is None else k * float(ltv.dt),
                gain=float(gains[start:, i].max() / peak), departure=departure, span=span,
                pace=pace))
    return out


def tail_warning(tails: Sequence[InputTail], units: Mapping[str, str] | None = None) -> str:
    """One warning for the collapsed inputs, with the remedy ("" for none)."""
    if not tails:
        return ""
    units = units or {}
    parts = []
    for tail in tails:
        unit = f" {units[tail.label]}" if tail.label in units else ""
        during = f" ({tail.seconds:.3g} s)" if tail.seconds is not None else ""
        parts.append(
            f"input {tail.label!r}: over samples {tail.start}..{tail.start + tail.samples - 1}"
            f"{during}, the end of the tracked trial, it acts on the tracked outputs with at "
            f"most {tail.gain:.0%} of its largest gain, and the learned input moves there "
            f"by {tail.departure:.3g}{unit} "
            f"({tail.departure / tail.span:.0%} of its range; elsewhere it changes by at "
            f"most {tail.pace:.3g}{unit} over {tail.samples} samples)")
    first = tails[0]
    return ("the learned input collapses at the end of the trial, where it no longer "
            "affects the tracked outputs (outputs lag inputs), so the law leaves it free: "
            + "; ".join(parts) + ". Hold it there: with a constrained law, an InputRate "
            f"group on the input over samples {first.start - 1}.."
            f"{first.start + first.samples - 2} with max_rate=0 (a terminal hold) or a small "
            "max_rate (smoothness); with any law, a trial longer than the motion that "
            "matters")
