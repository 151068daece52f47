"""Helpers of the tests that drive ``ilc-opt`` in-process on small problems (the ``cli``
fixture itself is in ``conftest.py``)."""

from __future__ import annotations

import csv
import json
from pathlib import Path

from hypothesis import HealthCheck, settings
from hypothesis import strategies as st

from ilc_opt.io.results import LOCK_FILE

REPO = Path(__file__).resolve().parents[1]
LTI = str(REPO / "problems" / "user_lti.py")
FAULTY = str(REPO / "tests" / "faulty_problem.py")
INSPECTION = str(REPO / "problems" / "opl_inspection.py")
QUIET = ("--no-plots", "--quiet")


def summary(out: Path) -> dict:
    return json.loads((out / "summary.json").read_text())


def snapshot(directory: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(directory.iterdir())
            if p.is_file() and p.name != LOCK_FILE}


def one_line(err: str) -> str:
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    return lines[0]


def write_log(path: Path, header: list[str], rows) -> Path:
    with path.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(header)
        w.writerows([[repr(float(v)) for v in row] for row in rows])
    return path


#: the hypothesis strategies and settings of the property-based tests
NAMES = st.from_regex(r"\A[A-Za-z_][A-Za-z0-9_]{0,7}\Z")
FINITE = st.floats(allow_nan=False, allow_infinity=False)
HYPO = settings(max_examples=60, deadline=None,
                suppress_health_check=[HealthCheck.function_scoped_fixture])
