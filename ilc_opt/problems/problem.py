"""Problems: everything needed to run a study, and loading them from problem files.

A problem file is a Python file (``problems/*.py``) defining ``build(**overrides)`` that
returns a :class:`Problem`, and optionally a module docstring whose first line is the
one-line description shown by ``ilc-opt list``. ``overrides`` are the ``--set key=value``
options of the command line; a problem declares the keys it accepts with their defaults
in ``Problem.settings`` (values given as strings are converted to the default's type).
A problem file may import modules that sit beside it (``import my_task``) at its top
level: its directory is on ``sys.path`` only while the file is imported, and the sibling
modules it imported are dropped from ``sys.modules`` afterwards (the problem module keeps
them), so two problem directories with same-named helpers do not see each other's.

Settings are checked by name before anything runs (:data:`SETTING_RULES`): noise levels,
standard deviations, weights, filter frequencies and seeds (``*noise*``, ``*sigma*``,
``*std*``, ``q_*``/``r_*``, ``*_hz``, ``seed``) must be >= 0; sample times, durations,
time constants and trial counts (``dt``, ``T``, ``trials``, ``*tau``) must be > 0. A
problem file is Python code run with the user's rights: load only files you trust. The
format, with a complete example, is described in ``docs/problem_files.md``.
"""

from __future__ import annotations

import importlib.util
import re
import sys
import warnings
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from types import ModuleType
from typing import Any

import numpy as np

from .._html import html_fields
from .._validate import check_range
from ..core.constraints import ConstraintGroup
from ..core.model import Model
from ..core.plants import Plant
from ..core.reference import Reference
from ..core.saturation import Saturation
from ..errors import IlcError, IlcWarning, ProblemFileError, ShapeError, ValueRangeError
from ..estimation import Estimation
from ..laws.base import LawUpdate, LearningLaw
from ..learning.learn import check_measured_signals
from ..learning.precheck import check_first_update
from ..learning.runner import TrialHistory, TrialRecord, run_trials
from .domain import Domain

__all__ = ["Problem", "Exog", "horizon_samples", "resolve_problem", "load_problem_module",
           "build_problem", "parse_settings", "apply_settings", "problem_description",
           "SETTING_RULES", "MODEL_FROM", "PRELEARN", "check_setting", "check_problem"]


#: the exogenous inputs a model is given: an ``(N, nw)`` array or ``{label: (N,) or scalar}``
Exog = np.ndarray | Mapping[str, np.ndarray | float]

#: (name pattern, lower bound, strict) checks of numeric settings by their name
SETTING_RULES: tuple[tuple[re.Pattern[str], float, bool], ...] = (
    (re.compile(r"noise|sigma|std|(^|_)seed$|_hz$|^[qrQR](_|$)"), 0.0, False),
    (re.compile(r"^(dt|T|trials)$|tau$"), 0.0, True),
)


@dataclass
class Problem:
    """A complete, runnable ILC study.

    Attributes
    ----------
    name : problem name (file stem).
    model : the learning model (closed loop when a controller is in it); None for a
        model-free study (then ``dt`` must be given).
    plant : the plant that runs the trials.
    reference : targets and tracked entries.
    law : the learning law.
    trials : default number of trials.
    dt : sample time [s]. The model's: it may be omitted when there is a model, and a
        value that differs from ``model.dt`` is refused, as is an output filter, a law or
        a domain built for another sample time.
    x0 : model initial state; ``model_exog``: the model's known exogenous inputs.
    u0 : first-trial ILC input (default zeros).
    constraints : the constraint groups a trial is judged against (one violation metric
        each, see :func:`ilc_opt.io.metrics.metric_registry`); default: the law's.
    domain : the application's metrics and plots (:class:`ilc_opt.problems.domain.Domain`), if any.
    output_filter : optional zero-phase smoothing of the measured outputs before learning.
    trial_gain : gain ``beta`` in (0, 1] of the cross-trial estimate of the repeating error
        the law learns from (:func:`ilc_opt.learning.learn.repeating_error`); 1: the measured error.
    trial_gain_decay : the gain after trial ``j`` is ``max(trial_gain, 1 / (j + 1))``
        (:func:`ilc_opt.learning.learn.trial_gain_at`): the mean of the trials so far, until
        it falls to ``trial_gain``.
    constraint_filter : smoothing of the measured outputs that constraint rows are predicted
        from (default: the output filter's result).
    estimation : model parameters to fit after every trial (:mod:`ilc_opt.estimation`);
        None: the model is trusted as given.
    saturation : the plant-side series (``Measurement.extras``) that show limits the plant
        enforces itself, each belonging to a constraint group
        (:class:`~ilc_opt.core.saturation.Saturation`).
    units : unit of each signal label (state, input, output, auxiliary signal), e.g.
        ``{"q": "m", "f": "N"}``; they label plots, CSV headers and reports. Added to (and
        overriding) the domain's ``units``; see :meth:`signal_units`.
    settings : the ``--set`` keys this problem accepts and the values used.
    description : one line for ``ilc-opt list``.

    Raises
    ------
    ValueRangeError
        If ``dt`` is missing (no model) or disagrees with the model, the output filter,
        the law, the domain or the plant's model (whose input and output labels must be
        the model's), or the domain lacks a member of the protocol.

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
    dt: float | None = None
    x0: np.ndarray | None = None
    model_exog: Exog | None = None
    u0: np.ndarray | None = None
    constraints: Sequence[ConstraintGroup] | None = None
    domain: Domain | None = None
    settings: dict[str, Any] = field(default_factory=dict)
    description: str = ""
    output_filter: Callable[[np.ndarray], np.ndarray] | None = None
    units: Mapping[str, str] = field(default_factory=dict)
    trial_gain: float = 1.0
    trial_gain_decay: bool = False
    constraint_filter: Callable[[np.ndarray], np.ndarray] | None = None
    estimation: Estimation | None = None
    saturation: Sequence[Saturation] = ()

    def __post_init__(self) -> None:
        check_range(f"problem {self.name!r}: trial_gain", self.trial_gain, 0.0, 1.0,
                    open_hi=False)
        if self.domain is not None and not isinstance(self.domain, Domain):
            missing = [a for a in ("metrics", "units", "plot_files", "dt", "measure",
                                   "draw_plots") if not hasattr(self.domain, a)]
            raise ValueRangeError(f"problem {self.name!r}: domain {type(self.domain).__name__} "
                                  f"lacks {missing} (see ilc_opt.problems.domain.Domain)")
        if self.model is not None:
            if self.dt is not None and not _same_dt(self.dt, self.model.dt):
                raise ValueRangeError(
                    f"problem {self.name!r}: dt={self.dt} differs from the model's "
                    f"dt={self.model.dt}")
            self.dt = float(self.model.dt)
        elif self.dt is None:
            raise ValueRangeError(
                f"problem {self.name!r}: dt is required when there is no model")
        for what, other in (("output filter", self.output_filter),
                            ("constraint filter", self.constraint_filter), ("law", self.law),
                            ("domain", self.domain)):
            odt = getattr(other, "dt", None)
            if odt is not None and not _same_dt(odt, self.dt):
                raise ValueRangeError(
                    f"problem {self.name!r}: the {what} is built for dt={odt}, "
                    f"the model has dt={self.dt}")
        if self.estimation is not None:
            if self.model is None:
                raise ValueRangeError(f"problem {self.name!r}: estimation needs a model")
            self.estimation.check_model(self.model.param_labels, self.model.params())
        self._check_plant()
        if self.constraints is None:
            self.constraints = list(getattr(self.law, "constraints", None) or [])
        else:
            self.constraints = list(self.constraints)
        names = [g.name for g in self.constraints]
        for sat in self.saturation:
            if sat.group not in names:
                raise ValueRangeError(f"problem {self.name!r}: saturation of group "
                                      f"{sat.group!r}: no such constraint group {names}")
        # a plant that declares what it measures must report every signal the law's
        # constraint groups are predicted from (the others are checked on their first trial)
        check_measured_signals(self.model, getattr(self.law, "constraints", ()),
                               plant=self.plant if isinstance(self.plant, Plant) else None)

    def _check_plant(self) -> None:
        """A plant that simulates a model (``plant.model``) is checked like the filters and
        the law: its sample time must be the problem's and its input and output labels the
        learning model's (it is driven by the model's inputs and measured in its outputs)."""
        plant_model = getattr(self.plant, "model", None)
        if plant_model is None or self.model is None or self.dt is None:
            return
        pdt = getattr(plant_model, "dt", None)
        if pdt is not None and not _same_dt(pdt, self.dt):
            raise ValueRangeError(
                f"problem {self.name!r}: the plant is built for dt={pdt}, the model has "
                f"dt={self.dt}")
        for kind in ("input_labels", "output_labels"):
            theirs = tuple(getattr(plant_model, kind, None) or ())
            ours = tuple(getattr(self.model, kind))
            if theirs and theirs != ours:
                raise ValueRangeError(
                    f"problem {self.name!r}: the plant's {kind.replace('_', ' ')} "
                    f"{list(theirs)} differ from the model's {list(ours)}")

    def signal_units(self) -> dict[str, str]:
        """Unit of every label the problem declares one for: the domain's ``units``, then
        the problem's own ``units`` (which win)."""
        out = dict(getattr(self.domain, "units", None) or {})
        out.update({str(k): str(v) for k, v in dict(self.units).items()})
        return out

    def missing_units(self) -> list[str]:
        """The model's state, input, output and signal labels without a declared unit."""
        m = self.model
        if m is None:
            return []
        known = self.signal_units()
        labels = dict.fromkeys((*m.state_labels, *m.input_labels, *m.output_labels,
                                *m.signal_labels))
        return [lab for lab in labels if lab not in known]

    def __repr__(self) -> str:
        """Name, model sizes, horizon, law, constraint groups, trials and domain."""
        m = self.model
        parts = [repr(self.name)]
        if m is not None:
            parts.append(f"model {m.name!r} nx={m.nx} nu={m.nu} ny={m.ny}")
        parts.append(f"N={self.reference.N}, dt={self.dt:g}")
        parts.append(f"law {self.law.name!r}")
        groups = [g.name for g in self.constraints or ()]
        if groups:
            parts.append(f"{len(groups)} group(s) [{', '.join(groups)}]")
        parts.append(f"{self.trials} trials")
        if self.domain is not None:
            parts.append(f"domain {type(self.domain).__name__}")
        if self.output_filter is not None:
            parts.append(f"filter {type(self.output_filter).__name__}")
        return f"Problem({', '.join(parts)})"

    def _repr_html_(self) -> str:
        """A table of the problem's parts under its name: model, horizon, law, constraint
        groups (with their units), trials, domain and filter (notebook display)."""
        m = self.model
        fields: dict[str, Any] = {}
        if m is not None:
            fields["model"] = f"{m.name} (nx={m.nx}, nu={m.nu}, ny={m.ny})"
        fields["horizon"] = f"N={self.reference.N}, dt={self.dt:g} s"
        fields["law"] = self.law.name
        for g in self.constraints or ():
            fields[f"group {g.name}"] = f"{type(g).__name__}" + (f" [{g.unit}]" if g.unit
                                                                 else "")
        fields["trials"] = self.trials
        if self.domain is not None:
            fields["domain"] = type(self.domain).__name__
        if self.output_filter is not None:
            fields["output filter"] = type(self.output_filter).__name__
        return html_fields(fields, f"Problem {self.name!r}")

    def run(
        self,
        trials: int | None = None,
        *,
        history: TrialHistory | None = None,
        callback: Callable[[TrialRecord, TrialHistory], None] | None = None,
        divergence_factor: float = 1e3,
        resolved: LawUpdate | None = None,
        prechecked: bool = False,
    ) -> TrialHistory:
        """Run the problem's trials (default ``self.trials``) with
        :func:`ilc_opt.learning.runner.run_trials` after :func:`check_problem`.

        ``history`` continues an earlier run; ``resolved``, the update of its last trial
        solved again (``self.law.set_constraint(...)``, then ``self.law.resolve()``),
        replaces that trial's update, so the next trial flies its ``u_next``
        (:mod:`ilc_opt.learning.resolved`). Before the first trial a copy of the law computes
        one update on the model's own trial, as ``ilc-opt run`` does, so a constraint on an
        unknown label or exogenous inputs of another length than the reference raise
        here instead of failing trial 0 on the plant. A learned input that collapses at
        the end of the trial is warned about once, after the last trial
        (:meth:`input_tail_warning`, an :class:`~ilc_opt.errors.IlcWarning`).
        ``prechecked``: that update has been checked already (``check_problem(...,
        dry_update=True)``, as ``ilc-opt run`` does before it writes anything), so
        :func:`~ilc_opt.learning.runner.run_trials` does not compute it again."""
        check_problem(self, trials)
        history = run_trials(
            self.model, self.plant, self.reference, self.law,
            trials=self.trials if trials is None else trials, u0=self.u0, x0=self.x0,
            model_exog=self.model_exog, history=history, callback=callback,
            divergence_factor=divergence_factor, output_filter=self.output_filter,
            trial_gain=self.trial_gain, trial_gain_decay=self.trial_gain_decay,
            constraint_filter=self.constraint_filter,
            estimation=self.estimation, saturation=self.saturation, resolved=resolved,
            prechecked=prechecked,
        )
        note = self.input_tail_warning(history)
        if note:
            warnings.warn(note, IlcWarning, stacklevel=2)
        return history

    def input_tail_warning(self, history: TrialHistory) -> str:
        """The warning of a learned input that collapses at the end of the trial, where it
        no longer acts on the tracked outputs, with the remedy; "" when none does
        (:mod:`ilc_opt.learning.tail`). Judged on the last trial's learned input (its
        ``u_next``) along the model linearised on that trial; "" without a model."""
        from ..core.plants import Measurement
        from ..learning.learn import linearize_trial
        from ..learning.tail import collapsed_inputs, tail_warning

        model = self.model
        if model is None or not history.records:
            return ""
        last = history.records[-1]
        u = last.u if last.u_next is None else last.u_next
        x0 = np.zeros(model.nx) if self.x0 is None else self.x0
        try:
            ltv = linearize_trial(model, last.u, Measurement(y=last.y, x=last.x), x0,
                                  self.model_exog)
        except IlcError:
            return ""
        tails = collapsed_inputs(ltv, self.reference.mask, u, labels=model.input_labels)
        return tail_warning(tails, self.signal_units())


def horizon_samples(T: float, dt: float) -> int:
    """The number of samples ``N = T / dt`` of a trial of duration ``T`` [s].

    Raises
    ------
    ValueRangeError
        ``T`` is not a whole multiple of ``dt`` (within 1e-9 of a sample), so the trial
        would silently be shorter or longer than ``T``, or shorter than one sample.
    """
    check_range("dt", dt, 0.0, np.inf)
    check_range("T", T, 0.0, np.inf)
    N = int(round(T / dt))
    if N < 1 or abs(N * dt - T) > 1e-9 * dt * max(N, 1):
        raise ValueRangeError(f"T={T:g} s is not a whole number of samples of dt={dt:g} s "
                              f"(T / dt = {T / dt:g}); choose T = k dt, k >= 1")
    return N


def _same_dt(a: float, b: float) -> bool:
    return abs(float(a) - float(b)) <= 1e-12 * max(1.0, abs(float(b)))


def _module_name(path: Path) -> str:
    return "ilc_opt_problem_" + re.sub(r"\W", "_", path.stem)


def load_problem_module(path: str | Path) -> ModuleType:
    """Import a problem file by path and check it has ``build``; modules beside it are
    importable while it loads (see the module docstring), no ``sys.path`` change remains."""
    path = Path(path)
    if not path.is_file():
        raise ProblemFileError(f"problem file {str(path)!r} does not exist")
    spec = importlib.util.spec_from_file_location(_module_name(path), path)
    if spec is None or spec.loader is None:
        raise ProblemFileError(f"problem file {str(path)!r} cannot be imported")
    module = importlib.util.module_from_spec(spec)
    # registered under its own name while it runs, as an import would (dataclasses and
    # pickling look the module up there); replaced by a later load of the same file
    sys.modules[spec.name] = module
    folder = str(path.resolve().parent)
    before = set(sys.modules)
    sys.path.insert(0, folder)
    try:
        spec.loader.exec_module(module)
    except KeyboardInterrupt:
        sys.modules.pop(spec.name, None)
        raise
    except BaseException as exc:  # user code (also sys.exit()): report the file and the error
        sys.modules.pop(spec.name, None)
        raise ProblemFileError(f"problem file {str(path)!r} failed to import: {exc!r}") from exc
    finally:
        sys.path.remove(folder)
        for name in set(sys.modules) - before:  # siblings only: new top-level packages
            origin = getattr(sys.modules[name], "__file__", None) or ""
            if (name.partition(".")[0] not in before and origin
                    and Path(origin).resolve().is_relative_to(folder)):
                del sys.modules[name]
    if not callable(getattr(module, "build", None)):
        raise ProblemFileError(f"problem file {str(path)!r} defines no build(**overrides)")
    return module


def problem_description(path: str | Path) -> str:
    """First line of the problem file's docstring (without importing dependencies).

    The file is read as Python reads it: UTF-8 unless a PEP 263 coding line says otherwise;
    a file that does not decode, or does not parse, is described as unreadable with the
    reason."""
    import ast

    try:
        doc = ast.get_docstring(ast.parse(Path(path).read_bytes()))
    except (OSError, SyntaxError, ValueError) as exc:  # ValueError: e.g. a NUL byte
        return f"(unreadable: {exc})"
    return (doc or "").strip().splitlines()[0] if doc else ""


def _shown(text: str, limit: int = 60) -> str:
    """``text`` for a one-line message: cut after ``limit`` characters, saying how long."""
    return text if len(text) <= limit else f"{text[:limit]}... ({len(text)} characters)"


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
            f"--set {key}={_shown(text)}: expected {type(default).__name__} "
            f"(default {default!r})") from None
    return text


def check_setting(key: str, value: Any, *, source: str = "--set", text: str | None = None
                  ) -> Any:
    """Check ``value`` of setting ``key`` against :data:`SETTING_RULES`; return it.

    Raises
    ------
    ValueRangeError
        A numeric value (or entry of a sequence) below the bound of its name; the
        message names ``source`` (``--set``, or where recorded settings came from), the
        key and the bound.
    """
    for pattern, bound, strict in SETTING_RULES:
        if not pattern.search(key):
            continue
        values = value if isinstance(value, tuple | list) else [value]
        for v in values:
            if isinstance(v, bool) or not isinstance(v, int | float | np.integer | np.floating):
                continue
            if not np.isfinite(v) or v < bound or (strict and v == bound):
                rel = ">" if strict else ">="
                shown = _shown(repr(value) if text is None else text)
                raise ValueRangeError(
                    f"{source} {key}={shown}: must be finite and {rel} {bound:g}")
    return value


def check_problem(problem: Problem, trials: int | None = None, *,
                  dry_update: bool = False) -> None:
    """Check a problem before its first trial runs (on hardware: before a flight).

    The reference, ``u0`` and ``x0`` must fit the model, and the memory the run will need
    (:func:`ilc_opt.core.sizing.estimate_run_memory` from N, the model sizes, the law and the
    number of trials) must fit the memory available. With ``dry_update`` a copy of the
    law also computes one update on the model's own trial driven by ``u0`` (no plant), so
    weights, constraint groups and labels are checked by the code that uses them; a
    solver that does not converge there is left for the real trials to report.

    Raises
    ------
    ShapeError
        A size does not match; the message names the item.
    ValueRangeError
        The memory estimate exceeds the available memory; the message gives both.
    ProblemFileError
        The dry update failed on the problem's configuration; the message has the cause.
    """
    from .._validate import as_array
    from ..core.sizing import check_memory, estimate_run_memory
    from ..laws.norm_optimal import LiftedNormOptimal

    trials = problem.trials if trials is None else int(trials)
    ref, model = problem.reference, problem.model
    ref.check_trackable(f"problem {problem.name!r}: reference")
    N, ny = ref.N, ref.ny
    nx, nu, ns = 0, 0, 0
    if model is not None:
        nx, nu, ns = model.nx, model.nu, len(getattr(model, "signal_labels", ()))
        if model.ny != ny:
            raise ShapeError(f"problem {problem.name!r}: reference has {ny} outputs, the "
                             f"model {model.ny}")
        if problem.x0 is not None:
            as_array("x0", problem.x0, (nx,))
        if problem.u0 is not None:
            as_array("u0", problem.u0, (N, nu))
    elif problem.u0 is not None:
        nu = as_array("u0", problem.u0, (N, None)).shape[1]
    check_memory(
        estimate_run_memory(N, nx, nu, ny, ns, trials,
                            lifted=isinstance(problem.law, LiftedNormOptimal)),
        f"problem {problem.name!r} (N = {N}, nx = {nx}, nu = {nu}, ny = {ny}, "
        f"{trials} trial(s))")
    if dry_update:
        check_first_update(problem.law, ref, model=model, u0=problem.u0, x0=problem.x0,
                           model_exog=problem.model_exog, name=problem.name)


def parse_settings(pairs: list[str]) -> dict[str, str]:
    """``["k=v", ...]`` -> ``{k: v}`` (values stay strings until the problem converts)."""
    out = {}
    for item in pairs:
        if "=" not in item:
            raise ValueRangeError(f"--set {_shown(item)!r}: expected key=value")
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
        check_setting(key, merged[key], source="--set" if isinstance(val, str) else "setting",
                      text=val if isinstance(val, str) else None)
    return merged


#: the setting every problem accepts: start the model from an earlier run's estimate
MODEL_FROM = "model_from"
#: the setting every problem with a model accepts: learn the first input on the model
PRELEARN = "prelearn"


def build_problem(path: str | Path, **overrides: Any) -> Problem:
    """Load a problem file and call its ``build(**overrides)``.

    ``model_from=DIR`` (accepted by every problem) starts the model from the parameters
    estimated in the last trial of the run in result directory ``DIR``, or from a
    parameter file of ``ilc-opt identify`` (:func:`ilc_opt.estimation.read_estimate`):
    ``problem.model`` becomes ``model.with_params(...)``, so the learner (and the prior of
    any further estimation) starts from the corrected model; the plant is untouched.
    ``prelearn=K`` (K > 0) then learns the first trial's input on the model itself: ``K``
    trials of the problem's law with the model as the plant (noise-free, from ``u0``), the
    last computed input becoming ``problem.u0`` -- a model-based feed-forward, as good as
    the model is.
    """
    model_from = overrides.pop(MODEL_FROM, None)
    prelearn = overrides.pop(PRELEARN, 0)
    module = load_problem_module(path)
    try:
        problem = module.build(**overrides)
    except KeyboardInterrupt:
        raise
    except IlcError as exc:  # kept as it is (its type), naming the file it came from
        if str(path) not in str(exc):
            exc.args = (f"problem file {str(path)!r}: {exc}", *exc.args[1:])
        raise
    except BaseException as exc:  # user code (also sys.exit()): name the file
        raise ProblemFileError(f"problem file {str(path)!r}: build() failed: {exc!r}") from exc
    if not isinstance(problem, Problem):
        raise ProblemFileError(
            f"problem file {str(path)!r}: build() returned {type(problem).__name__}, "
            "expected ilc_opt.Problem")
    if not problem.description:
        problem.description = problem_description(path)
    if model_from is not None:
        _start_from_estimate(problem, Path(str(model_from)))
    trials = _convert(PRELEARN, str(prelearn), 0) if isinstance(prelearn, str) else prelearn
    if not isinstance(trials, int) or trials < 0:
        raise ValueRangeError(f"--set {PRELEARN}={prelearn}: expected a trial count >= 0")
    if trials:
        _prelearn(problem, trials)
    return problem


def _prelearn(problem: Problem, trials: int) -> None:
    from ..core.plants import SimulatedPlant

    model = problem.model
    if model is None:
        raise ValueRangeError(f"{PRELEARN}: problem {problem.name!r} has no model")
    x0 = problem.x0 if problem.x0 is not None else np.zeros(model.nx)
    twin = SimulatedPlant(model, x0=x0, exog=problem.model_exog)
    history = run_trials(model, twin, problem.reference, problem.law, trials=trials,
                         u0=problem.u0, x0=x0, model_exog=problem.model_exog)
    last = history.records[-1] if history.records else None
    if last is None or last.u_next is None:
        raise ValueRangeError(f"{PRELEARN}={trials}: learning on the model stopped: "
                              f"{history.message}")
    problem.u0 = last.u_next
    problem.settings[PRELEARN] = trials


def _start_from_estimate(problem: Problem, source: Path) -> None:
    from ..estimation import read_estimate

    if problem.model is None:
        raise ValueRangeError(f"{MODEL_FROM}: problem {problem.name!r} has no model")
    try:
        values = read_estimate(source)
    except IlcError as exc:
        raise ValueRangeError(f"{MODEL_FROM}={source}: {exc}") from None
    if not values:
        raise ValueRangeError(f"{MODEL_FROM}={source}: the run holds no parameter "
                              "estimate (run it with estimation on)")
    unknown = sorted(set(values) - set(problem.model.param_labels))
    if unknown:
        raise ValueRangeError(f"{MODEL_FROM}={source}: parameters {unknown} are not the "
                              f"model's {list(problem.model.param_labels)}")
    problem.model = problem.model.with_params(values)
    problem.settings[MODEL_FROM] = str(source)


def resolve_problem(name: str) -> Path:
    """A problem file path from a path or a bare name in ``./problems``."""
    path = Path(name)
    if path.is_file():
        return path
    for cand in (Path("problems") / name, Path("problems") / f"{name}.py"):
        if cand.is_file():
            return cand
    raise IlcError(f"problem {name!r} not found (no such file, nor problems/{name}.py)")
