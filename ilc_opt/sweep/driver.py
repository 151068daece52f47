"""The sweep driver: :func:`run_sweep` submits the variants to Dask and collects the rows."""

from __future__ import annotations

import contextlib
import hashlib
import os
import sys
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np

from ..io._lock import DirectoryLocked, directory_lock
from ..learning.views import frame
from ..problems.domain import ERROR_NORM, MetricRegistry, MetricSpec
from .cluster import open_client
from .errors import SweepError
from .report import aggregate, format_table, is_number, write_report
from .run import finite_number, one_line, run_variant
from .storage import METRIC_PREFIXES, RowWriter, open_out_dir, row_columns, sweep_meta
from .variants import expand_variants, problem_defaults

__all__ = ["SweepResult", "run_sweep"]


@dataclass
class SweepResult:
    """Outcome of :func:`run_sweep`.

    Attributes
    ----------
    problem : path of the problem file.
    grid : the converted grid ``{key: [values]}``; ``seeds``: the seeds (``[None]`` if none).
    settings : the fixed settings of every run; ``trials``: trials per run (None: default).
    rows : one dict per (variant, seed), in grid order (see the :mod:`ilc_opt.sweep` docstring).
    metrics : the problem's metric registry (the ``first_*``/``final_*`` columns).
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
    metrics: MetricRegistry = field(default_factory=MetricRegistry)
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

    def table(self, metrics: Sequence[MetricSpec] | None = None, markdown: bool = False) -> str:
        """:func:`format_table` of the aggregate (default: the ``brief`` metrics)."""
        return format_table(self.aggregate, self.metrics.brief() if metrics is None else metrics,
                            markdown=markdown)

    def to_pandas(self) -> Any:
        """The rows as a :class:`pandas.DataFrame`, one per (variant, seed) in grid order:
        ``id``, ``variant``, ``seed``, the grid keys (typed, one column per swept setting),
        the status, ``first_<m>`` / ``final_<m>`` of every metric, ``error_norms`` (the
        per-trial list as JSON text) and the run's record; the metric columns' units in
        ``df.attrs["units"]``, the fixed settings in ``df.attrs["settings"]``.

        Raises
        ------
        MissingExtra
            pandas is not installed (``pip install 'ilc_opt[analysis]'``).
        """
        units = {prefix + name: unit for name, unit in self.metrics.units().items()
                 for prefix in METRIC_PREFIXES}
        return frame(self.rows, units=units, index=None,
                     attrs={"problem": self.problem, "settings": dict(self.settings)})

    def column(self, name: str) -> np.ndarray:
        """One column of the rows as an array (None -> NaN for numeric columns)."""
        vals = [r.get(name) for r in self.rows]
        if all(v is None or is_number(v) for v in vals):
            return np.array([np.nan if v is None else float(v) for v in vals])
        return np.array(vals, dtype=object)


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
            e = finite_number(row.get(f"final_{ERROR_NORM.name}"))
            detail = f"final |e| {e:.3e}" if e is not None else "no trials"
        print(f"[{done:>{width}}/{total}] {status:<9} {row.get('id') or '(default)'}  {detail}  "
              f"| failures {failed}  elapsed {elapsed:.1f} s  eta {eta:.0f} s",
              file=out, flush=True)

    return show


@contextlib.contextmanager
def _locked(out_dir: Path | None) -> Iterator[None]:
    """Hold the lock of the sweep's result directory (nothing without one)."""
    if out_dir is None:
        yield
        return
    if out_dir.exists() and not out_dir.is_dir():
        raise SweepError(f"{out_dir}: exists and is not a directory")
    try:
        with directory_lock(out_dir):
            yield
    except DirectoryLocked as exc:
        raise SweepError(f"{out_dir}: in use by another sweep or run (process "
                         f"{exc.holder or '?'}); wait for it to end or choose another "
                         "--out") from None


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
    force: bool = False,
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
    force : replace the files of ``out`` that no sweep wrote, or a finished sweep, when
        not resuming (refused otherwise). ``out`` is locked for the whole sweep: a second
        sweep into it is refused while the first runs.

    Returns
    -------
    :class:`SweepResult`.

    Raises
    ------
    SweepError, ValueRangeError
        Bad grid, seeds or settings (before anything runs); resume of a different sweep;
        ``out`` in use by another sweep, or holding results a fresh sweep would delete.
    ProblemFileError
        The problem does not build with its defaults and the fixed ``settings`` (it is
        built once before the runs, for the metric registry that names the row columns).
    """
    from distributed import as_completed

    from ..io.metrics import metric_registry
    from ..problems.problem import build_problem

    started = time.perf_counter()
    path = Path(problem_path)
    if not path.is_file():
        raise SweepError(f"problem file {str(path)!r} does not exist")
    if workers is not None and scheduler is not None:
        raise SweepError("give either workers (a local cluster) or scheduler, not both")
    if trials is not None and int(trials) < 1:
        raise SweepError(f"--trials: must be >= 1, got {trials}")
    source = path.read_bytes()  # as it is: the file's own coding line decodes it
    defaults = problem_defaults(path)
    variants, typed_grid, fixed = expand_variants(defaults, grid, seeds, settings)
    seed_list = list(dict.fromkeys(v.seed for v in variants))
    grid_keys = list(typed_grid)
    registry = metric_registry(build_problem(path, **fixed))
    columns = row_columns(grid_keys, registry)
    result = SweepResult(problem=str(path), grid=typed_grid, seeds=seed_list,
                         settings=fixed, trials=trials, metrics=registry,
                         out=Path(out) if out else None)

    out_dir = Path(out) if out is not None else None
    if resume and out_dir is None:
        raise SweepError("resume needs an output directory (out=/--out)")
    with _locked(out_dir):
        done: dict[str, dict[str, Any]] = {}
        writer: RowWriter | None = None
        if out_dir is not None:
            meta = sweep_meta(path.resolve(), source, grid_keys, fixed, trials, registry)
            done, writer = open_out_dir(out_dir, meta, columns, defaults, resume, retry_failed,
                                             announce=bool(progress), force=force)

        todo = [v for v in variants if v.id not in done]
        result.reused = len(variants) - len(todo)
        show = progress if callable(progress) else (_progress_printer(len(variants))
                                                   if progress else None)
        new_rows: dict[str, dict[str, Any]] = {}
        failed = sum(1 for v in variants if done.get(v.id, {}).get("status") == "failed")
        try:
            if todo:
                client, cluster, desc, close = open_client(workers, scheduler, len(todo))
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
                            res = {"status": "failed", "error": one_line(exc), "trials_run": 0,
                                   "error_norms": "[]", "worker": "",
                                   "finished_at": datetime.now(UTC).isoformat()}
                        row: dict[str, Any] = {c: None for c in columns}
                        row.update({"id": v.id, "variant": v.key, "seed": v.seed, **v.values,
                                    **res})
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
        result.aggregate = aggregate(result.rows, registry)
        if out_dir is not None and report:
            write_report(out_dir, result.rows, registry, plots=plots)
        result.elapsed = time.perf_counter() - started
    return result
