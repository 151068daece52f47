"""The ``ilc-opt`` command.

::

    ilc-opt run PROBLEM [--trials K] [--out DIR] [--set key=value ...] [--resume]
    ilc-opt update PROBLEM --trial LOG --out NEXT.csv [--set key=value ...]
                   [--format csv|ulog|bag] [--map label=source ...] [--preset px4]
                   [--applied INPUT.csv] [--time-unit us] [--jitter-tol S] [--start S]
                   [--export NEXT.npz|NEXT_BAG ...] [--check-limits]
    ilc-opt list [--dir problems]
    ilc-opt plot DIR [--problem PROBLEM]
    ilc-opt bench [--quick] [--json FILE]
    ilc-opt sweep PROBLEM --grid key=v1,v2 [--grid ...] [--seeds K] [--workers W | --scheduler A]

``PROBLEM`` is a path to a problem file or the name of one in ``./problems``. Bad
options, unknown ``--set`` keys and bad values give a one-line error and exit code 2;
a run that diverges or whose solver fails exits with 1 after saving every finished trial.
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Sequence
from pathlib import Path

from .errors import IlcError
from .sweep_cli import add_sweep_parser, cmd_sweep

__all__ = ["main"]

EXIT_USAGE = 2


class _Parser(argparse.ArgumentParser):
    """argparse with one-line errors and exit code 2."""

    def error(self, message: str) -> None:  # type: ignore[override]
        print(f"ilc-opt: error: {message}", file=sys.stderr)
        raise SystemExit(EXIT_USAGE)


def resolve_problem(name: str) -> Path:
    """A problem file path from a path or a bare name in ``./problems``."""
    path = Path(name)
    if path.is_file():
        return path
    for cand in (Path("problems") / name, Path("problems") / f"{name}.py"):
        if cand.is_file():
            return cand
    raise IlcError(f"problem {name!r} not found (no such file, nor problems/{name}.py)")


def _parser() -> argparse.ArgumentParser:
    p = _Parser(prog="ilc-opt", description="Model-based iterative learning control studies.")
    sub = p.add_subparsers(dest="command", required=True, parser_class=_Parser)
    run = sub.add_parser("run", help="run the trials of a problem and write results + plots")
    run.add_argument("problem")
    run.add_argument("--trials", type=int, default=None, help="number of trials")
    run.add_argument("--out", default=None, help="result directory (default results/<name>)")
    run.add_argument("--set", dest="settings", action="append", default=[],
                     metavar="KEY=VALUE", help="override a problem setting (repeatable)")
    run.add_argument("--resume", action="store_true",
                     help="continue an interrupted run from its last finished trial")
    run.add_argument("--no-plots", action="store_true", help="skip the plots")
    run.add_argument("--quiet", action="store_true", help="no progress display")
    upd = sub.add_parser("update", help="one learning update from a logged trial (CSV)")
    upd.add_argument("problem")
    upd.add_argument("--trial", required=True, help="logged trial CSV (time + labels)")
    upd.add_argument("--out", required=True, help="CSV for the next trial's ILC input")
    upd.add_argument("--set", dest="settings", action="append", default=[],
                     metavar="KEY=VALUE")
    upd.add_argument("--format", choices=("csv", "ulog", "bag"), default=None,
                     help="log format (default from the suffix: .ulg, bag directory, .csv)")
    upd.add_argument("--map", action="append", default=[], metavar="LABEL=SOURCE",
                     help="take LABEL from a log column/topic field (repeatable)")
    upd.add_argument("--preset", default=None, help="topic preset of the log (px4)")
    upd.add_argument("--applied", default=None,
                     help="CSV of the input flown in the trial, when the log lacks it")
    upd.add_argument("--time-unit", default=None, choices=("s", "ms", "us", "ns"),
                     help="unit of a CSV log's time column (default s)")
    upd.add_argument("--jitter-tol", type=float, default=None, metavar="SECONDS",
                     help="timestamp-jitter tolerance (default dt/4)")
    upd.add_argument("--start", type=float, default=None, metavar="SECONDS",
                     help="log time of the trial's first sample (default: see the docs)")
    upd.add_argument("--export", action="append", default=[], metavar="PATH",
                     help="also export the next input + prediction (.csv, .npz, bag dir)")
    upd.add_argument("--check-limits", action="store_true",
                     help="refuse to write an input whose prediction breaks a constraint")
    lst = sub.add_parser("list", help="list the problem files")
    lst.add_argument("--dir", default="problems")
    plot = sub.add_parser("plot", help="re-draw the plots of a result directory")
    plot.add_argument("directory")
    plot.add_argument("--problem", default=None, help="problem file (for task geometry)")
    bench = sub.add_parser("bench", help="performance benchmark (per-phase timings)")
    bench.add_argument("--quick", action="store_true")
    bench.add_argument("--json", default=None)
    add_sweep_parser(sub)
    return p


def _progress(row: dict, total: int) -> str:
    err = row["error_norm"]
    parts = [f"trial {row['trial'] + 1:>3}/{total}",
             f"|e| {err:.3e}" if err is not None else "|e| non-finite"]
    if row.get("p2p_error_max") is not None:
        parts.append(f"p2p max {row['p2p_error_max']:.3e}")
    if row.get("waypoint_error_max") is not None:
        parts.append(f"waypoint max {row['waypoint_error_max']:.3f} m")
    if row.get("cable_deviation_max") is not None:
        parts.append(f"cable {row['cable_deviation_max']:.3f} m")
    if row.get("dock_speed") is not None:
        parts.append(f"dock {row['dock_position_error']:.3f} m {row['dock_speed']:.3f} m/s")
    if row.get("rotor_speed_max") is not None:
        parts.append(f"rotors {row['rotor_speed_min']:.0f}..{row['rotor_speed_max']:.0f} rad/s")
    if row.get("update_seconds") is not None:
        parts.append(f"{row['solver']} {row['update_seconds']:.2f} s")
    return "  ".join(parts)


def cmd_run(args: argparse.Namespace) -> int:
    from .metrics import trial_metrics
    from .problem import build_problem, parse_settings
    from .report import PLOT_FILES
    from .results import ResultStore

    path = resolve_problem(args.problem)
    problem = build_problem(path, **parse_settings(args.settings))
    trials = args.trials if args.trials is not None else problem.trials
    if trials < 1:
        raise IlcError(f"--trials: must be >= 1, got {trials}")
    out = Path(args.out) if args.out else Path("results") / path.stem
    history = None
    if args.resume:
        store = ResultStore(out)
        history = store.load_history()
        print(f"resuming {out}: {len(history)} finished trial(s)")
    else:
        # start afresh, deleting only what a run writes (never the rest of the directory)
        store = ResultStore(out)
        store.clear()
        for name in PLOT_FILES:
            (out / name).unlink(missing_ok=True)
        store.write_meta(problem.name, problem.settings, _labels(problem), problem.reference,
                         problem.dt)
    started = time.perf_counter()

    def on_trial(record, hist) -> None:
        row = trial_metrics(problem, record)
        store.save_trial(record, row)
        if not args.quiet:
            print(_progress(row, trials), flush=True)

    history = problem.run(trials, history=history, callback=on_trial)
    store.set_status(history.status, history.message)
    if not args.no_plots:
        from .report import draw_plots

        draw_plots(out, problem=problem, history=history)
    elapsed = time.perf_counter() - started
    print(f"{history.status}: {len(history)} trial(s) in {elapsed:.1f} s; results in {out}")
    if history.status != "completed":
        print(f"ilc-opt: {history.message}", file=sys.stderr)
        return 1
    return 0


def _labels(problem) -> dict:
    m = problem.model
    if m is None:
        return {"outputs": list(problem.reference.labels)}
    return {"states": list(m.state_labels), "inputs": list(m.input_labels),
            "outputs": list(m.output_labels), "signals": list(m.signal_labels)}


def cmd_update(args: argparse.Namespace) -> int:
    from .logged import update_from_log
    from .problem import build_problem, parse_settings

    path = resolve_problem(args.problem)
    problem = build_problem(path, **parse_settings(args.settings))
    from .logs.update import run_update, uses_log_options

    if uses_log_options(args):
        return run_update(problem, args)
    info = update_from_log(problem, args.trial, args.out)
    print(f"wrote {args.out}: next-trial input for {info['N']} samples "
          f"(error norm of the logged trial {info['error_norm']:.3e}, law {info['law']})")
    return 0


def cmd_list(args: argparse.Namespace) -> int:
    from .problem import problem_description

    files = sorted(Path(args.dir).glob("*.py"))
    if not files:
        raise IlcError(f"no problem files in {args.dir!r}")
    width = max(len(f.stem) for f in files)
    for f in files:
        if f.stem.startswith("_"):
            continue
        print(f"{f.stem:<{width}}  {problem_description(f)}")
    return 0


def cmd_plot(args: argparse.Namespace) -> int:
    from .problem import build_problem
    from .report import draw_plots
    from .results import ResultStore

    summary = ResultStore(args.directory).summary()
    name = args.problem or summary.get("problem")
    problem = None
    if name:
        try:
            path = resolve_problem(name)
        except IlcError:
            path = None  # geometry plots need the problem file; the others do not
        if path is not None:
            problem = build_problem(path, **dict(summary.get("settings") or {}))
    written = draw_plots(Path(args.directory), problem=problem)
    print(f"wrote {len(written)} plot(s) in {args.directory}")
    return 0


def cmd_bench(args: argparse.Namespace) -> int:
    from .bench import run_bench

    run_bench(quick=args.quick, json_path=args.json)
    return 0


COMMANDS = {"run": cmd_run, "update": cmd_update, "list": cmd_list, "plot": cmd_plot,
            "bench": cmd_bench, "sweep": cmd_sweep}


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``ilc-opt`` console script."""
    args = _parser().parse_args(argv)
    try:
        return COMMANDS[args.command](args)
    except IlcError as exc:
        msg = str(exc).strip().replace("\n", "; ")
        print(f"ilc-opt: error: {msg}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        print("ilc-opt: interrupted; finished trials are saved (use --resume)", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
