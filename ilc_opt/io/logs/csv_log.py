"""The CSV reader of the toolkit: trial logs, ``--applied`` inputs and CSV exports.

Format: UTF-8 text (a leading byte-order mark is ignored); optional comment lines starting
with ``#`` (metadata: the toolkit's exports carry their provenance there; skipped by the
table; a ``# units: {JSON}`` line declares the columns' units, which must match the
problem's where a reader is given them) and blank lines anywhere; one header row of
distinct, non-empty column names; then one row per time stamp with as many fields as the
header. The time column (default ``time``) holds floats or integers in ``time_unit``; an
**empty cell** means "no sample of this column at this time", so a merge of per-topic CSVs
at different rates reads as it is (each column keeps its own stamps). Any other cell is a
number (``nan`` and ``inf`` are kept as such: a non-finite sample inside the trial's window
is refused when the log is resampled, one outside it is ignored). Columns are mapped to the
problem's labels with ``--map label=column`` (a label without a map is looked up under its
own name); see :mod:`ilc_opt.io.logs.trial_log` for resampling.

Every error is an :class:`~ilc_opt.errors.IlcError` whose one-line message names the file
and, where it applies, the line (counted in the file, comments included), the column or
the byte offset of a non-UTF-8 byte.
"""

from __future__ import annotations

import csv
import io
import json
from collections.abc import Collection, Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ...errors import LabelError, ShapeError, ValueRangeError
from .trial_log import Series, check_log_file, to_seconds

__all__ = ["CsvTable", "read_csv_table", "read_csv_columns", "read_csv_series",
           "read_csv_inputs"]


@dataclass(frozen=True)
class CsvTable:
    """The raw cells of a CSV file, column by column.

    ``columns`` maps each header name (in header order) to its stripped cells, one per data
    row; ``lines`` holds the file line of each data row (1-based, for error messages);
    ``comments`` the text of the ``#`` lines without the ``#``.
    """

    path: Path
    columns: dict[str, list[str]]
    lines: list[int]
    comments: list[str]

    @property
    def where(self) -> str:
        return _where(self.path)


def _where(path: Path) -> str:
    return f"trial log {str(path)!r}"


def _decode(path: Path) -> str:
    where = _where(path)
    check_log_file(path, where)
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise ValueRangeError(f"{where}: cannot be read ({exc.strerror or exc})") from None
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:  # the offset is the file's: the whole file is decoded
        raise ValueRangeError(f"{where}: not UTF-8 text (byte {exc.start}: "
                              f"{raw[exc.start:exc.start + 1]!r})") from None
    return text.removeprefix("\ufeff")


def _check_header(where: str, header: list[str]) -> None:
    if len(header) == 1:
        for sep, name in ((";", "semicolons"), ("\t", "tabs"), ("|", "bars")):
            if sep in header[0]:
                raise ValueRangeError(
                    f"{where}: the header {header[0][:60]!r} is separated by {name}; the log "
                    "format is comma-separated with a decimal point (re-export it as CSV)")
    empty = [j + 1 for j, h in enumerate(header) if not h]
    if empty:
        raise LabelError(f"{where}: header column(s) {empty} have no name")
    seen: dict[str, int] = {}
    for j, h in enumerate(header, start=1):
        if h in seen:
            raise LabelError(f"{where}: column {h!r} appears twice in the header "
                             f"(columns {seen[h]} and {j})")
        seen[h] = j


def read_csv_table(path: str | Path, max_rows: int | None = None) -> CsvTable:
    """Read a CSV file into its raw cells (see the module docstring for the format).

    ``max_rows`` stops reading (with an error) as soon as the file has more data rows, so
    an oversized file is never parsed whole.

    Raises
    ------
    ValueRangeError
        The file cannot be read, is not UTF-8 text or not CSV.
    LabelError
        A header name is empty or appears twice.
    ShapeError
        No header or no data row, a row with another number of fields than the header, or
        more than ``max_rows`` data rows.
    """
    path = Path(path)
    where = _where(path)
    text = _decode(path)
    comments: list[str] = []
    lineno = 0

    def table_lines() -> Iterator[str]:
        nonlocal lineno
        for n, line in enumerate(io.StringIO(text, newline=""), start=1):
            lineno = n  # the file line of the row csv.reader is reading
            if line.startswith("#"):
                comments.append(line[1:].strip())
            elif line.strip():
                yield line

    header: list[str] | None = None
    columns: dict[str, list[str]] = {}
    lines: list[int] = []
    try:
        for row in csv.reader(table_lines()):
            if header is None:
                header = [h.strip() for h in row]
                _check_header(where, header)
                columns = {h: [] for h in header}
                continue
            if max_rows is not None and len(lines) >= max_rows:
                raise ShapeError(f"{where}: more than {max_rows} samples (line {lineno})")
            if len(row) != len(header):
                raise ShapeError(f"{where}: line {lineno} has {len(row)} fields, header has "
                                 f"{len(header)}")
            for h, cell in zip(header, row, strict=True):
                columns[h].append(cell.strip())
            lines.append(lineno)
    except csv.Error as exc:
        raise ValueRangeError(f"{where}: not a CSV file (line {lineno}: {exc})") from None
    if header is None or not lines:
        raise ShapeError(f"{where}: needs a header and at least one row")
    return CsvTable(path=path, columns=columns, lines=lines, comments=comments)


def _check_units(table: CsvTable, units: Mapping[str, str] | None, where: str) -> None:
    """Refuse a column whose unit, declared in the file's ``# units: {JSON}`` line (the
    toolkit's exports carry one), differs from ``units`` (label -> the problem's unit);
    a column or a label without a declared unit is not checked."""
    if not units:
        return
    declared: dict[str, Any] = {}
    for comment in table.comments:
        if comment.startswith("units:"):
            try:
                parsed = json.loads(comment.split(":", 1)[1])
            except ValueError:
                raise ValueRangeError(f"{where}: its '# units:' line is not a JSON object"
                                      ) from None
            declared = parsed if isinstance(parsed, dict) else {}
    for name in table.columns:
        have, want = declared.get(name), units.get(name)
        if have and want and have != want:
            raise ValueRangeError(f"{where}: column {name!r} is in {have!r} (its '# units:' "
                                  f"line), the problem's {name!r} in {want!r}; convert it")


def read_csv_columns(path: str | Path) -> tuple[dict[str, list[str]], list[str]]:
    """The raw cells of a CSV ``{column: [cell, ...]}`` and its ``#`` comment lines."""
    table = read_csv_table(path)
    return table.columns, table.comments


def _numbers(table: CsvTable, column: str) -> np.ndarray:
    """The cells of ``column`` as floats; an empty cell is NaN (no sample)."""
    cells = table.columns[column]
    out = np.full(len(cells), np.nan)
    for i, cell in enumerate(cells):
        if cell == "":
            continue
        try:
            out[i] = float(cell)
        except ValueError:
            raise ValueRangeError(f"{table.where}: line {table.lines[i]}, column {column!r}: "
                                  f"{cell!r} is not a number") from None
    return out


def _stamps(table: CsvTable, column: str) -> np.ndarray:
    """Integer stamps stay int64 (exact); anything else is float and must be finite."""
    cells = table.columns[column]
    if "" in cells:
        raise ValueRangeError(f"{table.where}: time column {column!r} has an empty cell "
                              f"(line {table.lines[cells.index('')]})")
    try:
        return np.array([int(c) for c in cells], dtype=np.int64)
    except (ValueError, OverflowError):
        t = _numbers(table, column)
    bad = ~np.isfinite(t)
    if bad.any():
        i = int(np.argmax(bad))
        raise ValueRangeError(f"{table.where}: line {table.lines[i]}, time column "
                              f"{column!r}: {cells[i]!r} is not finite")
    return t


def read_csv_series(path: str | Path, time_column: str = "time", time_unit: str = "s",
                    max_rows: int | None = None, columns: Collection[str] | None = None,
                    units: Mapping[str, str] | None = None) -> dict[str, Series]:
    """Every column of a CSV (only those named in ``columns``, when given: a column the
    caller does not use may hold anything, e.g. notes) as a :class:`Series` on the time
    column [s from the first stamp], in header order; empty cells are dropped per column
    (the module docstring has the format, :func:`read_csv_table` the errors and
    ``max_rows``). With ``units`` (label -> unit) a column whose ``# units:`` line
    declares another unit is refused."""
    table = read_csv_table(path, max_rows=max_rows)
    _check_units(table, units, table.where)
    if time_column not in table.columns:
        raise LabelError(f"{table.where}: no time column {time_column!r}; columns: "
                         f"{list(table.columns)}")
    t = to_seconds(_stamps(table, time_column), time_unit)
    out = {}
    for name, cells in table.columns.items():
        if name == time_column or (columns is not None and name not in columns):
            continue
        v = _numbers(table, name)
        keep = np.array([c != "" for c in cells], dtype=bool)
        out[name] = Series(t[keep], v[keep], name)
    return out


def read_csv_inputs(path: str | Path, labels: Sequence[str], option: str,
                    units: Mapping[str, str] | None = None) -> np.ndarray:
    """The input file ``path`` (``--applied``, ``fly --input``: what ``update --out``
    wrote) as an ``(N, len(labels))`` array in ``labels`` order.

    Every label needs a column with a finite number in every row (an input is flown as it
    is: nothing is interpolated); the message names ``option``, the file and the cell.
    With ``units`` (label -> unit) a column whose ``# units:`` line declares another unit
    is refused.
    """
    table = read_csv_table(path)
    where = f"{option} {str(path)!r}"
    _check_units(table, units, where)
    absent = [lab for lab in labels if lab not in table.columns]
    if absent:
        raise LabelError(f"{where}: no column(s) {absent}; columns: {list(table.columns)}")
    out = np.empty((len(table.lines), len(labels)))
    for j, lab in enumerate(labels):
        v = _numbers(table, lab)
        bad = ~np.isfinite(v)
        if bad.any():
            i = int(np.argmax(bad))
            cell = table.columns[lab][i]
            raise ValueRangeError(f"{where}: line {table.lines[i]}, column {lab!r}: "
                                  f"{cell or 'an empty cell'!r} is not a finite input")
        out[:, j] = v
    return out
