"""``ilc-opt update``: one learning update from a logged trial (the command-line layer).

::

    ilc-opt update PROBLEM --trial LOG --out NEXT.csv [--set key=value ...]
                   [--format csv|ulog|bag] [--map label=source ...] [--preset px4|ros_enu]
                   [--applied INPUT.csv] [--flight RECORD] [--time-unit us] [--jitter-tol S]
                   [--start S] [--export NEXT.npz|NEXT_BAG ...] [--check-limits]
                   [--model-signals]

Every invocation, with or without log options, is
:func:`ilc_opt.io.logs.update.update_from_log` (typed arguments; this module only maps the
options onto them and prints its report). ``--out`` is always the CSV of
:mod:`ilc_opt.io.logs.export` (``#`` provenance lines, header, one row per sample); the file
format is described in ``docs/plant_protocol.md`` ("Logged flights").
"""

from __future__ import annotations

import argparse
import math
import sys
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from ..io.logs.reading import LogReading

__all__ = ["add_update_parser", "cmd_update", "add_log_reading_options", "log_reading",
           "finite_float"]



def finite_float(text: str) -> float:
    """The argparse type of every float option: a finite number (``nan``/``inf`` are
    refused, as ``--set`` refuses them), else a one-line usage error naming the value."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"must be finite, got {text!r}")
    return value


def add_log_reading_options(parser: argparse.ArgumentParser) -> None:
    """The options that say how to read a logged trial (``update`` and ``identify``)."""
    parser.add_argument("--format", choices=("csv", "ulog", "bag"), default=None,
                        help="log format (default from the suffix: .ulg, bag directory, .csv)")
    parser.add_argument("--map", action="append", default=[], metavar="LABEL=SOURCE",
                        help="take LABEL from a log column/topic field (repeatable)")
    parser.add_argument("--preset", default=None, help="topic preset of the log (px4, ros_enu)")
    parser.add_argument("--applied", default=None,
                        help="CSV of the input flown in the trial, when the log lacks it")
    parser.add_argument("--flight", default=None,
                        help="flight record (NAME.json: sample 0 and the input flown) of a "
                             "ULog; default NAME.json beside NAME.ulg")
    parser.add_argument("--time-unit", default="s", choices=("s", "ms", "us", "ns"),
                        help="unit of a CSV log's time column (default s)")
    parser.add_argument("--jitter-tol", type=finite_float, default=None, metavar="SECONDS",
                        help="timestamp-jitter tolerance (default dt/4)")
    parser.add_argument("--start", type=finite_float, default=None, metavar="SECONDS",
                        help="log time of the trial's first sample (default: see the docs)")


def log_reading(args: argparse.Namespace) -> LogReading:
    """The reading options of :func:`add_log_reading_options` as the one record
    :func:`ilc_opt.io.logs.update.update_from_log` and
    :func:`ilc_opt.io.logs.identify.identify_from_logs` take."""
    from ..io.logs.reading import LogReading

    return LogReading(fmt=args.format, column_map=tuple(args.map), preset=args.preset,
                      time_unit=args.time_unit, jitter_tol=args.jitter_tol, start=args.start,
                      applied=args.applied, flight=args.flight)


def add_update_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Add the ``update`` subcommand to ``subparsers``."""
    upd = subparsers.add_parser("update", help="one learning update from a logged trial")
    upd.add_argument("problem")
    upd.add_argument("--trial", required=True,
                     help="logged trial: CSV (time + labels), PX4 ULog or ROS 2 bag")
    upd.add_argument("--out", required=True,
                     help="CSV for the next trial's ILC input (with its prediction)")
    upd.add_argument("--set", dest="settings", action="append", default=[],
                     metavar="KEY=VALUE")
    add_log_reading_options(upd)
    upd.add_argument("--export", action="append", default=[], metavar="PATH",
                     help="also export the next input + prediction (.csv, .npz, bag dir)")
    upd.add_argument("--check-limits", action="store_true",
                     help="refuse to write an input whose prediction breaks a constraint")
    upd.add_argument("--model-signals", action="store_true",
                     help="take auxiliary signals a constraint needs but the log lacks "
                          "(e.g. U1..U4) from the model along the logged states")
    return upd


def cmd_update(args: argparse.Namespace) -> int:
    """Run ``ilc-opt update`` (see the module docstring)."""
    from ..io.logs.update import update_from_log
    from ..problems.problem import parse_settings, resolve_problem
    from .loading import load_problem

    path = resolve_problem(args.problem)
    problem = load_problem(path, parse_settings(args.settings))
    update_from_log(
        problem, args.trial, args.out, log_reading(args), exports=args.export,
        check_limits=args.check_limits,
        signal_source="model" if args.model_signals else "measured",
        report=lambda line: print(line, flush=True),
        warn=lambda w: print(f"ilc-opt: warning: {w}", file=sys.stderr),
        protect={"the problem file": path})
    return 0
