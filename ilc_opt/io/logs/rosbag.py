"""ROS 2 bags (SQLite3 or MCAP storage) via ``rosbags`` (the ``logs`` extra).

Reading: every numeric field of every message becomes a
:class:`~ilc_opt.io.logs.trial_log.Series` named ``<topic>.<field path>``, e.g.
``/odom.pose.pose.position.x`` or ``/cmd.data[2]`` (array fields are indexed). A message
with a ``header.stamp`` is timed by it, any other by the bag's receive time (integer
nanoseconds, converted exactly); times are seconds after the bag's start. Messages of
types the reader does not know (custom packages) are skipped unless their definition is in
the bag (ROS 2 bags written with rosbags or ``ros2 bag`` carry it).

Writing: :func:`write_series_bag` writes named per-sample vectors as
``std_msgs/msg/Float64MultiArray`` messages (the labels in ``layout.dim[0].label``) plus
a ``std_msgs/msg/String`` metadata topic, the form used by the exports.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ...errors import ValueRangeError
from .trial_log import Series, to_seconds

__all__ = ["read_bag_series", "read_bag_messages", "write_series_bag", "typestore"]


def typestore() -> Any:
    """The ROS 2 (Humble) type store of rosbags."""
    try:
        from rosbags.typesys import Stores, get_typestore
    except ImportError:  # pragma: no cover - depends on the environment
        raise ValueRangeError("ROS 2 bags need rosbags: pip install ilc_opt[logs]") from None
    return get_typestore(Stores.ROS2_HUMBLE)


def _flatten(msg: Any, prefix: str, out: dict[str, float]) -> None:
    for name in getattr(msg, "__dataclass_fields__", {}):
        if name == "__msgtype__":
            continue
        val = getattr(msg, name)
        key = f"{prefix}.{name}"
        if isinstance(val, bool | int | float | np.number):
            out[key] = float(val)
        elif isinstance(val, np.ndarray) and val.dtype.kind in "biuf":
            for i, v in enumerate(val.reshape(-1)):
                out[f"{key}[{i}]"] = float(v)
        elif isinstance(val, list | tuple):
            for i, v in enumerate(val):
                if hasattr(v, "__dataclass_fields__"):
                    _flatten(v, f"{key}[{i}]", out)
        elif hasattr(val, "__dataclass_fields__"):
            _flatten(val, key, out)


def _stamp_ns(msg: Any, received: int) -> int:
    stamp = getattr(getattr(msg, "header", None), "stamp", None)
    if stamp is None:
        return int(received)
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def read_bag_messages(path: str | Path, topics: Sequence[str] | None = None
                      ) -> list[tuple[str, int, Any]]:
    """``[(topic, receive time [ns], message), ...]`` of a bag (all topics by default)."""
    try:
        from rosbags.highlevel import AnyReader
    except ImportError:  # pragma: no cover
        raise ValueRangeError("ROS 2 bags need rosbags: pip install ilc_opt[logs]") from None
    path = Path(path)
    if not path.exists():
        raise ValueRangeError(f"ROS 2 bag {str(path)!r}: no such file or directory")
    out = []
    try:
        with AnyReader([path], default_typestore=typestore()) as reader:
            conns = [c for c in reader.connections if topics is None or c.topic in topics]
            for conn, t, raw in reader.messages(connections=conns):
                out.append((conn.topic, int(t), reader.deserialize(raw, conn.msgtype)))
    except Exception as exc:  # rosbags raises its own error types on corrupt bags
        if isinstance(exc, ValueRangeError):
            raise
        raise ValueRangeError(f"ROS 2 bag {str(path)!r}: cannot be read ({exc})") from None
    return out


def read_bag_series(path: str | Path) -> dict[str, Series]:
    """Every numeric message field of a bag as a Series (see the module docstring)."""
    msgs = read_bag_messages(path)
    rows: dict[str, tuple[list[int], list[float]]] = {}
    for topic, received, msg in msgs:
        flat: dict[str, float] = {}
        _flatten(msg, topic, flat)
        ns = _stamp_ns(msg, received)
        for key, val in flat.items():
            ts, vs = rows.setdefault(key, ([], []))
            ts.append(ns)
            vs.append(val)
    if not rows:
        return {}
    origin = min(ts[0] for ts, _ in rows.values())
    out = {}
    for key, (ts, vs) in rows.items():
        t = to_seconds(np.array(ts, dtype=np.int64), "ns", origin)
        order = np.argsort(t, kind="stable")
        out[key] = Series(t[order], np.array(vs)[order], key)
    return out


def write_series_bag(
    path: str | Path,
    stamps_ns: np.ndarray,
    topics: Mapping[str, tuple[Sequence[str], np.ndarray]],
    metadata: str,
    *,
    mcap: bool = True,
) -> None:
    """Write a ROS 2 bag: per topic, one ``Float64MultiArray`` per sample (``(N, k)``
    values, labels in ``layout.dim[0].label`` comma separated) stamped ``stamps_ns``, and
    ``metadata`` as one ``std_msgs/msg/String`` on ``/ilc/metadata``.

    ``path`` must not exist (a bag is a directory); MCAP storage by default.
    """
    from rosbags.rosbag2 import StoragePlugin, Writer

    ts = typestore()
    F64 = ts.types["std_msgs/msg/Float64MultiArray"]
    Layout = ts.types["std_msgs/msg/MultiArrayLayout"]
    Dim = ts.types["std_msgs/msg/MultiArrayDimension"]
    String = ts.types["std_msgs/msg/String"]
    stamps = np.asarray(stamps_ns, dtype=np.int64)
    plugin = StoragePlugin.MCAP if mcap else StoragePlugin.SQLITE3
    with Writer(Path(path), version=9, storage_plugin=plugin) as writer:
        meta = writer.add_connection("/ilc/metadata", String.__msgtype__, typestore=ts)
        writer.write(meta, int(stamps[0]) if stamps.size else 0,
                     ts.serialize_cdr(String(data=metadata), String.__msgtype__))
        for topic, (labels, values) in topics.items():
            vals = np.asarray(values, dtype=float)
            if vals.shape != (stamps.size, len(labels)):
                raise ValueRangeError(f"bag topic {topic!r}: values {vals.shape}, expected "
                                      f"({stamps.size}, {len(labels)})")
            conn = writer.add_connection(topic, F64.__msgtype__, typestore=ts)
            lay = Layout(dim=[Dim(label=",".join(labels), size=len(labels),
                                  stride=len(labels))], data_offset=0)
            for k in range(stamps.size):
                writer.write(conn, int(stamps[k]),
                             ts.serialize_cdr(F64(layout=lay, data=vals[k]), F64.__msgtype__))
