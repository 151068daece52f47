"""ilc_opt: model-based iterative learning control with CasADi, Riccati sweeps and sparse QPs.

The public API, importable from the package root:

* models: :class:`Model`, :class:`LinearModel`, :class:`LTV` (trial linearisations)
* feedback in the loop: :func:`lqr_hover`, :class:`PID`, :class:`StateFeedback`,
  :func:`closed_loop`; output smoothing :class:`ZeroPhaseLowpass`,
  :class:`NoiseMatchedLowpass`
* references and learning laws: :class:`Reference`, :class:`NormOptimal`,
  :class:`ConstrainedNormOptimal`, :class:`Gradient`, :class:`Newton`, :class:`PType`, ...;
  the registry of laws by name :func:`make_law` / :data:`LAWS`
* constraints on the next trial: :class:`SignalBounds`, :class:`LinearRows`,
  :class:`InputRate`
* plants and trials: :class:`SimulatedPlant`, :class:`GustModel`, :func:`run_trials`
* problems and their domains: :class:`Problem`, :func:`build_problem`, :class:`Domain`,
  :class:`MetricSpec`, :func:`metric_registry`, :func:`trial_metrics`

Application domains live in :mod:`ilc_opt.domains` (the quadrotor inspection study:
:mod:`ilc_opt.domains.quadrotor`) and are imported from there.

The package is laid out by layer; a module imports modules of its own layer or of earlier
ones only (checked by ``tests/test_architecture.py``, which maps each package prefix to its
layer):

1. foundations at the root: :mod:`ilc_opt.errors` and the private helpers ``_validate``
   (argument checks), ``_vec`` (BLAS-free vector sums), ``_codegen`` (compiled C),
   ``_json`` (the one JSON converter: non-finite numbers are ``null``), ``_names``
   (identifiers from group names), ``_html`` (the tables of the notebook display) and
   ``_version``;
2. :mod:`ilc_opt.core` -- the modelling layer: models, linearisations, references, weights,
   feedback, filters, plants, constraints, plant-side saturation and the safeguards of a
   constrained update;
3. :mod:`ilc_opt.qp` -- constrained updates as sparse QPs;
4. :mod:`ilc_opt.laws` -- the learning laws and their registry;
5. :mod:`ilc_opt.estimation` -- fitting a model's parameters to measured trials;
6. :mod:`ilc_opt.learning` -- one learning step, the trial runner, repeatability and
   convergence analysis, the pandas and xarray views of a run (whose ``.plot()`` methods
   bind :mod:`ilc_opt.plots` when called, the one call-time binding of a higher layer);
7. :mod:`ilc_opt.problems` -- problems, problem files and the :class:`Domain` protocol with
   the metric registry, the time scale at which a task meets its limits, learning slow
   then speeding up;
8. :mod:`ilc_opt.io` -- the result store, the summary rows of a run and logged trials;
9. :mod:`ilc_opt.plots` -- the plots of a run, of its constraints and a result directory's
   standard set;
10. :mod:`ilc_opt.sweep` -- parameter sweeps and Monte Carlo runs;
11. :mod:`ilc_opt.commands` -- the ``ilc-opt`` command, its subcommands, the benchmark and
    the notebooks' helpers;
12. :mod:`ilc_opt.domains` -- application domains, on top of the generic layers; no generic
    module imports one (the benchmark loads the quadrotor study from its problem file).
"""

from importlib import import_module
from importlib.util import find_spec
from typing import Any

#: public name -> submodule; imported on first access (PEP 562), so ``import ilc_opt``
#: and ``ilc-opt --help`` do not pay for NumPy, SciPy and CasADi
_LAZY = {
    **dict.fromkeys(("ConstraintGroup", "InputRate", "LinearRows", "SignalBounds",
                     "group_violation"), "core.constraints"),
    **dict.fromkeys(("Domain", "MetricRegistry", "MetricSpec", "PlotContext"),
                    "problems.domain"),
    **dict.fromkeys(("ConstraintError", "IlcError", "InfeasibleError", "LabelError",
                     "ModelError", "ProblemFileError", "ShapeError", "SolverError",
                     "TaskError", "ValueRangeError"), "errors"),
    **dict.fromkeys(("PID", "StateFeedback", "closed_loop", "lqr_hover"), "core.feedback"),
    **dict.fromkeys(("ZeroPhaseLowpass", "NoiseMatchedLowpass"), "core.filters"),
    **dict.fromkeys(("LAWS", "ConstrainedNormOptimal", "DType", "Gradient", "LawUpdate",
                     "LearningLaw", "LiftedNormOptimal", "Newton", "NoLearning",
                     "NormOptimal", "PDType", "PIDType", "PType", "law_names", "make_law"),
                    "laws"),
    "LinearModel": "core.linear_model",
    **dict.fromkeys(("LTV", "Signal"), "core.ltv"),
    **dict.fromkeys(("metric_registry", "trial_metrics"), "io.metrics"),
    **dict.fromkeys(("Model", "Trajectory"), "core.model"),
    **dict.fromkeys(("GustModel", "Measurement", "SimulatedPlant"), "core.plants"),
    **dict.fromkeys(("Problem", "apply_settings", "build_problem", "horizon_samples"),
                    "problems.problem"),
    "Reference": "core.reference",
    **dict.fromkeys(("TrialHistory", "TrialRecord", "run_trials"), "learning.runner"),
}


def __getattr__(name: str) -> Any:
    mod = _LAZY.get(name)
    if mod is None:
        # a submodule (``ilc_opt.qp`` after a bare ``import ilc_opt``)
        if not name.startswith("_") and find_spec(f"{__name__}.{name}") is not None:
            return import_module(f".{name}", __name__)
        raise AttributeError(f"module 'ilc_opt' has no attribute {name!r}")
    value = getattr(import_module(f".{mod}", __name__), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted([*globals(), *_LAZY])


from ._version import __version__  # noqa: E402

__all__ = [
    # errors
    "ConstraintError", "IlcError", "InfeasibleError", "LabelError", "ModelError",
    "ProblemFileError", "ShapeError", "SolverError", "TaskError", "ValueRangeError",
    # models and feedback
    "Model", "Trajectory", "LinearModel", "LTV", "Signal", "PID", "StateFeedback",
    "closed_loop", "lqr_hover", "ZeroPhaseLowpass", "NoiseMatchedLowpass",
    # laws
    "LearningLaw", "LawUpdate", "NormOptimal", "LiftedNormOptimal", "ConstrainedNormOptimal",
    "Gradient", "Newton", "PType", "DType", "PDType", "PIDType", "NoLearning", "LAWS",
    "law_names", "make_law",
    # constraints
    "ConstraintGroup", "SignalBounds", "LinearRows", "InputRate", "group_violation",
    # plants, trials, problems
    "GustModel", "Measurement", "SimulatedPlant", "Reference",
    "TrialHistory", "TrialRecord", "run_trials", "Problem", "build_problem", "apply_settings",
    "horizon_samples",
    # domains and metrics
    "Domain", "MetricSpec", "MetricRegistry", "PlotContext", "metric_registry",
    "trial_metrics",
    "__version__",
]
