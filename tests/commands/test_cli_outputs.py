"""Hostile use of the writing commands, round two (issue 28, items 1-5): nothing is lost.

Every writing command (``run``, ``run --resume``, ``plot``, ``sweep``, ``update``,
``bench --json``) obeys the same rules, proven by one parametrised test per rule: a
symbolic link at the lock file or at an output is never followed (its target keeps its
bytes), a held lock refuses a second writer, and an output name that cannot be a file is
refused before any work. Then the rules of each command: ``update``'s outputs against every
input (also the ones a flight record names) and each other; a sweep's ``--out``; a rerun
into a finished run; the counts a result directory claims. All through the real CLI.
"""

from __future__ import annotations

import json
import os
import tracemalloc
from pathlib import Path

import numpy as np
import pytest

from ilc_opt.commands.cli import main
from ilc_opt.errors import IlcError
from ilc_opt.io._lock import directory_lock
from ilc_opt.io.logs.flight_record import FlightRecordFile, write_flight_record
from ilc_opt.io.results import LOCK_FILE, MANIFEST_FILE
from ilc_opt.problems.problem import build_problem

REPO = Path(__file__).resolve().parents[2]
LTI = str(REPO / "problems" / "user_lti.py")
MSD = str(REPO / "tests" / "data" / "estimated_msd.py")  # a problem that estimates
QUIET = ("--no-plots", "--quiet")
SWEEP = ("sweep", LTI, "--grid", "R=1e-6", "--trials", "1", "--workers", "1", *QUIET)
VICTIM = b"precious bytes\n"

@pytest.fixture(scope="module")
def finished(tmp_path_factory) -> Path:
    """A finished 2-trial run of the LTI problem (copied by the tests that change it)."""
    out = tmp_path_factory.mktemp("finished") / "run"
    assert main(["run", LTI, "--trials", "2", "--out", str(out), *QUIET]) == 0
    return out


@pytest.fixture(scope="module")
def swept(tmp_path_factory) -> Path:
    """A finished sweep of one LTI variant (copied by the tests that change it)."""
    out = tmp_path_factory.mktemp("swept") / "sweep"
    assert main([*SWEEP, "--out", str(out)]) == 0
    return out


def copy_dir(src: Path, dst: Path) -> Path:
    dst.mkdir(parents=True)
    for p in src.iterdir():
        if p.is_file() and p.name != LOCK_FILE:
            (dst / p.name).write_bytes(p.read_bytes())
    return dst


def victim(tmp_path: Path) -> Path:
    path = tmp_path / "victim.txt"
    path.write_bytes(VICTIM)
    return path


def lti_log(tmp_path: Path) -> Path:
    """A logged trial of the LTI problem (its plant driven by a random input)."""
    problem = build_problem(LTI, noise=0.0)
    N, dt = problem.reference.N, problem.dt
    u = 0.5 * np.random.default_rng(0).standard_normal((N, 1))
    y = problem.plant.run(u, 0).y
    rows = [f"{k * dt!r},{float(u[k, 0])!r},{float(y[k, 0])!r}" for k in range(N)]
    path = tmp_path / "flight.csv"
    path.write_text("time,f,q\n" + "\n".join(rows) + "\n")
    return path


def one_line(err: str) -> str:
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    return lines[0]


def snapshot(directory: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(directory.iterdir())
            if p.is_file() and not p.is_symlink() and p.name != LOCK_FILE}


# ------------------------------------------------------------------ the shared rules
def _target_dir(command: str, tmp_path: Path, finished: Path, swept: Path) -> tuple[Path, list]:
    """The directory a locking command writes and its arguments."""
    if command in ("run", "run --resume"):
        out = copy_dir(finished, tmp_path / "out")
        extra = ["--resume", "--trials", "3"] if command == "run --resume" else ["--force"]
        return out, ["run", LTI, "--out", out, *extra, *QUIET]
    if command == "plot":
        out = copy_dir(finished, tmp_path / "out")
        return out, ["plot", out]
    out = copy_dir(swept, tmp_path / "out")
    return out, [*SWEEP, "--out", out, *(["--resume"] if command == "sweep --resume" else [])]


LOCKING = ["run", "run --resume", "plot", "sweep", "sweep --resume"]


@pytest.mark.parametrize("command", LOCKING)
def test_a_link_at_the_lock_file_is_never_followed(tmp_path, cli, finished, swept, command):
    target = victim(tmp_path)
    out, args = _target_dir(command, tmp_path, finished, swept)
    (out / LOCK_FILE).symlink_to(target)
    before = snapshot(out)
    rc, _, err = cli(*args)
    assert rc == 2 and "the lock file is a symbolic link" in one_line(err)
    assert target.read_bytes() == VICTIM  # not truncated, no pid written into it
    assert snapshot(out) == before


@pytest.mark.parametrize("command", LOCKING)
def test_a_held_lock_refuses_a_second_writer(tmp_path, cli, finished, swept, command):
    out, args = _target_dir(command, tmp_path, finished, swept)
    before = snapshot(out)
    with directory_lock(out):  # another writer holds it (flock: per open file)
        rc, _, err = cli(*args)
    assert rc == 2 and f"process {os.getpid()}" in one_line(err)
    assert "in use by another" in err and snapshot(out) == before


def _output_link(command: str, tmp_path: Path, finished: Path, swept: Path
                 ) -> tuple[Path, list]:
    """A command and the output name it writes (where a link is planted)."""
    if command == "plot":
        out = copy_dir(finished, tmp_path / "out")
        return out / "error_norms.png", ["plot", out]
    if command == "run":
        out = copy_dir(finished, tmp_path / "out")
        return out / "summary.json", ["run", LTI, "--out", out, "--trials", "2", "--force",
                                      *QUIET]
    if command == "sweep":
        out = copy_dir(swept, tmp_path / "out")
        return out / "report.md", [*SWEEP, "--out", out, "--resume"]
    log = lti_log(tmp_path)
    if command == "identify":  # the same labels as the LTI's log: f, q, dq
        return tmp_path / "params.json", ["identify", MSD, "--trial", log, "--out",
                                          tmp_path / "params.json"]
    if command == "update --out":
        return tmp_path / "next.csv", ["update", LTI, "--trial", log, "--out",
                                       tmp_path / "next.csv"]
    return tmp_path / "next.npz", ["update", LTI, "--trial", log, "--out",
                                   tmp_path / "a.csv", "--export", tmp_path / "next.npz"]


@pytest.mark.parametrize("command", ["run", "plot", "sweep", "update --out",
                                     "update --export", "identify"])
def test_a_link_at_an_output_is_replaced_never_written_through(tmp_path, cli, finished,
                                                               swept, command):
    target = victim(tmp_path)
    link, args = _output_link(command, tmp_path, finished, swept)
    link.unlink(missing_ok=True)
    link.symlink_to(target)
    rc, _, err = cli(*args)
    assert rc == 0, err
    assert target.read_bytes() == VICTIM
    assert not link.is_symlink() and link.is_file()  # the new output replaced the link


def test_rows_are_never_appended_through_a_link(tmp_path, swept):
    from ilc_opt.errors import OutputPathError
    from ilc_opt.sweep.storage import RowWriter

    target = victim(tmp_path)
    (tmp_path / "rows.csv").symlink_to(target)
    with pytest.raises(OutputPathError, match="symbolic link"):
        RowWriter(tmp_path / "rows.csv", ["id"])
    assert target.read_bytes() == VICTIM


@pytest.mark.parametrize("name", ["", "a directory"])
@pytest.mark.parametrize("command", ["bench --json", "update --out", "update --export",
                                     "identify"])
def test_an_output_that_cannot_be_a_file_is_refused_before_any_work(tmp_path, cli, command,
                                                                    name):
    bad = tmp_path / "dir.csv"
    bad.mkdir()
    given = "" if name == "" else str(bad)
    log = lti_log(tmp_path)
    args = {"bench --json": ["bench", "--quick", "--json", given],
            "update --out": ["update", LTI, "--trial", log, "--out", given],
            "update --export": ["update", LTI, "--trial", log, "--out", tmp_path / "n.csv",
                                "--export", given],
            "identify": ["identify", MSD, "--trial", log, "--out", given]}[command]
    rc, out, err = cli(*args)
    assert rc == 2, err
    message = one_line(err)
    option = "--out" if command == "identify" else command.split()[1]
    assert message.startswith(f"ilc-opt: error: {option} ")
    assert ("empty file name" if name == "" else "is a directory; give a file name") in message
    assert "wrote" not in out and not (tmp_path / "n.csv").exists()  # before any work


# ------------------------------------------------------------------ item 2: update
def test_update_refuses_an_output_that_is_another_output(tmp_path, cli):
    log = lti_log(tmp_path)
    rc, _, err = cli("update", LTI, "--trial", log, "--out", tmp_path / "a.csv",
                     "--export", tmp_path / "a.csv")
    assert rc == 2 and "--export" in one_line(err) and "is also --out" in err
    assert not (tmp_path / "a.csv").exists()


def test_update_refuses_to_overwrite_the_input_a_flight_record_names(tmp_path, cli):
    """The flight record's input file (the record of what was flown) is an input too."""
    log = lti_log(tmp_path)
    ulog = tmp_path / "flight_000.ulg"
    ulog.write_bytes(b"not read: --start is given")
    record = tmp_path / "flight_000.json"
    N = build_problem(LTI).reference.N
    write_flight_record(record, FlightRecordFile(t0_us=0, input="flight_000_input.csv",
                                                 trial=0, wall_s=1.0, speed=1.0),
                        np.ones((N, 1)), ("f",), 0.01)
    flown = tmp_path / "flight_000_input.csv"
    before = {p.name: p.read_bytes() for p in (record, flown, log)}
    for option in ("--out", "--export"):
        args = ["--out", flown] if option == "--out" else ["--out", tmp_path / "n.csv",
                                                           "--export", flown]
        rc, _, err = cli("update", LTI, "--trial", ulog, "--flight", record, "--start", "0",
                         *args)
        assert rc == 2 and f"{option} " in one_line(err) and "the applied input" in err
        rc, _, err = cli("update", LTI, "--trial", ulog, "--start", "0", "--flight", record,
                         "--out", tmp_path / "m.csv", "--export", record)
        assert rc == 2 and "is the flight record" in one_line(err)
    assert {p.name: p.read_bytes() for p in (record, flown, log)} == before


def test_update_writes_nothing_when_an_export_would_fail(tmp_path, cli):
    log = lti_log(tmp_path)
    (tmp_path / "bag").mkdir()
    for bad in (tmp_path / "next.txt", tmp_path / "bag"):
        rc, out, err = cli("update", LTI, "--trial", log, "--out", tmp_path / "n.csv",
                           "--export", bad)
        assert rc == 2 and str(bad) in one_line(err)
        assert not (tmp_path / "n.csv").exists() and "wrote" not in out


# ------------------------------------------------------------------ item 3: sweep
def test_a_fresh_sweep_keeps_files_no_sweep_wrote(tmp_path, cli):
    out = tmp_path / "notes"
    out.mkdir()
    (out / "report.md").write_text("my own report")
    (out / "rows.csv").write_text("a,b\n1,2\n")
    rc, _, err = cli(*SWEEP, "--out", out)
    assert rc == 2 and "holds rows.csv, report.md, not written by a sweep" in one_line(err)
    assert (out / "report.md").read_text() == "my own report"
    assert (out / "rows.csv").read_text() == "a,b\n1,2\n"


def test_a_fresh_sweep_into_a_finished_one_is_refused_unless_forced(tmp_path, cli, swept):
    out = copy_dir(swept, tmp_path / "out")
    before = snapshot(out)
    rc, _, err = cli(*SWEEP, "--out", out)
    assert rc == 2 and "holds a sweep with 1 finished run(s)" in one_line(err)
    assert "--resume" in err and "--force" in err and snapshot(out) == before
    rc, _, err = cli(*SWEEP, "--out", out, "--force")
    assert rc == 0, err
    rows = (out / "rows.csv").read_text().splitlines()
    assert len(rows) == 2 and rows[1] != before["rows.csv"].decode().splitlines()[1]


# ------------------------------------------------------------------ item 4: rerun
def test_a_rerun_into_a_finished_run_is_refused_unless_forced(tmp_path, cli, finished):
    out = copy_dir(finished, tmp_path / "out")
    before = snapshot(out)
    rc, _, err = cli("run", LTI, "--trials", "2", "--out", out, *QUIET)
    assert rc == 2 and "would delete its 2 trial(s)" in one_line(err)
    assert "--resume" in err and "--force" in err and snapshot(out) == before
    rc, _, err = cli("run", LTI, "--trials", "1", "--out", out, "--force", *QUIET)
    assert rc == 0, err
    assert sorted(p.name for p in out.glob("trial_*.npz")) == ["trial_000.npz"]


# ------------------------------------------------------------------ item 5: counts
@pytest.mark.parametrize("command", ["plot", "run"])
def test_a_hand_edited_trial_count_in_the_manifest_costs_nothing(tmp_path, cli, finished,
                                                                 command):
    out = copy_dir(finished, tmp_path / "out")
    man = json.loads((out / MANIFEST_FILE).read_text())
    man["trials"] = 10**6  # 10**7 took 3.3 GB, 10**9 exhausted the memory
    (out / MANIFEST_FILE).write_text(json.dumps(man))
    args = (["plot", out] if command == "plot"
            else ["run", LTI, "--trials", "1", "--out", out, "--force", *QUIET])
    tracemalloc.start()
    try:
        rc, _, err = cli(*args)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert rc == 0, err
    assert peak < 40e6, f"{peak / 1e6:.0f} MB"  # 5 MB; 10**6 trial names alone: > 100 MB


def test_a_huge_manifest_is_not_parsed(tmp_path, cli, finished):
    from ilc_opt.io._manifest import MAX_MANIFEST_BYTES, read_manifest

    out = copy_dir(finished, tmp_path / "out")
    man = json.loads((out / MANIFEST_FILE).read_text())
    man["files"] = [f"f{i}" for i in range(MAX_MANIFEST_BYTES // 4)]
    (out / MANIFEST_FILE).write_text(json.dumps(man))
    assert read_manifest(out) is None


# ------------------------------------------------------------------ plot (confusing cases)
def test_plot_names_the_problem_drawn_plots_it_did_not_redraw(tmp_path, cli, finished):
    out = copy_dir(finished, tmp_path / "out")
    assert cli("plot", out, "--problem", LTI)[0] == 0  # constraints.png: needs the problem
    rc, _, err = cli("plot", out)
    assert rc == 0 and one_line(err) == ("ilc-opt: note: constraints.png not redrawn (drawn "
                                         "from the problem: plot with --problem PROBLEM)")


def test_plot_refuses_a_problem_file_other_than_the_recorded_one(tmp_path, cli, finished):
    out = copy_dir(finished, tmp_path / "out")
    other = tmp_path / "user_lti.py"
    other.write_text(Path(LTI).read_text() + "\n# edited since the run\n")
    before = snapshot(out)
    rc, _, err = cli("plot", out, "--problem", other)
    assert rc == 2 and "not the problem file the run in" in one_line(err)
    assert snapshot(out) == before


def test_plot_of_a_truncated_summary_names_the_resume_that_rebuilds_it(tmp_path, cli,
                                                                         finished):
    out = copy_dir(finished, tmp_path / "out")
    (out / "summary.json").write_bytes((out / "summary.json").read_bytes()[:100])
    rc, _, err = cli("plot", out)
    assert rc == 2 and "--resume` rebuilds it" in one_line(err)
    rc, _, err = cli("run", LTI, "--trials", "2", "--out", out, "--resume", *QUIET)
    assert rc == 0, err
    assert cli("plot", out)[0] == 0


# ------------------------------------------------------------------ the size of a run
def test_a_run_says_how_much_it_will_write_before_the_first_trial(tmp_path, cli, monkeypatch):
    import ilc_opt.commands.cli as cli_module

    monkeypatch.setattr(cli_module, "NOTE_BYTES", 10_000)  # a small threshold, a real run
    rc, _, err = cli("run", LTI, "--trials", "2", "--out", tmp_path / "r", "--no-plots")
    assert rc == 0, err
    assert "ilc-opt: note: 2 trial(s) will write about 53.5 kB to" in err
    written = sum(p.stat().st_size for p in (tmp_path / "r").glob("trial_*.npz"))
    assert 0.5 < written / 54784 < 2  # the estimate is of the right size


def test_a_run_that_cannot_fit_on_the_disk_is_refused():
    from ilc_opt.core.sizing import check_disk, estimate_result_bytes

    size = estimate_result_bytes(400, 2, 1, 1, 0, trials=100_000)
    assert size > 2e9
    with pytest.raises(IlcError, match=r"--trials 100000: writes about 2\.6 GB of trial "
                                       r"files, 1\.0 GB are free on out"):
        check_disk(size, "out", "--trials 100000", free=2**30)


def test_fly_refuses_a_record_that_is_its_input(tmp_path, cli):
    flown = tmp_path / "next.csv"
    flown.write_text("time,f\n0,1\n")
    rc, _, err = cli("fly", LTI, "--input", flown, "--record", flown, "--dry-run")
    assert rc == 2 and "--record" in one_line(err) and "is the input" in err
    assert flown.read_text() == "time,f\n0,1\n"
