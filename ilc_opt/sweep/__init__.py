"""Batch studies: parameter sweeps and Monte Carlo runs of a problem on Dask.

A sweep runs one problem file for every combination of a grid of its ``--set`` settings
(the keys of the problem's ``DEFAULTS``, converted like ``--set`` values) times ``K`` noise
seeds (the ``seed`` setting). Every (variant, seed) is a full run -- build the problem, run
its trials, measure every trial -- exactly what ``ilc-opt run`` computes, executed as one
task on Dask's distributed scheduler: a :class:`~distributed.LocalCluster` of single-threaded
worker processes sized to the machine by default, or an existing cluster (``scheduler=``
address or :class:`~distributed.Client`), used unchanged.

Results are one row per (variant, seed) (:func:`~ilc_opt.sweep.storage.row_columns`): the first-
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

from .cluster import local_client
from .driver import SweepResult, run_sweep
from .errors import SweepError
from .report import aggregate, format_table, plot_sweep, write_report
from .run import run_variant
from .storage import META_FILE, ROWS_FILE, read_metrics, read_rows
from .variants import Variant, expand_variants, problem_defaults, variant_key

__all__ = [
    "SweepError",
    "Variant",
    "SweepResult",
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
    "read_metrics",
    "plot_sweep",
]
