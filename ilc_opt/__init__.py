"""ilc_opt: model-based iterative learning control with CasADi, Riccati sweeps and OSQP.

The main objects, importable from the package root:

* models: :class:`Model`, :class:`LinearModel`, :func:`quadrotor`, :class:`QuadrotorParams`
* feedback in the loop: :func:`lqr_hover`, :class:`PID`, :func:`closed_loop`
* references and learning laws: :class:`Reference`, :class:`NormOptimal`, :class:`Gradient`,
  :class:`Newton`, :class:`PType`, :class:`DType`, ...
* plants and trials: :class:`SimulatedPlant`, :class:`GustModel`, :func:`run_trials`
* problems: :class:`Problem`
"""

import sys
from importlib import import_module
from importlib.util import find_spec
from types import ModuleType
from typing import Any

#: public name -> submodule; imported on first access (PEP 562), so ``import ilc_opt``
#: and ``ilc-opt --help`` do not pay for NumPy, SciPy and CasADi
_LAZY = {
    **dict.fromkeys(("ConstraintError", "DivergenceError", "IlcError", "InfeasibleError",
                     "LabelError", "ModelError", "ProblemFileError", "ShapeError",
                     "SolverError", "TaskError", "ValueRangeError"), "errors"),
    **dict.fromkeys(("PID", "StateFeedback", "closed_loop", "lqr_hover"), "feedback"),
    **dict.fromkeys(("DType", "Gradient", "LearningLaw", "LiftedNormOptimal", "Newton",
                     "NormOptimal", "PDType", "PIDType", "PType"), "laws"),
    "LinearModel": "linear_model",
    **dict.fromkeys(("LTV", "Signal"), "ltv"),
    **dict.fromkeys(("Model", "Trajectory"), "model"),
    **dict.fromkeys(("GustModel", "Measurement", "SimulatedPlant",
                     "thesis_disturbance_torque"), "plants"),
    "Problem": "problem",
    **dict.fromkeys(("QuadrotorParams", "quadrotor"), "quadrotor"),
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


class _Package(ModuleType):
    """Keeps a public name that is also a submodule's name (``quadrotor``) meaning the
    public object: the import system sets ``ilc_opt.quadrotor`` to the submodule when it
    is first imported, which would shadow the function."""

    def __setattr__(self, name: str, value: Any) -> None:
        if (isinstance(value, ModuleType) and _LAZY.get(name) == name
                and value.__name__ == f"{__name__}.{name}"):
            return
        super().__setattr__(name, value)


sys.modules[__name__].__class__ = _Package


__version__ = "0.1.0"

__all__ = [
    "ConstraintError", "DivergenceError", "IlcError", "InfeasibleError", "LabelError",
    "ModelError", "ProblemFileError", "ShapeError", "SolverError", "TaskError",
    "ValueRangeError", "PID", "StateFeedback", "closed_loop", "lqr_hover", "DType",
    "Gradient", "LearningLaw", "LiftedNormOptimal", "Newton", "NormOptimal", "PDType",
    "PIDType", "PType", "LinearModel", "LTV", "Signal", "Model", "Trajectory", "GustModel",
    "Measurement", "SimulatedPlant", "thesis_disturbance_torque", "Problem",
    "QuadrotorParams", "quadrotor", "Reference", "TrialHistory", "TrialRecord",
    "run_trials", "__version__",
]
