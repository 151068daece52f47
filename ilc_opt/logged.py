"""One learning update from a logged trial (a real flight or another tool).

CSV format (comma separated, one header row, one row per sample, SI units):

* ``time`` — sample time [s], uniformly spaced by the problem's ``dt``;
* one column per **learning input** of the problem's model, named by its input label
  (e.g. ``v_U1``..``v_U4`` with the LQR in the loop): the ILC signal applied in the trial;
* one column per **output** label (e.g. ``x, y, z, psi``): the measured outputs;
* optionally one column per **state** label (e.g. ``phi, ..., dz``): when every state is
  present the model is linearised along the logged states, otherwise along a simulation
  of the model driven by the logged input;
* optionally one column per **auxiliary signal** label (e.g. ``U1..U4``, the total thrust
  and torques): needed when a constraint group of the law is on such a signal.

The next input is computed by :func:`ilc_opt.learn.learn_step`, the same step
``ilc-opt run`` takes after every trial (output filter and safeguards included).

The next trial's ILC input is written in the same format (``time`` + input labels).
"""

from __future__ import annotations

import csv
import io
from pathlib import Path
from typing import Any, cast

import numpy as np

from ._atomic import atomic_write_text
from .errors import LabelError, ShapeError, ValueRangeError
from .learn import learn_step
from .plants import Measurement
from .problem import Problem

__all__ = ["read_log", "write_inputs", "update_from_log"]


def read_log(path: str | Path, max_rows: int | None = None) -> dict[str, np.ndarray]:
    """Read a CSV log into ``{column: (N,) array}``; errors name the line and column.

    The file must be UTF-8 text with one header row of distinct, non-empty column names
    and at least one data row of finite numbers. ``max_rows`` stops reading (with an
    error) as soon as the log has more data rows, so an oversized log is never read whole.
    """
    path = Path(path)
    where = f"trial log {str(path)!r}"
    try:
        with path.open(newline="", encoding="utf-8") as fh:
            reader = csv.reader(fh)
            header = [h.strip() for h in next(reader, [])]
            _check_header(where, header)
            rows: list[list[float]] = []
            for i, row in enumerate(reader, start=2):
                if max_rows is not None and len(rows) >= max_rows:
                    raise ShapeError(f"{where}: more than {max_rows} samples (line {i})")
                rows.append(_parse_row(where, i, row, header))
    except OSError as exc:
        raise ValueRangeError(f"{where}: cannot be read ({exc.strerror or exc})") from None
    except UnicodeDecodeError as exc:
        raise ValueRangeError(f"{where}: not UTF-8 text (byte {exc.start}: "
                              f"{exc.object[exc.start:exc.start + 1]!r})") from None
    except csv.Error as exc:
        raise ValueRangeError(f"{where}: not a CSV file ({exc})") from None
    if not rows:
        raise ShapeError(f"{where}: needs a header and at least one row")
    data = np.array(rows, dtype=float).reshape(len(rows), len(header))
    return {h: data[:, j] for j, h in enumerate(header)}


def _check_header(where: str, header: list[str]) -> None:
    if not header:
        raise ShapeError(f"{where}: needs a header and at least one row")
    empty = [j + 1 for j, h in enumerate(header) if not h]
    if empty:
        raise LabelError(f"{where}: header column(s) {empty} have no name")
    seen: dict[str, int] = {}
    for j, h in enumerate(header, start=1):
        if h in seen:
            raise LabelError(f"{where}: column {h!r} appears twice in the header "
                             f"(columns {seen[h]} and {j})")
        seen[h] = j


def _parse_row(where: str, line: int, row: list[str], header: list[str]) -> list[float]:
    if len(row) != len(header):
        raise ShapeError(f"{where}: line {line} has {len(row)} fields, header has {len(header)}")
    out = []
    for j, cell in enumerate(row):
        try:
            v = float(cell)
        except ValueError:
            raise ValueRangeError(f"{where}: line {line}, column {header[j]!r}: {cell!r} is "
                                  "not a number") from None
        if not np.isfinite(v):
            raise ValueRangeError(f"{where}: line {line}, column {header[j]!r} is not finite")
        out.append(v)
    return out


def write_inputs(path: str | Path, time: np.ndarray, labels: tuple[str, ...], u: np.ndarray
                 ) -> None:
    """Write ``time`` + input columns as CSV, atomically (a failed write leaves any old
    file as it was, never a part)."""
    buf = io.StringIO(newline="")
    w = csv.writer(buf)
    w.writerow(["time", *labels])
    for t, row in zip(time, u, strict=True):
        w.writerow([f"{t:.6f}", *(f"{v:.9g}" for v in row)])
    atomic_write_text(Path(path), buf.getvalue())


def update_from_log(problem: Problem, log_path: str | Path, out_path: str | Path
                    ) -> dict[str, Any]:
    """Compute the next trial's input from a logged trial and write it to ``out_path``."""
    model = problem.model
    if model is None:
        raise ValueRangeError("update: the problem has no model, so its labels are unknown")
    N = problem.reference.N
    log = read_log(log_path, max_rows=N + 1)
    missing = [c for c in ("time", *model.input_labels, *model.output_labels) if c not in log]
    if missing:
        raise LabelError(f"trial log {str(log_path)!r}: missing column(s) {missing}; "
                         f"required: time, inputs {list(model.input_labels)}, outputs "
                         f"{list(model.output_labels)}")
    n = log["time"].size
    if n != N:
        raise ShapeError(f"trial log {str(log_path)!r}: {n} samples, the problem's trial has {N}")
    if n > 1 and not np.allclose(np.diff(log["time"]), cast(float, problem.dt), rtol=1e-3,
                                 atol=1e-9):
        raise ValueRangeError(f"trial log {str(log_path)!r}: time column is not uniformly "
                              f"spaced by dt = {problem.dt} s")
    u = np.stack([log[c] for c in model.input_labels], axis=1)
    y = np.stack([log[c] for c in model.output_labels], axis=1)
    x = None
    if all(s in log for s in model.state_labels):
        x = np.stack([log[s] for s in model.state_labels], axis=1)  # x_N is not logged
    signals = None
    if model.signal_labels and all(s in log for s in model.signal_labels):
        signals = np.stack([log[s] for s in model.signal_labels], axis=1)
    res = learn_step(problem.law, problem.reference, u, Measurement(y=y, x=x, signals=signals),
                     model=model, x0=problem.x0, model_exog=problem.model_exog,
                     output_filter=problem.output_filter,
                     constraint_filter=problem.constraint_filter)
    write_inputs(out_path, log["time"], model.input_labels, res.update.u_next)
    e = problem.reference.error(y)
    return {"N": N, "error_norm": float(np.linalg.norm(e)), "law": problem.law.name,
            "info": res.info()}
