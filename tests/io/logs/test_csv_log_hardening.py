"""CSV logs in and out under hostile-but-realistic use (cases numbered as in the
hardening issue): 1 outputs that are inputs, atomic CSV output; 9 duplicated CSV columns; 14
a log that is not UTF-8. Property-based tests (hypothesis) cover the one CSV reader of the
toolkit (trial logs, ``--applied`` inputs, the ``--out`` file)."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
import pytest
from cli_cases import FINITE, HYPO, LTI, NAMES, REPO, one_line, write_log
from hypothesis import given
from hypothesis import strategies as st

from ilc_opt.errors import IlcError, LabelError, ValueRangeError
from ilc_opt.io.logs.csv_log import read_csv_series, read_csv_table
from ilc_opt.io.logs.export import NextTrial, export_next
from ilc_opt.problems.problem import build_problem


def lti_log(tmp_path: Path) -> Path:
    """A logged trial of the LTI problem (its plant driven by a random input)."""
    problem = build_problem(LTI, noise=0.0)
    N, dt = problem.reference.N, problem.dt
    u = 0.5 * np.random.default_rng(0).standard_normal((N, 1))
    y = problem.plant.run(u, 0).y
    return write_log(tmp_path / "flight.csv", ["time", "f", "q"],
                     np.c_[np.arange(N) * dt, u, y])


@pytest.mark.parametrize("how", ["same path", "symlink", "hard link", "problem file"])
def test_case01_update_refuses_an_output_that_is_an_input(tmp_path, cli, how):
    log = lti_log(tmp_path)
    problem = tmp_path / "prob.py"
    shutil.copy(LTI, problem)
    out = {"same path": log, "symlink": tmp_path / "link.csv",
           "hard link": tmp_path / "hard.csv", "problem file": problem}[how]
    if how == "symlink":
        out.symlink_to(log)
    elif how == "hard link":
        os.link(log, out)
    before = {p: p.read_bytes() for p in (log, problem)}
    rc, _, err = cli("update", problem, "--trial", log, "--out", out)
    assert rc == 2
    assert "refusing to overwrite an input" in one_line(err)
    assert {p: p.read_bytes() for p in (log, problem)} == before
    # and a proper output still works
    rc, _, err = cli("update", problem, "--trial", log, "--out", tmp_path / "next.csv")
    assert rc == 0, err
    assert read_csv_series(tmp_path / "next.csv")["f"].v.size == 400


def test_case01_failed_output_write_leaves_the_old_file(tmp_path):
    """A write that fails half-way (file size limit: the disk-full error, EFBIG) keeps the
    previous output whole and leaves no temporary file."""
    out = tmp_path / "next.csv"
    out.write_text("time,f\n0,1\n")
    script = f"""
import resource, signal, numpy as np
from ilc_opt.io.logs.export import NextTrial, export_next
signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
resource.setrlimit(resource.RLIMIT_FSIZE, (4096, resource.RLIM_INFINITY))
try:
    export_next({str(out)!r}, NextTrial(np.arange(5000.0), ("f",), np.ones((5000, 1))))
except OSError as exc:
    print("failed:", exc.strerror)
"""
    proc = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                          timeout=120, cwd=REPO)
    assert "failed: File too large" in proc.stdout, proc.stderr
    assert out.read_text() == "time,f\n0,1\n"
    assert [p.name for p in tmp_path.iterdir()] == ["next.csv"]
    export_next(out, NextTrial(np.arange(3.0), ("f",), np.full((3, 1), 2.5)))
    np.testing.assert_array_equal(read_csv_series(out)["f"].v, [2.5, 2.5, 2.5])


def test_case09_a_duplicated_csv_column_is_an_error(tmp_path, cli):
    log = write_log(tmp_path / "dup.csv", ["time", "f", "q", "q"],
                    [[0.0, 1.0, 2.0, 3.0], [0.01, 1.0, 2.0, 4.0]])
    with pytest.raises(LabelError, match=r"column 'q' appears twice in the header "
                                         r"\(columns 3 and 4\)"):
        read_csv_table(log)
    rc, _, err = cli("update", LTI, "--trial", log, "--out", tmp_path / "next.csv")
    assert rc == 2 and "column 'q' appears twice" in one_line(err)
    assert not (tmp_path / "next.csv").exists()


def test_case14_non_utf8_log(tmp_path, cli):
    log = tmp_path / "bad.csv"
    log.write_bytes(b"time,f,q\n0,\xff,1\n")
    rc, _, err = cli("update", LTI, "--trial", log, "--out", tmp_path / "next.csv")
    assert rc == 2 and "not UTF-8 text (byte 11: b'\\xff')" in one_line(err)


# the one CSV reader of the toolkit (trial logs, --applied inputs, the --out file)
COMMENT = st.text(max_size=20).filter(lambda c: not {"\r", "\n"} & set(c))


STAMPS = st.floats(-1e9, 1e9)


@HYPO
@given(header=st.lists(NAMES.filter(lambda n: n != "time"), min_size=1, max_size=5,
                       unique=True), data=st.data())
def test_property_csv_reader_round_trips_any_table(header, data):
    n = data.draw(st.integers(1, 15))
    rows = data.draw(st.lists(st.lists(FINITE, min_size=len(header), max_size=len(header)),
                              min_size=n, max_size=n))
    stamps = data.draw(st.lists(STAMPS, min_size=n, max_size=n))
    comments = data.draw(st.lists(COMMENT, max_size=3))
    with tempfile.TemporaryDirectory() as d:
        path = write_log(Path(d) / "t.csv", ["time", *header],
                         [[t, *row] for t, row in zip(stamps, rows, strict=True)])
        path.write_text("".join(f"#{c}\n" for c in comments) + path.read_text() + "# end\n")
        table = read_csv_table(path)
        series = read_csv_series(path)
    assert table.comments == [c.strip() for c in comments] + ["end"]
    assert table.lines == list(range(len(comments) + 2, len(comments) + 2 + n))
    assert list(series) == header
    t = np.array(stamps) - stamps[0]
    for j, h in enumerate(header):
        np.testing.assert_array_equal(series[h].v, np.array(rows)[:, j])
        np.testing.assert_array_equal(series[h].t, t)


@HYPO
@given(header=st.lists(NAMES, min_size=1, max_size=5, unique=True), data=st.data())
def test_property_csv_reader_names_a_duplicated_column(header, data):
    dup = data.draw(st.sampled_from(header))
    pos = data.draw(st.integers(0, len(header)))
    cols = header[:pos] + [dup] + header[pos:]
    with tempfile.TemporaryDirectory() as d:
        path = write_log(Path(d) / "t.csv", cols, [[0.0] * len(cols)])
        with pytest.raises(LabelError, match=f"column '{dup}' appears twice"):
            read_csv_table(path)
        with pytest.raises(LabelError, match=f"column '{dup}' appears twice"):
            read_csv_series(path)


@HYPO
@given(blob=st.binary(max_size=300) | st.text(max_size=200).map(str.encode),
       table=st.booleans())
def test_property_csv_reader_on_any_bytes_gives_a_table_or_an_ilc_error(blob, table):
    """Any bytes (after a valid table, or alone) read as a table or fail with one
    IlcError naming the file; never another exception."""
    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / "t.csv"
        path.write_bytes((b"time,a\n0,1\n" if table else b"") + blob)
        for read in (read_csv_table, read_csv_series):
            try:
                got = read(path)
            except IlcError as exc:
                assert str(path) in str(exc) and "\n" not in str(exc)
                continue
            if read is read_csv_table:
                assert {len(c) for c in got.columns.values()} == {len(got.lines)}
                assert got.lines == sorted(got.lines)
            else:
                assert all(s.t.shape == s.v.shape and s.t.ndim == 1 for s in got.values())


def test_non_utf8_byte_is_named_by_its_offset_in_the_file(tmp_path):
    rows = "".join(f"{k},{k}\n" for k in range(3000))  # well past any read buffer
    head = f"# a comment\ntime,f\n{rows}".encode()
    log = tmp_path / "big.csv"
    log.write_bytes(head + b"3000,\xfe\n")
    with pytest.raises(ValueRangeError, match=f"big.csv.*not UTF-8 text \\(byte {len(head) + 5}: "
                                              r"b'\\xfe'\)"):
        read_csv_series(log)
