"""Sweep results summarised: aggregation over seeds, tables, the report files and plots.

The report of any problem shows only the metrics the problem declares (its registry,
stored in ``sweep.json``): a table of the tracking and the domain's metrics, a table of
the constraint groups (the measured violation of each in its unit, the active rows of the
updates), the convergence of the error norm per variant (``sweep_convergence.png``) and
each reported metric against every swept key. The safeguards' predicted violations and
back-offs and the update time stay in ``report.csv``.
"""

from __future__ import annotations

import csv
import io
import json
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any, Protocol, cast

import numpy as np

from .._html import format_cell
from ..io._atomic import atomic_write_text
from ..problems.domain import UPDATE_SECONDS, MetricRegistry, MetricSpec
from .errors import SweepError
from .run import finite_number
from .storage import REPORT_CSV, REPORT_MD, csv_value, is_standard_column
from .variants import format_value

__all__ = ["aggregate", "format_table", "write_report", "plot_sweep", "plot_convergence",
           "is_number", "registry_of_rows", "report_sections"]


class _SweepLike(Protocol):
    rows: list[dict[str, Any]]
    metrics: MetricRegistry


def _grid_keys(rows: Sequence[Mapping[str, Any]]) -> list[str]:
    keys: list[str] = []
    for row in rows:
        for k in row:
            if not is_standard_column(k) and k not in keys:
                keys.append(k)
    return keys


def registry_of_rows(rows: Sequence[Mapping[str, Any]]) -> MetricRegistry:
    """A registry named after the ``final_*`` columns of ``rows`` (labels = names, no
    units), for rows read without their ``sweep.json``."""
    names: dict[str, None] = {}
    for row in rows:
        for k in row:
            if k.startswith("final_"):
                names[k.removeprefix("final_")] = None
    return MetricRegistry(MetricSpec(n, n) for n in names)


def _present(rows: Sequence[Mapping[str, Any]], metrics: MetricRegistry) -> list[MetricSpec]:
    return [m for m in metrics.values()
            if any(finite_number(r.get(f"final_{m.name}")) is not None for r in rows)]


def aggregate(
    rows: Sequence[Mapping[str, Any]],
    metrics: MetricRegistry | None = None,
) -> list[dict[str, Any]]:
    """Final metrics over the seeds of each variant: median and worst.

    Parameters
    ----------
    rows : sweep rows (:attr:`SweepResult.rows` or :func:`read_rows`).
    metrics : the metric registry of the rows (:attr:`SweepResult.metrics`,
        :func:`read_metrics`); default :func:`registry_of_rows`. Its metrics with a
        ``final_<name>`` value in some row are aggregated.

    Returns
    -------
    One dict per variant, in first-appearance order: ``variant``, the grid values,
    ``runs`` (seeds), ``failed`` and ``diverged`` counts, and ``final_<name>_median`` /
    ``final_<name>_worst`` over the runs that produced the metric. Worst is the maximum
    (the minimum for a metric declared ``worse="min"``); failed runs without trials do
    not enter them.
    """
    rows = list(rows)
    specs = _present(rows, metrics if metrics is not None else registry_of_rows(rows))
    keys = _grid_keys(rows)
    groups: dict[str, list[Mapping[str, Any]]] = {}
    for row in rows:
        groups.setdefault(str(row.get("variant", "")), []).append(row)
    out = []
    for variant, members in groups.items():
        agg: dict[str, Any] = {"variant": variant}
        for k in keys:
            agg[k] = members[0].get(k)
        agg["runs"] = len(members)
        agg["failed"] = sum(r.get("status") == "failed" for r in members)
        agg["diverged"] = sum(r.get("status") == "diverged" for r in members)
        for spec in specs:
            col = f"final_{spec.name}"
            vals = [v for v in (finite_number(r.get(col)) for r in members) if v is not None]
            agg[f"{col}_median"] = float(np.median(vals)) if vals else None
            agg[f"{col}_worst"] = spec.worst(vals) if vals else None
        out.append(agg)
    return out


def format_table(
    agg: Sequence[Mapping[str, Any]],
    metrics: Sequence[MetricSpec] | MetricRegistry | None = None,
    markdown: bool = False,
) -> str:
    """A text (or Markdown) table of :func:`aggregate` output.

    ``metrics``: the metrics to show (columns ``<label> [<unit>] med`` / ``worst``, those
    aggregated in ``agg``); default every aggregated ``final_*`` metric, named by column.
    """
    agg = list(agg)
    if not agg:
        return "(no rows)"
    if metrics is None:
        names = [k.removeprefix("final_").removesuffix("_median") for k in agg[0]
                 if k.startswith("final_") and k.endswith("_median")]
        specs = [MetricSpec(n, n) for n in names]
    else:
        specs = list(metrics.values() if isinstance(metrics, MetricRegistry) else metrics)
    specs = [m for m in specs if any(a.get(f"final_{m.name}_median") is not None for a in agg)]
    keys = [k for k in agg[0] if k not in ("variant", "runs", "failed", "diverged")
            and not k.startswith("final_")]
    head = [*keys, "runs", "failed"]
    cols = list(head)
    for m in specs:
        cols += [f"{m.header} med", f"{m.header} worst"]
    body = []
    for a in agg:
        line = [format_value(a.get(k)) if k in keys else format_cell(a.get(k)) for k in head]
        for m in specs:
            line += [format_cell(a.get(f"final_{m.name}_median")),
                     format_cell(a.get(f"final_{m.name}_worst"))]
        body.append(line)
    if markdown:
        lines = ["| " + " | ".join(cols) + " |", "|" + "|".join("---" for _ in cols) + "|"]
        lines += ["| " + " | ".join(r) + " |" for r in body]
        return "\n".join(lines)
    widths = [max(len(c), *(len(r[i]) for r in body)) for i, c in enumerate(cols)]
    fmt = lambda r: "  ".join(v.rjust(w) for v, w in zip(r, widths, strict=True))  # noqa: E731
    return "\n".join([fmt(cols), fmt(["-" * w for w in widths]), *(fmt(r) for r in body)])


def report_sections(present: Sequence[MetricSpec]) -> dict[str, list[MetricSpec]]:
    """The metrics of a report by section: ``"tracking"`` (the core error metrics and the
    domain's), ``"constraints"`` (measured violations and active rows per group) and
    ``"csv only"`` (predicted violations, back-offs, the trust radius, the update time)."""
    out: dict[str, list[MetricSpec]] = {"tracking": [], "constraints": [], "csv only": []}
    for m in present:
        if m.kind in ("core", "domain") and m.name != UPDATE_SECONDS.name:
            out["tracking"].append(m)
        elif (m.kind == "violation" and m.name.startswith("violation_")) or (
                m.kind == "activity" and m.name.startswith("active_")):
            out["constraints"].append(m)
        else:
            out["csv only"].append(m)
    return out


def write_report(directory: str | Path, rows: Sequence[Mapping[str, Any]],
                 metrics: MetricRegistry | None = None, plots: bool = True) -> list[Path]:
    """Write ``report.csv``, ``report.md`` and (``plots``) the PNGs of a sweep; return paths.

    ``metrics`` is the rows' registry (default :func:`registry_of_rows`): every metric of
    it present in the rows goes to ``report.csv``; ``report.md`` and the plots show the
    tracking and constraint sections of :func:`report_sections`, with labels and units,
    and the convergence of the error norm per variant.
    """
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    metrics = metrics if metrics is not None else registry_of_rows(rows)
    agg = aggregate(rows, metrics)
    written = []
    if agg:
        cols = list(agg[0])
        buf = io.StringIO(newline="")
        w = csv.DictWriter(buf, fieldnames=cols)
        w.writeheader()
        for a in agg:
            w.writerow({c: csv_value(a.get(c)) for c in cols})
        atomic_write_text(directory / REPORT_CSV, buf.getvalue())
        written.append(directory / REPORT_CSV)
    present = _present(rows, metrics)
    sections = report_sections(present)
    shown = sections["tracking"] + sections["constraints"]
    lower = [m.name for m in shown if m.worse == "min"]
    md = ["# Sweep report", "",
          f"{len(rows)} run(s), {len(agg)} variant(s); final-trial metrics over the seeds "
          "of each variant: median and worst (the max"
          + (f"; the min for {', '.join(lower)}" if lower else "") + ").", ""]
    if sections["tracking"]:
        md += ["## Tracking", "", format_table(agg, metrics=sections["tracking"],
                                               markdown=True), ""]
    if sections["constraints"]:
        md += ["## Constraint groups", "",
               "Measured violation of each group on the final trial (in the group's unit) "
               "and the active rows of the update computed from it.", "",
               format_table(agg, metrics=sections["constraints"], markdown=True), ""]
    if sections["csv only"]:
        md += [f"Also in `{REPORT_CSV}`: "
               + ", ".join(m.header for m in sections["csv only"]) + ".", ""]
    failed = [r for r in rows if r.get("status") == "failed"]
    if failed:
        md += ["## Failed runs", ""]
        md += [f"- `{r.get('id')}`: {r.get('error')}" for r in failed]
        md.append("")
    atomic_write_text(directory / REPORT_MD, "\n".join(md))
    written.append(directory / REPORT_MD)
    if plots:
        if any(_curve(r) for r in rows):
            fig = plot_convergence(rows, path=directory / "sweep_convergence.png")
            written.append(directory / "sweep_convergence.png")
            fig.clear()
        for spec in shown:
            if spec.kind == "activity":
                continue
            metric = f"final_{spec.name}"
            figs = plot_sweep(rows, metric=metric, out_dir=directory, metrics=metrics)
            written += [directory / f"sweep_{metric}_vs_{k}.png" for k in figs]
            for fig in figs.values():
                fig.clear()
    return written


def _curve(row: Mapping[str, Any]) -> list[float]:
    """The error norm per trial of a run (its ``error_norms`` column), NaN for gaps."""
    raw = row.get("error_norms")
    try:
        vals = json.loads(raw) if isinstance(raw, str) else list(raw or [])
    except (TypeError, ValueError):
        return []
    return [float(v) if finite_number(v) is not None else float("nan") for v in vals]


def plot_convergence(
    result: _SweepLike | Sequence[Mapping[str, Any]],
    path: str | Path | None = None,
    max_lines: int = 10,
) -> Any:
    """Error norm per trial of every variant: the median over its seeds (line) and the
    single seeds (thin), log scale; at most ``max_lines`` variants (the first ones)."""
    from ..plots import new_figure, save_figure, style_axes

    rows = list(cast("Iterable[Mapping[str, Any]]", getattr(result, "rows", result)))
    by_variant: dict[str, list[list[float]]] = {}
    for r in rows:
        curve = _curve(r)
        if curve:
            by_variant.setdefault(str(r.get("variant", "")), []).append(curve)
    fig = new_figure(height=3.8)
    ax = fig.add_subplot(1, 1, 1)
    for k, (variant, curves) in enumerate(list(by_variant.items())[:max_lines]):
        n = max(len(c) for c in curves)
        M = np.full((len(curves), n), np.nan)
        for i, c in enumerate(curves):
            M[i, :len(c)] = c
        color = f"C{k % 10}"
        for c in curves:
            ax.plot(range(len(c)), c, color=color, alpha=0.3, lw=0.8)
        with np.errstate(all="ignore"):
            med = np.nanmedian(M, axis=0) if M.size else M
        ax.plot(range(n), med, "-o", color=color, ms=3, label=variant or "all")
    from matplotlib.ticker import MaxNLocator

    ax.set_yscale("log")
    ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    ax.set_xlabel("trial $j$")
    ax.set_ylabel("error norm")
    ax.set_title("convergence per variant (median over seeds; thin: seeds)")
    if len(by_variant) > max_lines:
        ax.text(0.99, 0.01, f"first {max_lines} of {len(by_variant)} variants",
                transform=ax.transAxes, ha="right", va="bottom", fontsize=8)
    ax.legend(fontsize=8, loc="best")
    ax.grid(True, which="both", alpha=0.3)
    style_axes(ax)
    return save_figure(fig, path)


def is_number(v: Any) -> bool:
    """True for ints and floats (NumPy's too), False for bools and anything else."""
    return isinstance(v, int | float | np.integer | np.floating) and not isinstance(v, bool)


def plot_sweep(
    result: _SweepLike | Sequence[Mapping[str, Any]],
    metric: str = "final_error_norm",
    params: Sequence[str] | None = None,
    out_dir: str | Path | None = None,
    max_lines: int = 8,
    metrics: MetricRegistry | None = None,
) -> dict[str, Any]:
    """``metric`` against every swept parameter, one figure per parameter.

    Each figure shows, for every combination of the *other* grid values (one line each, up
    to ``max_lines``; beyond that all are pooled), the median over the seeds (solid), the
    worst (dashed) and the single runs (dots). Numeric parameters are on a numeric axis
    (logarithmic when they span two decades), others are categorical; the metric is on a
    log axis when it spans more than a decade. Failed runs are left out.

    Parameters
    ----------
    result : a :class:`SweepResult` or its rows.
    metric : a metric column of the rows (``final_error_norm``, ``first_<name>``, ...).
    params : grid keys to plot against (default: every key with two or more values).
    out_dir : when given, each figure is saved as ``sweep_<metric>_vs_<key>.png`` there.
    max_lines : the largest number of other-value combinations drawn as separate lines.
    metrics : the registry of the rows, for the axis label and the worst direction
        (default: a :class:`SweepResult`'s, else the metric's name and "max").

    Returns
    -------
    ``{key: matplotlib Figure}`` (Agg canvas, no pyplot state).
    """
    from ..plots import new_figure, save_figure, style_axes

    if metrics is None:
        metrics = getattr(result, "metrics", None)
    rows = list(cast("Iterable[Mapping[str, Any]]", getattr(result, "rows", result)))
    ok = [r for r in rows
          if r.get("status") != "failed" and finite_number(r.get(metric)) is not None]
    keys = _grid_keys(rows)
    if params is None:
        params = [k for k in keys if len({format_value(r.get(k)) for r in rows}) >= 2]
    base = metric.removeprefix("final_").removeprefix("first_")
    spec = metrics[base] if metrics is not None and base in metrics else MetricSpec(base, base)
    ylabel = spec.header
    if metric.startswith("final_"):
        ylabel = f"final {ylabel}"
    figures: dict[str, Any] = {}
    for p in params:
        if p not in keys:
            raise SweepError(f"plot_sweep: {p!r} is not a swept parameter; swept: {keys}")
        xs_all: list[Any] = []
        for r in rows:
            if not any(format_value(r.get(p)) == format_value(x) for x in xs_all):
                xs_all.append(r.get(p))
        numeric = all(is_number(x) for x in xs_all)
        if numeric:
            xs_all = sorted(xs_all, key=float)
            pos = {format_value(x): float(x) for x in xs_all}
        else:
            pos = {format_value(x): float(i) for i, x in enumerate(xs_all)}
        others = [k for k in keys if k != p]
        groups: dict[str, list[Mapping[str, Any]]] = {}
        for r in ok:
            label = ", ".join(f"{k}={format_value(r.get(k))}" for k in others)
            groups.setdefault(label, []).append(r)
        if len(groups) > max_lines:
            groups = {f"all {len(groups)} combinations of {', '.join(others)}": ok}
        fig = new_figure(height=3.8)
        ax = fig.add_subplot(1, 1, 1)
        colors = [f"C{i % 10}" for i in range(len(groups))]
        ys_all = []
        for (label, members), color in zip(groups.items(), colors, strict=True):
            by_x: dict[str, list[float]] = {}
            for r in members:
                by_x.setdefault(format_value(r.get(p)), []).append(float(r[metric]))
            xs = [x for x in pos if x in by_x]
            xv = np.array([pos[x] for x in xs])
            med = np.array([np.median(by_x[x]) for x in xs])
            worst = np.array([spec.worst(by_x[x]) for x in xs])
            for x in xs:
                ax.plot([pos[x]] * len(by_x[x]), by_x[x], ".", color=color, alpha=0.35, ms=5)
                ys_all += by_x[x]
            ax.plot(xv, med, "-o", color=color, ms=4, label=label or "median")
            ax.plot(xv, worst, "--", color=color, lw=1.0)
        ax.set_xlabel(p)
        ax.set_ylabel(ylabel)
        if numeric:
            xf = np.array([pos[k] for k in pos])
            if np.all(xf > 0) and xf.max() / xf.min() >= 100:
                ax.set_xscale("log")
        else:
            ax.set_xticks(list(pos.values()), list(pos.keys()))
        ys = np.array(ys_all)
        if ys.size and np.all(ys > 0) and ys.max() / ys.min() > 10:
            ax.set_yscale("log")
        ax.set_title(f"{ylabel} vs {p}  (median solid, worst dashed, dots: seeds)")
        if groups and (len(groups) > 1 or next(iter(groups))):
            ax.legend(fontsize=8, loc="best")
        ax.grid(True, alpha=0.3)
        style_axes(ax)
        if out_dir is not None:
            save_figure(fig, Path(out_dir) / f"sweep_{metric}_vs_{p}.png")
        figures[p] = fig
    return figures
