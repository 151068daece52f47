"""The result store under hostile-but-realistic use of ``ilc-opt run``/``plot``
(cases numbered as in the hardening issue): 2 results are data; 3 one writer per directory;
4 resume only the recorded run; 11 only the run's own files are removed; 14
operating-system errors and derived data."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys

import pytest
from cli_cases import FAULTY, LTI, QUIET, REPO, one_line, snapshot, summary

from ilc_opt.io.results import MANIFEST_FILE, ResultStore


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


def test_case14_a_full_disk_ends_in_one_line_and_keeps_the_finished_trials(tmp_path):
    """Writes fail past a file size limit (EFBIG, as ENOSPC on a full disk): one-line
    error, exit 1, every trial file on disk complete."""
    out = tmp_path / "run"
    script = f"""
import resource, signal, sys
from ilc_opt.commands.cli import main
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
