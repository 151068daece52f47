"""Problems: everything needed to run a study, and loading them from problem files.

A problem file is a Python file (``problems/*.py``) defining ``build(**overrides)`` that
returns a :class:`Problem`, and optionally a module docstring whose first line is the
one-line description shown by ``ilc-opt list``. ``overrides`` are the ``--set key=value``
options of the command line; a problem declares the keys it accepts with their defaults
in ``Problem.settings`` (values given as strings are converted to the default's type).
Loading a file never touches ``sys.path``.
"""

from __future__ import annotations

import importlib.util
import re
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from types import ModuleType
from typing import Any

import numpy as np

from .errors import IlcError, ProblemFileError, ValueRangeError
from .laws.base import LearningLaw
from .model import Model
from .plants import Plant
from .reference import Reference
from .runner import TrialHistory, TrialRecord, run_trials

__all__ = ["Problem", "load_problem_module", "build_problem", "parse_settings",
           "apply_settings", "problem_description"]


@dataclass
class Problem:
    """A complete, runnable ILC study.

    Attributes
    ----------
    name : problem name (file stem).
    model : the learning model (closed loop when a controller is in it).
    plant : the plant that runs the trials.
    reference : targets and tracked entries.
    law : the learning law.
    trials : default number of trials.
    dt : sample time [s].
    x0 : model initial state; ``model_exog``: the model's known exogenous inputs.
    u0 : first-trial ILC input (default zeros).
    task : the compiled inspection task, if any (for metrics and plots).
    vehicle : the quadrotor model of the plant (rotor speeds), if any.
    output_filter : optional zero-phase smoothing of the measured outputs before learning.
    settings : the ``--set`` keys this problem accepts and the values used.
    description : one line for ``ilc-opt list``.

    Examples
    --------
    What a problem file's ``build(**overrides)`` returns, run directly:

    >>> import numpy as np
    >>> from ilc_opt import LinearModel, NormOptimal, Problem, Reference, SimulatedPlant
    >>> model = LinearModel([[1.0, 0.1], [0.0, 1.0]], [[0.005], [0.1]], [[1.0, 0.0]],
    ...                     dt=0.1)
    >>> problem = Problem(name="demo", model=model,
    ...                   plant=SimulatedPlant(model, x0=[0.0, 0.0]),
    ...                   reference=Reference.full(np.ones((40, 1))),
    ...                   law=NormOptimal(Q=1.0, R=1e-4), trials=4)
    >>> history = problem.run()
    >>> len(history), bool(np.all(np.diff(history.error_norms) < 0))
    (4, True)
    """

    name: str
    model: Model | None
    plant: Plant | Callable[[np.ndarray], object]
    reference: Reference
    law: LearningLaw
    trials: int = 10
    dt: float = 0.02
    x0: np.ndarray | None = None
    model_exog: Any = None
    u0: np.ndarray | None = None
    task: Any = None
    vehicle: Any = None
    settings: dict[str, Any] = field(default_factory=dict)
    description: str = ""
    output_filter: Callable[[np.ndarray], np.ndarray] | None = None

    def run(
        self,
        trials: int | None = None,
        *,
        history: TrialHistory | None = None,
        callback: Callable[[TrialRecord, TrialHistory], None] | None = None,
        divergence_factor: float = 1e3,
    ) -> TrialHistory:
        """Run the problem's trials (default ``self.trials``) with
        :func:`ilc_opt.runner.run_trials`; ``history`` resumes an unfinished run."""
        return run_trials(
            self.model, self.plant, self.reference, self.law,
            trials=self.trials if trials is None else trials, u0=self.u0, x0=self.x0,
            model_exog=self.model_exog, history=history, callback=callback,
            divergence_factor=divergence_factor, output_filter=self.output_filter,
        )


def _module_name(path: Path) -> str:
    return "ilc_opt_problem_" + re.sub(r"\W", "_", path.stem)


def load_problem_module(path: str | Path) -> ModuleType:
    """Import a problem file by path (no ``sys.path`` change) and check it has ``build``."""
    path = Path(path)
    if not path.is_file():
        raise ProblemFileError(f"problem file {str(path)!r} does not exist")
    spec = importlib.util.spec_from_file_location(_module_name(path), path)
    if spec is None or spec.loader is None:
        raise ProblemFileError(f"problem file {str(path)!r} cannot be imported")
    module = importlib.util.module_from_spec(spec)
    try:
        spec.loader.exec_module(module)
    except Exception as exc:  # user code: report the file and the error
        raise ProblemFileError(f"problem file {str(path)!r} failed to import: {exc!r}") from exc
    if not callable(getattr(module, "build", None)):
        raise ProblemFileError(f"problem file {str(path)!r} defines no build(**overrides)")
    return module


def problem_description(path: str | Path) -> str:
    """First line of the problem file's docstring (without importing dependencies)."""
    import ast

    try:
        doc = ast.get_docstring(ast.parse(Path(path).read_text()))
    except (OSError, SyntaxError) as exc:
        return f"(unreadable: {exc})"
    return (doc or "").strip().splitlines()[0] if doc else ""


def _convert(key: str, text: str, default: Any) -> Any:
    """Convert a ``--set`` string to the type of the default value."""
    try:
        if isinstance(default, bool):
            low = text.strip().lower()
            if low in ("1", "true", "yes", "on"):
                return True
            if low in ("0", "false", "no", "off"):
                return False
            raise ValueError(text)
        if isinstance(default, int):
            return int(text)
        if isinstance(default, float):
            val = float(text)
            if not np.isfinite(val):
                raise ValueError(text)
            return val
        if isinstance(default, tuple | list):
            return type(default)(float(v) for v in text.split(","))
    except ValueError:
        raise ValueRangeError(
            f"--set {key}={text}: expected {type(default).__name__} "
            f"(default {default!r})") from None
    return text


def parse_settings(pairs: list[str]) -> dict[str, str]:
    """``["k=v", ...]`` -> ``{k: v}`` (values stay strings until the problem converts)."""
    out = {}
    for item in pairs:
        if "=" not in item:
            raise ValueRangeError(f"--set {item!r}: expected key=value")
        k, v = item.split("=", 1)
        out[k.strip()] = v.strip()
    return out


def apply_settings(defaults: Mapping[str, Any], overrides: Mapping[str, Any]) -> dict[str, Any]:
    """Merge overrides into a problem's defaults; unknown keys and bad values raise."""
    unknown = sorted(set(overrides) - set(defaults))
    if unknown:
        raise ValueRangeError(f"unknown setting(s) {unknown}; known: {sorted(defaults)}")
    merged = dict(defaults)
    for key, val in overrides.items():
        merged[key] = _convert(key, val, defaults[key]) if isinstance(val, str) else val
    return merged


def build_problem(path: str | Path, **overrides: Any) -> Problem:
    """Load a problem file and call its ``build(**overrides)``."""
    module = load_problem_module(path)
    try:
        problem = module.build(**overrides)
    except IlcError:
        raise
    except Exception as exc:  # user code: name the file
        raise ProblemFileError(f"problem file {str(path)!r}: build() failed: {exc!r}") from exc
    if not isinstance(problem, Problem):
        raise ProblemFileError(
            f"problem file {str(path)!r}: build() returned {type(problem).__name__}, "
            "expected ilc_opt.Problem")
    if not problem.description:
        problem.description = problem_description(path)
    return problem
