"""PX4 ULog flight logs (read with ``pyulog``, the ``logs`` extra).

Every field of every logged topic becomes a :class:`~ilc_opt.io.logs.trial_log.Series`
named ``topic.field`` (``topic_<i>.field`` for multi-instance ``i > 0``, as PX4's
``ulog2csv`` names them; array fields are ``field[j]``, e.g. ``vehicle_attitude.q[0]``).
Times are seconds after the log's start stamp; a topic's ``timestamp_sample`` (the sensor's
sampling instant) is used when it has one, else its ``timestamp`` (integer microseconds,
converted exactly). The PX4 topic preset that maps these to the quadrotor problem's labels
is :mod:`ilc_opt.domains.quadrotor.px4`.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ...errors import ValueRangeError
from .trial_log import Series, check_log_file, to_seconds

__all__ = ["read_ulog_series", "ulog_start_us"]


def _pyulog():
    try:
        from pyulog import ULog
    except ImportError:  # pragma: no cover - depends on the environment
        raise ValueRangeError("reading ULog files needs pyulog: pip install ilc_opt[logs]"
                              ) from None
    return ULog


def read_ulog_series(path: str | Path) -> dict[str, Series]:
    """Every numeric topic field of a ULog file as a Series (see the module docstring)."""
    ULog = _pyulog()
    path = check_log_file(path, f"ULog {str(path)!r}")
    try:
        log = ULog(str(path))
    except Exception as exc:  # pyulog raises plain exceptions on a corrupt file
        raise ValueRangeError(f"ULog {str(path)!r}: cannot be parsed ({exc})") from None
    origin = int(log.start_timestamp)
    out: dict[str, Series] = {}
    for d in log.data_list:
        topic = d.name if d.multi_id == 0 else f"{d.name}_{d.multi_id}"
        stamp_field = "timestamp_sample" if "timestamp_sample" in d.data else "timestamp"
        t = to_seconds(np.asarray(d.data[stamp_field]).astype(np.int64), "us", origin)
        order = np.argsort(t, kind="stable")
        for name, values in d.data.items():
            if name in ("timestamp", "timestamp_sample") or name.startswith("_padding"):
                continue
            out[f"{topic}.{name}"] = Series(t[order], np.asarray(values, float)[order],
                                            f"{topic}.{name}")
    return out



def ulog_start_us(path: str | Path) -> int:
    """The ULog's start stamp [us]: the origin of :func:`read_ulog_series`' times (PX4's
    boot clock)."""
    ULog = _pyulog()
    check_log_file(path, f"ULog {str(path)!r}")
    try:
        return int(ULog(str(path), message_name_filter_list=[]).start_timestamp)
    except Exception as exc:  # pyulog raises plain exceptions on a corrupt file
        raise ValueRangeError(f"ULog {str(path)!r}: cannot be parsed ({exc})") from None
