"""Flight records: the input flown and sample 0 of a flight, read back bit for bit."""

from __future__ import annotations

import json

import numpy as np
import pytest

from ilc_opt.errors import ValueRangeError
from ilc_opt.io.logs.csv_log import read_csv_series
from ilc_opt.io.logs.flight_record import (
    FlightRecordFile,
    read_flight_record,
    record_beside,
    write_flight_record,
)


def test_a_record_and_its_input_read_back_exactly(tmp_path):
    rng = np.random.default_rng(0)
    u = rng.standard_normal((50, 3)) * 10.0 ** rng.integers(-12, 12, (50, 3))
    path = tmp_path / "flight_003.json"
    rec = FlightRecordFile(t0_us=123_456_789, input="flight_003_input.csv", trial=3,
                           wall_s=12.5, speed=4.0)
    write_flight_record(path, rec, u, ("a", "b", "c"), 0.02)
    back, input_file = read_flight_record(path)
    assert back == rec
    cols = read_csv_series(input_file)
    assert np.array_equal(np.stack([cols[k].v for k in "abc"], axis=1), u)
    assert record_beside(tmp_path / "flight_003.ulg") == path
    assert record_beside(tmp_path / "flight_004.ulg") is None


@pytest.mark.parametrize("edit, message", [
    ({"t0_us": -1}, "t0_us must be an integer >= 0"),
    ({"t0_us": 1.5}, "t0_us must be an integer >= 0"),
    ({"input": "../elsewhere.csv"}, "input must name a file beside the record"),
    ({"speed": "fast"}, "speed must be a number"),
    ({"format": 7}, "not a flight record"),
])
def test_a_bad_record_is_refused_naming_the_item(tmp_path, edit, message):
    path = tmp_path / "r.json"
    raw = {"format": 1, "t0_us": 10, "input": "r_input.csv", **edit}
    path.write_text(json.dumps(raw))
    with pytest.raises(ValueRangeError, match=message):
        read_flight_record(path)


def test_an_unreadable_record_is_one_line(tmp_path):
    path = tmp_path / "r.json"
    path.write_bytes(b"\xff\xfe not json")
    with pytest.raises(ValueRangeError, match="cannot be read"):
        read_flight_record(path)
