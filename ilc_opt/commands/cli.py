"""The ``ilc-opt`` command.

::

    ilc-opt run PROBLEM [--trials K] [--out DIR] [--set key=value ...] [--resume] [--force]
    ilc-opt update PROBLEM --trial LOG --out NEXT.csv [--set key=value ...]
                   [--format csv|ulog|bag] [--map label=source ...] [--preset px4|ros_enu]
                   [--applied INPUT.csv] [--flight RECORD] [--time-unit us] [--jitter-tol S]
                   [--start S] [--export NEXT.npz|NEXT_BAG ...] [--check-limits]
                   [--model-signals]  (ilc_opt.commands.update)
    ilc-opt fly PROBLEM --input NEXT.csv [--url MAVLINK] [--dry-run] [--record FLIGHT.json]
    ilc-opt list [--dir problems]
    ilc-opt plot DIR [--problem PROBLEM]
    ilc-opt bench [--quick] [--json FILE]
    ilc-opt sweep PROBLEM --grid key=v1,v2 [--grid ...] [--seeds K] [--workers W | --scheduler A]

``PROBLEM`` is a path to a problem file or the name of one in ``./problems``. Bad
options, unknown ``--set`` keys and bad values give a one-line error and exit code 2;
a run that diverges or whose solver fails exits with 1 after saving every finished trial;
Ctrl-C records the status ``"interrupted"`` and exits with 130, saying how many finished
trials (or sweep runs) were saved.

``run`` holds an exclusive lock on ``--out``, refuses to replace files no run wrote there,
the results of a different run or the trials of the same one (``--force`` to replace), and
``--resume`` refuses to continue a run recorded with another problem or other settings
(``--force`` to continue anyway); it says before the first trial how much a large run will
write, and refuses one that the disk cannot hold. ``plot`` reads a results directory as
data: it imports a problem file only when one is named with ``--problem`` (which must be
the recorded file). No command writes through a symbolic link or into one of its inputs
(``ilc_opt.io._atomic``). Every float option is finite; an unknown ``MPLBACKEND`` is replaced
by ``Agg``.
"""

from __future__ import annotations

import argparse
import os
import re
import signal
import sys
import threading
import time
import warnings
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TextIO

from ..errors import CompileNote, IlcError, IlcWarning, Interrupted
from ..problems.domain import ERROR_NORM, TRUST_RADIUS, UPDATE_SECONDS, MetricRegistry
from .identify import add_identify_parser, cmd_identify
from .sweep import add_sweep_parser, cmd_sweep
from .update import add_update_parser, cmd_update, finite_float

__all__ = ["main"]

EXIT_USAGE = 2
EXIT_FAILED = 1
EXIT_INTERRUPTED = 130
#: largest ``--trials`` (every trial rewrites the summary)
MAX_TRIALS = 100_000
#: a run whose trial files exceed this size is announced with its estimate
NOTE_BYTES = 1 << 30


class _Parser(argparse.ArgumentParser):
    """argparse with one-line errors and exit code 2."""

    def error(self, message: str) -> None:  # type: ignore[override]
        print(f"ilc-opt: error: {message}", file=sys.stderr)
        raise SystemExit(EXIT_USAGE)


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
    run.add_argument("--force", action="store_true",
                     help="replace files or a different run in --out; resume despite "
                          "changed settings")
    run.add_argument("--no-plots", action="store_true", help="skip the plots")
    run.add_argument("--quiet", action="store_true", help="no progress display")
    fly = sub.add_parser("fly", help="fly an input file on a vehicle (a PX4 problem: MAVLink)")
    fly.add_argument("problem")
    fly.add_argument("--input", required=True,
                     help="CSV of the ILC input to fly (what update --out wrote)")
    fly.add_argument("--url", default="udpin:0.0.0.0:14550",
                     help="MAVLink endpoint of the vehicle (pymavlink connection string)")
    fly.add_argument("--dry-run", action="store_true",
                     help="check and print what would be flown; send nothing")
    fly.add_argument("--record", default=None,
                     help="write the flight record (sample 0, the input flown) here")
    fly.add_argument("--corridor", type=finite_float, default=2.0, metavar="METRES",
                     help="largest distance of a setpoint from the task's path")
    fly.add_argument("--min-altitude", type=finite_float, default=0.5, metavar="METRES",
                     help="lowest setpoint altitude above the take-off point")
    fly.add_argument("--timeout", type=finite_float, default=30.0, metavar="SECONDS",
                     help="how long to wait for the vehicle's heartbeat")
    fly.add_argument("--set", dest="settings", action="append", default=[],
                     metavar="KEY=VALUE")
    add_update_parser(sub)
    add_identify_parser(sub)
    lst = sub.add_parser("list", help="list the problem files")
    lst.add_argument("--dir", default="problems")
    plot = sub.add_parser("plot", help="re-draw the plots of a result directory")
    plot.add_argument("directory")
    plot.add_argument("--problem", default=None,
                      help="problem file to import for the task geometry plots (code: "
                           "name only files you trust)")
    bench = sub.add_parser("bench", help="performance benchmark (per-phase timings)")
    bench.add_argument("--quick", action="store_true")
    bench.add_argument("--json", default=None)
    add_sweep_parser(sub)
    return p


def _progress(row: dict, total: int, metrics: MetricRegistry) -> str:
    """One line per finished trial (0-based, with the count): every ``brief`` metric of
    the registry that the row has, the groups the trial violated (in their units), the
    active rows per group of the update computed from it, the violated trials of the last
    ones beside the stated probability of each chance group, the trust-region radius (as a
    fraction of the initial one, ``*`` when the step reached it) and the solver with the
    update time; with parameter estimation, the estimates (``(prior)``: not identified)."""
    j = int(row["trial"])
    parts = [f"trial {j:>3} [{j + 1}/{total}]"]
    for spec in metrics.brief():
        value = row.get(spec.name)
        if value is not None:
            parts.append(spec.show(value))
        elif spec is ERROR_NORM:
            parts.append(f"{spec.label} non-finite")
    for word, targets in (("viol", False), ("off target", True)):
        shown = [f"{spec.label.removesuffix(' violation').removesuffix(' off target')} "
                 f"{row[spec.name]:.3g}" + (f" {spec.unit}" if spec.unit else "")
                 for spec in metrics.of_kind("violation")
                 if spec.name.startswith("violation_") and spec.target == targets
                 and (row.get(spec.name) or 0) > 1e-9]
        if shown:
            parts.append(f"{word} " + ", ".join(shown))
    counts = [(spec.label.removesuffix(" active"), row[spec.name])
              for spec in metrics.of_kind("activity")
              if spec.name.startswith("active_") and row.get(spec.name) is not None]
    if counts:
        shown = [f"{name} {n}" for name, n in counts if n]
        parts.append("active " + (", ".join(shown) if shown else "0"))
    chance = row.get("chance") or {}
    if chance:
        parts.append("rate " + ", ".join(f"{name} {c['violated']}/{c['trials']} (p {c['p']:g})"
                                         for name, c in chance.items()))
    if row.get(TRUST_RADIUS.name) is not None:
        parts.append(f"trust {row[TRUST_RADIUS.name]:.2g}x"
                     + ("*" if row.get("trust_active") else ""))
    est = row.get("estimate")
    if isinstance(est, dict):
        parts.append("fit " + " ".join(
            f"{lab} {e['value']:.4g}" + ("" if e["identified"] else "(prior)")
            for lab, e in est["parameters"].items()))
    if row.get(UPDATE_SECONDS.name) is not None:
        parts.append(f"{row['solver']} {row[UPDATE_SECONDS.name]:.2f} s")
    return "  ".join(parts)


def _new_warnings(row: dict, seen: set[str]) -> list[str]:
    """The row's update warnings not shown before (numbers ignored when comparing)."""
    out = []
    for w in row.get("warnings") or ():
        key = re.sub(r"[-+]?\d[\d.e+-]*", "#", str(w))
        if key not in seen:
            seen.add(key)
            out.append(f"ilc-opt: warning: trial {row['trial']}: {w}")
    return out


def cmd_run(args: argparse.Namespace) -> int:
    from ..io._atomic import check_output_dir
    from ..io.metrics import metric_registry
    from ..io.results import ResultStore
    from ..plots.report import plot_files
    from ..problems.problem import build_problem, check_problem, parse_settings, resolve_problem
    from ..problems.time_scaling import LEARN_SLOW, LEARN_SLOW_TRIALS
    from .loading import load_problem

    path = resolve_problem(args.problem)
    settings = parse_settings(args.settings)
    slow = (settings.pop(LEARN_SLOW, "off"), settings.pop(LEARN_SLOW_TRIALS, None))
    problem = load_problem(path, settings, quiet=args.quiet)
    trials = args.trials if args.trials is not None else problem.trials
    if not 1 <= trials <= MAX_TRIALS:
        raise IlcError(f"--trials: must be in 1..{MAX_TRIALS}, got {trials}")
    check_problem(problem, trials, dry_update=True)
    missing = problem.missing_units()
    if missing and not args.quiet:
        shown = ", ".join(missing[:6]) + (f", ... ({len(missing)} labels)"
                                          if len(missing) > 6 else "")
        print(f"ilc-opt: note: no unit declared for {shown}; declare them with "
              "Problem(units={...})", file=sys.stderr)
    out = check_output_dir(args.out, Path("results") / path.stem)
    if str(slow[0]).strip().lower() != "off":
        return _run_learn_slow(args, path, settings, problem, out, *slow)
    _check_result_size(problem, trials, out, quiet=args.quiet)
    registry = metric_registry(problem)
    if args.resume and not out.is_dir():
        raise IlcError(f"{out}: nothing to resume (no such directory)")
    store = ResultStore(out)
    with store.locked():
        history = None
        if args.resume:
            changed = store.check_resume(problem.name, problem.settings, path, force=args.force)
            history = store.load_history()
            print(f"resuming {out}: {len(history)} finished trial(s)"
                  + (f" (--force: {'; '.join(changed)})" if changed else ""))
        else:
            store.prepare_fresh(problem.name, problem.settings, path, force=args.force,
                                may_write=plot_files(problem))
        store.write_meta(problem.name, problem.settings, _labels(problem), problem.reference,
                         problem.dt, metrics=registry.to_list(), problem_file=path,
                         units=problem.signal_units())
        attach = getattr(problem.plant, "attach_results", None)
        if callable(attach):  # a plant that keeps files of its own (flight logs)
            attach(store.directory, store.claim)
        return _run_trials(args, problem, store, trials, history, registry,
                           rebuild=lambda s: build_problem(path, **{**settings, "time_scale": s}),
                           prechecked=True)


def _run_learn_slow(args: argparse.Namespace, path: Path, settings: dict, problem, out: Path,
                    value: str, per_scale: str | None) -> int:
    """``--set learn_slow=on|<scale>``: learn the timed task slow, then faster
    (:func:`ilc_opt.problems.time_scaling.run_time_scaled`), each stage a results directory
    ``time_scale_<s>`` in ``out`` and the stages in ``out/summary.json``."""
    from ..io.metrics import metric_registry
    from ..io.results import ResultStore
    from ..plots.report import plot_files
    from ..problems.problem import build_problem
    from ..problems.time_scaling import (
        LEARN_SLOW,
        LEARN_SLOW_TRIALS,
        TRIALS_PER_SCALE,
        learn_slow_start,
        run_time_scaled,
    )

    if "time_scale" not in problem.settings:
        raise IlcError(f"--set {LEARN_SLOW}: problem {problem.name!r} has no time_scale "
                       "setting (it is no timed task)")
    if args.resume:
        raise IlcError(f"--set {LEARN_SLOW}: --resume is not supported; run it again")
    try:
        trials = TRIALS_PER_SCALE if per_scale is None else int(per_scale)
    except ValueError:
        trials = 0
    if trials < 1:
        raise IlcError(f"--set {LEARN_SLOW_TRIALS}={per_scale}: expected an integer >= 1")
    target = float(problem.settings["time_scale"])

    def build(s: float):
        return build_problem(path, **{**settings, "time_scale": s})

    start = learn_slow_start(build, value, target)
    recorded = {**problem.settings, LEARN_SLOW: str(value), LEARN_SLOW_TRIALS: trials}
    top = ResultStore(out)

    def stage(p, s: float, k: int):
        store = ResultStore(out / f"time_scale_{s:.4g}")
        registry = metric_registry(p)
        with store.locked():
            store.prepare_fresh(p.name, p.settings, path, force=args.force,
                                may_write=plot_files(p))
            store.write_meta(p.name, p.settings, _labels(p), p.reference, p.dt,
                             metrics=registry.to_list(), problem_file=path,
                             units=p.signal_units())
            _run_trials(args, p, store, k, None, registry, prefix=f"time_scale {s:.4g}  ")
        return store.load_history(allow_empty=True)

    with top.locked():
        top.prepare_fresh(problem.name, recorded, path, force=args.force)
        top.write_meta(problem.name, recorded, _labels(problem), None, problem.dt,
                       problem_file=path, units=problem.signal_units())
        try:
            run = run_time_scaled(build, start, target, trials_per_scale=trials,
                                  run_stage=stage)
        except BaseException as exc:  # the stages kept their trials; say how it ended
            top.set_status("interrupted" if isinstance(exc, KeyboardInterrupt) else "failed",
                           f"{type(exc).__name__}: {exc}")
            raise
        top.note(LEARN_SLOW, run.summary())
        top.set_status("completed", run.message())
    print(run.message())
    return 0 if run.fastest is not None else EXIT_FAILED


def _check_result_size(problem, trials: int, out: Path, *, quiet: bool) -> None:
    """Refuse a run whose trial files cannot fit on the disk of ``out``; note one above
    :data:`NOTE_BYTES` (the size is said before the first trial, not found at the end)."""
    import numpy as np

    from ..core.sizing import check_disk, estimate_result_bytes, format_bytes

    m, ref = problem.model, problem.reference
    if m is not None:
        size = estimate_result_bytes(ref.N, m.nx, m.nu, m.ny, len(m.signal_labels), trials)
    else:
        nu = 0 if problem.u0 is None else np.shape(problem.u0)[1]
        size = estimate_result_bytes(ref.N, 0, nu, ref.ny, 0, trials)
    check_disk(size, out, f"--trials {trials}")
    if size > NOTE_BYTES and not quiet:
        print(f"ilc-opt: note: {trials} trial(s) will write about {format_bytes(size)} to "
              f"{out}", file=sys.stderr)


class _SigintLatch:
    """Ctrl-C during a run, remembered: the handler raises KeyboardInterrupt as Python's
    default does and also sets a flag that the end of every trial checks. Python drops an
    exception raised while a ``__del__`` method or a callback of a library runs ("Exception
    ignored in ..."), so a Ctrl-C landing there would be lost; the flag ends the run after
    the trial in progress instead. Installed only in the main thread; the previous handler
    is restored on exit."""

    def __init__(self) -> None:
        self.pending = False
        self._previous: object = None
        self._previous_term: object = None

    def _handler(self, signum: int, frame: object) -> None:
        self.pending = True
        raise KeyboardInterrupt

    def check(self) -> None:
        """Raise KeyboardInterrupt if a Ctrl-C arrived (and was swallowed)."""
        if self.pending:
            raise KeyboardInterrupt

    def __enter__(self) -> _SigintLatch:
        if threading.current_thread() is threading.main_thread():
            self._previous = signal.signal(signal.SIGINT, self._handler)
            # a termination request (kill, a scheduler) ends the run as Ctrl-C does: the
            # finished trials are kept and a plant's processes stopped
            self._previous_term = signal.signal(signal.SIGTERM, self._handler)
        return self

    def __exit__(self, *exc: object) -> None:
        if self._previous is not None:
            signal.signal(signal.SIGINT, self._previous)  # type: ignore[arg-type]
            signal.signal(signal.SIGTERM, self._previous_term)  # type: ignore[arg-type]
            self._previous = None


def _run_trials(args: argparse.Namespace, problem, store, trials: int, history,
                registry: MetricRegistry, rebuild=None, prefix: str = "",
                prechecked: bool = False) -> int:
    """Run the trials into the locked ``store``; record how the run ended, whatever ends it.

    When limit groups stayed violated (:func:`ilc_opt.problems.feasibility.persistently_violated`)
    and the problem has a ``time_scale`` setting, the time scale at which the model meets
    them (``rebuild(s)``: the problem at scale ``s``) is added to the message, which
    ``summary.json`` keeps. ``prefix`` starts every progress line; ``prechecked``: the
    first update was checked before anything was written (it is not checked again)."""
    from ..io.metrics import trial_metrics
    from ..plots.report import plot_files

    started = time.perf_counter()
    warned: set[str] = set()
    sigint = _SigintLatch()

    def on_trial(record, hist) -> None:
        row = trial_metrics(problem, record)
        store.save_trial(record, row)
        if not args.quiet:
            print(prefix + _progress(row, trials, registry), flush=True)
            for line in _new_warnings(row, warned):
                print(line, file=sys.stderr, flush=True)
        sigint.check()

    try:
        with sigint:
            history = problem.run(trials, history=history, callback=on_trial,
                                  prechecked=prechecked)
    except KeyboardInterrupt:
        done = len(store.trial_files())
        store.set_status("interrupted", f"interrupted by the user after {done} trial(s)")
        raise Interrupted(f"interrupted; {done} finished trial(s) saved in {store.directory}"
                          + (" (use --resume)" if done else "")) from None
    except BaseException as exc:  # record the cause, keep the trials, then report it
        store.set_status("failed", f"{type(exc).__name__}: {exc}")
        raise
    note = _feasibility_note(problem, history, rebuild)
    if note:
        history.message = f"{history.message}; {note}" if history.message else note
        print(f"ilc-opt: warning: {note}", file=sys.stderr)
    store.set_status(history.status, history.message)
    out = store.directory
    if not args.no_plots and len(history):
        from ..plots.report import draw_plots

        store.claim(plot_files(problem))
        try:
            draw_plots(out, problem=problem, history=history)
        except (IlcError, ValueError) as exc:  # the run's status is what matters
            print(f"ilc-opt: warning: plots not drawn ({exc})", file=sys.stderr)
    elapsed = time.perf_counter() - started
    print(f"{history.status}: {len(history)} trial(s) in {elapsed:.1f} s; results in {out}")
    if history.status != "completed":
        print(f"ilc-opt: {history.message}", file=sys.stderr)
        return EXIT_FAILED
    return 0


def _feasibility_note(problem, history, rebuild) -> str:
    """The time scale at which the model meets the persistently violated limit groups
    ("" when none is, or the problem has no ``time_scale`` setting)."""
    from ..problems.feasibility import feasible_time_scale, persistently_violated, time_scale_note

    groups = persistently_violated(history)
    if not groups or rebuild is None or "time_scale" not in problem.settings:
        return ""
    start = float(problem.settings["time_scale"])
    return time_scale_note(groups, feasible_time_scale(rebuild, groups, start=start,
                                                       stop=4.0 * start), 4.0 * start,
                           start=start)


def _labels(problem) -> dict:
    m = problem.model
    if m is None:
        return {"outputs": list(problem.reference.labels)}
    return {"states": list(m.state_labels), "inputs": list(m.input_labels),
            "outputs": list(m.output_labels), "signals": list(m.signal_labels)}


def cmd_fly(args: argparse.Namespace) -> int:
    from .._validate import check_positive
    from ..io._atomic import check_output_file, check_outputs
    from ..io.logs.csv_log import read_csv_inputs
    from ..problems.problem import parse_settings, resolve_problem
    from .loading import load_problem

    path = resolve_problem(args.problem)
    if args.record is not None:  # the record (and the input copy beside it) is an output
        check_outputs([("--record", args.record)],
                      {"the input": args.input, "the problem file": path})
        check_output_file(args.record, "--record")
    problem = load_problem(path, parse_settings(args.settings))
    fly = getattr(problem.domain, "fly", None)
    if not callable(fly):
        raise IlcError(f"fly: problem {problem.name!r} has no vehicle to fly (its domain "
                       "defines no fly)")
    check_positive("--corridor", args.corridor)
    check_positive("--min-altitude", args.min_altitude)
    assert problem.model is not None  # a domain that flies has a model
    u = read_csv_inputs(args.input, problem.model.input_labels, "--input",
                        units=problem.signal_units())
    check_positive("--timeout", args.timeout)
    return int(fly(problem, u, url=args.url, dry_run=args.dry_run, record=args.record,
                   corridor=args.corridor, min_altitude=args.min_altitude,
                   heartbeat_timeout=args.timeout))


def cmd_list(args: argparse.Namespace) -> int:
    from ..problems.problem import problem_description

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
    from ..io._atomic import check_output_dir
    from ..io._manifest import run_identity
    from ..io.results import ResultsError, ResultStore
    from ..plots.report import CORE_PLOT_FILES, draw_plots, plot_files
    from ..problems.problem import resolve_problem
    from .loading import load_problem

    store = ResultStore(check_output_dir(args.directory, Path("."), "plot"))
    try:
        summary = store.summary()
    except ResultsError as exc:
        if not store.trial_files():
            raise
        raise ResultsError(f"{exc}; its trials are intact: `ilc-opt run PROBLEM --out "
                           f"{store.directory} --resume` rebuilds it") from None
    problem = None
    if args.problem:  # only a file the user names is imported: a results directory is data
        path = resolve_problem(args.problem)
        recorded = summary.get("settings") or {}
        try:
            problem = load_problem(path, dict(recorded))
        except IlcError as exc:
            raise IlcError(f"{store.summary_path}: its recorded settings do not build "
                           f"{str(path)!r}: {exc}") from None
        recorded_sha = (store.recorded_identity() or {}).get("problem_sha256")
        if recorded_sha and run_identity("", {}, path)["problem_sha256"] != recorded_sha:
            raise IlcError(f"--problem {str(path)!r}: not the problem file the run in "
                           f"{store.directory} was recorded with (its content differs); "
                           "name that file, or plot without --problem")
    with store.locked():
        store.claim(plot_files(problem))
        written = draw_plots(Path(args.directory), problem=problem)
        names = {p.name for p in written}
        # the problem's own plots (constraints, the domain's) of an earlier draw
        stale = [n for n in sorted(store.owned_files()) if n.endswith(".png")
                 and n not in names and (n == "constraints.png" or n not in CORE_PLOT_FILES)
                 and (store.directory / n).is_file()]
    print(f"wrote {len(written)} plot(s) in {args.directory}")
    if stale and problem is None:
        print(f"ilc-opt: note: {', '.join(stale)} not redrawn (drawn from the problem: plot "
              "with --problem PROBLEM)", file=sys.stderr)
    return 0


def cmd_bench(args: argparse.Namespace) -> int:
    from .bench import run_bench

    run_bench(quick=args.quick, json_path=args.json)
    return 0


def _usable_matplotlib_backend() -> str | None:
    """Make an unknown ``MPLBACKEND`` harmless: matplotlib refuses to import under it (a
    traceback even when nothing is drawn), so it is replaced by ``Agg`` -- the toolkit
    draws files only -- before anything imports matplotlib; returns the note to show."""
    name = os.environ.get("MPLBACKEND")
    if not name or "matplotlib" in sys.modules:
        return None
    try:
        import matplotlib  # noqa: F401
    except ValueError:
        for mod in [m for m in sys.modules if m.partition(".")[0] == "matplotlib"]:
            del sys.modules[mod]  # the failed import's partial modules
        os.environ["MPLBACKEND"] = "Agg"
        return f"MPLBACKEND={name!r} is not a matplotlib backend; drawing with 'Agg'"
    return None


COMMANDS = {"run": cmd_run, "update": cmd_update, "identify": cmd_identify, "fly": cmd_fly,
            "list": cmd_list, "plot": cmd_plot, "bench": cmd_bench, "sweep": cmd_sweep}


def _toolkit_warnings_as_lines(show: Callable[..., None]) -> Callable[..., None]:
    """A ``warnings.showwarning`` that prints the toolkit's own warnings as one line on
    stderr, ``ilc-opt: note: ...`` for a :class:`~ilc_opt.errors.CompileNote` and
    ``ilc-opt: warning: ...`` for another :class:`~ilc_opt.errors.IlcWarning`, and hands
    every other warning to ``show``."""

    def show_warning(message: Warning | str, category: type[Warning], filename: str,
                     lineno: int, file: TextIO | None = None, line: str | None = None
                     ) -> None:
        if not issubclass(category, IlcWarning):
            show(message, category, filename, lineno, file, line)
            return
        kind = "note" if issubclass(category, CompileNote) else "warning"
        text = str(message).strip().replace("\n", "; ")
        print(f"ilc-opt: {kind}: {text}", file=sys.stderr, flush=True)

    return show_warning


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``ilc-opt`` console script."""
    args = _parser().parse_args(argv)
    note = _usable_matplotlib_backend()
    if note and not getattr(args, "no_plots", False):
        print(f"ilc-opt: warning: {note}", file=sys.stderr)
    with warnings.catch_warnings():
        warnings.showwarning = _toolkit_warnings_as_lines(warnings.showwarning)
        return _dispatch(args)


def _dispatch(args: argparse.Namespace) -> int:
    """Run the command, its errors as one line on stderr and an exit code."""
    try:
        if "ILC_OPT_CODEGEN" in os.environ:  # a bad value is named before any work
            from .._codegen import codegen_mode

            codegen_mode()
        return COMMANDS[args.command](args)
    except IlcError as exc:
        msg = str(exc).strip().replace("\n", "; ")
        print(f"ilc-opt: error: {msg}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt as exc:  # what was saved is said by the command that saved it
        print(f"ilc-opt: {exc if isinstance(exc, Interrupted) else 'interrupted'}",
              file=sys.stderr)
        return EXIT_INTERRUPTED
    except OSError as exc:  # full or read-only disk, a file where a directory should be, ...
        where = f"{exc.filename}: " if exc.filename else ""
        print(f"ilc-opt: error: {where}{exc.strerror or exc}", file=sys.stderr)
        return EXIT_FAILED


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
