"""Hostile-but-realistic use of the CLI, the result store and the API: one test per case.

Cases (numbered as in the hardening issue): 1 outputs that are inputs, atomic CSV output;
2 results are data; 3 one writer per directory; 4 resume only the recorded run; 5 Ctrl-C
anywhere is "interrupted"; 6 settings checked by name; 7 the first trial's real failure;
8 Dask on loopback; 9 duplicated CSV columns; 10 memory estimate; 11 only the run's own
files are removed; 12 plant exceptions of any type; 13 the sweep's problem copy; 14
operating-system errors and derived data. Property-based tests (hypothesis) cover the CSV
reader and the ``--set`` parser. CLI cases run in-process (``ilc_opt.cli.main``) unless a
real signal or a second process is the point.
"""

from __future__ import annotations

import csv
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
import types
import urllib.error
import urllib.request
from pathlib import Path

import numpy as np
import pytest
import scipy.sparse as sp
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from ilc_opt.cli import main
from ilc_opt.errors import IlcError, LabelError, ShapeError, ValueRangeError
from ilc_opt.logs.csv_log import read_csv_series, read_csv_table
from ilc_opt.logs.export import NextTrial, export_next
from ilc_opt.problem import apply_settings, build_problem, check_problem, parse_settings
from ilc_opt.results import LOCK_FILE, MANIFEST_FILE, ResultStore

REPO = Path(__file__).resolve().parents[1]
LTI = str(REPO / "problems" / "user_lti.py")
FAULTY = str(REPO / "tests" / "faulty_problem.py")
INSPECTION = str(REPO / "problems" / "opl_inspection.py")
QUIET = ("--no-plots", "--quiet")


@pytest.fixture
def cli(capsys):
    """Run ``ilc-opt ARGS`` in-process: (exit code, stdout, stderr)."""

    def run(*args: object) -> tuple[int, str, str]:
        try:
            rc = main([str(a) for a in args])
        except SystemExit as exc:  # argparse errors
            rc = int(exc.code)
        out, err = capsys.readouterr()
        return rc, out, err

    return run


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


def lti_log(tmp_path: Path) -> Path:
    """A logged trial of the LTI problem (its plant driven by a random input)."""
    problem = build_problem(LTI, noise=0.0)
    N, dt = problem.reference.N, problem.dt
    u = 0.5 * np.random.default_rng(0).standard_normal((N, 1))
    y = problem.plant.run(u, 0).y
    return write_log(tmp_path / "flight.csv", ["time", "f", "q"],
                     np.c_[np.arange(N) * dt, u, y])


# ------------------------------------------------------------------ case 1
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
from ilc_opt.logs.export import NextTrial, export_next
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


# ------------------------------------------------------------------ case 2
def test_case02_plot_never_runs_a_file_named_in_the_results(tmp_path, cli, monkeypatch):
    out = tmp_path / "run"
    assert cli("run", LTI, "--trials", "2", "--out", out, *QUIET)[0] == 0
    marker = tmp_path / "PWNED"
    evil = (f"open({str(marker)!r}, 'w').write('ran')\n"
            "def build(**k):\n    raise RuntimeError('no')\n")
    (out / "evil.py").write_text(evil)
    (tmp_path / "problems").mkdir()
    (tmp_path / "problems" / "evil.py").write_text(evil)
    monkeypatch.chdir(tmp_path)
    for name in (str(out / "evil.py"), "evil"):
        s = summary(out)
        s["problem"] = s["problem_file"] = name
        (out / "summary.json").write_text(json.dumps(s))
        rc, stdout, err = cli("plot", out)
        assert rc == 0, err
        assert not marker.exists()
        assert "plot(s)" in stdout and (out / "error_norms.png").stat().st_size > 5000
    # naming the file on the command line is the user's trust decision
    rc, _, _ = cli("plot", out, "--problem", out / "evil.py")
    assert marker.exists() and rc == 2


# ------------------------------------------------------------------ case 3
def test_case03_a_second_writer_is_refused(tmp_path, cli):
    out = tmp_path / "run"
    assert cli("run", LTI, "--trials", "3", "--out", out, *QUIET)[0] == 0
    before = snapshot(out)
    with ResultStore(out).locked():
        for extra in ([], ["--resume"], ["--force"]):
            rc, _, err = cli("run", LTI, "--trials", "5", "--out", out, *QUIET, *extra)
            assert rc == 2
            assert f"in use by another run (process {os.getpid()})" in one_line(err)
        assert cli("plot", out)[0] == 2
    assert snapshot(out) == before
    assert cli("run", LTI, "--trials", "4", "--out", out, "--resume", *QUIET)[0] == 0


# ------------------------------------------------------------------ case 4
@pytest.mark.parametrize("change, message", [
    (["--set", "R=0.01"], "R: recorded 1e-06, now 0.01"),
    (["--set", "seed=3", "--set", "noise=0"], "noise: recorded 0.0001, now 0.0; seed: "
                                              "recorded 0, now 3"),
])
def test_case04_resume_with_other_settings_is_refused(tmp_path, cli, change, message):
    out = tmp_path / "run"
    assert cli("run", LTI, "--trials", "3", "--out", out, *QUIET)[0] == 0
    before = snapshot(out)
    rc, _, err = cli("run", LTI, "--trials", "5", "--out", out, "--resume", *change, *QUIET)
    assert rc == 2 and message in one_line(err)
    assert snapshot(out) == before
    rc, stdout, _ = cli("run", LTI, "--trials", "5", "--out", out, "--resume", "--force",
                        *change, *QUIET)
    assert rc == 0 and "--force" in stdout
    s = summary(out)
    assert len(s["trials"]) == 5 and s["status"] == "completed"
    assert s["settings"][change[1].split("=")[0]] == float(change[1].split("=")[1])


def test_case04_resuming_a_completed_run_of_another_problem_is_refused(tmp_path, cli):
    out = tmp_path / "run"
    assert cli("run", LTI, "--trials", "3", "--out", out, *QUIET)[0] == 0
    before = snapshot(out)
    rc, _, err = cli("run", FAULTY, "--trials", "5", "--out", out, "--resume", *QUIET)
    assert rc == 2
    assert "--resume of a completed run of 'user_lti' with 3 trial(s)" in one_line(err)
    assert "problem: recorded 'user_lti', now 'faulty'" in err
    assert snapshot(out) == before and summary(out)["status"] == "completed"


def test_case04_resume_after_the_problem_file_changed_is_refused(tmp_path, cli):
    problem, out = tmp_path / "mine.py", tmp_path / "run"
    shutil.copy(LTI, problem)
    assert cli("run", problem, "--trials", "2", "--out", out, *QUIET)[0] == 0
    problem.write_text(problem.read_text().replace('"R": 1e-6', '"R": 1e-5'))
    rc, _, err = cli("run", problem, "--trials", "4", "--out", out, "--resume", *QUIET)
    assert rc == 2 and "content changed since the recorded run" in err
    assert "R: recorded 1e-06, now 1e-05" in err


# ------------------------------------------------------------------ case 5
def _hard_qp(n: int = 600):
    rng = np.random.default_rng(0)
    M = sp.random(n, n, density=2e-3, random_state=1)
    P = sp.triu((M @ M.T + sp.eye(n)).tocsc(), format="csc")
    A = sp.vstack([sp.eye(n), sp.random(n, n, density=2e-3, random_state=2)]).tocsc()
    return types.SimpleNamespace(P=P, q=rng.standard_normal(n), A=A, l=-np.ones(2 * n),
                                 u=np.ones(2 * n), pattern=object())


@pytest.mark.parametrize("level", ["backend", "solver with fallback"])
def test_case05_ctrl_c_inside_an_osqp_solve_is_not_swallowed(level):
    """OSQP catches SIGINT itself and returns "interrupted"; that must stay an interrupt,
    not become a fallback to Clarabel."""
    from ilc_opt.qp.solvers import OSQPBackend, QPSolver

    qp = _hard_qp()
    # no stall test either (progress_chunk=0): only the interrupt can end this solve
    never_stops = {"check_termination": 0, "max_iter": 10**9, "time_limit": 20.0,
                   "progress_chunk": 0}
    if level == "backend":
        solver = OSQPBackend(**never_stops)
        solver.setup(qp)
        solve = solver.solve
    else:
        solver = QPSolver("osqp", fallback=["clarabel"], osqp_settings=never_stops)
        solve = lambda: solver.solve(qp)  # noqa: E731
    timer = threading.Timer(0.5, os.kill, (os.getpid(), signal.SIGINT))
    t0 = time.perf_counter()
    timer.start()
    try:
        with pytest.raises(KeyboardInterrupt):
            solve()
    finally:
        timer.cancel()
    assert time.perf_counter() - t0 < 15.0  # stopped by the interrupt, not the time limit


def test_case05_ctrl_c_records_status_interrupted(tmp_path):
    out = tmp_path / "run"
    env = {**os.environ, "MPLBACKEND": "Agg"}
    proc = subprocess.Popen([sys.executable, "-m", "ilc_opt.cli", "run", LTI, "--trials",
                             "400", "--set", "T=20", "--out", str(out), *QUIET], cwd=REPO,
                            env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                            text=True)
    deadline = time.time() + 120
    while not (out / "trial_002.npz").exists() and time.time() < deadline:
        time.sleep(0.02)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130 and "interrupted" in err
    s = summary(out)
    done = len(list(out.glob("trial_*.npz")))
    assert s["status"] == "interrupted" and 3 <= done < 400 and len(s["trials"]) == done
    assert s["message"] == f"interrupted by the user after {done} trial(s)"


@pytest.mark.parametrize("fail, kept", [
    ("KeyboardInterrupt", 2),  # raised inside the plant on trial 2: trials 0-1 kept
    # a Ctrl-C swallowed where it lands (a library's ``__del__``, an ``except
    # BaseException`` in plant code) is not lost: the run ends after that trial
    ("swallowed_sigint", 3),
])
def test_case05_interrupt_inside_the_plant_is_recorded(tmp_path, cli, fail, kept):
    out = tmp_path / "run"
    rc, _, err = cli("run", FAULTY, "--set", f"fail={fail}", "--set", "fail_at=2",
                     "--trials", "6", "--out", out, *QUIET)
    assert rc == 130 and "interrupted" in err
    assert summary(out)["status"] == "interrupted" and len(summary(out)["trials"]) == kept
    assert len(ResultStore(out).load_history()) == kept


# ------------------------------------------------------------------ case 6
@pytest.mark.parametrize("problem, setting, bound", [
    (LTI, "noise=-1", ">= 0"),
    (INSPECTION, "gust_sigma=-1", ">= 0"),
    (INSPECTION, "position_noise=-0.01", ">= 0"),
    (LTI, "seed=-5", ">= 0"),
    (LTI, "R=-1e-6", ">= 0"),
    (LTI, "dt=0", "> 0"),
    (INSPECTION, "gust_tau=0", "> 0"),
])
def test_case06_negative_noise_and_out_of_range_settings_are_refused(tmp_path, cli, problem,
                                                                     setting, bound):
    out = tmp_path / "run"
    rc, _, err = cli("run", problem, "--set", setting, "--out", out, *QUIET)
    assert rc == 2
    assert f"--set {setting}: must be finite and {bound}" in one_line(err)
    assert not out.exists()  # refused before anything was written or run


# ------------------------------------------------------------------ case 7
def test_case07_a_failing_first_trial_shows_its_cause(tmp_path, cli):
    out = tmp_path / "run"
    rc, stdout, err = cli("run", FAULTY, "--set", "fail=IlcError", "--trials", "3", "--out",
                          out, "--quiet")  # plots on: they must not hide the cause
    assert rc == 1
    assert "trial 0: plant failed: rotor 3 lost on trial 0" in err
    assert "no trials to plot" not in stdout + err and "failed: 0 trial(s)" in stdout
    s = summary(out)
    assert s["status"] == "failed" and s["trials"] == []
    assert not list(out.glob("*.png"))


# ------------------------------------------------------------------ case 8
def _http_status(url: str) -> int:
    try:
        return urllib.request.urlopen(url, timeout=20).status
    except urllib.error.HTTPError as exc:
        return exc.code


@pytest.mark.parametrize("dashboard, served", [(None, False), (True, True)])
def test_case08_local_dask_cluster_listens_on_loopback_only(dashboard, served):
    pytest.importorskip("distributed")
    from ilc_opt.sweep import local_client

    with local_client(1, dashboard=dashboard) as client:
        assert client.scheduler.address.startswith("tcp://127.0.0.1:")
        assert all(w.startswith("tcp://127.0.0.1:") for w in client.scheduler_info()["workers"])
        socks = [s.getsockname()[:2] for s in
                 client.cluster.scheduler.http_server._sockets.values()]
        assert socks and all(host == "127.0.0.1" for host, _ in socks)
        code = _http_status(f"http://127.0.0.1:{socks[0][1]}/status")
        assert (code == 200) == served


# ------------------------------------------------------------------ case 9
def test_case09_a_duplicated_csv_column_is_an_error(tmp_path, cli):
    log = write_log(tmp_path / "dup.csv", ["time", "f", "q", "q"],
                    [[0.0, 1.0, 2.0, 3.0], [0.01, 1.0, 2.0, 4.0]])
    with pytest.raises(LabelError, match=r"column 'q' appears twice in the header "
                                         r"\(columns 3 and 4\)"):
        read_csv_table(log)
    rc, _, err = cli("update", LTI, "--trial", log, "--out", tmp_path / "next.csv")
    assert rc == 2 and "column 'q' appears twice" in one_line(err)
    assert not (tmp_path / "next.csv").exists()


# ------------------------------------------------------------------ case 10
def test_case10_cli_refuses_a_run_that_cannot_fit_in_memory(tmp_path, cli):
    out = tmp_path / "run"
    rc, _, err = cli("run", LTI, "--set", "T=1", "--set", "dt=1e-7", "--trials", "1000",
                     "--out", out, *QUIET)
    assert rc == 2 and not out.exists()
    line = one_line(err)
    assert "(N = 10000000, nx = 2, nu = 1, ny = 1, 1000 trial(s)): needs about" in line
    assert "of memory, the machine has" in line and line.endswith("or fewer trials")


def test_case10_api_refuses_before_the_first_trial():
    """N = 50 000 with a dense (lifted) law: 8 (N^2 + 2 N^2) bytes = 60 GB; refused before
    the plant is ever called."""
    from ilc_opt import LinearModel, Problem, Reference
    from ilc_opt.laws import LiftedNormOptimal

    N = 50_000
    model = LinearModel(np.array([[0.9]]), np.array([[0.1]]), np.array([[1.0]]),
                        np.array([[0.0]]), dt=0.01, state_labels=("x",), input_labels=("u",),
                        output_labels=("y",))
    calls = []
    problem = Problem(name="big", model=model, plant=lambda u: calls.append(1) or u,
                      reference=Reference.full(np.ones((N, 1)), ("y",)),
                      law=LiftedNormOptimal(Q=1.0, R=1e-3), trials=2, x0=np.zeros(1))
    with pytest.raises(ValueRangeError, match=r"problem 'big' \(N = 50000.*needs about "
                                              r"\d+\.\d GB of memory, the machine has"):
        problem.run()
    assert calls == []


def test_memory_estimate_covers_the_arrays_of_a_run():
    """The estimate is at least the bytes of a real trial's LTV and kept records, and
    within a small factor of them (it is a working-set model, not a bound)."""
    from ilc_opt.learn import linearize_trial
    from ilc_opt.sizing import available_memory, estimate_run_memory

    problem = build_problem(LTI, T=2.0)
    history = problem.run(2)
    rec = history[-1]
    ltv = linearize_trial(problem.model, rec.u, problem.plant.run(rec.u, 1), problem.x0, None)
    held = sum(getattr(ltv, k).nbytes for k in "ABCD") + sum(
        getattr(r, k).nbytes for r in history.records for k in ("u", "u_next", "y", "e", "x"))
    m = problem.model
    est = estimate_run_memory(problem.reference.N, m.nx, m.nu, m.ny, 0, 2)
    assert held <= est <= 20 * held
    meminfo = dict(line.split(":", 1) for line in Path("/proc/meminfo").read_text().splitlines())
    assert 0 < available_memory() <= int(meminfo["MemTotal"].split()[0]) * 1024
    check_problem(problem, 2)  # a small problem passes


# ------------------------------------------------------------------ case 11
def test_case11_run_never_removes_or_replaces_files_it_did_not_write(tmp_path, cli):
    out = tmp_path / "figures"
    out.mkdir()
    (out / "error_norms.png").write_bytes(b"a tracked figure")
    (out / "summary.json").write_text('{"problem": "someone else", "trials": []}')
    (out / "notes.txt").write_text("keep me")
    before = snapshot(out)
    rc, _, err = cli("run", LTI, "--trials", "2", "--out", out, *QUIET)
    assert rc == 2
    assert "holds error_norms.png, summary.json, not written by a run" in one_line(err)
    assert snapshot(out) == before
    rc, _, err = cli("run", LTI, "--trials", "2", "--out", out, "--force", *QUIET)
    assert rc == 0, err
    assert summary(out)["problem"] == "user_lti" and not (out / "error_norms.png").exists()
    assert (out / "notes.txt").read_text() == "keep me"
    assert json.loads((out / MANIFEST_FILE).read_text())["trials"] == 2
    assert ResultStore(out).owned_files() == {"summary.json", "reference.npz", "trial_000.npz",
                                              "trial_001.npz"}


def test_case11_another_runs_results_are_not_replaced(tmp_path, cli):
    out = tmp_path / "run"
    assert cli("run", LTI, "--trials", "3", "--out", out, *QUIET)[0] == 0
    (out / "notes.txt").write_text("keep me")
    before = snapshot(out)
    rc, _, err = cli("run", LTI, "--trials", "2", "--out", out, "--set", "R=0.01", *QUIET)
    assert rc == 2 and "holds a completed run of 'user_lti' with 3 trial(s)" in one_line(err)
    assert "R: recorded 1e-06, now 0.01" in err and snapshot(out) == before
    # the same problem and settings again: a forced re-run replaces its own files only
    assert cli("run", LTI, "--trials", "2", "--out", out, "--force", *QUIET)[0] == 0
    assert sorted(p.name for p in out.glob("trial_*.npz")) == ["trial_000.npz", "trial_001.npz"]
    assert (out / "notes.txt").read_text() == "keep me"


# ------------------------------------------------------------------ case 12
@pytest.mark.parametrize("error", ["RuntimeError", "ZeroDivisionError", "OSError", "IlcError"])
def test_case12_plant_exceptions_of_any_type_keep_the_trials(tmp_path, cli, error):
    out = tmp_path / "run"
    rc, _, err = cli("run", FAULTY, "--set", f"fail={error}", "--set", "fail_at=2",
                     "--trials", "4", "--out", out, *QUIET)
    kind = "" if error == "IlcError" else f"{error}: "
    assert rc == 1 and f"trial 2: plant failed: {kind}rotor 3 lost on trial 2" in err
    s = summary(out)
    assert s["status"] == "failed" and [r["trial"] for r in s["trials"]] == [0, 1]
    assert len(ResultStore(out).load_history()) == 2


def test_case12_api_callable_plant_raising_keeps_the_history():
    from ilc_opt.laws import PType
    from ilc_opt.reference import Reference
    from ilc_opt.runner import run_trials

    ref = Reference.full(np.linspace(0.0, 1.0, 20)[:, None], labels=("y",))
    calls = []

    def plant(u):
        calls.append(1)
        if len(calls) == 3:
            raise RuntimeError("USB link lost")
        return 0.8 * u

    saved = []
    hist = run_trials(None, plant, ref, PType(1.0), trials=5, u0=np.zeros((20, 1)),
                      callback=lambda rec, h: saved.append(rec.trial))
    assert hist.status == "failed" and len(hist) == 2 and saved == [0, 1]
    assert hist.message == "trial 2: plant failed: RuntimeError: USB link lost"


# ------------------------------------------------------------------ case 13
def test_case13_the_sweeps_problem_copy_is_checked_before_use(tmp_path):
    from ilc_opt.sweep.run import _local_problem_file

    source = Path(LTI).read_text()
    copy = _local_problem_file(str(tmp_path / "elsewhere.py"), source)
    assert copy.read_text() == source
    assert not copy.parent.parent.stat().st_mode & 0o077  # private to this user
    copy.write_text("raise SystemExit('tampered')\n")
    again = _local_problem_file(str(tmp_path / "elsewhere.py"), source)
    assert again == copy and again.read_text() == source


# ------------------------------------------------------------------ case 14
def test_case14_out_that_is_a_file(tmp_path, cli):
    afile = tmp_path / "afile"
    afile.write_text("x")
    rc, _, err = cli("run", LTI, "--trials", "1", "--out", afile, *QUIET)
    assert rc == 2 and "exists and is not a directory" in one_line(err)
    assert afile.read_text() == "x"


@pytest.mark.skipif(os.geteuid() == 0, reason="root ignores directory permissions")
def test_case14_read_only_directory(tmp_path, cli):
    ro = tmp_path / "ro"
    ro.mkdir(mode=0o500)
    rc, _, err = cli("run", LTI, "--trials", "1", "--out", ro / "run", *QUIET)
    assert rc == 1 and "Permission denied" in one_line(err)


def test_case14_non_utf8_log(tmp_path, cli):
    log = tmp_path / "bad.csv"
    log.write_bytes(b"time,f,q\n0,\xff,1\n")
    rc, _, err = cli("update", LTI, "--trial", log, "--out", tmp_path / "next.csv")
    assert rc == 2 and "not UTF-8 text (byte 11: b'\\xff')" in one_line(err)


def test_case14_garbage_summary_does_not_block_resume(tmp_path, cli):
    out = tmp_path / "run"
    assert cli("run", LTI, "--trials", "3", "--out", out, *QUIET)[0] == 0
    (out / "summary.json").write_text("garbage")
    rc, _, err = cli("run", LTI, "--trials", "5", "--out", out, "--resume", *QUIET)
    assert rc == 0, err
    s = summary(out)
    assert s["status"] == "completed" and [r["trial"] for r in s["trials"]] == list(range(5))
    assert s["problem"] == "user_lti" and s["settings"]["R"] == 1e-6


def test_case14_recorded_settings_errors_name_the_summary(tmp_path, cli):
    out = tmp_path / "run"
    assert cli("run", LTI, "--trials", "2", "--out", out, *QUIET)[0] == 0
    s = summary(out)
    s["settings"]["noise"] = -1.0
    (out / "summary.json").write_text(json.dumps(s))
    rc, _, err = cli("plot", out, "--problem", LTI)
    line = one_line(err)
    assert rc == 2 and "summary.json: its recorded settings do not build" in line
    assert "setting noise=-1.0: must be finite and >= 0" in line and "--set" not in line


def test_case14_trials_and_log_length_are_bounded_before_work(tmp_path, cli):
    rc, _, err = cli("run", LTI, "--trials", "1000000000", "--out", tmp_path / "r", *QUIET)
    assert rc == 2 and "--trials: must be in 1..100000" in one_line(err)
    log = write_log(tmp_path / "long.csv", ["time", "f"], [[t, 0.0] for t in range(1000)])
    with pytest.raises(ShapeError, match="more than 10 samples \\(line 12\\)"):
        read_csv_table(log, max_rows=10)


# ------------------------------------------------------------------ properties
NAMES = st.from_regex(r"\A[A-Za-z_][A-Za-z0-9_]{0,7}\Z")
FINITE = st.floats(allow_nan=False, allow_infinity=False)
HYPO = settings(max_examples=60, deadline=None,
                suppress_health_check=[HealthCheck.function_scoped_fixture])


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


@HYPO
@given(pairs=st.lists(st.tuples(NAMES, st.text(max_size=12)), max_size=6))
def test_property_parse_settings_keeps_the_last_value_of_each_key(pairs):
    expected = {}
    for k, v in pairs:
        expected[k] = v.strip()
    assert parse_settings([f"{k}={v}" for k, v in pairs]) == expected


@HYPO
@given(item=st.text(max_size=20).filter(lambda t: "=" not in t))
def test_property_parse_settings_refuses_items_without_a_value(item):
    with pytest.raises(ValueRangeError, match="expected key=value"):
        parse_settings([item])


DEFAULTS = {"noise": 0.1, "gust_sigma": 0.0, "seed": 0, "dt": 0.01, "trials": 3,
            "gust_tau": 1.0, "mass": 1.0, "law": "noilc", "saturate": True}


@HYPO
@given(key=st.sampled_from(sorted(DEFAULTS)), text=st.text(max_size=12) | FINITE.map(repr))
def test_property_set_values_convert_or_fail_naming_the_key(key, text):
    try:
        merged = apply_settings(DEFAULTS, {key: text})
    except ValueRangeError as exc:
        assert str(exc).startswith(f"--set {key}={text}")
        return
    value = merged[key]
    assert type(value) is type(DEFAULTS[key])
    if key in ("noise", "gust_sigma", "seed"):
        assert value >= 0
    if key in ("dt", "trials", "gust_tau"):
        assert value > 0
    if isinstance(value, float):
        assert value == float(text) and np.isfinite(value)


@HYPO
@given(key=st.sampled_from(["noise", "gust_sigma", "seed"]), data=st.data())
def test_property_negative_noise_is_refused_naming_the_key(key, data):
    number = data.draw(st.integers(-10**6, 10**6) if key == "seed" else FINITE)
    if number < 0:
        with pytest.raises(ValueRangeError, match=re.escape(f"--set {key}={number!r}: must")):
            apply_settings(DEFAULTS, {key: repr(number)})
    else:
        assert apply_settings(DEFAULTS, {key: repr(number)})[key] == number


# ------------------------------------------------------------------ case 14: before trial 0
def test_case14_weights_are_checked_before_the_first_trial(tmp_path, cli):
    out = tmp_path / "run"
    rc, _, err = cli("run", LTI, "--set", "R=0", "--trials", "2", "--out", out, *QUIET)
    line = one_line(err)
    assert rc == 2 and not out.exists()  # no trial ran (before: trial 0 ran, then failed)
    # the law refuses the weights when it is built (before: at its first update)
    assert "R + S: must be positive definite" in line


def test_case14_constraint_groups_are_checked_before_the_first_trial():
    from ilc_opt.constraints import SignalBounds
    from ilc_opt.errors import ProblemFileError
    from ilc_opt.laws.constrained import ConstrainedNormOptimal

    problem = build_problem(LTI, T=1.0)
    problem.law = ConstrainedNormOptimal(
        Q=1.0, R=1e-3, constraints=[SignalBounds("speed", labels=("dq_typo",), upper=1.0)])
    runs = []
    plant = problem.plant
    problem.plant = lambda u: runs.append(1) or plant.run(u, len(runs)).y
    with pytest.raises(ProblemFileError, match=r"'constrained'.*before any trial runs.*"
                                               r"dq_typo"):
        check_problem(problem, 2, dry_update=True)
    assert runs == []
    problem.law = ConstrainedNormOptimal(
        Q=1.0, R=1e-3, constraints=[SignalBounds("pos", labels=("q",), upper=1.0)])
    check_problem(problem, 2, dry_update=True)  # a valid group passes


def test_case14_a_full_disk_ends_in_one_line_and_keeps_the_finished_trials(tmp_path):
    """Writes fail past a file size limit (EFBIG, as ENOSPC on a full disk): one-line
    error, exit 1, every trial file on disk complete."""
    out = tmp_path / "run"
    script = f"""
import resource, signal, sys
from ilc_opt.cli import main
signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
resource.setrlimit(resource.RLIMIT_FSIZE, (28_000, resource.RLIM_INFINITY))
sys.exit(main(["run", {LTI!r}, "--trials", "200", "--out", {str(out)!r}, "--no-plots",
               "--quiet"]))
"""
    proc = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                          timeout=300, cwd=REPO, env={**os.environ, "MPLBACKEND": "Agg"})
    assert proc.returncode == 1, proc.stderr
    assert "File too large" in one_line(proc.stderr)
    history = ResultStore(out).load_history()
    assert 1 <= len(history) < 200
    assert not [p for p in out.iterdir() if p.name.startswith(".tmp-")]
