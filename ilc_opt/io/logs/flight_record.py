"""Flight records: what a flight's log cannot say about the trial it flew.

A flight stack logs what it measured, but not always which input a trial flew nor when the
trial began (PX4 logs its offboard setpoint at 5 Hz). Whoever flies a trial -- a plant,
``ilc-opt fly`` -- writes a flight record beside it:

* ``NAME.json``: ``{"format": 1, "t0_us": T, "input": "NAME_input.csv", ...}`` -- the
  vehicle time of sample 0 [us on the clock of the log: PX4's boot clock] and the file of
  the input flown, plus how the flight went (wall time, speed-up, settling time);
* ``NAME_input.csv``: a header ``time,<input labels>`` and one row per sample, every value
  written with its shortest exact decimal form (``repr``), so it reads back bit for bit.

``ilc-opt update --trial NAME.ulg`` takes sample 0 and the input from ``NAME.json`` when it
lies beside the log (or ``--flight RECORD``) and neither ``--start`` nor ``--applied`` is
given. Records are data: read as JSON and CSV, nothing in them is run.
"""

from __future__ import annotations

import csv
import io
import json
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from ..._json import json_text
from ...errors import ShapeError, ValueRangeError
from .._atomic import atomic_write_text

__all__ = ["FlightRecordFile", "write_flight_record", "read_flight_record", "record_beside"]

_FORMAT = 1


@dataclass(frozen=True)
class FlightRecordFile:
    """A flight record (see the module docstring): ``t0_us`` the vehicle time of sample
    0, ``input`` the input file's name (beside the record); the rest describe the flight
    (None where unknown)."""

    t0_us: int
    input: str
    trial: int | None = None
    wall_s: float | None = None
    trial_wall_s: float | None = None
    settle_s: float | None = None
    late_max_s: float | None = None
    speed: float | None = None


def write_flight_record(path: str | Path, record: FlightRecordFile, u: np.ndarray,
                        labels: tuple[str, ...], dt: float) -> None:
    """Write the record ``path`` and its input file (``record.input`` beside it)."""
    path = Path(path)
    u = np.asarray(u, dtype=float)
    if u.ndim != 2 or u.shape[1] != len(labels):
        raise ShapeError(f"flight record: input of shape {u.shape} for labels {labels}")
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["time", *labels])
    for k, row in enumerate(u):
        w.writerow([repr(k * float(dt)), *(repr(float(v)) for v in row)])
    atomic_write_text(path.with_name(record.input), buf.getvalue())
    atomic_write_text(path, json_text({"format": _FORMAT, **asdict(record)}, indent=1))


def read_flight_record(path: str | Path) -> tuple[FlightRecordFile, Path]:
    """The record ``path`` and the path of its input file.

    Raises
    ------
    ValueRangeError
        Unreadable, not a flight record, or ``t0_us`` not an integer (the item named).
    """
    path = Path(path)
    try:
        raw = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ValueRangeError(f"flight record {str(path)!r}: cannot be read ({exc})") from None
    if not isinstance(raw, dict) or raw.get("format") != _FORMAT:
        raise ValueRangeError(f"flight record {str(path)!r}: not a flight record (format "
                              f"{_FORMAT})")
    t0, inp = raw.get("t0_us"), raw.get("input")
    if not isinstance(t0, int) or isinstance(t0, bool) or t0 < 0:
        raise ValueRangeError(f"flight record {str(path)!r}: t0_us must be an integer >= 0")
    if not isinstance(inp, str) or not inp or Path(inp).name != inp:
        raise ValueRangeError(f"flight record {str(path)!r}: input must name a file beside "
                              "the record")
    fields = {k: raw.get(k) for k in ("trial", "wall_s", "trial_wall_s", "settle_s",
                                      "late_max_s", "speed")}
    for k, v in fields.items():
        if v is not None and (isinstance(v, bool) or not isinstance(v, int | float)):
            raise ValueRangeError(f"flight record {str(path)!r}: {k} must be a number")
    trial = fields.pop("trial")
    rec = FlightRecordFile(t0_us=t0, input=inp, trial=None if trial is None else int(trial),
                           **{k: None if v is None else float(v) for k, v in fields.items()})
    return rec, path.with_name(inp)


def record_beside(log: str | Path) -> Path | None:
    """The flight record ``NAME.json`` beside the log ``NAME.<ext>``, if there is one."""
    p = Path(log).with_suffix(".json")
    return p if p.is_file() else None
