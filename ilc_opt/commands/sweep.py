"""The ``ilc-opt sweep`` subcommand: parameter sweeps and Monte Carlo runs on Dask.

::

    ilc-opt sweep PROBLEM --grid key=v1,v2,... [--grid ...] [--seeds K] [--trials T]
                  [--workers W | --scheduler ADDRESS] [--out DIR] [--resume] [--force]
                  [--retry-failed] [--set key=value ...] [--no-plots] [--quiet]

Every combination of the ``--grid`` values times ``K`` seeds is one full run of the problem
(what ``ilc-opt run`` computes) on a local Dask cluster sized to the machine, or on the
existing cluster at ``--scheduler``. Rows go to ``DIR/rows.csv`` as runs finish (default
``results/<problem>_sweep``); ``--resume`` continues a killed sweep without recomputing
finished runs. ``--out`` is locked while the sweep runs, and a fresh sweep refuses to
replace files no sweep wrote or a sweep's finished rows (``--force`` replaces them). The
report (median and worst over seeds per variant) is printed and written to
``DIR/report.csv``/``report.md`` with plots of the final metrics vs each swept key.
Exit code 0 when every run finished (converged or diverged), 1 when some run raised (its
row has ``status=failed`` and the message), 2 for bad options.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from ..errors import Interrupted, ValueRangeError

__all__ = ["add_sweep_parser", "cmd_sweep", "parse_grid"]


def add_sweep_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Add the ``sweep`` subcommand to an ``add_subparsers()`` object; return its parser."""
    sw = subparsers.add_parser(
        "sweep", help="parameter sweep / Monte Carlo of a problem on Dask (local or a cluster)")
    sw.add_argument("problem")
    sw.add_argument("--grid", action="append", default=[], metavar="KEY=V1,V2,...",
                    help="swept setting and its values (repeatable; Cartesian product)")
    sw.add_argument("--seeds", type=int, default=1, metavar="K",
                    help="noise seeds per variant: seed, seed+1, ... (default 1)")
    sw.add_argument("--trials", type=int, default=None, help="trials per run")
    where = sw.add_mutually_exclusive_group()
    where.add_argument("--workers", type=int, default=None, metavar="W",
                       help="local cluster worker processes (default: the usable cores)")
    where.add_argument("--scheduler", default=None, metavar="ADDRESS",
                       help="use the existing Dask cluster at ADDRESS (tcp://host:port)")
    sw.add_argument("--out", default=None,
                    help="result directory (default results/<problem>_sweep)")
    sw.add_argument("--resume", action="store_true",
                    help="continue an interrupted sweep; finished runs are not recomputed")
    sw.add_argument("--force", action="store_true",
                    help="without --resume: replace the files or the finished sweep in --out")
    sw.add_argument("--retry-failed", action="store_true",
                    help="with --resume: recompute runs that failed before")
    sw.add_argument("--set", dest="settings", action="append", default=[],
                    metavar="KEY=VALUE", help="fixed setting of every run (repeatable)")
    sw.add_argument("--no-plots", action="store_true", help="skip the plots")
    sw.add_argument("--quiet", action="store_true", help="no per-run progress lines")
    return sw


def parse_grid(items: list[str]) -> dict[str, list[str]]:
    """``["k=v1,v2", ...]`` -> ``{k: ["v1", "v2"]}`` (values stay strings)."""
    grid: dict[str, list[str]] = {}
    for item in items:
        if "=" not in item:
            raise ValueRangeError(f"--grid {item!r}: expected key=v1,v2,...")
        key, text = item.split("=", 1)
        key = key.strip()
        values = [v.strip() for v in text.split(",")]
        if not key or not values or any(v == "" for v in values):
            raise ValueRangeError(f"--grid {item!r}: expected key=v1,v2,... (no empty values)")
        if key in grid:
            raise ValueRangeError(f"--grid {key}: given twice; list all values in one --grid")
        grid[key] = values
    return grid


def cmd_sweep(args: argparse.Namespace) -> int:
    """Run ``ilc-opt sweep``; returns the exit code (see the module docstring)."""
    from ..io._atomic import check_output_dir
    from ..problems.problem import parse_settings, resolve_problem
    from ..sweep import run_sweep

    path = resolve_problem(args.problem)
    out = check_output_dir(args.out, Path("results") / f"{path.stem}_sweep")
    if args.retry_failed and not args.resume:
        raise ValueRangeError("--retry-failed needs --resume")
    try:
        result = run_sweep(path, parse_grid(args.grid), seeds=args.seeds, trials=args.trials,
                           workers=args.workers, scheduler=args.scheduler, out=out,
                           resume=args.resume, settings=parse_settings(args.settings),
                           retry_failed=args.retry_failed, progress=not args.quiet,
                           plots=not args.no_plots, force=args.force)
    except KeyboardInterrupt:
        from ..sweep.storage import ROWS_FILE, read_rows

        done = len(read_rows(out)) if (out / ROWS_FILE).is_file() else 0
        raise Interrupted(f"interrupted; {done} finished run(s) in {out / ROWS_FILE}"
                          + (" (--resume continues)" if done else "")) from None
    print()
    print(result.table())
    failed = result.failed
    diverged = sum(r.get("status") == "diverged" for r in result.rows)
    print(f"\nsweep: {len(result.rows)} run(s) ({result.computed} computed, {result.reused} "
          f"reused), {len(failed)} failed, {diverged} diverged, in {result.elapsed:.1f} s; "
          f"results in {out}")
    if failed:
        for row in failed[:5]:
            print(f"ilc-opt: run {row['id'] or '(default)'} failed: {row['error']}",
                  file=sys.stderr)
        if len(failed) > 5:
            print(f"ilc-opt: ... and {len(failed) - 5} more (see {out / 'rows.csv'})",
                  file=sys.stderr)
        return 1
    return 0
