"""How a run ends when something goes wrong (cases numbered as in the hardening
issue): 5 Ctrl-C anywhere is "interrupted"; 7 the first trial's real failure; 12 plant
exceptions of any type keep the finished trials. CLI cases run in-process
(``ilc_opt.commands.cli.main``) unless a real signal is the point."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time
import types

import numpy as np
import pytest
import scipy.sparse as sp
from cli_cases import FAULTY, LTI, QUIET, REPO, summary

from ilc_opt.io.results import ResultStore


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
    proc = subprocess.Popen([sys.executable, "-m", "ilc_opt.commands.cli", "run", LTI, "--trials",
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
    from ilc_opt.core.reference import Reference
    from ilc_opt.laws import PType
    from ilc_opt.learning.runner import run_trials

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
