"""Sweep rows on disk: the ``rows.csv`` columns, writing and reading rows, ``sweep.json``
and the resume of a result directory."""

from __future__ import annotations

import csv
import hashlib
import io
import json
import math
import os
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

from .._json import json_text
from ..errors import IlcError
from ..io._atomic import atomic_write_text, open_append
from ..problems.domain import MetricRegistry
from .errors import SweepError
from .variants import convert_value, format_value

__all__ = ["ROWS_FILE", "META_FILE", "REPORT_CSV", "REPORT_MD", "read_rows", "read_metrics",
           "row_columns", "is_standard_column", "csv_value", "sweep_meta", "open_out_dir",
           "RowWriter"]

ROWS_FILE = "rows.csv"
META_FILE = "sweep.json"
REPORT_CSV = "report.csv"
REPORT_MD = "report.md"
FORMAT_VERSION = 1

_HEAD = ("id", "variant", "seed")
_STATUS = ("status", "error", "trials_run")
_TAIL = ("error_norms", "elapsed_seconds", "worker", "finished_at")
_STANDARD = frozenset({*_HEAD, *_STATUS, *_TAIL})
#: prefixes of the metric columns: the first and the final trial's value of a metric
METRIC_PREFIXES = ("first_", "final_")


def row_columns(grid_keys: Sequence[str], metrics: Iterable[str]) -> list[str]:
    """The ``rows.csv`` columns: id, variant, seed, the grid keys, the status columns,
    ``first_<m>`` and ``final_<m>`` for every metric name ``m``, then the run's record."""
    names = list(metrics)
    return [*_HEAD, *grid_keys, *_STATUS, *(f"first_{m}" for m in names),
            *(f"final_{m}" for m in names), *_TAIL]


def is_standard_column(col: str) -> bool:
    """True for the columns every sweep has and the metric columns (not grid keys); a
    setting is therefore never named ``first_*`` or ``final_*``."""
    return col in _STANDARD or col.startswith(METRIC_PREFIXES)


def _is_float_column(col: str) -> bool:
    return col == "elapsed_seconds" or col.startswith(METRIC_PREFIXES)


def csv_value(value: Any) -> str:
    """The CSV text of a value (empty for None and non-finite floats)."""
    if value is None:
        return ""
    if isinstance(value, float):
        return repr(value) if math.isfinite(value) else ""
    return str(value)


def _parse_row(raw: Mapping[str, str], grid_keys: Sequence[str],
               defaults: Mapping[str, Any] | None) -> dict[str, Any]:
    row: dict[str, Any] = {}
    for col, text in raw.items():
        if _is_float_column(col):
            row[col] = float(text) if text != "" else None
        elif col in ("seed", "trials_run"):
            row[col] = int(text) if text != "" else None
        elif col in grid_keys:
            row[col] = convert_value(defaults, col, text) if defaults is not None else text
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
    grid_keys = [c for c in header if not is_standard_column(c)]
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


class RowWriter:
    """Append rows to a CSV: header once, flush + fsync after every row."""

    def __init__(self, path: Path, columns: Sequence[str]) -> None:
        self.path = path
        self.columns = list(columns)
        new = not path.is_file() or path.stat().st_size == 0
        self._fh = open_append(path)
        self._writer = csv.DictWriter(self._fh, fieldnames=self.columns, extrasaction="ignore")
        if new:
            self._writer.writeheader()
            self._sync()

    def _sync(self) -> None:
        self._fh.flush()
        os.fsync(self._fh.fileno())

    def write(self, row: Mapping[str, Any]) -> None:
        self._writer.writerow({c: csv_value(row.get(c)) for c in self.columns})
        self._sync()

    def close(self) -> None:
        self._fh.close()


def _rewrite_rows(path: Path, columns: Sequence[str], rows: Iterable[Mapping[str, Any]]) -> None:
    buf = io.StringIO(newline="")
    w = csv.DictWriter(buf, fieldnames=list(columns), extrasaction="ignore")
    w.writeheader()
    for row in rows:
        w.writerow({c: csv_value(row.get(c)) for c in columns})
    atomic_write_text(path, buf.getvalue())


def sweep_meta(problem: Path, source: bytes, grid_keys: Sequence[str],
               fixed: Mapping[str, Any], trials: int | None,
               metrics: MetricRegistry) -> dict[str, Any]:
    """The content of ``sweep.json``: what the sweep is (checked on resume) and the
    metric registry of its rows (labels and units for reports)."""
    return {"format": FORMAT_VERSION, "problem": str(problem),
            "problem_sha256": hashlib.sha256(source).hexdigest(),
            "grid_keys": list(grid_keys),
            "settings": {k: format_value(v) for k, v in sorted(fixed.items())},
            "trials": trials, "metrics": metrics.to_list()}


def read_metrics(directory: str | Path) -> MetricRegistry:
    """The metric registry recorded in ``DIR/sweep.json`` (empty when there is none)."""
    try:
        meta = json.loads((Path(directory) / META_FILE).read_text())
        return MetricRegistry.from_list(meta.get("metrics"))
    except (OSError, ValueError, TypeError) as exc:
        raise SweepError(f"{Path(directory) / META_FILE}: cannot be read ({exc})") from None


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


def _sweep_files(out_dir: Path) -> list[str]:
    """Names of the files a sweep writes that are present in ``out_dir``."""
    named = [n for n in (ROWS_FILE, META_FILE, REPORT_CSV, REPORT_MD, "sweep_convergence.png")
             if (out_dir / n).is_file() or (out_dir / n).is_symlink()]
    return named + sorted(p.name for p in out_dir.glob("sweep_*_vs_*.png"))


def _check_fresh(out_dir: Path, force: bool) -> None:
    """Refuse (unless ``force``) a fresh sweep into ``out_dir`` that would delete files no
    sweep wrote (no readable ``sweep.json`` records one) or a sweep's finished rows."""
    present = _sweep_files(out_dir)
    if force or not present:
        return
    meta_path = out_dir / META_FILE
    try:
        recorded = isinstance(json.loads(meta_path.read_text(encoding="utf-8")), dict)
    except (OSError, ValueError):
        recorded = False
    if not recorded:
        shown = ", ".join(present[:5]) + (f" and {len(present) - 5} more"
                                          if len(present) > 5 else "")
        raise SweepError(f"{out_dir}: holds {shown}, not written by a sweep recorded in "
                         f"{META_FILE}; refusing to replace them (choose another --out, or "
                         "--force)")
    rows, _, _ = _load_rows(out_dir / ROWS_FILE, None, None)
    if rows:
        raise SweepError(f"{out_dir}: holds a sweep with {len(rows)} finished run(s); a fresh "
                         "sweep would delete them: --resume to continue it, choose another "
                         "--out, or --force to replace it")


def open_out_dir(out_dir: Path, meta: Mapping[str, Any], columns: Sequence[str],
                 defaults: Mapping[str, Any], resume: bool, retry_failed: bool,
                 announce: bool, force: bool = False,
                 ) -> tuple[dict[str, dict[str, Any]], RowWriter]:
    """Prepare a result directory; returns (finished rows by id, writer of new rows).

    The caller holds the directory's lock. With ``resume`` and an existing ``sweep.json``
    (which must match ``meta``) the finished rows are kept (the failed ones dropped with
    ``retry_failed``) and ``rows.csv`` is rewritten if a row was dropped or unreadable;
    otherwise the previous results are removed (``announce``: say so when nothing was
    there to resume) -- unless that would delete files no sweep wrote or a sweep's
    finished rows, which is refused without ``force``.
    """
    done: dict[str, dict[str, Any]] = {}
    out_dir.mkdir(parents=True, exist_ok=True)
    rows_path, meta_path = out_dir / ROWS_FILE, out_dir / META_FILE
    if resume and meta_path.is_file():
        _check_meta(meta_path, meta)
        old, dirty, _ = _load_rows(rows_path, columns, defaults)
        keep = [r for r in old if retry_failed is False or r.get("status") != "failed"]
        if dirty or len(keep) != len(old):
            _rewrite_rows(rows_path, columns, keep)
        done = {r["id"]: r for r in keep}
    else:
        _check_fresh(out_dir, force)
        if resume and announce:
            print(f"nothing to resume in {out_dir}: starting the sweep", flush=True)
        for name in _sweep_files(out_dir):
            (out_dir / name).unlink(missing_ok=True)
    atomic_write_text(meta_path, json_text(meta, indent=2) + "\n")
    return done, RowWriter(rows_path, columns)
