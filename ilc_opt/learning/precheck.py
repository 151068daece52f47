"""The check before the first trial: one update of a copy of the law on the model's own trial.

A configuration error (a constraint group on an unknown label, a weight of the wrong
size, exogenous inputs of another length than the reference) would otherwise surface
only at the first update, after the plant has flown trial 0. :func:`check_first_update`
finds it before: the model is simulated with the first input ``u_0`` (no plant), linearised
along that trial when the law needs a model, and a copy of the law computes one update

.. math::

    u_1 = \\mathcal{L}(u_0, r - y_0^{\\text{model}}),

so every size, label and weight is checked by the code that uses it. The law itself is
untouched (its copy is discarded). A solver that does not converge on the nominal trial
is no configuration error: it is left for the real trials to report.

:func:`ilc_opt.learning.runner.run_trials` runs it before its first trial, and
:func:`ilc_opt.problems.problem.check_problem` (the command line's check, before any file
is written) runs the same function; ``ilc-opt run`` runs it once, there, and tells
``run_trials`` so (``prechecked=True``).
"""

from __future__ import annotations

import copy
from collections.abc import Mapping

import numpy as np

from ..core.ltv import LTV
from ..core.model import Model
from ..core.plants import Measurement
from ..core.reference import Reference
from ..errors import IlcError, ProblemFileError, ShapeError, SolverError
from ..laws.base import LearningLaw
from .learn import linearize_trial

__all__ = ["check_first_update"]


def check_first_update(
    law: LearningLaw,
    reference: Reference,
    *,
    model: Model | None = None,
    ltv: LTV | None = None,
    u0: np.ndarray | None = None,
    x0: np.ndarray | None = None,
    model_exog: np.ndarray | Mapping[str, np.ndarray | float] | None = None,
    name: str = "",
) -> None:
    """Compute one update of a copy of ``law`` on the model's trial driven by ``u0``.

    Parameters
    ----------
    law, reference : the learning law and the reference of the run.
    model : the learning model; None for a model-free law (then the update starts from
        a zero output, and only when ``u0`` gives the input's size) or a fixed ``ltv``.
    ltv : a fixed linearisation used instead of linearising the model.
    u0 : the first trial's input ``(N, nu)`` (default zeros).
    x0 : the model's initial state (default zeros).
    model_exog : the model's known exogenous inputs (as for ``run_trials``).
    name : the problem's name, named first in the messages (empty: none).

    Raises
    ------
    ShapeError
        The exogenous inputs do not cover the reference's ``N`` samples.
    ProblemFileError
        The law fails on the model's own trial; the message has the cause.
    """
    where = f"problem {name!r}: " if name else ""
    N = reference.N
    if model is not None:
        u = np.zeros((N, model.nu)) if u0 is None else np.asarray(u0, dtype=float)
    elif u0 is not None and (ltv is not None or not law.needs_model):
        u = np.asarray(u0, dtype=float)
    else:
        return  # nothing to check it against without a model (or a first input)
    y = np.zeros((N, reference.ny))
    lin = ltv
    if model is not None:
        try:
            w = model.exog(model_exog, N)
        except IlcError as exc:
            raise ShapeError(f"{where}model_exog: {exc} (the reference has N = {N} samples)"
                             ) from None
        x0 = np.zeros(model.nx) if x0 is None else x0
        sim = model.simulate(x0, u, w=w)
        y = sim.y
        if law.needs_model and lin is None:
            meas = Measurement(y=sim.y, x=sim.x, signals=sim.signals)
            lin = linearize_trial(model, u, meas, x0, model_exog)
    try:
        trial_law = copy.deepcopy(law)
    except Exception:  # noqa: BLE001 - a law that cannot be copied is left to the trials
        return
    try:
        trial_law.update(u, reference.error(y), reference, lin)
    except SolverError:
        return
    except IlcError as exc:
        msg = str(exc).strip().replace("\n", "; ")
        raise ProblemFileError(f"{where}the learning law {law.name!r} fails on the model's "
                               f"own trial, before any trial runs: {msg}") from None
