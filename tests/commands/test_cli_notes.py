"""What ``ilc-opt`` says without stopping (issue 28, friction): the toolkit's warnings are
one line each, ``ilc-opt: warning: ...`` (a learned input that collapses at the end of the
trial, once per run) and ``ilc-opt: note: ...`` (a compile of a few seconds, once per
library: a cached one is loaded in silence)."""

from __future__ import annotations

from pathlib import Path

import pytest

from ilc_opt import _codegen

REPO = Path(__file__).resolve().parents[2]
JOINT = REPO / "tests" / "data" / "flexible_joint.py"
LTI = REPO / "problems" / "user_lti.py"


def test_a_collapsing_learned_input_is_one_warning_line_after_the_run(tmp_path, cli):
    rc, out, err = cli("run", JOINT, "--no-plots", "--quiet", "--out", tmp_path / "r")
    assert rc == 0 and out.startswith("completed: 10 trial(s)")
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("ilc-opt: warning: the learned input collapses at the end "
                               "of the trial, where it no longer affects the tracked outputs")
    assert "over samples 144..149 (0.12 s)" in lines[0]
    assert "InputRate group on the input over samples 143..148 with max_rate=0" in lines[0]


@pytest.mark.slow
@pytest.mark.skipif(_codegen._compiler() is None, reason="no C compiler")
def test_a_compile_is_one_note_line_and_a_cached_library_none(tmp_path, cli, monkeypatch):
    monkeypatch.setenv("ILC_OPT_CACHE", str(tmp_path / "cache"))
    monkeypatch.setenv("ILC_OPT_CODEGEN", "1")  # compile even this small problem's parts
    args = ("run", LTI, "--set", "T=1", "--trials", "2", "--no-plots", "--quiet")
    rc, _, err = cli(*args, "--out", tmp_path / "a")
    notes = [ln for ln in err.splitlines() if ln.startswith("ilc-opt: note: ")]
    assert rc == 0 and notes, err
    assert all(ln.startswith("ilc-opt: note: compiling ") for ln in notes)
    assert any("the NOILC Riccati sweep in C for nx=2, nu=1, ny=1" in ln for ln in notes)
    assert len(set(notes)) == len(notes)  # each library once
    rc, _, err = cli(*args, "--out", tmp_path / "b")
    assert rc == 0 and "ilc-opt: note: " not in err  # all cached now
