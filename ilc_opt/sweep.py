"""Batch studies: parameter sweeps and Monte Carlo runs of a problem on Dask.

A sweep runs one problem file for every combination of a grid of its ``--set`` settings
(the keys of the problem's ``DEFAULTS``, converted like ``--set`` values) times ``K`` noise
seeds (the ``seed`` setting). Every (variant, seed) is a full run -- build the problem, run
its trials, measure every trial -- exactly what ``ilc-opt run`` computes, executed as one
task on Dask's distributed scheduler: a :class:`~distributed.LocalCluster` of single-threaded
worker processes sized to the machine by default, or an existing cluster (``scheduler=``
address or :class:`~distributed.Client`), used unchanged.

Results are one row per (variant, seed) (see :data:`METRICS` for the columns): the first-
and final-trial summary metrics, the per-trial error norms as a JSON list, the run status
and, for a run that raised, the error message (``status="failed"``; the sweep goes on).
With ``out=DIR`` the rows are appended to ``DIR/rows.csv`` as they finish (flushed and
fsync'ed row by row, header once), so a killed sweep continues with ``resume=True`` and
recomputes nothing finished: rows are identified by a stable id, the sorted ``key=value``
pairs of the grid plus the seed (``R=1e-06,plant_mass=1.2|seed=3``). ``DIR/sweep.json``
records what the sweep is (problem file hash, fixed settings, trials, grid keys); a resume
with different ones is refused. At the end :func:`aggregate` summarises the final metrics
over the seeds of each variant (median and worst), written as ``report.csv`` and
``report.md``, and :func:`plot_sweep` draws each final metric against every swept parameter
(``sweep_<metric>_vs_<key>.png``).

The local cluster's worker processes are started so that they do not re-run the caller's
main script, so :func:`run_sweep` also works from an unguarded script (e.g. a notebook
exported to ``.py``); a cluster created by the caller still needs the usual
``if __name__ == "__main__":`` guard in scripts.
"""

from __future__ import annotations

import contextlib
import csv
import hashlib
import importlib.machinery
import io
import itertools
import json
import logging
import math
import os
import socket
import sys
import tempfile
import time
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np

from .errors import IlcError, ValueRangeError

__all__ = [
    "SweepError",
    "Variant",
    "SweepResult",
    "METRICS",
    "ROWS_FILE",
    "META_FILE",
    "problem_defaults",
    "expand_variants",
    "variant_key",
    "run_variant",
    "run_sweep",
    "local_client",
    "aggregate",
    "format_table",
    "write_report",
    "read_rows",
    "plot_sweep",
]

ROWS_FILE = "rows.csv"
META_FILE = "sweep.json"
REPORT_CSV = "report.csv"
REPORT_MD = "report.md"
FORMAT_VERSION = 1

#: per-trial metrics of :func:`ilc_opt.metrics.trial_metrics` kept as ``first_*``/``final_*``
METRICS: tuple[str, ...] = (
    "error_norm",
    "p2p_error_max",
    "constraint_violation_max",
    "waypoint_error_max",
    "cable_deviation_max",
    "dock_position_error",
    "dock_speed",
    "rotor_speed_min",
    "rotor_speed_max",
    "update_seconds",
)
#: final metrics aggregated in the report (those present in the rows)
REPORT_METRICS: tuple[str, ...] = tuple(f"final_{m}" for m in METRICS if m != "update_seconds")
#: the compact subset shown by :func:`format_table` by default
TABLE_METRICS: tuple[str, ...] = ("final_error_norm", "final_p2p_error_max",
                                  "final_waypoint_error_max", "final_constraint_violation_max")
_LOWER_IS_WORSE = frozenset({"final_rotor_speed_min", "first_rotor_speed_min"})

_HEAD = ("id", "variant", "seed")
_TAIL = ("status", "error", "trials_run",
         *(f"first_{m}" for m in METRICS), *(f"final_{m}" for m in METRICS),
         "error_norms", "final_constraint_violation", "elapsed_seconds", "worker",
         "finished_at")
_FLOAT_COLUMNS = frozenset({*(f"first_{m}" for m in METRICS), *(f"final_{m}" for m in METRICS),
                            "elapsed_seconds"})
_STANDARD = frozenset({*_HEAD, *_TAIL})


class SweepError(IlcError, ValueError):
    """A sweep is ill-defined (grid, seeds, resume mismatch) or its cluster cannot start."""


# ------------------------------------------------------------------ variants
def _fmt_value(value: Any) -> str:
    """Canonical text of a setting value (stable across CLI strings and Python values)."""
    if isinstance(value, bool) or value is None:
        return str(value)
    if isinstance(value, float | np.floating):
        return repr(float(value))
    if isinstance(value, int | np.integer):
        return str(int(value))
    if isinstance(value, tuple | list):
        return "(" + ";".join(_fmt_value(v) for v in value) + ")"
    return str(value)


def variant_key(values: Mapping[str, Any]) -> str:
    """``"k1=v1,k2=v2"`` with the keys sorted (``""`` for a sweep without a grid)."""
    return ",".join(f"{k}={_fmt_value(values[k])}" for k in sorted(values))


@dataclass(frozen=True)
class Variant:
    """One run of a sweep: the grid values and the seed (``None`` if not swept)."""

    values: Mapping[str, Any]
    seed: int | None

    @property
    def key(self) -> str:
        """The variant without the seed (the group aggregated over seeds)."""
        return variant_key(self.values)

    @property
    def id(self) -> str:
        """Stable row id: sorted ``key=value`` pairs plus the seed."""
        return self.key if self.seed is None else f"{self.key}|seed={self.seed}"

    def settings(self, fixed: Mapping[str, Any]) -> dict[str, Any]:
        """The ``build(**overrides)`` of this run."""
        out = {**fixed, **self.values}
        if self.seed is not None:
            out["seed"] = self.seed
        return out


def problem_defaults(path: str | Path) -> dict[str, Any]:
    """The settings a problem file accepts: its ``DEFAULTS`` (else ``build().settings``)."""
    from .problem import build_problem, load_problem_module

    module = load_problem_module(path)
    defaults = getattr(module, "DEFAULTS", None)
    if isinstance(defaults, Mapping):
        return dict(defaults)
    return dict(build_problem(path).settings or {})


def _convert(defaults: Mapping[str, Any], key: str, value: Any) -> Any:
    from .problem import apply_settings

    return apply_settings(defaults, {key: value})[key]


def expand_variants(
    defaults: Mapping[str, Any],
    grid: Mapping[str, Sequence[Any]],
    seeds: int | Sequence[int] = 1,
    settings: Mapping[str, Any] | None = None,
) -> tuple[list[Variant], dict[str, list[Any]], dict[str, Any]]:
    """Check and expand a sweep into its runs.

    Parameters
    ----------
    defaults : the problem's settings (:func:`problem_defaults`).
    grid : ``{key: [values]}``; values are strings (converted like ``--set``) or values.
    seeds : number of seeds ``K`` (``seed, seed+1, ...`` from the fixed or default seed)
        or an explicit list of seeds.
    settings : fixed settings of every run.

    Returns
    -------
    variants : the runs, grid-major (Cartesian product in the grid's key order), seed-minor.
    grid : the converted grid.
    fixed : the converted fixed settings.
    """
    fixed = {k: _convert(defaults, k, v) for k, v in dict(settings or {}).items()}
    typed: dict[str, list[Any]] = {}
    for key, values in grid.items():
        if isinstance(values, str | bytes) or not isinstance(values, Iterable):
            values = [values]
        values = list(values)
        if not values:
            raise SweepError(f"--grid {key}: no values")
        if key in fixed:
            raise SweepError(f"--grid {key} is also fixed by --set {key}=...; give it once")
        conv = [_convert(defaults, key, v) for v in values]
        texts = [_fmt_value(v) for v in conv]
        dup = sorted({t for t in texts if texts.count(t) > 1})
        if dup:
            raise SweepError(f"--grid {key}: repeated value(s) {dup}")
        typed[key] = conv
    if isinstance(seeds, int | np.integer):
        count = int(seeds)
        if count < 1:
            raise SweepError(f"--seeds: must be >= 1, got {count}")
        if "seed" not in defaults:
            if count > 1:
                raise SweepError(f"--seeds {count}: the problem has no 'seed' setting; "
                                 f"known settings: {sorted(defaults)}")
            seed_list: list[int | None] = [None]
        elif "seed" in typed:
            if count > 1:
                raise SweepError(f"--seeds {count} and --grid seed=...: give the seeds once")
            seed_list = [None]
        else:
            base = int(fixed.pop("seed", defaults["seed"]))
            seed_list = list(range(base, base + count))
    else:
        seed_list = [int(s) for s in seeds]
        if not seed_list:
            raise SweepError("seeds: empty list")
        if len(set(seed_list)) != len(seed_list):
            raise SweepError(f"seeds: repeated seeds in {seed_list}")
        if "seed" not in defaults or "seed" in typed:
            raise SweepError("seeds: a seed list needs a problem 'seed' setting not in the grid")
        fixed.pop("seed", None)
    keys = list(typed)
    variants = [Variant(dict(zip(keys, combo, strict=True)), seed)
                for combo in itertools.product(*(typed[k] for k in keys))
                for seed in seed_list]
    return variants, typed, fixed


# ------------------------------------------------------------------ the task
_LOCAL_FILES: dict[str, Path] = {}


def _local_problem_file(path: str, source: str) -> Path:
    """The problem file on this worker: ``path`` if it holds ``source``, else a private copy."""
    p = Path(path)
    try:
        if p.is_file() and p.read_text() == source:
            return p
    except OSError:
        pass
    digest = hashlib.sha256(source.encode()).hexdigest()[:16]
    cached = _LOCAL_FILES.get(digest)
    if cached is not None and cached.is_file():
        return cached
    folder = Path(tempfile.gettempdir()) / "ilc_opt_sweep" / digest
    folder.mkdir(parents=True, exist_ok=True)
    target = folder / p.name
    if not target.is_file():
        tmp = folder / f".tmp-{os.getpid()}-{p.name}"
        tmp.write_text(source)
        os.replace(tmp, target)
    _LOCAL_FILES[digest] = target
    return target


def _one_line(exc: BaseException) -> str:
    text = str(exc).strip().replace("\r", "").replace("\n", "; ")
    return f"{type(exc).__name__}: {text}" if text else type(exc).__name__


def _num(value: Any) -> float | None:
    if value is None or isinstance(value, bool):
        return None
    try:
        v = float(value)
    except (TypeError, ValueError):
        return None
    return v if math.isfinite(v) else None


def run_variant(
    problem_file: str,
    source: str,
    settings: Mapping[str, Any],
    trials: int | None = None,
) -> dict[str, Any]:
    """Run one sweep variant (the Dask task); never raises.

    The computation of ``ilc-opt run``: :func:`~ilc_opt.problem.build_problem`,
    :func:`~ilc_opt.runner.run_trials` and :func:`~ilc_opt.metrics.trial_metrics` per trial.

    Parameters
    ----------
    problem_file : path of the problem file (used when it holds ``source`` on this worker).
    source : the problem file's text (a worker without the file runs a private copy).
    settings : ``build(**settings)``.
    trials : number of trials (default: the problem's).

    Returns
    -------
    The result columns of the row (``status``, ``error``, ``trials_run``, ``first_*``,
    ``final_*``, ``error_norms``, ``final_constraint_violation`` (per constraint group, JSON),
    ``elapsed_seconds``, ``worker``, ``finished_at``).
    """
    from .metrics import trial_metrics
    from .problem import build_problem
    from .results import json_safe
    from .runner import run_trials

    started = time.perf_counter()
    row: dict[str, Any] = {"status": "failed", "error": "", "trials_run": 0,
                           "error_norms": "[]"}
    metrics: list[dict[str, Any]] = []
    try:
        path = _local_problem_file(problem_file, source)
        problem = build_problem(path, **dict(settings))
        count = problem.trials if trials is None else int(trials)
        if count < 1:
            raise ValueRangeError(f"trials: must be >= 1, got {count}")

        def on_trial(record, hist) -> None:
            metrics.append(trial_metrics(problem, record))

        history = run_trials(problem.model, problem.plant, problem.reference, problem.law,
                             trials=count, u0=problem.u0, x0=problem.x0,
                             model_exog=problem.model_exog, callback=on_trial,
                             output_filter=problem.output_filter)
        row["status"] = history.status
        row["error"] = "" if history.status == "completed" else history.message
    except Exception as exc:  # noqa: BLE001 - a failing variant is a result, not a crash
        row["status"] = "failed"
        row["error"] = _one_line(exc)
    if metrics:
        for tag, m in (("first", metrics[0]), ("final", metrics[-1])):
            for key in METRICS:
                row[f"{tag}_{key}"] = _num(m.get(key))
    row["trials_run"] = len(metrics)
    row["final_constraint_violation"] = json.dumps(
        json_safe(metrics[-1].get("constraint_violation") or {}) if metrics else {})
    row["error_norms"] = json.dumps(json_safe([m.get("error_norm") for m in metrics]))
    row["error"] = str(row["error"]).replace("\n", "; ")
    row["elapsed_seconds"] = time.perf_counter() - started
    row["worker"] = f"{socket.gethostname()}:{os.getpid()}"
    row["finished_at"] = datetime.now(UTC).isoformat(timespec="microseconds")
    return row


# ------------------------------------------------------------------ rows on disk
def _columns(grid_keys: Sequence[str]) -> list[str]:
    return [*_HEAD, *grid_keys, *_TAIL]


def _csv_value(value: Any) -> str:
    if value is None:
        return ""
    if isinstance(value, float):
        return repr(value) if math.isfinite(value) else ""
    return str(value)


def _parse_row(raw: Mapping[str, str], grid_keys: Sequence[str],
               defaults: Mapping[str, Any] | None) -> dict[str, Any]:
    row: dict[str, Any] = {}
    for col, text in raw.items():
        if col in _FLOAT_COLUMNS:
            row[col] = float(text) if text != "" else None
        elif col in ("seed", "trials_run"):
            row[col] = int(text) if text != "" else None
        elif col in grid_keys:
            row[col] = _convert(defaults, col, text) if defaults is not None else text
        else:
            row[col] = text
    return row


def read_rows(directory: str | Path, defaults: Mapping[str, Any] | None = None,
              ) -> list[dict[str, Any]]:
    """The rows of ``DIR/rows.csv`` (typed; grid values converted when ``defaults`` given).

    A partial last line (a sweep killed while writing) and malformed rows are skipped.
    """
    path = Path(directory) / ROWS_FILE
    rows, _, _ = _load_rows(path, None, defaults)
    return rows


def _load_rows(path: Path, columns: Sequence[str] | None,
               defaults: Mapping[str, Any] | None) -> tuple[list[dict[str, Any]], bool, list]:
    """Read a rows file; returns (rows, needs_rewrite, header)."""
    if not path.is_file():
        return [], False, []
    text = path.read_text(encoding="utf-8")
    dirty = False
    if text and not text.endswith("\n"):
        text = text[: text.rfind("\n") + 1]  # drop a partially written last row
        dirty = True
    reader = csv.DictReader(io.StringIO(text, newline=""))
    header = list(reader.fieldnames or [])
    if columns is not None and header and header != list(columns):
        raise SweepError(f"{path}: columns differ from this sweep's; use a new --out "
                         "or run without --resume")
    grid_keys = [c for c in header if c not in _STANDARD]
    rows, seen = [], set()
    for raw in reader:
        if None in raw or any(v is None for v in raw.values()) or not raw.get("id"):
            dirty = True
            continue
        try:
            row = _parse_row(raw, grid_keys, defaults)
        except (ValueError, IlcError):
            dirty = True
            continue
        if row["id"] in seen:
            dirty = True
            continue
        seen.add(row["id"])
        rows.append(row)
    return rows, dirty, header


class _RowWriter:
    """Append rows to a CSV: header once, flush + fsync after every row."""

    def __init__(self, path: Path, columns: Sequence[str]) -> None:
        self.path = path
        self.columns = list(columns)
        new = not path.is_file() or path.stat().st_size == 0
        self._fh = open(path, "a", encoding="utf-8", newline="")  # noqa: SIM115
        self._writer = csv.DictWriter(self._fh, fieldnames=self.columns, extrasaction="ignore")
        if new:
            self._writer.writeheader()
            self._sync()

    def _sync(self) -> None:
        self._fh.flush()
        os.fsync(self._fh.fileno())

    def write(self, row: Mapping[str, Any]) -> None:
        self._writer.writerow({c: _csv_value(row.get(c)) for c in self.columns})
        self._sync()

    def close(self) -> None:
        self._fh.close()


def _atomic_text(path: Path, text: str) -> None:
    tmp = path.with_name(f".tmp-{os.getpid()}-{path.name}")
    with open(tmp, "w", encoding="utf-8", newline="") as fh:
        fh.write(text)
        fh.flush()
        os.fsync(fh.fileno())
    os.replace(tmp, path)


def _rewrite_rows(path: Path, columns: Sequence[str], rows: Iterable[Mapping[str, Any]]) -> None:
    buf = io.StringIO(newline="")
    w = csv.DictWriter(buf, fieldnames=list(columns), extrasaction="ignore")
    w.writeheader()
    for row in rows:
        w.writerow({c: _csv_value(row.get(c)) for c in columns})
    _atomic_text(path, buf.getvalue())


# ------------------------------------------------------------------ aggregation
def _grid_keys(rows: Sequence[Mapping[str, Any]]) -> list[str]:
    keys: list[str] = []
    for row in rows:
        for k in row:
            if k not in _STANDARD and k not in keys:
                keys.append(k)
    return keys


def _present(rows: Sequence[Mapping[str, Any]], metrics: Sequence[str]) -> list[str]:
    return [m for m in metrics if any(_num(r.get(m)) is not None for r in rows)]


def aggregate(
    rows: Sequence[Mapping[str, Any]],
    metrics: Sequence[str] | None = None,
) -> list[dict[str, Any]]:
    """Final metrics over the seeds of each variant: median and worst.

    Parameters
    ----------
    rows : sweep rows (:attr:`SweepResult.rows` or :func:`read_rows`).
    metrics : row columns to aggregate (default: the ``final_*`` metrics present).

    Returns
    -------
    One dict per variant, in first-appearance order: ``variant``, the grid values,
    ``runs`` (seeds), ``failed`` and ``diverged`` counts, and ``<metric>_median`` /
    ``<metric>_worst`` over the runs that produced the metric. Worst is the maximum (the
    minimum for ``*_rotor_speed_min``); failed runs without trials do not enter them.
    """
    rows = list(rows)
    metrics = list(metrics) if metrics is not None else _present(rows, REPORT_METRICS)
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
        for m in metrics:
            vals = [v for v in (_num(r.get(m)) for r in members) if v is not None]
            agg[f"{m}_median"] = float(np.median(vals)) if vals else None
            if not vals:
                agg[f"{m}_worst"] = None
            else:
                agg[f"{m}_worst"] = float(min(vals) if m in _LOWER_IS_WORSE else max(vals))
        out.append(agg)
    return out


def _cell(value: Any) -> str:
    if value is None:
        return "-"
    if isinstance(value, float):
        return f"{value:.4g}"
    return str(value)


def format_table(
    agg: Sequence[Mapping[str, Any]],
    metrics: Sequence[str] | None = None,
    markdown: bool = False,
) -> str:
    """A text (or Markdown) table of :func:`aggregate` output.

    ``metrics`` are base names (``final_error_norm``); default: the compact set
    (final error norm, p2p max, waypoint max, constraint violation) present in ``agg``.
    """
    agg = list(agg)
    if not agg:
        return "(no rows)"
    if metrics is None:
        metrics = [m for m in TABLE_METRICS
                   if any(a.get(f"{m}_median") is not None for a in agg)]
    keys = [k for k in agg[0] if k not in ("variant", "runs", "failed", "diverged")
            and not k.endswith(("_median", "_worst"))]
    head = [*keys, "runs", "failed"]
    cols = list(head)
    for m in metrics:
        name = m.removeprefix("final_")
        cols += [f"{name} med", f"{name} worst"]
    body = []
    for a in agg:
        line = [_fmt_value(a.get(k)) if k in keys else _cell(a.get(k)) for k in head]
        for m in metrics:
            line += [_cell(a.get(f"{m}_median")), _cell(a.get(f"{m}_worst"))]
        body.append(line)
    if markdown:
        lines = ["| " + " | ".join(cols) + " |", "|" + "|".join("---" for _ in cols) + "|"]
        lines += ["| " + " | ".join(r) + " |" for r in body]
        return "\n".join(lines)
    widths = [max(len(c), *(len(r[i]) for r in body)) for i, c in enumerate(cols)]
    fmt = lambda r: "  ".join(v.rjust(w) for v, w in zip(r, widths, strict=True))  # noqa: E731
    return "\n".join([fmt(cols), fmt(["-" * w for w in widths]), *(fmt(r) for r in body)])


def write_report(directory: str | Path, rows: Sequence[Mapping[str, Any]],
                 plots: bool = True) -> list[Path]:
    """Write ``report.csv``, ``report.md`` and (``plots``) the PNGs of a sweep; return paths."""
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    agg = aggregate(rows)
    written = []
    if agg:
        cols = list(agg[0])
        buf = io.StringIO(newline="")
        w = csv.DictWriter(buf, fieldnames=cols)
        w.writeheader()
        for a in agg:
            w.writerow({c: _csv_value(a.get(c)) for c in cols})
        _atomic_text(directory / REPORT_CSV, buf.getvalue())
        written.append(directory / REPORT_CSV)
    metrics = _present(rows, REPORT_METRICS)
    md = ["# Sweep report", "",
          f"{len(rows)} run(s), {len(agg)} variant(s); final-trial metrics over the seeds "
          "of each variant: median and worst (max; min for rotor_speed_min).", "",
          format_table(agg, metrics=metrics, markdown=True), ""]
    failed = [r for r in rows if r.get("status") == "failed"]
    if failed:
        md += ["## Failed runs", ""]
        md += [f"- `{r.get('id')}`: {r.get('error')}" for r in failed]
        md.append("")
    _atomic_text(directory / REPORT_MD, "\n".join(md))
    written.append(directory / REPORT_MD)
    if plots:
        for metric in metrics:
            figs = plot_sweep(rows, metric=metric, out_dir=directory)
            written += [directory / f"sweep_{metric}_vs_{k}.png" for k in figs]
            for fig in figs.values():
                fig.clear()
    return written


# ------------------------------------------------------------------ plots
def _is_number(v: Any) -> bool:
    return isinstance(v, int | float | np.integer | np.floating) and not isinstance(v, bool)


def plot_sweep(
    result: SweepResult | Sequence[Mapping[str, Any]],
    metric: str = "final_error_norm",
    params: Sequence[str] | None = None,
    out_dir: str | Path | None = None,
    max_lines: int = 8,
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
    metric : a row column (``final_error_norm``, ``final_waypoint_error_max``, ...).
    params : grid keys to plot against (default: every key with two or more values).
    out_dir : when given, each figure is saved as ``sweep_<metric>_vs_<key>.png`` there.
    max_lines : the largest number of other-value combinations drawn as separate lines.

    Returns
    -------
    ``{key: matplotlib Figure}`` (Agg canvas, no pyplot state).
    """
    from .plots import _METRIC_NAMES, _new_figure, _style, save_figure

    rows = list(result.rows if isinstance(result, SweepResult) else result)
    ok = [r for r in rows if r.get("status") != "failed" and _num(r.get(metric)) is not None]
    keys = _grid_keys(rows)
    if params is None:
        params = [k for k in keys if len({_fmt_value(r.get(k)) for r in rows}) >= 2]
    base = metric.removeprefix("final_").removeprefix("first_")
    ylabel = _METRIC_NAMES.get(base, base)
    if metric.startswith("final_"):
        ylabel = f"final {ylabel}"
    figures: dict[str, Any] = {}
    for p in params:
        if p not in keys:
            raise SweepError(f"plot_sweep: {p!r} is not a swept parameter; swept: {keys}")
        xs_all = []
        for r in rows:
            if not any(_fmt_value(r.get(p)) == _fmt_value(x) for x in xs_all):
                xs_all.append(r.get(p))
        numeric = all(_is_number(x) for x in xs_all)
        if numeric:
            xs_all = sorted(xs_all, key=float)
            pos = {_fmt_value(x): float(x) for x in xs_all}
        else:
            pos = {_fmt_value(x): float(i) for i, x in enumerate(xs_all)}
        others = [k for k in keys if k != p]
        groups: dict[str, list[Mapping[str, Any]]] = {}
        for r in ok:
            label = ", ".join(f"{k}={_fmt_value(r.get(k))}" for k in others)
            groups.setdefault(label, []).append(r)
        if len(groups) > max_lines:
            groups = {f"all {len(groups)} combinations of {', '.join(others)}": ok}
        fig = _new_figure(height=3.8)
        ax = fig.add_subplot(1, 1, 1)
        colors = [f"C{i % 10}" for i in range(len(groups))]
        ys_all = []
        for (label, members), color in zip(groups.items(), colors, strict=True):
            by_x: dict[str, list[float]] = {}
            for r in members:
                by_x.setdefault(_fmt_value(r.get(p)), []).append(float(r[metric]))
            xs = [x for x in pos if x in by_x]
            xv = np.array([pos[x] for x in xs])
            med = np.array([np.median(by_x[x]) for x in xs])
            worst = np.array([(min if metric in _LOWER_IS_WORSE else max)(by_x[x]) for x in xs])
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
        _style(ax)
        if out_dir is not None:
            save_figure(fig, Path(out_dir) / f"sweep_{metric}_vs_{p}.png")
        figures[p] = fig
    return figures


# ------------------------------------------------------------------ the sweep
@dataclass
class SweepResult:
    """Outcome of :func:`run_sweep`.

    Attributes
    ----------
    problem : path of the problem file.
    grid : the converted grid ``{key: [values]}``; ``seeds``: the seeds (``[None]`` if none).
    settings : the fixed settings of every run; ``trials``: trials per run (None: default).
    rows : one dict per (variant, seed), in grid order (see the module docstring).
    aggregate : :func:`aggregate` of the rows.
    out : result directory (None: nothing written).
    computed, reused : runs computed by this call / taken over from a resumed ``rows.csv``.
    elapsed : wall time of the call [s]; ``scheduler``: what ran the tasks.
    """

    problem: str
    grid: dict[str, list[Any]]
    seeds: list[int | None]
    settings: dict[str, Any]
    trials: int | None
    rows: list[dict[str, Any]] = field(default_factory=list)
    aggregate: list[dict[str, Any]] = field(default_factory=list)
    out: Path | None = None
    computed: int = 0
    reused: int = 0
    elapsed: float = 0.0
    scheduler: str = ""

    @property
    def failed(self) -> list[dict[str, Any]]:
        """The rows of runs that raised."""
        return [r for r in self.rows if r.get("status") == "failed"]

    def table(self, metrics: Sequence[str] | None = None, markdown: bool = False) -> str:
        """:func:`format_table` of the aggregate."""
        return format_table(self.aggregate, metrics=metrics, markdown=markdown)

    def column(self, name: str) -> np.ndarray:
        """One column of the rows as an array (None -> NaN for numeric columns)."""
        vals = [r.get(name) for r in self.rows]
        if all(v is None or _is_number(v) for v in vals):
            return np.array([np.nan if v is None else float(v) for v in vals])
        return np.array(vals, dtype=object)


def _default_workers() -> int:
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not on Linux
        return max(1, os.cpu_count() or 1)


def _meta(problem: Path, source: str, grid_keys: Sequence[str], fixed: Mapping[str, Any],
          trials: int | None) -> dict[str, Any]:
    return {"format": FORMAT_VERSION, "problem": str(problem),
            "problem_sha256": hashlib.sha256(source.encode()).hexdigest(),
            "grid_keys": list(grid_keys),
            "settings": {k: _fmt_value(v) for k, v in sorted(fixed.items())},
            "trials": trials}


def _check_meta(path: Path, expected: Mapping[str, Any]) -> None:
    try:
        old = json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        raise SweepError(f"{path}: cannot be read ({exc}); run without --resume") from None
    for key in ("problem_sha256", "grid_keys", "settings", "trials"):
        if old.get(key) != expected.get(key):
            what = {"problem_sha256": "the problem file changed",
                    "grid_keys": "the swept keys differ",
                    "settings": "the fixed --set settings differ",
                    "trials": "the number of trials differs"}[key]
            raise SweepError(f"cannot resume {path.parent}: {what} "
                             f"(was {old.get(key)!r}, now {expected.get(key)!r}); "
                             "use a new --out or run without --resume")


def _progress_printer(total: int, stream: Any = None) -> Callable[..., None]:
    width = len(str(total))

    def show(row: Mapping[str, Any], done: int, failed: int, elapsed: float) -> None:
        out = stream or sys.stdout
        rate = elapsed / done if done else 0.0
        eta = rate * (total - done)
        status = row.get("status", "?")
        if status == "failed":
            detail = f"error: {str(row.get('error'))[:120]}"
        else:
            e = _num(row.get("final_error_norm"))
            detail = f"final |e| {e:.3e}" if e is not None else "no trials"
        print(f"[{done:>{width}}/{total}] {status:<9} {row.get('id') or '(default)'}  {detail}  "
              f"| failures {failed}  elapsed {elapsed:.1f} s  eta {eta:.0f} s",
              file=out, flush=True)

    return show


@contextlib.contextmanager
def _main_not_reimported() -> Iterator[None]:
    """Spawn worker processes without re-running a plain script's top-level code.

    ``multiprocessing`` (spawn/forkserver) makes each child import the parent's main *file*
    as ``__mp_main__``, so an unguarded script (or a notebook exported to ``.py``) that
    calls :func:`run_sweep` would run again in every worker. A main module whose spec is
    named ``__main__`` is not re-imported; the sweep tasks are library functions and never
    need the main module, so this is safe. Restored on exit.
    """
    main = sys.modules.get("__main__")
    if main is None or getattr(main, "__spec__", None) is not None \
            or getattr(main, "__file__", None) is None:
        yield
        return
    main.__spec__ = importlib.machinery.ModuleSpec("__main__", None)
    try:
        yield
    finally:
        main.__spec__ = None


def _open_client(workers: int | None, scheduler: Any, n_tasks: int):
    """(client, cluster, description, close_client); cluster is None unless started here."""
    from distributed import Client

    if scheduler is not None:
        if isinstance(scheduler, Client):
            return scheduler, None, f"existing client {scheduler.scheduler.address}", False
        try:
            client = Client(str(scheduler), timeout="10s")
        except Exception as exc:  # noqa: BLE001 - report the address
            raise SweepError(f"--scheduler {scheduler}: cannot connect ({_one_line(exc)})") \
                from None
        return client, None, f"cluster at {scheduler}", True
    n = workers if workers is not None else _default_workers()
    n = min(n, max(1, n_tasks)) if n >= 1 else n
    cluster = _start_local_cluster(n)
    client = Client(cluster)
    return client, cluster, f"LocalCluster({n} worker process(es) x 1 thread)", True


def _start_local_cluster(n: int):
    from distributed import LocalCluster

    if n < 1:
        raise SweepError(f"--workers: must be >= 1, got {n}")
    try:
        with _main_not_reimported():
            return LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                                dashboard_address=":0", silence_logs=logging.ERROR)
    except Exception as exc:  # noqa: BLE001 - report why
        raise SweepError(f"cannot start a local Dask cluster ({_one_line(exc)})") from None


@contextlib.contextmanager
def local_client(workers: int | None = None) -> Iterator[Any]:
    """A local cluster for several sweeps: ``with local_client(2) as c: run_sweep(...,
    scheduler=c)``.

    Single-threaded worker processes (default: one per usable core), started like the
    cluster of :func:`run_sweep` (safe from an unguarded script); closed on exit. Reusing
    one cluster saves the start-up and the workers' warm-up (imports) of every sweep.
    """
    from distributed import Client

    cluster = _start_local_cluster(workers if workers is not None else _default_workers())
    client = Client(cluster)
    try:
        yield client
    finally:
        client.close()
        cluster.close()


def run_sweep(
    problem_path: str | Path,
    grid: Mapping[str, Sequence[Any]],
    seeds: int | Sequence[int] = 1,
    trials: int | None = None,
    workers: int | None = None,
    scheduler: Any = None,
    out: str | Path | None = None,
    resume: bool = False,
    settings: Mapping[str, Any] | None = None,
    *,
    retry_failed: bool = False,
    progress: bool | Callable[..., None] = True,
    report: bool = True,
    plots: bool = True,
) -> SweepResult:
    """Run a parameter sweep / Monte Carlo study of a problem file on Dask.

    Parameters
    ----------
    problem_path : the problem file.
    grid : ``{setting: [values]}``; the Cartesian product is swept (values as for ``--set``:
        strings are converted to the default's type). ``{}`` runs the defaults only.
    seeds : ``K`` noise seeds per variant (``seed`` setting: base, base+1, ...; the base is
        ``settings["seed"]`` or the problem's default) or an explicit list of seeds.
    trials : trials per run (default: the problem's).
    workers : size of the local cluster (default: the usable cores). Excludes ``scheduler``.
    scheduler : an existing cluster: scheduler address (``tcp://host:port``) or a
        :class:`distributed.Client`; used unchanged (its workers need ``ilc_opt``).
    out : result directory for ``rows.csv``, ``sweep.json``, the report and plots (None:
        keep the rows in memory only).
    resume : continue the sweep in ``out``: finished rows are kept and not recomputed.
    settings : fixed settings of every run (``--set``).
    retry_failed : with ``resume``, recompute the runs that failed before.
    progress : print one line per finished run (done/total, failures, elapsed), or a
        callable ``(row, done, failed, elapsed)``; False for silence.
    report, plots : with ``out``, write ``report.csv``/``report.md`` and the PNGs.

    Returns
    -------
    :class:`SweepResult`.

    Raises
    ------
    SweepError, ValueRangeError
        Bad grid, seeds or settings (before anything runs); resume of a different sweep.
    """
    from distributed import as_completed

    started = time.perf_counter()
    path = Path(problem_path)
    if not path.is_file():
        raise SweepError(f"problem file {str(path)!r} does not exist")
    if workers is not None and scheduler is not None:
        raise SweepError("give either workers (a local cluster) or scheduler, not both")
    if trials is not None and int(trials) < 1:
        raise SweepError(f"--trials: must be >= 1, got {trials}")
    source = path.read_text()
    defaults = problem_defaults(path)
    variants, typed_grid, fixed = expand_variants(defaults, grid, seeds, settings)
    seed_list = list(dict.fromkeys(v.seed for v in variants))
    grid_keys = list(typed_grid)
    columns = _columns(grid_keys)
    result = SweepResult(problem=str(path), grid=typed_grid, seeds=seed_list,
                         settings=fixed, trials=trials, out=Path(out) if out else None)

    done: dict[str, dict[str, Any]] = {}
    writer: _RowWriter | None = None
    out_dir = Path(out) if out is not None else None
    if resume and out_dir is None:
        raise SweepError("resume needs an output directory (out=/--out)")
    if out_dir is not None:
        out_dir.mkdir(parents=True, exist_ok=True)
        rows_path, meta_path = out_dir / ROWS_FILE, out_dir / META_FILE
        meta = _meta(path.resolve(), source, grid_keys, fixed, trials)
        if resume and meta_path.is_file():
            _check_meta(meta_path, meta)
            old, dirty, _ = _load_rows(rows_path, columns, defaults)
            keep = [r for r in old if retry_failed is False or r.get("status") != "failed"]
            if dirty or len(keep) != len(old):
                _rewrite_rows(rows_path, columns, keep)
            done = {r["id"]: r for r in keep}
        else:
            if resume and progress:
                print(f"nothing to resume in {out_dir}: starting the sweep", flush=True)
            for name in (ROWS_FILE, META_FILE, REPORT_CSV, REPORT_MD):
                (out_dir / name).unlink(missing_ok=True)
            for png in out_dir.glob("sweep_*_vs_*.png"):
                png.unlink()
        _atomic_text(meta_path, json.dumps(meta, indent=2) + "\n")
        writer = _RowWriter(rows_path, columns)

    todo = [v for v in variants if v.id not in done]
    result.reused = len(variants) - len(todo)
    show = progress if callable(progress) else (_progress_printer(len(variants))
                                               if progress else None)
    new_rows: dict[str, dict[str, Any]] = {}
    failed = sum(1 for v in variants if done.get(v.id, {}).get("status") == "failed")
    try:
        if todo:
            client, cluster, desc, close = _open_client(workers, scheduler, len(todo))
            result.scheduler = desc
            if progress is True:
                print(f"sweep {path.name}: {len(variants)} run(s) "
                      f"({len(variants) // max(1, len(seed_list))} variant(s) x "
                      f"{len(seed_list)} seed(s)), {len(todo)} to compute"
                      f"{f', {result.reused} finished before' if result.reused else ''}; "
                      f"{desc}", flush=True)
            futures = {}
            try:
                for v in todo:
                    tag = hashlib.sha1(v.id.encode()).hexdigest()[:10]
                    fut = client.submit(run_variant, str(path.resolve()), source,
                                        v.settings(fixed), trials, pure=False,
                                        key=f"ilc_sweep-{tag}-{os.urandom(4).hex()}")
                    futures[fut] = v
                count = result.reused
                for fut in as_completed(list(futures)):
                    v = futures.pop(fut)
                    try:
                        res = fut.result()
                    except Exception as exc:  # noqa: BLE001 - e.g. a killed worker
                        res = {"status": "failed", "error": _one_line(exc), "trials_run": 0,
                               "error_norms": "[]", "worker": "",
                               "finished_at": datetime.now(UTC).isoformat()}
                    row = {c: None for c in columns}
                    row.update({"id": v.id, "variant": v.key, "seed": v.seed, **v.values, **res})
                    if writer is not None:
                        writer.write(row)
                    new_rows[v.id] = row
                    count += 1
                    failed += row["status"] == "failed"
                    if show is not None:
                        show(row, count, failed, time.perf_counter() - started)
            finally:
                for fut in futures:
                    fut.cancel()
                if close:
                    client.close()
                if cluster is not None:
                    cluster.close()
    finally:
        if writer is not None:
            writer.close()
    result.computed = len(new_rows)
    result.rows = [new_rows.get(v.id) or done[v.id] for v in variants]
    result.aggregate = aggregate(result.rows)
    if out_dir is not None and report:
        write_report(out_dir, result.rows, plots=plots)
    result.elapsed = time.perf_counter() - started
    return result
