"""``ilc-opt update`` and ``ilc-opt identify`` read their logs alike: the same log-reading
flags build the same :class:`~ilc_opt.io.logs.reading.LogReading` in both commands."""

from __future__ import annotations

import argparse

from ilc_opt.commands.identify import add_identify_parser
from ilc_opt.commands.update import add_update_parser, log_reading
from ilc_opt.io.logs.reading import LogReading

FLAGS = ["--format", "ulog", "--map", "x=vehicle_local_position.x", "--map", "z=-alt",
         "--preset", "px4", "--applied", "flown.csv", "--flight", "flight_003.json",
         "--time-unit", "us", "--jitter-tol", "0.005", "--start", "12.5"]


def _reading(command: str, flags: list[str]) -> LogReading:
    """The record ``command`` builds from ``flags`` (parsed as ``ilc-opt`` parses them)."""
    parser = argparse.ArgumentParser(prog="ilc-opt")
    sub = parser.add_subparsers(dest="command", required=True)
    add_update_parser(sub)
    add_identify_parser(sub)
    args = parser.parse_args([command, "problem.py", "--trial", "trial.ulg", "--out", "out",
                              *flags])
    return log_reading(args)


def test_update_and_identify_build_the_same_record_from_the_same_flags():
    assert _reading("update", FLAGS) == _reading("identify", FLAGS) == LogReading(
        fmt="ulog", column_map=("x=vehicle_local_position.x", "z=-alt"), preset="px4",
        time_unit="us", jitter_tol=0.005, start=12.5, applied="flown.csv",
        flight="flight_003.json")
    # without them: the record's defaults (everything from the log)
    assert _reading("update", []) == _reading("identify", []) == LogReading()
