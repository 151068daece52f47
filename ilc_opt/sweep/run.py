"""One sweep variant: the Dask task that builds, runs and measures a problem.

:func:`run_variant` is submitted to the workers by reference, so it stays a module-level
function of an importable module (``ilc_opt.sweep.run.run_variant``).
"""

from __future__ import annotations

import hashlib
import math
import os
import socket
import stat
import tempfile
import time
from collections.abc import Mapping
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from ..errors import ValueRangeError
from ..io._atomic import atomic_write
from ..problems.domain import ERROR_NORM

__all__ = ["run_variant", "one_line", "finite_number"]

def _local_problem_file(path: str, source: bytes | str) -> Path:
    """The problem file on this worker: ``path`` if it holds ``source`` (its bytes, which
    the file's PEP 263 coding line decodes; a ``str`` is taken as UTF-8), else a private
    copy."""
    if isinstance(source, str):
        source = source.encode("utf-8")
    p = Path(path)
    try:
        if p.is_file() and p.read_bytes() == source:
            return p
    except OSError:
        pass
    # the copy's path is derived from the content, so no cache of written copies is needed;
    # it lives in a directory private to this user and is checked before every use (a
    # file found there is code about to be imported)
    digest = hashlib.sha256(source).hexdigest()[:16]
    target = _private_dir() / digest / p.name
    try:
        same = target.is_file() and target.read_bytes() == source
    except OSError:
        same = False
    if not same:
        atomic_write(target, lambda fh: fh.write(source))
    return target


def _private_dir() -> Path:
    """``$TMPDIR/ilc_opt_sweep-<uid>``, created 0700; refused if another user owns it or it
    is open to others (then a fresh private temporary directory is used)."""
    uid = os.getuid() if hasattr(os, "getuid") else 0
    base = Path(tempfile.gettempdir()) / f"ilc_opt_sweep-{uid}"
    try:
        base.mkdir(mode=0o700, exist_ok=True)
        st = os.lstat(base)
        if stat.S_ISDIR(st.st_mode) and (not hasattr(os, "getuid") or (
                st.st_uid == uid and not st.st_mode & 0o077)):
            return base
    except OSError:
        pass
    return Path(tempfile.mkdtemp(prefix="ilc_opt_sweep-"))


def one_line(exc: BaseException) -> str:
    """``Type: message`` of an exception on one line."""
    text = str(exc).strip().replace("\r", "").replace("\n", "; ")
    return f"{type(exc).__name__}: {text}" if text else type(exc).__name__


def finite_number(value: Any) -> float | None:
    """``value`` as a finite float, or None (None, bools, non-numbers, NaN, inf)."""
    if value is None or isinstance(value, bool):
        return None
    try:
        v = float(value)
    except (TypeError, ValueError):
        return None
    return v if math.isfinite(v) else None


def run_variant(
    problem_file: str,
    source: bytes | str,
    settings: Mapping[str, Any],
    trials: int | None = None,
) -> dict[str, Any]:
    """Run one sweep variant (the Dask task); never raises.

    The computation of ``ilc-opt run``: :func:`~ilc_opt.problems.problem.build_problem`,
    :func:`~ilc_opt.learning.runner.run_trials` and :func:`~ilc_opt.io.metrics.trial_metrics`
    per trial.

    Parameters
    ----------
    problem_file : path of the problem file (used when it holds ``source`` on this worker).
    source : the problem file's bytes (a ``str``: its UTF-8 text); a worker without the
        file runs a private copy.
    settings : ``build(**settings)``.
    trials : number of trials (default: the problem's).

    Returns
    -------
    The result columns of the row (``status``, ``error``, ``trials_run``, ``first_<m>`` and
    ``final_<m>`` for every metric ``m`` of the problem's
    :func:`~ilc_opt.io.metrics.metric_registry`, ``error_norms``, ``elapsed_seconds``,
    ``worker``, ``finished_at``).
    """
    from .._json import json_text
    from ..io.metrics import metric_registry, trial_metrics
    from ..problems.problem import build_problem

    started = time.perf_counter()
    row: dict[str, Any] = {"status": "failed", "error": "", "trials_run": 0,
                           "error_norms": "[]"}
    metrics: list[dict[str, Any]] = []
    names: list[str] = []
    try:
        path = _local_problem_file(problem_file, source)
        problem = build_problem(path, **dict(settings))
        names = list(metric_registry(problem))
        count = problem.trials if trials is None else int(trials)
        if count < 1:
            raise ValueRangeError(f"trials: must be >= 1, got {count}")

        def on_trial(record, hist) -> None:
            metrics.append(trial_metrics(problem, record))

        history = problem.run(count, callback=on_trial)
        row["status"] = history.status
        row["error"] = "" if history.status == "completed" else history.message
    except Exception as exc:  # noqa: BLE001 - a failing variant is a result, not a crash
        row["status"] = "failed"
        row["error"] = one_line(exc)
    if metrics:
        for tag, m in (("first", metrics[0]), ("final", metrics[-1])):
            for key in names:
                row[f"{tag}_{key}"] = finite_number(m.get(key))
    row["trials_run"] = len(metrics)
    row["error_norms"] = json_text([m.get(ERROR_NORM.name) for m in metrics])
    row["error"] = str(row["error"]).replace("\n", "; ")
    row["elapsed_seconds"] = time.perf_counter() - started
    row["worker"] = f"{socket.gethostname()}:{os.getpid()}"
    row["finished_at"] = datetime.now(UTC).isoformat(timespec="microseconds")
    return row
