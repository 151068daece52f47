"""From logged trials to a corrected model: ``ilc-opt identify``.

:func:`identify_from_logs` reads each log as ``ilc-opt update`` does
(:func:`~ilc_opt.io.logs.update.flight_timing`, :func:`~ilc_opt.io.logs.update.read_trial`),
fits the parameters the problem declares (``Problem.estimation``) to all of them with
:func:`ilc_opt.estimation.fit_parameters` -- logged states when every state is in the
log (one-step residuals), else the outputs (output error from the problem's ``x0``) -- and
:func:`write_parameters` writes the estimates with their uncertainty as JSON, the file
``--set model_from=FILE`` starts a model from.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from ..._json import json_text
from ...errors import ValueRangeError
from ...estimation import (
    PARAMETERS_FORMAT,
    FitTrial,
    ParameterFit,
    estimate_entry,
    fit_parameters,
    fit_trial,
)
from .._atomic import atomic_write_text
from .reading import LogReading
from .update import flight_timing, read_trial

__all__ = ["identify_from_logs", "write_parameters"]


def identify_from_logs(problem: Any, logs: Sequence[str | Path],
                       reading: LogReading | None = None) -> ParameterFit:
    """Fit ``problem.estimation``'s parameters to the logged trials ``logs`` (oldest
    first; all of them are used, whatever the estimation's ``window``).

    ``reading`` says how to read every log (:class:`~ilc_opt.io.logs.reading.LogReading`,
    as ``ilc-opt update`` reads its log; default: everything from the log).

    Raises
    ------
    ValueRangeError
        If the problem declares no estimation or has no model, or no log is given.
    """
    est = getattr(problem, "estimation", None)
    model = problem.model
    if model is None or est is None:
        raise ValueRangeError(f"identify: problem {problem.name!r} declares no parameters to "
                              "estimate (Problem.estimation; the quadrotor problems: "
                              "--set estimate=params)")
    if not logs:
        raise ValueRangeError("identify: give at least one --trial LOG")
    reading = reading or LogReading()
    x0 = problem.x0 if problem.x0 is not None else np.zeros(model.nx)
    fits: list[FitTrial] = []
    for log in logs:
        timing = flight_timing(log, reading)
        trial = read_trial(log, problem, replace(reading, start=timing.start,
                                                 applied=timing.applied))
        # x_0..x_{N-1} only: a log's x_N is held from x_{N-1}, which no dynamics produce
        x = None if trial.x is None else trial.x[:trial.N]
        fits.append(fit_trial(model, trial.u, trial.y, x0=x0,
                              w=model.exog(problem.model_exog, trial.N), x=x))
    return fit_parameters(model, fits, replace(est, window=len(fits)))


def write_parameters(path: str | Path, fit: ParameterFit, *, problem: str,
                     sources: Sequence[str | Path]) -> Path:
    """Write a parameter file (:mod:`ilc_opt.estimation.record`): ``format``, ``problem``,
    ``sources`` (the logs) and the fit's ``estimate`` entry."""
    out = Path(path)
    body = {"format": PARAMETERS_FORMAT, "problem": problem,
            "sources": [str(s) for s in sources], "estimate": estimate_entry(fit)}
    atomic_write_text(out, json_text(body, indent=1) + "\n")
    return out
