"""The extension point of problem domains, and the one registry of per-trial metrics.

The generic core (model -> linearisation -> law -> plant -> results, summaries, plots, the
command line and sweeps) knows no application. What a study measures on each trial is
declared once, as :class:`MetricSpec` entries (name, label, unit, which direction is worse,
whether the progress line shows it) collected in a :class:`MetricRegistry`; every summary,
progress line, result plot and sweep report reads names, labels and units from it, and the
registry is stored with the results (``summary.json``, ``sweep.json``) so a result directory
is labelled without the problem file.

A problem's registry (:func:`ilc_opt.io.metrics.metric_registry`) is

* the core metrics :data:`CORE_METRICS` (error norm, point-to-point error, update time),
* one violation metric per constraint group of the problem (:func:`violation_metric`),
  named ``violation_<group>`` and measured in the group's ``unit``,
* the metrics of the problem's :class:`Domain`, if it has one.

A *domain* is any object with the attributes of the :class:`Domain` protocol: the metrics
it declares, :meth:`Domain.measure` that evaluates them on a finished trial, the sample
time it was built for, and the plots it adds to a result directory. A problem file passes
one as ``Problem(domain=...)``; the quadrotor inspection study
(:mod:`ilc_opt.domains.quadrotor`) is one such domain, and a problem needs none.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal, Protocol, runtime_checkable

from .._names import active_name, group_slug, violation_name
from ..errors import ValueRangeError

if TYPE_CHECKING:
    import numpy as np

    from ..core.constraints import ConstraintGroup
    from ..core.reference import Reference
    from ..learning.runner import TrialHistory, TrialRecord

__all__ = [
    "MetricSpec",
    "MetricRegistry",
    "Domain",
    "PlotContext",
    "SignalLookup",
    "CORE_METRICS",
    "ERROR_NORM",
    "P2P_ERROR_MAX",
    "TRUE_ERROR_NORM",
    "LEARNED_ERROR_NORM",
    "UPDATE_SECONDS",
    "violation_metric",
    "safeguard_metrics",
    "activity_metric",
    "TRUST_RADIUS",
]

#: ``label -> (N,)`` trajectory of a state, output, auxiliary signal or input of one trial
SignalLookup = Callable[[str], "np.ndarray"]

_KINDS = ("core", "violation", "domain", "activity")


@dataclass(frozen=True)
class MetricSpec:
    """One per-trial metric: the single place its name, label and unit are written.

    Parameters
    ----------
    name : key of the metric in summary rows (``summary.json``) and, prefixed ``first_`` /
        ``final_``, in sweep rows.
    label : short human-readable name (plot axes, table headers, the progress line).
    unit : unit of the value (``"m"``, ``"rad/s"``, ``""`` for none).
    worse : ``"max"`` when larger values are worse (errors, violations), ``"min"`` when
        smaller ones are (a lower bound that matters, e.g. a minimum rotor speed); the
        sweep report's "worst" over seeds follows it.
    brief : shown on the ``ilc-opt run`` progress line and in the compact sweep table.
    fmt : format spec of the value on the progress line.
    kind : ``"core"``, ``"violation"``, ``"domain"`` or ``"activity"`` (which plot of a
        result directory draws it; activity: active rows of a constrained update).
    target : the violation metric of a target (a group of equality rows, e.g. a docking
        point): its distance from the target, which noise never makes exactly zero, so the
        progress line shows it as "off target", not as a violation.
    """

    name: str
    label: str
    unit: str = ""
    worse: Literal["max", "min"] = "max"
    brief: bool = False
    fmt: str = ".3g"
    kind: Literal["core", "violation", "domain", "activity"] = "domain"
    target: bool = False

    def __post_init__(self) -> None:
        if not self.name or not self.name.isidentifier():
            raise ValueRangeError(f"metric name {self.name!r}: expected an identifier")
        if self.worse not in ("max", "min"):
            raise ValueRangeError(f"metric {self.name!r}: worse must be 'max' or 'min'")
        if self.kind not in _KINDS:
            raise ValueRangeError(f"metric {self.name!r}: kind must be one of {_KINDS}")

    @property
    def header(self) -> str:
        """``label [unit]`` (the label alone without a unit)."""
        return f"{self.label} [{self.unit}]" if self.unit else self.label

    def show(self, value: float) -> str:
        """The progress-line text of a value: ``label value unit``."""
        unit = f" {self.unit}" if self.unit else ""
        return f"{self.label} {value:{self.fmt}}{unit}"

    def worst(self, values: Sequence[float]) -> float:
        """The worst of ``values`` (max, or min when ``worse == "min"``)."""
        return float(min(values) if self.worse == "min" else max(values))

    def to_dict(self) -> dict[str, Any]:
        """The fields as a JSON-ready dict (inverse of ``MetricSpec(**d)``)."""
        return asdict(self)


class MetricRegistry(Mapping[str, MetricSpec]):
    """An ordered, read-only ``name -> MetricSpec`` mapping with unique names.

    Parameters
    ----------
    specs : the metrics, in display order.

    Raises
    ------
    ValueRangeError
        If two specs share a name.
    """

    def __init__(self, specs: Iterable[MetricSpec] = ()) -> None:
        self._specs: dict[str, MetricSpec] = {}
        for spec in specs:
            if spec.name in self._specs:
                raise ValueRangeError(f"metric {spec.name!r} is declared twice")
            self._specs[spec.name] = spec

    def __getitem__(self, name: str) -> MetricSpec:
        return self._specs[name]

    def __iter__(self) -> Iterator[str]:
        return iter(self._specs)

    def __len__(self) -> int:
        return len(self._specs)

    def __repr__(self) -> str:
        return f"MetricRegistry({list(self._specs)})"

    def of_kind(self, kind: str) -> list[MetricSpec]:
        """The specs of one ``kind`` in order."""
        return [s for s in self._specs.values() if s.kind == kind]

    def brief(self) -> list[MetricSpec]:
        """The specs shown on the progress line and in compact tables."""
        return [s for s in self._specs.values() if s.brief]

    def units(self) -> dict[str, str]:
        """``{name: unit}`` of the metrics that have a unit (the ``units`` of a table)."""
        return {s.name: s.unit for s in self._specs.values() if s.unit}

    def to_list(self) -> list[dict[str, Any]]:
        """JSON-ready list of the specs (stored in ``summary.json`` and ``sweep.json``)."""
        return [s.to_dict() for s in self._specs.values()]

    @classmethod
    def from_list(cls, items: Iterable[Mapping[str, Any]] | None) -> MetricRegistry:
        """Inverse of :meth:`to_list` (an empty registry for None).

        Raises
        ------
        ValueRangeError
            If an entry is not a metric spec (unknown or missing fields).
        """
        specs = []
        for d in items or ():
            try:
                specs.append(MetricSpec(**dict(d)))
            except (TypeError, ValueError) as exc:
                raise ValueRangeError(f"metric registry entry {d!r}: {exc}") from None
        return cls(specs)


ERROR_NORM = MetricSpec("error_norm", "error norm", "", brief=True, fmt=".3e", kind="core")
TRUE_ERROR_NORM = MetricSpec("true_error_norm", "true error norm", "", brief=True, fmt=".3e",
                             kind="core")
LEARNED_ERROR_NORM = MetricSpec("learned_error_norm", "learned-from error norm", "",
                                fmt=".3e", kind="core")
P2P_ERROR_MAX = MetricSpec("p2p_error_max", "p2p error max", "", brief=True, fmt=".3e",
                           kind="core")
UPDATE_SECONDS = MetricSpec("update_seconds", "update time", "s", fmt=".2f", kind="core")
#: metrics of every problem: the tracking error norm ``||e||`` of the measured outputs, of
#: the noise-free outputs when the plant knows them (a simulation) and of the error the
#: law learned from (after the output filter), the largest point-to-point error
#: ``max |e_t|`` over the targets (in the output units), the update's wall time
CORE_METRICS: tuple[MetricSpec, ...] = (ERROR_NORM, TRUE_ERROR_NORM, LEARNED_ERROR_NORM,
                                        P2P_ERROR_MAX, UPDATE_SECONDS)


def violation_metric(group: ConstraintGroup, target: bool = False) -> MetricSpec:
    """The metric ``violation_<name>`` of a constraint group: its largest violation by
    the trial (:func:`ilc_opt.core.constraints.group_violation`) in the group's unit; for a
    ``target`` (equality rows) the distance from it, labelled "off target"."""
    return MetricSpec(violation_name(group.name),
                      f"{group.name} {'off target' if target else 'violation'}", group.unit,
                      kind="violation", target=target)


def safeguard_metrics(group: ConstraintGroup) -> tuple[MetricSpec, MetricSpec]:
    """The metrics ``predicted_violation_<name>`` (the violation of the trial that the
    previous update predicted) and ``backoff_<name>`` (the margin the update after the
    trial tightened the group by) in the group's unit, drawn beside the measured violation;
    problems whose law takes a trust region and back-off (:mod:`ilc_opt.core.safety`) have them."""
    slug = group_slug(group.name)
    return (MetricSpec("predicted_violation_" + slug, f"{group.name} predicted", group.unit,
                       kind="violation"),
            MetricSpec("backoff_" + slug, f"{group.name} back-off", group.unit,
                       kind="violation"))


def activity_metric(group: ConstraintGroup | str) -> MetricSpec:
    """The metric ``active_<name>`` of a constraint group (or of the ``"trust_region"``):
    the number of its rows at a bound in the update computed from the trial
    (:mod:`ilc_opt.qp.introspect`)."""
    name = group if isinstance(group, str) else group.name
    return MetricSpec(active_name(name), f"{name} active", "rows", fmt="d",
                      kind="activity")


#: the trust-region radius of the update computed from the trial, as a fraction of the
#: initial radius (:mod:`ilc_opt.core.safety`)
TRUST_RADIUS = MetricSpec("trust_radius", "trust radius", "x initial", fmt=".2g",
                          kind="activity")


@dataclass(frozen=True)
class PlotContext:
    """What a domain's plots get: the finished trials and where to write.

    Attributes
    ----------
    history : the trials of the run.
    reference : the run's reference.
    dt : sample time [s] (the problem's).
    trials : indices into ``history`` of the trials to draw (first, middle, last).
    values : ``values(record)`` is the :data:`SignalLookup` of one trial.
    out : ``out(filename)`` is the path to write a plot to (and records it).
    title : the problem's name, for figure titles.
    """

    history: TrialHistory
    reference: Reference
    dt: float
    trials: tuple[int, ...]
    values: Callable[[TrialRecord], SignalLookup]
    out: Callable[[str], Path]
    title: str = ""


@runtime_checkable
class Domain(Protocol):
    """What an application adds to the generic core (see the module docstring).

    Attributes
    ----------
    metrics : the metrics :meth:`measure` returns, in display order.
    units : unit of each signal label the domain knows (output plot axes).
    plot_files : every file :meth:`draw_plots` may write (so a fresh run can remove them).
    dt : the sample time the domain's data (a compiled task, say) was built for; a
        :class:`~ilc_opt.problems.problem.Problem` refuses a domain whose ``dt`` differs from its
        model's (None: no time base of its own).
    """

    @property
    def metrics(self) -> tuple[MetricSpec, ...]: ...

    @property
    def units(self) -> Mapping[str, str]: ...

    @property
    def plot_files(self) -> tuple[str, ...]: ...

    @property
    def dt(self) -> float | None: ...

    def measure(self, record: TrialRecord, values: SignalLookup) -> Mapping[str, float | None]:
        """The domain's metrics of one finished trial (None: not measurable in it)."""
        ...

    def draw_plots(self, ctx: PlotContext) -> None:
        """Draw the domain's plots of a run (files named in ``plot_files``)."""
        ...
