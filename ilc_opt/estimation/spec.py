"""What a model may have estimated: parameters with bounds and a prior, and the fit settings.

A model's CasADi parameters ``p`` (``model.param_labels``) are physical data the learning
laws trust. :class:`EstimatedParameter` declares one of them as estimable: bounds
``[lower, upper]`` and a Gaussian prior ``N(prior, scale^2)`` (the prior defaults to the
model's nominal value). :class:`Estimation` collects the declared parameters with the
settings of the fit (:func:`ilc_opt.estimation.fit_parameters`): the shooting segment
length, the trials it uses and their forgetting factor, and the thresholds below which the
data are said not to identify a parameter.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from .._validate import check_positive, check_range
from ..errors import LabelError, ValueRangeError

__all__ = ["EstimatedParameter", "Estimation", "ESTIMATE_MODES"]

#: the values of a problem's ``estimate`` setting: fit the declared parameters, or not
ESTIMATE_MODES = ("params", "off")


@dataclass(frozen=True)
class EstimatedParameter:
    """One estimable model parameter.

    Parameters
    ----------
    label : the model's parameter label (``model.param_labels``).
    lower, upper : hard bounds; an estimate never leaves them.
    scale : standard deviation of the prior (> 0), in the parameter's unit; it also sets the
        parameter's scale in the fit, so give a physically sensible spread (e.g. 20 % of a
        mass).
    prior : prior mean; None: the model's nominal value.
    """

    label: str
    lower: float
    upper: float
    scale: float
    prior: float | None = None

    def __post_init__(self) -> None:
        for name in ("lower", "upper", "scale"):
            if not math.isfinite(float(getattr(self, name))):
                raise ValueRangeError(f"estimated parameter {self.label!r}: {name} must be "
                                      f"finite, got {getattr(self, name)}")
        if not self.lower < self.upper:
            raise ValueRangeError(f"estimated parameter {self.label!r}: lower={self.lower} "
                                  f"must be below upper={self.upper}")
        check_positive(f"estimated parameter {self.label!r}: scale", self.scale)
        if self.prior is not None and not self.lower <= self.prior <= self.upper:
            raise ValueRangeError(f"estimated parameter {self.label!r}: prior={self.prior} "
                                  f"outside [{self.lower}, {self.upper}]")


@dataclass(frozen=True)
class Estimation:
    """The parameters to estimate and how (see :func:`ilc_opt.estimation.fit_parameters`).

    Parameters
    ----------
    parameters : the estimable parameters, **in priority order**: when two of them cannot
        be told apart by the data (e.g. a thrust gain and the mass, which enter the motion
        only as a ratio), the later one is kept at its prior.
    segment : samples per shooting segment when the plant measures the states: each segment
        is simulated from the measured state at its start (1: one-step prediction error;
        larger: multiple shooting). Without measured states the whole trial is one segment
        from the model's initial state (output error).
    window : the last ``window`` trials enter the fit.
    forgetting : weight ``forgetting**age`` of a trial ``age`` trials before the last one
        (in (0, 1]; < 1 follows slow drift such as a draining battery).
    min_shrink : a parameter counts as identified when the data shrink its prior standard
        deviation at least by this factor (posterior std <= prior std / ``min_shrink``);
        the others are named and kept at their prior.
    max_condition : largest condition number of the data's information matrix (in prior
        scales) over the identified parameters; beyond it the lowest-priority parameter of
        the least-informed direction is kept at its prior.
    max_iterations : Levenberg-Marquardt iterations per fit.
    """

    parameters: Sequence[EstimatedParameter]
    segment: int = 1
    window: int = 2
    forgetting: float = 1.0
    min_shrink: float = 3.0
    max_condition: float = 1e8
    max_iterations: int = 30
    labels: tuple[str, ...] = field(init=False)

    def __post_init__(self) -> None:
        params = tuple(self.parameters)
        if not params:
            raise ValueRangeError("estimation: declare at least one parameter to estimate")
        for p in params:
            if not isinstance(p, EstimatedParameter):
                raise ValueRangeError(f"estimation: {p!r} is no EstimatedParameter")
        labels = tuple(p.label for p in params)
        dup = sorted({lab for lab in labels if labels.count(lab) > 1})
        if dup:
            raise ValueRangeError(f"estimation: parameter(s) {dup} declared twice")
        object.__setattr__(self, "parameters", params)
        object.__setattr__(self, "labels", labels)
        for name in ("segment", "window", "max_iterations"):
            value = getattr(self, name)
            if not isinstance(value, int) or value < 1:
                raise ValueRangeError(f"estimation: {name} must be an integer >= 1, got "
                                      f"{value!r}")
        check_range("estimation: forgetting", self.forgetting, 0.0, 1.0, open_hi=False)
        check_positive("estimation: min_shrink", self.min_shrink)
        check_positive("estimation: max_condition", self.max_condition)

    def check_model(self, param_labels: Sequence[str], nominal: Sequence[float] | np.ndarray
                    ) -> None:
        """Refuse parameters the model does not have and a nominal value outside its bounds."""
        for p in self.parameters:
            if p.label not in param_labels:
                raise LabelError(f"estimation: the model has no parameter {p.label!r}; "
                                 f"known: {list(param_labels)}")
            if p.prior is None:
                value = float(nominal[list(param_labels).index(p.label)])
                if not p.lower <= value <= p.upper:
                    raise ValueRangeError(f"estimated parameter {p.label!r}: the model's "
                                          f"value {value} is outside [{p.lower}, {p.upper}]")
