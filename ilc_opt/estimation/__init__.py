"""Parameter estimation: correct a model's parameters from the trials it is learning on.

:class:`EstimatedParameter` and :class:`Estimation` declare what may be estimated;
:func:`fit_trial` turns a plant's measurement into the data of a fit; :func:`fit_parameters`
fits by regularised Gauss-Newton / Levenberg-Marquardt with CasADi's exact sensitivities and
returns a :class:`ParameterFit` (estimates, standard deviations, what the data do not
identify and why); :func:`estimate_entry` and :func:`read_estimate` are its stored form (a
trial row's ``estimate``, a parameter file) and reading it back (``model_from``).
"""

from .fit import ParameterFit, Unidentified, fit_parameters
from .record import PARAMETERS_FORMAT, estimate_entry, read_estimate
from .residuals import FitTrial, ResidualModel, TrialResiduals, fit_trial
from .spec import ESTIMATE_MODES, EstimatedParameter, Estimation

__all__ = ["EstimatedParameter", "Estimation", "ESTIMATE_MODES", "FitTrial", "fit_trial",
           "ResidualModel", "TrialResiduals", "ParameterFit", "Unidentified", "fit_parameters",
           "estimate_entry", "read_estimate", "PARAMETERS_FORMAT"]
