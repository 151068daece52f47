"""Learning through PX4 SITL: a run of the PX4 inspection problem, and the same update from
its flight log with ``ilc-opt update --preset px4`` (marked ``px4``; skipped, saying why,
without PX4 SITL)."""

from __future__ import annotations

import csv
import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

pytest.importorskip("pymavlink", reason="flying PX4 needs pymavlink (the px4 extra)")

SHORT = ["--set", "variant=short", "--set", "positioning=precise"]


def _cli(*args: str, cwd) -> subprocess.CompletedProcess:
    env = {**os.environ, "MPLBACKEND": "Agg"}
    return subprocess.run([sys.executable, "-m", "ilc_opt.commands.cli", *args], cwd=cwd, env=env,
                          capture_output=True, text=True, timeout=900)


def _px4_pids() -> set[int]:
    out = set()
    for d in os.listdir("/proc"):
        if d.isdigit():
            try:
                with open(f"/proc/{d}/cmdline", "rb") as fh:
                    cmd = fh.read().split(b"\0")
            except OSError:
                continue
            if cmd and cmd[0].endswith(b"/bin/px4"):
                out.add(int(d))
    return out


@pytest.fixture(scope="module")
def px4_run(run_sitl, repo_root, tmp_path_factory):
    """The short PX4 inspection with precise positioning through the CLI, interrupted by
    Ctrl-C in the air on its third trial: (result directory, exit code, PX4 processes
    left)."""
    before = _px4_pids()
    out = tmp_path_factory.mktemp("px4_run")
    env = {**os.environ, "MPLBACKEND": "Agg", "ILC_OPT_PX4_SITL": str(run_sitl)}
    proc = subprocess.Popen([sys.executable, "-m", "ilc_opt.commands.cli", "run",
                             str(repo_root / "problems" / "px4_inspection.py"), "--trials", "3",
                             "--out", str(out), *SHORT], cwd=repo_root, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    end = time.monotonic() + 900
    while time.monotonic() < end and not (out / "flight_001.json").exists():
        time.sleep(0.5)
    while time.monotonic() < end and not (_px4_pids() - before):
        time.sleep(0.2)
    time.sleep(4.0)  # the third trial's PX4 is up, the vehicle on its way
    flying = bool(_px4_pids() - before)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    time.sleep(1.0)
    assert flying, f"no PX4 flying the third trial: {err[-2000:]}"
    return out, proc.returncode, _px4_pids() - before


@pytest.mark.px4
@pytest.mark.slow
def test_ctrl_c_mid_flight_stops_px4_and_keeps_the_finished_trials(px4_run):
    out, code, left = px4_run
    assert code == 130
    assert not left, f"PX4 processes {left} outlived the run"
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "interrupted" and len(summary["trials"]) == 2


@pytest.mark.px4
@pytest.mark.slow
def test_a_run_keeps_every_flight_log_and_learns(px4_run, repo_root):
    from ilc_opt.io.results import ResultStore

    px4_run = px4_run[0]

    names = {p.name for p in px4_run.iterdir()}
    for k in (0, 1):
        assert {f"flight_{k:03d}.ulg", f"flight_{k:03d}.json",
                f"flight_{k:03d}_input.csv"} <= names
    done = _cli("plot", str(px4_run), "--problem",
                str(repo_root / "problems" / "px4_inspection.py"), cwd=repo_root)
    assert done.returncode == 0, done.stderr[-2000:]
    names = {p.name for p in px4_run.iterdir()}
    assert {"flight_path_3d.png", "motor_outputs.png"} <= names
    history = ResultStore(px4_run).load_history()
    assert len(history) == 2
    # trial 0 flies PX4's plain reference: no offset
    assert np.all(history[0].u == 0.0)
    assert np.any(history[1].u != 0.0)
    # the truth (SITL's ground truth) is recorded beside PX4's estimate
    truth = np.stack([history[0].extras[f"true_{a}"] for a in "xyz"], axis=1)
    est = np.abs(truth - history[0].y[:, :3]).max()
    assert est < 0.2  # precise positioning: EKF2 on the fed-back truth


@pytest.mark.px4
@pytest.mark.slow
def test_update_from_the_flight_log_gives_the_runs_next_setpoints(px4_run, repo_root, tmp_path):
    from ilc_opt.io.results import ResultStore

    px4_run = px4_run[0]

    nxt = tmp_path / "next.csv"
    done = _cli("update", str(repo_root / "problems" / "px4_inspection.py"), "--trial",
                str(px4_run / "flight_000.ulg"), "--preset", "px4", "--out", str(nxt), *SHORT,
                cwd=repo_root)
    assert done.returncode == 0, done.stderr[-2000:]
    assert "flight record" in done.stdout
    run = ResultStore(px4_run).load_history()[0].u_next
    with nxt.open(newline="") as fh:
        rows = [r for r in csv.reader(ln for ln in fh if not ln.startswith("#"))]
    header, body = rows[0], np.array(rows[1:], dtype=float)
    labels = [f"v_{f}" for f in ("x", "y", "z", "vx", "vy", "vz", "ax", "ay", "az", "yaw")]
    logged = body[:, [header.index(lab) for lab in labels]]
    scale = np.abs(run).max()
    assert scale > 0
    assert np.abs(logged - run).max() <= 1e-9 * scale


@pytest.mark.px4
@pytest.mark.slow
def test_the_model_of_px4_predicts_the_flight(px4_run, repo_root):
    """PX4's cascade model, fed the setpoints of trial 0 from the start, against SITL's
    ground truth (precise positioning: the estimator is not what differs)."""
    import warnings

    from ilc_opt.io.results import ResultStore
    from ilc_opt.problems.problem import build_problem

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        problem = build_problem(repo_root / "problems" / "px4_inspection.py",
                                variant="short", positioning="precise")
    rec = ResultStore(px4_run[0]).load_history()[0]
    sim = problem.model.simulate(problem.x0, rec.u, w=problem.model_exog)
    truth = np.stack([rec.extras[f"true_{a}"] for a in "xyz"], axis=1)
    rms = np.sqrt(np.mean((sim.y[:, :3] - truth) ** 2, axis=0))
    assert np.all(rms < 0.25), rms

