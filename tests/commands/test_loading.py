"""A slow problem import is announced (issue 28, friction): while a problem file's own code
(its import and ``build()``) runs past :data:`ilc_opt.commands.loading.SLOW_IMPORT_SECONDS`,
the command prints one note on stderr naming the file; a fast one prints nothing."""

from __future__ import annotations

from pathlib import Path

import pytest

from ilc_opt.commands import loading

SLOW = str(Path(__file__).resolve().parents[1] / "data" / "slow_import.py")


@pytest.mark.parametrize("command", ["run", "identify"])
def test_a_slow_problem_build_is_announced_once_while_it_runs(tmp_path, cli, monkeypatch,
                                                               command):
    monkeypatch.setattr(loading, "SLOW_IMPORT_SECONDS", 0.2)
    args = (["run", SLOW, "--trials", "1", "--no-plots", "--out", tmp_path / "r"]
            if command == "run" else
            ["identify", SLOW, "--trial", tmp_path / "none.csv", "--out", tmp_path / "p.json"])
    rc, _, err = cli(*args, "--set", "sleep=0.8")
    notes = [ln for ln in err.splitlines() if ln.startswith("ilc-opt: note: importing")]
    assert notes == [f"ilc-opt: note: importing {SLOW} and running its build() has taken "
                     "0.2 s so far; this is the problem file's own code (it has not "
                     "finished yet)"], err
    assert (rc == 0) if command == "run" else (rc != 0)  # identify: then the missing log


def test_a_fast_problem_build_and_quiet_say_nothing(tmp_path, cli, monkeypatch):
    monkeypatch.setattr(loading, "SLOW_IMPORT_SECONDS", 0.5)
    rc, _, err = cli("run", SLOW, "--trials", "1", "--no-plots", "--out", tmp_path / "a")
    assert rc == 0 and "note: importing" not in err
    monkeypatch.setattr(loading, "SLOW_IMPORT_SECONDS", 0.1)
    rc, _, err = cli("run", SLOW, "--trials", "1", "--no-plots", "--quiet", "--set",
                     "sleep=0.4", "--out", tmp_path / "b")
    assert rc == 0 and "note: importing" not in err
