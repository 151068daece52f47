"""The ``ilc-opt`` command end to end, in subprocesses (run, update, list, plot, resume)."""

from __future__ import annotations

import csv
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[2]
LTI = str(REPO / "problems" / "user_lti.py")


def ilc_opt(*args: str, check: bool = True, timeout: float = 300) -> subprocess.CompletedProcess:
    env = {**os.environ, "MPLBACKEND": "Agg"}
    proc = subprocess.run([sys.executable, "-m", "ilc_opt.commands.cli", *args], cwd=REPO, env=env,
                          capture_output=True, text=True, timeout=timeout)
    if check and proc.returncode != 0:
        raise AssertionError(f"exit {proc.returncode}\n{proc.stdout}\n{proc.stderr}")
    return proc


def summary(out: Path) -> dict:
    return json.loads((out / "summary.json").read_text())


@pytest.mark.slow
def test_run_writes_results_plots_and_summary(tmp_path):
    out = tmp_path / "lti"
    proc = ilc_opt("run", LTI, "--trials", "4", "--out", str(out), "--set", "noise=0")
    assert "trial   3 [4/4]" in proc.stdout  # 0-based trial index, then the count
    s = summary(out)
    assert s["status"] == "completed" and len(s["trials"]) == 4
    row = s["trials"][-1]
    for key in ("trial", "error_norm", "p2p_error_max", "update_seconds", "solver", "status"):
        assert key in row
    # the stored registry names exactly the core metrics (user_lti has no domain and no
    # constraints), with labels and units
    assert [m["name"] for m in s["metrics"]] == ["error_norm", "true_error_norm",
                                                 "learned_error_norm", "p2p_error_max",
                                                 "update_seconds"]
    assert s["metrics"][4]["unit"] == "s"
    # the simulated plant knows its noise-free outputs: the true error is reported
    assert all(r["true_error_norm"] is not None for r in s["trials"])
    norms = [r["error_norm"] for r in s["trials"]]
    assert all(b < a for a, b in zip(norms, norms[1:], strict=False))
    assert sorted(p.name for p in out.glob("trial_*.npz")) == [f"trial_{j:03d}.npz"
                                                               for j in range(4)]
    for png in ("error_norms.png", "outputs.png", "error_surface.png"):
        assert (out / png).stat().st_size > 5000
    # re-draw the plots from the directory alone
    for png in out.glob("*.png"):
        png.unlink()
    proc = ilc_opt("plot", str(out))
    assert (out / "error_norms.png").is_file() and "plot(s)" in proc.stdout


@pytest.mark.slow
def test_update_from_logged_csv_matches_in_process_update(tmp_path):
    from ilc_opt.problems.problem import build_problem

    problem = build_problem(LTI, noise=0.0)
    N, dt = problem.reference.N, problem.dt
    rng = np.random.default_rng(0)
    u = 0.5 * rng.standard_normal((N, 1))
    meas = problem.plant.run(u, 0)
    log = tmp_path / "flight.csv"
    with log.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["time", "f", "q"])
        for t in range(N):
            w.writerow([t * dt, repr(float(u[t, 0])), repr(float(meas.y[t, 0]))])
    nxt = tmp_path / "next.csv"
    ilc_opt("update", LTI, "--trial", str(log), "--out", str(nxt), "--set", "noise=0")
    from ilc_opt.io.logs.export import read_export

    data = read_export(nxt)  # provenance comment lines, time, input, predicted outputs
    assert data.input_labels == ("f",) and set(data.predicted) == {"q", "dq"}
    assert data.metadata["problem"] == "user_lti" and data.metadata["source"] == str(log)
    from ilc_opt.learning.learn import linearize_trial

    e = problem.reference.error(meas.y)
    ltv = linearize_trial(problem.model, u, meas.__class__(y=meas.y), problem.x0, None)
    expected = problem.law.update(u, e, problem.reference, ltv).u_next[:, 0]
    np.testing.assert_allclose(data.u_next[:, 0], expected, rtol=1e-7, atol=1e-10)
    # a log with a missing column is rejected with a one-line error naming it
    bad = tmp_path / "bad.csv"
    bad.write_text("time,f\n0,0\n")
    proc = ilc_opt("update", LTI, "--trial", str(bad), "--out", str(nxt), check=False)
    assert proc.returncode == 2 and "no signal for ['q']" in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1


def test_update_takes_one_path_and_writes_the_documented_next_input_file(tmp_path, capsys):
    """With or without log options, ``update`` writes the same file (docs/plant_protocol.md,
    "The next-input file"): provenance and units comments, header, ``k dt`` and %.17g rows;
    it reads back as ``--applied`` bit for bit, whatever ``--out`` is called."""
    from ilc_opt.commands.cli import main
    from ilc_opt.io.logs.csv_log import read_csv_series
    from ilc_opt.io.logs.reading import LogReading
    from ilc_opt.io.logs.update import read_trial, update_from_log
    from ilc_opt.problems.problem import build_problem

    problem = build_problem(LTI, noise=0.0)
    N, dt = problem.reference.N, problem.dt
    u = 0.5 * np.random.default_rng(0).standard_normal((N, 1))
    y = problem.plant.run(u, 0).y
    log = tmp_path / "flight.csv"
    with log.open("w", newline="") as fh:  # stamps from 5 s: the export counts from 0
        csv.writer(fh).writerows([["time", "f", "q"]] + [
            [repr(5.0 + k * dt), repr(float(u[k, 0])), repr(float(y[k, 0]))] for k in range(N)])
    files = {}
    for name, opts in (("bare", []), ("opts", ["--jitter-tol", "0.0025"]),
                       ("nosuffix", [])):
        out = tmp_path / (f"{name}.csv" if name != "nosuffix" else name)
        assert main(["update", LTI, "--trial", str(log), "--out", str(out), "--set",
                     "noise=0", *opts]) == 0
        files[name] = out.read_bytes()
    assert "linearisation: model simulation" in capsys.readouterr().out
    assert files["bare"] == files["opts"] == files["nosuffix"]
    lines = files["bare"].decode().splitlines()
    meta = json.loads(lines[0].removeprefix("# ilc_opt: "))
    assert meta["problem"] == "user_lti" and meta["source"] == str(log) and meta["dt"] == dt
    assert json.loads(lines[1].removeprefix("# units: ")) == {"time": "s", "f": "N",
                                                             "q": "m", "dq": "m/s"}
    assert lines[2] == "time,f,predicted.q,predicted.dq" and len(lines) == 3 + N
    assert [r.split(",")[0] for r in lines[3:6]] == ["0.000000", "0.010000", "0.020000"]
    lib = update_from_log(build_problem(LTI, noise=0.0), log, None)
    col = read_csv_series(tmp_path / "bare.csv")
    np.testing.assert_array_equal(col["f"].v, lib.next_trial.u_next[:, 0])
    again = read_trial(log, problem, LogReading(applied=tmp_path / "bare.csv"))
    np.testing.assert_array_equal(again.u, lib.next_trial.u_next)


def test_list_shows_problems_with_descriptions():
    proc = ilc_opt("list")
    lines = {ln.split()[0]: ln for ln in proc.stdout.splitlines() if ln.strip()}
    assert "opl_inspection" in lines and "user_lti" in lines
    assert "mass-spring-damper" in lines["user_lti"]


def _start(out: Path, *args: str) -> subprocess.Popen:
    env = {**os.environ, "MPLBACKEND": "Agg"}
    return subprocess.Popen([sys.executable, "-m", "ilc_opt.commands.cli", "run", LTI,
                             "--out", str(out), *args], cwd=REPO, env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)


def _wait(condition, what: str, timeout: float = 120) -> None:
    deadline = time.time() + timeout
    while not condition():
        if time.time() > deadline:
            raise AssertionError(f"timed out waiting for {what}")
        time.sleep(0.02)


@pytest.mark.slow
def test_concurrent_writers_kill_and_resume_equal_an_uninterrupted_run(tmp_path):
    """Two writers start on one directory: one runs, the other is refused. The runner is
    killed (-9), resumed while a second resumer is refused, killed again, and resumed to
    the end: the trials equal those of an uninterrupted run."""
    full, part = tmp_path / "full", tmp_path / "part"
    common = ["--set", "T=20", "--set", "seed=5", "--no-plots", "--quiet"]
    from ilc_opt.commands.cli import main

    assert main(["run", LTI, "--trials", "12", "--out", str(full), *common]) == 0
    trials = lambda: len(list(part.glob("trial_*.npz")))  # noqa: E731

    a, b = _start(part, "--trials", "100000", *common), _start(part, "--trials", "100000",
                                                               *common)
    _wait(lambda: a.poll() is not None or b.poll() is not None, "one writer to be refused")
    loser, winner = (a, b) if a.poll() is not None else (b, a)
    assert loser.returncode == 2, loser.stderr.read()
    assert f"in use by another run (process {winner.pid})" in loser.stderr.read()
    _wait(lambda: trials() >= 4, "4 trials")
    winner.send_signal(signal.SIGKILL)
    winner.wait()
    done = trials()

    first = _start(part, "--trials", "100000", "--resume", *common)
    _wait(lambda: trials() >= done + 2, "the resumed run's trials")
    second = ilc_opt("run", LTI, "--trials", "100000", "--out", str(part), "--resume", *common,
                     check=False)
    assert second.returncode == 2
    assert f"in use by another run (process {first.pid})" in second.stderr
    first.send_signal(signal.SIGKILL)
    first.wait()
    done = trials()
    assert summary(part)["status"] == "running"  # killed: nothing could record it

    total = max(done + 2, 12)
    assert main(["run", LTI, "--trials", str(total), "--out", str(part), "--resume",
                 *common]) == 0
    a_norms = [r["error_norm"] for r in summary(full)["trials"]]
    rows = summary(part)["trials"]
    assert [r["trial"] for r in rows] == list(range(total))
    assert summary(part)["status"] == "completed"
    np.testing.assert_allclose([r["error_norm"] for r in rows][:12], a_norms, rtol=1e-12)


@pytest.mark.parametrize("args, message", [
    (["run", LTI, "--bogus"], "unrecognized arguments"),
    (["run", LTI, "--set", "nokey=1"], "unknown setting(s) ['nokey']"),
    (["run", LTI, "--set", "R=abc"], "--set R=abc: expected float"),
    (["run", LTI, "--set", "R"], "expected key=value"),
    (["run", "no_such_problem"], "problem 'no_such_problem' not found"),
    (["frobnicate"], "invalid choice"),
])
def test_bad_options_give_one_line_error_and_exit_2(args, message):
    proc = ilc_opt(*args, check=False)
    assert proc.returncode == 2, proc.stderr
    assert message in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1, proc.stderr


@pytest.mark.slow
def test_run_into_an_existing_directory_keeps_unrelated_files(tmp_path):
    out = tmp_path / "mine"
    out.mkdir()
    (out / "notes.txt").write_text("keep me")
    ilc_opt("run", LTI, "--trials", "3", "--out", str(out), "--no-plots", "--quiet")
    # replacing the finished run needs --force (without it its 3 trials are kept)
    ilc_opt("run", LTI, "--trials", "2", "--out", str(out), "--no-plots", "--quiet", "--force")
    assert (out / "notes.txt").read_text() == "keep me"
    assert sorted(p.name for p in out.glob("trial_*.npz")) == ["trial_000.npz", "trial_001.npz"]
    assert len(summary(out)["trials"]) == 2
