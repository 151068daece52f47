"""One sweep run's copy of its problem file (case 13 of the hardening issue: the
sweep's problem copy is checked before use)."""

from __future__ import annotations

from pathlib import Path

from cli_cases import LTI


def test_case13_the_sweeps_problem_copy_is_checked_before_use(tmp_path):
    from ilc_opt.sweep.run import _local_problem_file

    source = Path(LTI).read_text()
    copy = _local_problem_file(str(tmp_path / "elsewhere.py"), source)
    assert copy.read_text() == source
    assert not copy.parent.parent.stat().st_mode & 0o077  # private to this user
    copy.write_text("raise SystemExit('tampered')\n")
    again = _local_problem_file(str(tmp_path / "elsewhere.py"), source)
    assert again == copy and again.read_text() == source
