"""ilc_opt: model-based iterative learning control with CasADi, Riccati sweeps and OSQP.

The main objects, importable from the package root:

* models: :class:`Model`, :class:`LinearModel`, :func:`quadrotor`, :class:`QuadrotorParams`
* feedback in the loop: :func:`lqr_hover`, :class:`PID`, :func:`closed_loop`
* references and learning laws: :class:`Reference`, :class:`NormOptimal`, :class:`Gradient`,
  :class:`Newton`, :class:`PType`, :class:`DType`, ...
* plants and trials: :class:`SimulatedPlant`, :class:`GustModel`, :func:`run_trials`
* problems: :class:`Problem`
"""

from .errors import (
    ConstraintError,
    DivergenceError,
    IlcError,
    InfeasibleError,
    LabelError,
    ModelError,
    ProblemFileError,
    ShapeError,
    SolverError,
    TaskError,
    ValueRangeError,
)
from .feedback import PID, StateFeedback, closed_loop, lqr_hover
from .laws import (
    DType,
    Gradient,
    LearningLaw,
    LiftedNormOptimal,
    Newton,
    NormOptimal,
    PDType,
    PIDType,
    PType,
)
from .linear_model import LinearModel
from .ltv import LTV, Signal
from .model import Model, Trajectory
from .plants import GustModel, Measurement, SimulatedPlant, thesis_disturbance_torque
from .problem import Problem
from .quadrotor import QuadrotorParams, quadrotor
from .reference import Reference
from .runner import TrialHistory, TrialRecord, run_trials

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
