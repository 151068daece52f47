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

Layers (a module imports modules of its own layer or of earlier ones only; checked by
``tests/test_architecture.py``):

1. foundations: ``errors``, ``_validate``, ``_vec``, ``_atomic``, ``_lock``, ``_manifest``,
   ``_codegen``, ``sizing``, ``weights``, ``integrators``;
2. the mathematical core: ``model``, ``ltv``, ``linear_model``, ``reference``,
   ``feedback``, ``filters``, ``constraints``, ``plants``, ``analysis``, ``safety``,
   ``qp``, ``laws``;
3. trials and problems: ``learn`` (one learning step), ``runner``, ``domain`` (the metric
   registry and the :class:`Domain` protocol), ``problem``, ``results``, ``metrics``,
   ``logs`` (logged trials and ``ilc-opt update``), ``plots``, ``constraint_plots``,
   ``report``;
4. commands: ``sweep``, ``sweep_cli``, ``cli``, ``cli_update``, ``notebook``, ``bench``;
5. domains (``domains.quadrotor``) on top of 1-3; no module above imports one (the
   benchmark loads the quadrotor study from its problem file).
"""

from importlib import import_module
from importlib.util import find_spec
from typing import Any

#: public name -> submodule; imported on first access (PEP 562), so ``import ilc_opt``
#: and ``ilc-opt --help`` do not pay for NumPy, SciPy and CasADi
_LAZY = {
    **dict.fromkeys(("ConstraintGroup", "InputRate", "LinearRows", "SignalBounds",
                     "group_violation"), "constraints"),
    **dict.fromkeys(("Domain", "MetricRegistry", "MetricSpec", "PlotContext"), "domain"),
    **dict.fromkeys(("ConstraintError", "IlcError", "InfeasibleError", "LabelError",
                     "ModelError", "ProblemFileError", "ShapeError", "SolverError",
                     "TaskError", "ValueRangeError"), "errors"),
    **dict.fromkeys(("PID", "StateFeedback", "closed_loop", "lqr_hover"), "feedback"),
    **dict.fromkeys(("ZeroPhaseLowpass", "NoiseMatchedLowpass"), "filters"),
    **dict.fromkeys(("LAWS", "ConstrainedNormOptimal", "DType", "Gradient", "LawUpdate",
                     "LearningLaw", "LiftedNormOptimal", "Newton", "NoLearning",
                     "NormOptimal", "PDType", "PIDType", "PType", "law_names", "make_law"),
                    "laws"),
    "LinearModel": "linear_model",
    **dict.fromkeys(("LTV", "Signal"), "ltv"),
    **dict.fromkeys(("metric_registry", "trial_metrics"), "metrics"),
    **dict.fromkeys(("Model", "Trajectory"), "model"),
    **dict.fromkeys(("GustModel", "Measurement", "SimulatedPlant"), "plants"),
    **dict.fromkeys(("Problem", "apply_settings", "build_problem", "horizon_samples"),
                    "problem"),
    "Reference": "reference",
    **dict.fromkeys(("TrialHistory", "TrialRecord", "run_trials"), "runner"),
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
