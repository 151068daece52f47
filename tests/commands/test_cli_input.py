"""Input of ``ilc-opt run`` checked by name before any work (cases numbered as in the
hardening issue): 6 settings checked by name; 10 a run that cannot fit in memory; 14
bounded trial counts and log lengths, weights and constraint groups checked before trial 0.
Property-based tests (hypothesis) cover the ``--set`` parser."""

from __future__ import annotations

import re

import numpy as np
import pytest
from cli_cases import FINITE, HYPO, INSPECTION, LTI, NAMES, QUIET, one_line, write_log
from hypothesis import given
from hypothesis import strategies as st

from ilc_opt.errors import ShapeError, ValueRangeError
from ilc_opt.io.logs.csv_log import read_csv_table
from ilc_opt.problems.problem import apply_settings, build_problem, check_problem, parse_settings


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


def test_case10_cli_refuses_a_run_that_cannot_fit_in_memory(tmp_path, cli):
    out = tmp_path / "run"
    rc, _, err = cli("run", LTI, "--set", "T=1", "--set", "dt=1e-7", "--trials", "1000",
                     "--out", out, *QUIET)
    assert rc == 2 and not out.exists()
    line = one_line(err)
    assert "(N = 10000000, nx = 2, nu = 1, ny = 1, 1000 trial(s)): needs about" in line
    assert "of memory, the machine has" in line and line.endswith("or fewer trials")


def test_case14_trials_and_log_length_are_bounded_before_work(tmp_path, cli):
    rc, _, err = cli("run", LTI, "--trials", "1000000000", "--out", tmp_path / "r", *QUIET)
    assert rc == 2 and "--trials: must be in 1..100000" in one_line(err)
    log = write_log(tmp_path / "long.csv", ["time", "f"], [[t, 0.0] for t in range(1000)])
    with pytest.raises(ShapeError, match="more than 10 samples \\(line 12\\)"):
        read_csv_table(log, max_rows=10)


def test_case14_weights_are_checked_before_the_first_trial(tmp_path, cli):
    out = tmp_path / "run"
    rc, _, err = cli("run", LTI, "--set", "R=0", "--trials", "2", "--out", out, *QUIET)
    line = one_line(err)
    assert rc == 2 and not out.exists()  # no trial ran (before: trial 0 ran, then failed)
    # the law refuses the weights when it is built (before: at its first update)
    assert "R + S: must be positive definite" in line


def test_case14_constraint_groups_are_checked_before_the_first_trial():
    from ilc_opt.core.constraints import SignalBounds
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
