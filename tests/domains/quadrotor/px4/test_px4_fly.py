"""``ilc-opt fly``: the checks before take-off, the dry run, and a real flight on PX4 SITL
over MAVLink (marked ``px4``)."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np
import pytest

LABELS = [f"v_{f}" for f in ("x", "y", "z", "vx", "vy", "vz", "ax", "ay", "az", "yaw")]
SHORT = ["--set", "variant=short"]
N = 850  # the short variant: 17 s of 0.02 s


def _input_csv(path, u: np.ndarray) -> str:
    rows = ["time," + ",".join(LABELS)]
    rows += [f"{k * 0.02!r}," + ",".join(repr(float(v)) for v in row) for k, row in enumerate(u)]
    path.write_text("\n".join(rows) + "\n")
    return str(path)


def _fly(*args: str, cwd) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "ilc_opt.commands.cli", "fly",
                           str(cwd / "problems" / "px4_inspection.py"), *args, *SHORT],
                          cwd=cwd, capture_output=True, text=True, timeout=600,
                          env={**os.environ, "MPLBACKEND": "Agg"})


def test_a_dry_run_prints_the_flight_and_sends_nothing(repo_root, tmp_path):
    u = np.zeros((N, 10))
    u[:, 0] = 0.3  # 30 cm north of the reference
    done = _fly("--input", _input_csv(tmp_path / "in.csv", u), "--dry-run",
                "--url", "udpin:127.0.0.1:1", cwd=repo_root)
    assert done.returncode == 0, done.stderr
    assert "850 setpoints of 0.02 s (17.0 s)" in done.stdout
    assert "at most 0.30 m from the task's path" in done.stdout
    assert "pre-flight checks passed" in done.stdout
    assert "dry run: nothing sent to udpin:127.0.0.1:1" in done.stdout


def test_an_input_outside_the_corridor_or_underground_is_refused(repo_root, tmp_path):
    u = np.zeros((N, 10))
    u[500:, 2] = 10.0  # 10 m down: off the path, below the take-off point
    done = _fly("--input", _input_csv(tmp_path / "in.csv", u), "--dry-run", cwd=repo_root)
    assert done.returncode == 2
    err = done.stderr.strip().splitlines()[-1]
    assert "refused before take-off" in err
    assert "sample 500 (10.00 s) is 10.00 m from the task's path (corridor 2 m)" in err
    assert "above the take-off point (at least 0.5 m)" in err


def test_an_input_beyond_px4s_setpoint_limits_is_refused(repo_root, tmp_path):
    u = np.zeros((N, 10))
    u[100:110, 5] = 4.0  # 4 m/s more downwards: beyond MPC_Z_VEL_MAX_DN
    done = _fly("--input", _input_csv(tmp_path / "in.csv", u), "--dry-run", cwd=repo_root)
    assert done.returncode == 2
    assert "px4:setpoint_speed_z exceeded by" in done.stderr


@pytest.mark.px4
def test_fly_streams_the_input_to_px4_and_records_the_flight(run_sitl, repo_root, tmp_path):
    from ilc_opt.domains.quadrotor.px4.sitl import start_sitl

    u = np.zeros((N, 10))
    with start_sitl(run_sitl, speed=4, workdir=tmp_path / "sitl") as sitl:
        done = _fly("--input", _input_csv(tmp_path / "in.csv", u), "--url", sitl.url,
                    "--record", str(tmp_path / "flight.json"), cwd=repo_root)
        logs = sitl.flight_logs()
    assert done.returncode == 0, done.stderr[-2000:]
    assert "flown: sample 0 at vehicle time" in done.stdout
    rec = json.loads((tmp_path / "flight.json").read_text())
    assert rec["t0_us"] > 0 and (tmp_path / rec["input"]).is_file()
    assert logs, "PX4 wrote no log"


def test_no_heartbeat_is_a_one_line_error_naming_the_endpoint(repo_root, tmp_path):
    import socket

    pytest.importorskip("pymavlink", reason="the MAVLink link needs pymavlink")
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    done = _fly("--input", _input_csv(tmp_path / "in.csv", np.zeros((N, 10))), "--url",
                f"udpin:127.0.0.1:{port}", "--timeout", "1", cwd=repo_root)
    assert done.returncode != 0
    last = done.stderr.strip().splitlines()[-1]
    assert f"udpin:127.0.0.1:{port}: no heartbeat from PX4 within 1 s" in last
