"""Hostile inputs, round two (issue 28, items 6-11 and the confusing cases): every one is
refused before any work with a one-line message that names the item and the fix, or read
as its format defines it -- never a wrong answer with exit 0, never a traceback.

Subjects: numeric options; the plant against the model; what a run can learn from; text
encodings of problem files and logs; the one CSV reader (with a property test on encodings,
separators and comment lines); log files that are not files; the environment
(``MPLBACKEND``, ``ILC_OPT_CODEGEN``); problem files that exit or are interrupted.
"""

from __future__ import annotations

import csv
import io
import os
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from ilc_opt import Reference, SimulatedPlant, run_trials
from ilc_opt.errors import IlcError, ValueRangeError
from ilc_opt.io.logs.csv_log import read_csv_series
from ilc_opt.io.logs.reading import LogReading
from ilc_opt.io.logs.update import read_trial
from ilc_opt.problems.problem import build_problem

REPO = Path(__file__).resolve().parents[2]
LTI = str(REPO / "problems" / "user_lti.py")
QUIET = ("--no-plots", "--quiet")

def ilc_opt(*args: object, env: dict[str, str] | None = None, cwd: Path = REPO
            ) -> subprocess.CompletedProcess:
    """``ilc-opt ARGS`` in a fresh interpreter (the environment or a signal is the point)."""
    return subprocess.run([sys.executable, "-m", "ilc_opt.commands.cli", *map(str, args)], cwd=cwd,
                          capture_output=True, text=True, timeout=120,
                          env={**os.environ, "MPLBACKEND": "Agg", **(env or {})})


def one_line(err: str) -> str:
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    return lines[0]


@pytest.fixture(scope="module")
def lti_trial() -> tuple[np.ndarray, np.ndarray, float]:
    """(u, y, dt) of one trial of the LTI problem's plant driven by a random input."""
    problem = build_problem(LTI, noise=0.0)
    u = 0.5 * np.random.default_rng(0).standard_normal((problem.reference.N, 1))
    return u, problem.plant.run(u, 0).y, float(problem.dt)


def write_log(path: Path, lti_trial, *, stamps: Callable[[int], str] | None = None,
              extra: dict[str, str] | None = None, encoding: str = "utf-8",
              prefix: str = "") -> Path:
    """The LTI trial as a CSV log (``time,f,q`` + ``extra`` constant columns)."""
    u, y, dt = lti_trial
    stamp = stamps or (lambda k: repr(k * dt))
    extra = extra or {}
    lines = [",".join(["time", "f", "q", *extra])]
    lines += [",".join([stamp(k), repr(float(u[k, 0])), repr(float(y[k, 0])), *extra.values()])
              for k in range(u.shape[0])]
    path.write_bytes((prefix + "\n".join(lines) + "\n").encode(encoding))
    return path


def problem_file(tmp_path: Path, body: str, name: str = "variant.py") -> Path:
    """A problem file that builds the LTI problem and then changes it (``body``)."""
    path = tmp_path / name
    path.write_text(
        '"""A variant of the LTI problem."""\n'
        "import dataclasses\n\nimport numpy as np\nimport scipy.signal\n\n"
        "from ilc_opt import LinearModel, Reference, SimulatedPlant\n"
        "from ilc_opt.problems.problem import load_problem_module\n\n"
        f"_lti = load_problem_module({LTI!r})\nDEFAULTS = _lti.DEFAULTS\n\n\n"
        "def build(**overrides):\n    p = _lti.build(**overrides)\n" + body)
    return path


# ------------------------------------------------------------------ item 6: numbers
@pytest.mark.parametrize("option, value", [("--start", "nan"), ("--start", "inf"),
                                           ("--jitter-tol", "nan"), ("--jitter-tol", "inf")])
def test_update_refuses_a_non_finite_number(tmp_path, cli, lti_trial, option, value):
    log = write_log(tmp_path / "log.csv", lti_trial)
    rc, out, err = cli("update", LTI, "--trial", log, "--out", tmp_path / "n.csv", option,
                       value)
    assert rc == 2 and f"argument {option}: must be finite, got '{value}'" in one_line(err)
    assert not (tmp_path / "n.csv").exists()


@pytest.mark.parametrize("option", ["--corridor", "--min-altitude", "--timeout"])
def test_fly_refuses_a_non_finite_number(tmp_path, cli, option):
    rc, _, err = cli("fly", LTI, "--input", tmp_path / "n.csv", "--dry-run", option, "nan")
    assert rc == 2 and f"argument {option}: must be finite" in one_line(err)


def test_the_api_refuses_a_non_finite_start(tmp_path, lti_trial):
    log = write_log(tmp_path / "log.csv", lti_trial)
    with pytest.raises(ValueRangeError, match="start nan: the log time of sample 0"):
        read_trial(log, build_problem(LTI), LogReading(start=float("nan")))


# ------------------------------------------------------------------ item 7: the plant
@pytest.mark.parametrize("change, message", [
    ("dt", "the plant is built for dt=0.02, the model has dt=0.01"),
    ("labels", "the plant's output labels ['z'] differ from the model's ['q']"),
])
def test_a_plant_that_does_not_fit_the_model_is_refused(tmp_path, cli, change, message):
    dt, out = ("0.02", "('q',)") if change == "dt" else ("0.01", "('z',)")
    path = problem_file(tmp_path, (
        "    plant = LinearModel(*scipy.signal.cont2discrete(\n"
        f"        _lti.mass_spring_damper(1.2, 20.0, 1.0), {dt}), state_labels=('q', 'dq'),\n"
        f"        input_labels=('f',), output_labels={out})\n"
        "    return dataclasses.replace(p, plant=SimulatedPlant(plant, x0=np.zeros(2)))\n"))
    rc, _, err = cli("run", path, "--trials", "2", "--out", tmp_path / "r", *QUIET)
    assert rc == 2 and message in one_line(err)
    assert not (tmp_path / "r").exists()


# ------------------------------------------------------------------ item 8: a run
def test_a_reference_that_tracks_nothing_is_refused(tmp_path, cli):
    path = problem_file(tmp_path, (
        "    ref = Reference(p.reference.values, np.zeros_like(p.reference.mask),\n"
        "                    p.reference.labels)\n"
        "    return dataclasses.replace(p, reference=ref)\n"))
    rc, _, err = cli("run", path, "--trials", "2", "--out", tmp_path / "r", *QUIET)
    assert rc == 2 and "reference: tracks nothing" in one_line(err)
    assert not (tmp_path / "r").exists()


@pytest.mark.parametrize("T", ["0.004", "3.995", "0.405"])
def test_a_horizon_that_is_not_a_whole_number_of_samples_is_refused(tmp_path, cli, T):
    rc, _, err = cli("run", LTI, "--set", f"T={T}", "--out", tmp_path / "r", *QUIET)
    assert rc == 2 and f"T={T} s is not a whole number of samples of dt=0.01 s" in one_line(
        err)


def test_an_empty_trial_is_refused_naming_the_horizon():
    p = build_problem(LTI)
    empty = Reference(np.zeros((0, 1)), np.ones((0, 1), dtype=bool))
    with pytest.raises(IlcError, match=r"reference: has no sample \(N = 0\)"):
        run_trials(p.model, p.plant, empty, p.law, trials=1)


@pytest.mark.parametrize("trials", [0, -1, 2.5, True])
def test_run_trials_refuses_a_count_below_one(trials):
    p = build_problem(LTI)
    with pytest.raises(ValueRangeError, match="trials: must be an integer >= 1"):
        run_trials(p.model, p.plant, p.reference, p.law, trials=trials)


def test_run_trials_refuses_a_reference_that_tracks_nothing():
    p = build_problem(LTI)
    ref = Reference(p.reference.values, np.zeros_like(p.reference.mask))
    with pytest.raises(ValueRangeError, match="tracks nothing"):
        run_trials(p.model, p.plant, ref, p.law, trials=2)


def test_a_negative_plant_seed_is_refused_when_built():
    p = build_problem(LTI)
    with pytest.raises(ValueRangeError, match="seed: must be an integer >= 0, got -5"):
        SimulatedPlant(p.model, x0=np.zeros(2), seed=-5)


# ------------------------------------------------------------------ item 9: encodings
LATIN1_PROBLEM = ("# -*- coding: latin-1 -*-\n"
                  '"""Probl\xe8me : le syst\xe8me masse-ressort."""\n'
                  "from ilc_opt.problems.problem import load_problem_module\n\n"
                  f"_lti = load_problem_module({LTI!r})\n"
                  "DEFAULTS, build = _lti.DEFAULTS, _lti.build\n")


def test_a_latin1_problem_file_with_a_coding_line_lists_and_runs(tmp_path, cli):
    folder = tmp_path / "problems"
    folder.mkdir()
    (folder / "latin.py").write_bytes(LATIN1_PROBLEM.encode("latin-1"))
    rc, out, err = cli("list", "--dir", folder)
    assert rc == 0 and "latin  Probl\xe8me : le syst\xe8me masse-ressort." in out, err
    rc, out, err = cli("run", folder / "latin.py", "--trials", "1", "--out", tmp_path / "r",
                       *QUIET)
    assert rc == 0 and "completed: 1 trial(s)" in out, err


def test_a_non_utf8_problem_file_without_a_coding_line_is_one_line(tmp_path, cli):
    folder = tmp_path / "problems"
    folder.mkdir()
    text = LATIN1_PROBLEM.split("\n", 1)[1]  # no coding line: Python reads UTF-8
    (folder / "bad.py").write_bytes(text.encode("latin-1"))
    rc, out, err = cli("list", "--dir", folder)
    assert rc == 0 and "bad  (unreadable:" in out and "utf-8" in out
    rc, _, err = cli("run", folder / "bad.py", "--out", tmp_path / "r", *QUIET)
    assert rc == 2 and "failed to import" in one_line(err) and "bad.py" in err


@pytest.mark.parametrize("log_options", [[], ["--map", "q=q"]], ids=["plain", "log options"])
@pytest.mark.parametrize("content, message", [
    ("latin-1", "not UTF-8 text (byte 11: b'\\xe9')"),
    ("binary", "not UTF-8 text (byte 1: b'\\x89')"),
])
def test_a_non_utf8_log_names_the_file_and_the_byte(tmp_path, cli, lti_trial, log_options,
                                                    content, message):
    if content == "latin-1":
        log = write_log(tmp_path / "log.csv", lti_trial, encoding="latin-1",
                        prefix="# pilote: J\xe9r\xf4me\n")
    else:
        log = tmp_path / "log.csv"
        log.write_bytes(b"\x00\x89PNG\r\n\x1a\n" + bytes(range(256)))
    rc, _, err = cli("update", LTI, "--trial", log, "--out", tmp_path / "n.csv", *log_options)
    assert rc == 2 and message in one_line(err) and str(log) in err


@pytest.mark.parametrize("log_options", [[], ["--map", "q=q"]], ids=["plain", "log options"])
def test_a_utf8_log_reads_the_same_with_a_bom(tmp_path, cli, lti_trial, log_options):
    plain = write_log(tmp_path / "plain.csv", lti_trial, prefix="# pilote: J\u00e9r\u00f4me\n")
    bom = write_log(tmp_path / "bom.csv", lti_trial, prefix="\ufeff")
    outs = []
    for log in (plain, bom):
        out = tmp_path / f"{log.stem}_next.csv"
        rc, _, err = cli("update", LTI, "--trial", log, "--out", out, *log_options)
        assert rc == 0, err
        outs.append(out.read_text("utf-8").splitlines()[1:])  # line 0 names the log
    assert outs[0] == outs[1]


def test_a_utf8_log_reads_under_lc_all_c(tmp_path, lti_trial):
    log = write_log(tmp_path / "log.csv", lti_trial, prefix="# pilote: J\u00e9r\u00f4me\n")
    proc = ilc_opt("update", LTI, "--trial", log, "--out", tmp_path / "n.csv", "--map", "q=q",
                   env={"LC_ALL": "C", "LANG": "C", "PYTHONUTF8": "0",
                        "PYTHONCOERCECLOCALE": "0"})
    assert proc.returncode == 0, proc.stderr


# ------------------------------------------------------------------ item 10: columns
@pytest.mark.parametrize("log_options", [[], ["--map", "q=q"], ["--map", "f=f"]],
                         ids=["plain", "map q", "map f"])
def test_a_duplicated_column_is_one_line_on_every_path(tmp_path, cli, lti_trial, log_options):
    log = write_log(tmp_path / "log.csv", lti_trial, extra={"f": "1.0"})
    rc, _, err = cli("update", LTI, "--trial", log, "--out", tmp_path / "n.csv", *log_options)
    assert rc == 2 and "column 'f' appears twice in the header (columns 2 and 4)" in one_line(
        err)


# ------------------------------------------------------------------ item 11: environment
def test_an_unknown_mplbackend_does_not_stop_a_run(tmp_path):
    proc = ilc_opt("run", LTI, "--trials", "1", "--out", tmp_path / "r", *QUIET,
                   env={"MPLBACKEND": "nonsense"})
    # nothing is drawn, so nothing is said of the backend (the problem's learned input
    # collapsing at its end is warned about, tests/learning/test_tail.py)
    other = [ln for ln in proc.stderr.splitlines() if "input collapses at the end" not in ln]
    assert proc.returncode == 0 and other == [], proc.stderr


def test_an_unknown_codegen_setting_is_refused(tmp_path, monkeypatch, cli):
    monkeypatch.setenv("ILC_OPT_CODEGEN", "garbage")
    rc, _, err = cli("run", LTI, "--trials", "1", "--out", tmp_path / "r", *QUIET)
    assert rc == 2 and one_line(err) == ("ilc-opt: error: ILC_OPT_CODEGEN='garbage': "
                                         "expected 0, 1 or auto (or off/on)")


@pytest.mark.parametrize("where", ["build", "import"])
@pytest.mark.parametrize("raised", ["sys.exit(0)", "raise SystemExit('bye')",
                                    "raise GeneratorExit"])
def test_a_problem_file_that_exits_is_an_error(tmp_path, cli, where, raised):
    path = tmp_path / "exits.py"
    body = f"    {raised}\n" if where == "build" else "    pass\n"
    top = raised + "\n" if where == "import" else ""
    path.write_text(f"import sys\n{top}\n\ndef build(**overrides):\n{body}")
    rc, _, err = cli("run", path, "--out", tmp_path / "r", *QUIET)
    assert rc == 2 and str(path) in one_line(err)
    assert ("build() failed" if where == "build" else "failed to import") in err


def test_ctrl_c_during_the_problem_import_claims_no_saved_trial(tmp_path):
    path = tmp_path / "slow.py"
    path.write_text("import os, signal, time\nos.kill(os.getpid(), signal.SIGINT)\n"
                    "time.sleep(30)\n\ndef build(**overrides):\n    pass\n")
    proc = ilc_opt("run", path, "--out", tmp_path / "r", *QUIET)
    assert proc.returncode == 130
    assert one_line(proc.stderr) == "ilc-opt: interrupted"
    assert not (tmp_path / "r").exists()


def test_ctrl_c_during_a_run_says_how_many_trials_were_saved(tmp_path):
    path = problem_file(tmp_path, (
        "    import os, signal\n    inner = p.plant\n\n"
        "    class Interrupting:\n        def run(self, u, trial):\n"
        "            if trial == 2:  # Ctrl-C\n"
        "                os.kill(os.getpid(), signal.SIGINT)\n"
        "            return inner.run(u, trial)\n\n"
        "    return dataclasses.replace(p, plant=Interrupting())\n"))
    proc = ilc_opt("run", path, "--trials", "5", "--out", tmp_path / "r", *QUIET)
    assert proc.returncode == 130, proc.stderr
    assert one_line(proc.stderr) == (f"ilc-opt: interrupted; 2 finished trial(s) saved in "
                                     f"{tmp_path / 'r'} (use --resume)")


# ------------------------------------------------------------------ the CSV reader
@pytest.mark.parametrize("kind", ["fifo", "directory"])
@pytest.mark.parametrize("suffix", [".csv", ".ulg"])
def test_a_log_that_is_not_a_file_is_named_for_what_it_is(tmp_path, cli, kind, suffix):
    log = tmp_path / f"log{suffix}"
    if kind == "fifo":
        os.mkfifo(log)  # reading it would block forever
    else:
        log.mkdir()
    extra = ["--format", "csv" if suffix == ".csv" else "ulog"]
    rc, _, err = cli("update", LTI, "--trial", log, "--out", tmp_path / "n.csv", *extra)
    what = "a FIFO (named pipe)" if kind == "fifo" else "a directory"
    assert rc == 2 and f"is {what}; give a log file" in one_line(err)


@pytest.mark.parametrize("sep, name", [(";", "semicolons"), ("\t", "tabs")])
def test_a_csv_with_another_separator_names_it(tmp_path, cli, lti_trial, sep, name):
    log = write_log(tmp_path / "log.csv", lti_trial)
    text = log.read_text().replace(",", sep).replace(".", ",")  # decimal comma
    log.write_text(text)
    rc, _, err = cli("update", LTI, "--trial", log, "--out", tmp_path / "n.csv")
    assert rc == 2 and f"is separated by {name}; the log format is comma-separated" in one_line(
        err)


@pytest.mark.parametrize("unit, scale", [("ms", 1e3), ("us", 1e6), ("ns", 1e9)])
def test_stamps_in_another_unit_name_the_time_unit_option(tmp_path, cli, lti_trial, unit,
                                                          scale):
    dt = lti_trial[2]
    log = write_log(tmp_path / "log.csv", lti_trial, stamps=lambda k: str(round(k * dt * scale)))
    rc, _, err = cli("update", LTI, "--trial", log, "--out", tmp_path / "n.csv")
    assert rc == 2 and f"are the stamps in {unit}? (--time-unit {unit})" in one_line(err)
    rc, _, err = cli("update", LTI, "--trial", log, "--out", tmp_path / "n.csv",
                     "--time-unit", unit)
    assert rc == 0, err


def test_an_unused_text_column_does_not_refuse_the_log(tmp_path, cli, lti_trial):
    log = write_log(tmp_path / "log.csv", lti_trial, extra={"note": "nominal flight"})
    rc, _, err = cli("update", LTI, "--trial", log, "--out", tmp_path / "n.csv")
    assert rc == 0, err
    rc, _, err = cli("update", LTI, "--trial", log, "--out", tmp_path / "n.csv",
                     "--map", "wind=note")  # used: then it must be numbers
    assert rc == 2 and "column 'note': 'nominal flight' is not a number" in one_line(err)


def test_a_map_to_a_missing_signal_lists_the_logs_signals(tmp_path, cli, lti_trial):
    log = write_log(tmp_path / "log.csv", lti_trial)
    rc, _, err = cli("update", LTI, "--trial", log, "--out", tmp_path / "n.csv",
                     "--map", "q=height")
    assert rc == 2 and "no signal for [\"q (as 'height')\"]" in one_line(err)
    assert err.rstrip().endswith("the log has f, q")


@pytest.mark.parametrize("cell", ["nan", "", "inf"])
def test_an_applied_input_with_a_missing_or_non_finite_cell_is_refused(tmp_path, cli,
                                                                       lti_trial, cell):
    log = write_log(tmp_path / "log.csv", lti_trial)
    assert cli("update", LTI, "--trial", log, "--out", tmp_path / "a.csv")[0] == 0
    lines = (tmp_path / "a.csv").read_text().splitlines()
    header = lines[2].split(",")
    row = lines[7].split(",")
    row[header.index("f")] = cell
    lines[7] = ",".join(row)
    (tmp_path / "a.csv").write_text("\n".join(lines) + "\n")
    rc, _, err = cli("update", LTI, "--trial", log, "--applied", tmp_path / "a.csv",
                     "--out", tmp_path / "n.csv")
    shown = repr(cell) if cell else "'an empty cell'"
    assert rc == 2 and f"line 8, column 'f': {shown} is not a finite input" in one_line(err)


def test_long_set_values_are_cut_in_the_message(tmp_path, cli):
    rc, _, err = cli("run", LTI, "--set", "R=" + "x" * 100_000, "--out", tmp_path / "r")
    assert rc == 2 and "... (100000 characters): expected float" in one_line(err)
    assert len(err) < 300


@pytest.mark.parametrize("command", ["run", "sweep", "plot"])
def test_an_empty_out_directory_is_refused(tmp_path, cli, command):
    args = {"run": ["run", LTI, "--out", ""], "sweep": ["sweep", LTI, "--out", ""],
            "plot": ["plot", ""]}[command]
    rc, _, err = cli(*args)
    assert rc == 2 and "'': empty directory name" in one_line(err)


_NAME = st.text(st.characters(min_codepoint=0x20, max_codepoint=0x2FF,
                              blacklist_characters=',"#\r\n\t;|\ufeff'), min_size=1,
                max_size=8).map(str.strip).filter(bool)


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(names=st.lists(_NAME, min_size=1, max_size=4, unique=True),
       data=st.data(), bom=st.booleans(), crlf=st.booleans(),
       comments=st.lists(st.tuples(st.integers(0, 6), st.text(max_size=12).filter(
           lambda s: "\r" not in s and "\n" not in s)), max_size=3))
def test_property_the_csv_reader_on_encodings_separators_and_comments(names, data, bom, crlf,
                                                                       comments):
    """A table reads back exactly whatever its line ends, a BOM and ``#`` lines anywhere
    (their text, any Unicode, is kept in order); latin-1 bytes are refused naming the
    first byte that is not UTF-8; another separator is named."""
    names = [n for n in names if n != "time"]
    rows = data.draw(st.lists(st.lists(st.floats(allow_nan=False, allow_infinity=False,
                                                 width=64), min_size=len(names),
                                       max_size=len(names)), min_size=1, max_size=5))
    buf = io.StringIO()
    csv.writer(buf, lineterminator="\n").writerows(
        [["time", *names]] + [[repr(float(k)), *map(repr, r)] for k, r in enumerate(rows)])
    lines = buf.getvalue().split("\n")[:-1]  # (splitlines would split at U+0085 too)
    for at, text in sorted(comments, reverse=True):
        lines.insert(min(at, len(lines)), "#" + text)
    eol = "\r\n" if crlf else "\n"
    text = ("\ufeff" if bom else "") + eol.join(lines) + eol
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "log.csv"
        path.write_bytes(text.encode("utf-8"))
        cols = read_csv_series(path)
        assert list(cols) == names
        for j, name in enumerate(names):
            assert [float(v) for v in cols[name].v] == [r[j] for r in rows]
        raw = text.encode("latin-1", "replace") if not text.isascii() else None
        if raw is not None and raw != text.encode("utf-8"):
            path.write_bytes(raw)
            try:
                raw.decode("utf-8")
            except UnicodeDecodeError as exc:
                with pytest.raises(IlcError, match=rf"not UTF-8 text \(byte {exc.start}:"):
                    read_csv_series(path)
        path.write_bytes(text.replace(",", ";").encode("utf-8"))
        if len(names) > 0:
            with pytest.raises(IlcError, match="separated by semicolons"):
                read_csv_series(path)


def test_comment_lines_are_read_alike_on_every_path(tmp_path, cli, lti_trial):
    log = write_log(tmp_path / "log.csv", lti_trial, prefix="# flight 3\n")
    lines = log.read_text().splitlines()
    lines.insert(50, "# a note in the middle of the data")
    log.write_text("\n".join(lines) + "\n")
    for options in ([], ["--map", "q=q"]):
        rc, _, err = cli("update", LTI, "--trial", log, "--out", tmp_path / "n.csv", *options)
        assert rc == 0, err


def test_the_units_line_of_an_input_file_is_checked(tmp_path, cli, lti_trial):
    log = write_log(tmp_path / "log.csv", lti_trial)
    assert cli("update", LTI, "--trial", log, "--out", tmp_path / "a.csv")[0] == 0
    text = (tmp_path / "a.csv").read_text()
    assert '"f": "N"' in text  # the toolkit's own units line
    (tmp_path / "a.csv").write_text(text.replace('"f": "N"', '"f": "kN"'))
    rc, _, err = cli("update", LTI, "--trial", log, "--applied", tmp_path / "a.csv",
                     "--out", tmp_path / "n.csv")
    assert rc == 2 and "column 'f' is in 'kN' (its '# units:' line), the problem's 'f' in 'N'" \
        in one_line(err)


def test_an_error_inside_build_names_the_problem_file(tmp_path, cli):
    path = problem_file(tmp_path, (
        "    values = p.reference.values.copy()\n    values[5, 0] = np.nan\n"
        "    return dataclasses.replace(p, reference=Reference(values, p.reference.mask))\n"))
    rc, _, err = cli("run", path, "--out", tmp_path / "r", *QUIET)
    assert rc == 2 and one_line(err) == (f"ilc-opt: error: problem file {str(path)!r}: values: "
                                         "non-finite target at sample 5, channel 0")
