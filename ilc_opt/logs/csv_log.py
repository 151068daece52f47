"""CSV trial logs with a column map, time units and a jitter tolerance.

Format: optional comment lines starting with ``#`` (metadata, ignored), one header row,
then one row per time stamp. The time column (default ``time``) holds floats or integers in
``time_unit``; an **empty cell** means "no sample of this column at this time", so a merge
of per-topic CSVs at different rates reads as it is (each column keeps its own stamps).
Columns are mapped to the problem's labels with ``--map label=column`` (a label without a
map is looked up under its own name); see :mod:`ilc_opt.logs.trial_log` for resampling.
"""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

from ..errors import LabelError, ShapeError, ValueRangeError
from .trial_log import Series, to_seconds

__all__ = ["read_csv_series", "read_csv_columns"]


def read_csv_columns(path: str | Path) -> tuple[dict[str, list[str]], list[str]]:
    """The raw cells of a CSV ``{column: [cell, ...]}`` and its ``#`` comment lines."""
    path = Path(path)
    try:
        with path.open(newline="") as fh:
            lines = fh.read().splitlines()
    except OSError as exc:
        raise ValueRangeError(f"trial log {str(path)!r}: cannot be read ({exc.strerror})"
                              ) from None
    comments = [ln[1:].strip() for ln in lines if ln.startswith("#")]
    rows = list(csv.reader(ln for ln in lines if ln.strip() and not ln.startswith("#")))
    if len(rows) < 2:
        raise ShapeError(f"trial log {str(path)!r}: needs a header and at least one row")
    header = [h.strip() for h in rows[0]]
    cols: dict[str, list[str]] = {h: [] for h in header}
    for i, row in enumerate(rows[1:], start=2):
        if len(row) != len(header):
            raise ShapeError(f"trial log {str(path)!r}: data row {i} has {len(row)} fields, "
                             f"header has {len(header)}")
        for h, cell in zip(header, row, strict=True):
            cols[h].append(cell.strip())
    return cols, comments


def _numbers(path: Path, column: str, cells: list[str]) -> np.ndarray:
    out = np.full(len(cells), np.nan)
    for i, cell in enumerate(cells):
        if cell == "":
            continue
        try:
            out[i] = float(cell)
        except ValueError:
            raise ValueRangeError(f"trial log {str(path)!r}: data row {i + 2}, column "
                                  f"{column!r}: {cell!r} is not a number") from None
    return out


def _stamps(path: Path, column: str, cells: list[str]) -> np.ndarray:
    """Integer stamps stay int64 (exact); anything else is float."""
    if "" in cells:
        raise ValueRangeError(f"trial log {str(path)!r}: time column {column!r} has an "
                              f"empty cell (data row {cells.index('') + 2})")
    try:
        return np.array([int(c) for c in cells], dtype=np.int64)
    except ValueError:
        return _numbers(path, column, cells)


def read_csv_series(path: str | Path, time_column: str = "time", time_unit: str = "s"
                    ) -> dict[str, Series]:
    """Every numeric column of a CSV as a :class:`Series` on the time column [s from the
    first stamp]; empty cells are dropped per column."""
    path = Path(path)
    cols, _ = read_csv_columns(path)
    if time_column not in cols:
        raise LabelError(f"trial log {str(path)!r}: no time column {time_column!r}; "
                         f"columns: {list(cols)}")
    t = to_seconds(_stamps(path, time_column, cols[time_column]), time_unit)
    out = {}
    for name, cells in cols.items():
        if name == time_column:
            continue
        v = _numbers(path, name, cells)
        keep = ~np.isnan(v)
        out[name] = Series(t[keep], v[keep], name)
    return out

