"""Exports of the next trial's input and its predicted trajectory: CSV, ``.npz``, ROS 2 bag.

Each export carries the same content (:class:`NextTrial`): the sample times ``k dt``
[s from the trial start], the next ILC input per input label, the predicted outputs and
auxiliary signals of that trial (``y_{j+1} ~ y_j + G (u_{j+1} - u_j)`` from the measured
trial and the LTV along it), the units of every column, and the metadata: problem name,
settings, index of the trial learnt from, toolkit version, law and solve record.

* **CSV** (always the ``ilc-opt update --out`` file; this module is its only writer) --
  UTF-8, ``\n`` line ends: the comment line ``# ilc_opt: {metadata JSON}`` (keys sorted),
  the comment line ``# units: {column label: unit}`` (``time`` in ``s``, ``""`` where no
  unit is declared), the header ``time,<input labels>,predicted.<label>,...``, then one row
  per sample k = 0..N-1: ``time`` = ``k dt`` with 6 decimals, every other cell with 17
  significant digits (``%.17g``: the float64 exactly). The toolkit's CSV reader
  (:mod:`ilc_opt.io.logs.csv_log`) skips the comments, so the file is also the ``--applied``
  input of the trial flown with it and the ``ilc-opt fly --input`` file.
* **npz** -- arrays ``time``, ``u_next``, ``predicted`` (N, k), string arrays
  ``input_labels``, ``predicted_labels`` and ``metadata`` / ``units`` as JSON strings.
* **ROS 2 bag** (a directory; MCAP storage) -- ``/ilc/next_input`` and ``/ilc/predicted``
  as one ``std_msgs/msg/Float64MultiArray`` per sample (stamped ``k dt`` in ns, labels in
  ``layout.dim[0].label``), ``/ilc/metadata`` a ``std_msgs/msg/String`` with the metadata
  and units as JSON.
"""

from __future__ import annotations

import io
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..._json import json_text
from ...errors import ValueRangeError
from .._atomic import atomic_write, atomic_write_text

__all__ = ["NextTrial", "export_next", "read_export", "export_format"]

_PRED = "predicted."


@dataclass(frozen=True)
class NextTrial:
    """The next trial's input and prediction (see the module docstring)."""

    time: np.ndarray
    input_labels: tuple[str, ...]
    u_next: np.ndarray
    predicted: dict[str, np.ndarray] = field(default_factory=dict)
    units: dict[str, str] = field(default_factory=dict)
    metadata: dict[str, Any] = field(default_factory=dict)

    def unit(self, label: str) -> str:
        return self.units.get(label, "")


def export_format(path: str | Path) -> str:
    """``"csv"``, ``"npz"`` or ``"bag"`` from a path's suffix (a bag has none or ``.bag``)."""
    suffix = Path(path).suffix.lower()
    if suffix == ".csv":
        return "csv"
    if suffix == ".npz":
        return "npz"
    if suffix in ("", ".bag", ".mcap"):
        return "bag"
    raise ValueRangeError(f"export {str(path)!r}: unknown format {suffix!r} "
                          "(use .csv, .npz or a bag directory)")


def _csv_text(nt: NextTrial) -> str:
    pred = list(nt.predicted)
    units = {"time": "s", **{lab: nt.unit(lab) for lab in (*nt.input_labels, *pred)}}
    lines = [f"# ilc_opt: {json_text(nt.metadata, sort_keys=True)}",
             f"# units: {json_text(units)}",
             ",".join(["time", *nt.input_labels, *[_PRED + p for p in pred]])]
    cols = [nt.time, *nt.u_next.T, *[nt.predicted[p] for p in pred]]
    for k in range(nt.time.size):
        lines.append(",".join([f"{cols[0][k]:.6f}", *(f"{c[k]:.17g}" for c in cols[1:])]))
    return "\n".join(lines) + "\n"


def export_next(path: str | Path, nt: NextTrial, fmt: str | None = None) -> Path:
    """Write ``nt`` to ``path`` in ``fmt`` (default from the suffix); returns the path.
    CSV and npz are written atomically; a bag directory must not exist yet."""
    path = Path(path)
    fmt = fmt or export_format(path)
    if fmt == "csv":
        atomic_write_text(path, _csv_text(nt))
    elif fmt == "npz":
        pred = list(nt.predicted)
        arrays: dict[str, Any] = dict(
            time=nt.time, u_next=nt.u_next, input_labels=np.array(nt.input_labels),
            predicted=(np.stack([nt.predicted[p] for p in pred], axis=1) if pred
                       else np.zeros((nt.time.size, 0))),
            predicted_labels=np.array(pred, dtype=str),
            metadata=np.array(json_text(nt.metadata, sort_keys=True)),
            units=np.array(json_text(nt.units)))

        def write(fh) -> None:
            buf = io.BytesIO()
            np.savez(buf, **arrays)
            fh.write(buf.getvalue())

        atomic_write(path, write)
    elif fmt == "bag":
        from .rosbag import write_series_bag

        if path.exists():
            raise ValueRangeError(f"export {str(path)!r}: a bag directory of that name "
                                  "exists already")
        pred = list(nt.predicted)
        topics = {"/ilc/next_input": (nt.input_labels, nt.u_next)}
        if pred:
            topics["/ilc/predicted"] = (tuple(pred), np.stack([nt.predicted[p] for p in pred],
                                                              axis=1))
        meta = json_text({"metadata": nt.metadata, "units": nt.units},
                         sort_keys=True)
        write_series_bag(path, np.round(nt.time * 1e9).astype(np.int64), topics, meta)
    else:
        raise ValueRangeError(f"export format {fmt!r}: expected csv, npz or bag")
    return path


def read_export(path: str | Path) -> NextTrial:
    """Read an export written by :func:`export_next` back (any of the three formats)."""
    path = Path(path)
    fmt = export_format(path)
    if fmt == "csv":
        from .csv_log import read_csv_columns

        cols, comments = read_csv_columns(path)
        meta: dict[str, Any]
        units: dict[str, str]
        meta = next((json.loads(c.split(":", 1)[1]) for c in comments
                     if c.startswith("ilc_opt:")), {})
        units = next((json.loads(c.split(":", 1)[1]) for c in comments
                      if c.startswith("units:")), {})
        inputs = tuple(c for c in cols if c != "time" and not c.startswith(_PRED))
        num = {c: np.array([float(v) for v in vals]) for c, vals in cols.items()}
        return NextTrial(time=num["time"], input_labels=inputs,
                         u_next=np.stack([num[c] for c in inputs], axis=1),
                         predicted={c[len(_PRED):]: num[c] for c in cols
                                    if c.startswith(_PRED)},
                         units={k: v for k, v in units.items() if k != "time"}, metadata=meta)
    if fmt == "npz":
        with np.load(path, allow_pickle=False) as z:
            pred = [str(p) for p in z["predicted_labels"]]
            return NextTrial(time=z["time"], input_labels=tuple(str(s) for s in
                                                                z["input_labels"]),
                             u_next=z["u_next"],
                             predicted={p: z["predicted"][:, i] for i, p in enumerate(pred)},
                             units=json.loads(str(z["units"])),
                             metadata=json.loads(str(z["metadata"])))
    from .rosbag import read_bag_messages

    rows: dict[str, list[tuple[int, np.ndarray]]] = {}
    labels: dict[str, tuple[str, ...]] = {}
    meta = {}
    for topic, t, msg in read_bag_messages(path):
        if topic == "/ilc/metadata":
            meta = json.loads(msg.data)
        else:
            rows.setdefault(topic, []).append((t, np.asarray(msg.data, float)))
            labels[topic] = tuple(msg.layout.dim[0].label.split(","))
    if "/ilc/next_input" not in rows:
        raise ValueRangeError(f"bag {str(path)!r}: no /ilc/next_input topic")
    stamps = np.array([t for t, _ in rows["/ilc/next_input"]], dtype=np.int64)
    u = np.stack([v for _, v in rows["/ilc/next_input"]])
    predicted: dict[str, np.ndarray] = {}
    if "/ilc/predicted" in rows:
        P = np.stack([v for _, v in rows["/ilc/predicted"]])
        predicted = {lab: P[:, i] for i, lab in enumerate(labels["/ilc/predicted"])}
    return NextTrial(time=stamps.astype(float) * 1e-9, input_labels=labels["/ilc/next_input"],
                     u_next=u, predicted=predicted, units=meta.get("units", {}),
                     metadata=meta.get("metadata", {}))
