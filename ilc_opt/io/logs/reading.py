"""How to read a logged trial: the options ``ilc-opt update`` and ``ilc-opt identify`` share.

:class:`LogReading` is the one record of them. :func:`~ilc_opt.io.logs.update.read_trial`
reads a log with it, :func:`~ilc_opt.io.logs.update.flight_timing` finds sample 0 and the
input flown with it, and :func:`~ilc_opt.io.logs.update.update_from_log` and
:func:`~ilc_opt.io.logs.identify.identify_from_logs` take it whole; the command line
builds it from its options in one place (:func:`ilc_opt.commands.update.log_reading`).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

__all__ = ["LogReading"]


@dataclass(frozen=True)
class LogReading:
    """The options of reading a logged trial (every field defaults to "from the log").

    Attributes
    ----------
    fmt : {"csv", "ulog", "bag"} or None
        The log format (``--format``); None: from the name (``.ulg``: ULog; a directory,
        ``.mcap``, ``.db3``: ROS 2 bag; else CSV).
    column_map : sequence of str, mapping of str to str, or None
        Where labels come from (``--map``): ``"label=source"`` items or ``{label:
        source}``, a source being a CSV column or a topic field, negated by a leading
        ``-``; empty (or None): every label from the column or field of its own name.
    preset : str or None
        The topic preset of the problem's domain (``--preset``, e.g. ``px4``,
        ``ros_enu``); None: none.
    time_unit : {"s", "ms", "us", "ns"}
        The unit of a CSV log's time column (``--time-unit``; ULog stamps are
        microseconds, bag stamps nanoseconds whatever it says).
    jitter_tol : float or None
        The timestamp-jitter tolerance [s] (``--jitter-tol``); None: ``dt / 4``.
    start : float or None
        The log time [s] of the trial's sample 0 (``--start``: seconds after the first
        stamp of a CSV, the ULog's start stamp, the bag's first message); None: the first
        stamp of a CSV, the flight record's ``t0_us`` for a ULog that has one, else the
        latest first stamp of the signals the trial needs.
    applied : str, Path, ndarray or None
        The input flown in the trial when the log lacks it (``--applied``): a CSV with
        the input labels (e.g. the ``update`` export the trial flew) or an ``(N, nu)``
        array; None: from the log, or from the flight record.
    flight : str, Path or None
        The flight record of a ULog (``--flight``, ``NAME.json``: sample 0 and the input
        flown); None: ``NAME.json`` beside ``NAME.ulg`` when there is one and neither
        ``start`` nor ``applied`` is given.
    """

    fmt: str | None = None
    column_map: Sequence[str] | Mapping[str, str] | None = ()
    preset: str | None = None
    time_unit: str = "s"
    jitter_tol: float | None = None
    start: float | None = None
    applied: str | Path | np.ndarray | None = None
    flight: str | Path | None = None
