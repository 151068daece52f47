"""Every problem file builds and runs; bad problem files give clear ilc_opt errors."""

from __future__ import annotations

import ast
import sys
from pathlib import Path

import numpy as np
import pytest

from ilc_opt.errors import IlcError, ProblemFileError, ValueRangeError
from ilc_opt.io.metrics import trial_metrics
from ilc_opt.problems.problem import Problem, build_problem, load_problem_module

ROOT = Path(__file__).resolve().parents[2]
PROBLEM_FILES = sorted((ROOT / "problems").glob("*.py"))

# reduced settings for the problems we know (short horizon / coarse grid, 2 trials);
# any other problem file gets ``trials=2`` (if it accepts it) at its own horizon
REDUCED = {
    "opl_inspection": {"dt": 0.04},   # the task's times cannot shrink much (reachability)
    "opl_inspection_span2": {"dt": 0.04},
    "docking": {"dt": 0.04},
    "user_lti": {"T": 1.0},
    "attitude_sine_step": {"dt": 0.04},  # the step ends at 7 s: T cannot shrink
    "p2p_six_points": {"dt": 0.04},
    # PX4 problems against the model of PX4's cascade (tests marked px4 fly the real SITL)
    "px4_inspection": {"plant": "model", "variant": "short"},
    "px4_binding_motors": {"plant": "model"},
}
#: problem files built but not run here, with the reason
BUILD_ONLY: dict[str, str] = {}


def _defaults(path: Path) -> dict:
    """The problem file's ``DEFAULTS`` (empty if it has none)."""
    return dict(getattr(load_problem_module(path), "DEFAULTS", {}) or {})


def _reduced_overrides(path: Path) -> dict:
    defaults = _defaults(path)
    wanted = {"trials": 2, **REDUCED.get(path.stem, {})}
    return {k: v for k, v in wanted.items() if k in defaults}


def test_problem_files_found():
    stems = {p.stem for p in PROBLEM_FILES}
    assert {"opl_inspection", "docking", "user_lti"} <= stems


@pytest.mark.parametrize("path", PROBLEM_FILES, ids=[p.stem for p in PROBLEM_FILES])
def test_problem_builds_and_runs(path):
    overrides = _reduced_overrides(path)
    problem = build_problem(path, **overrides)
    assert isinstance(problem, Problem)
    assert problem.description, "problem files need a module docstring (ilc-opt list)"
    for key, val in overrides.items():
        assert problem.settings.get(key) == val
    if path.stem in BUILD_ONLY:
        pytest.skip(BUILD_ONLY[path.stem])
    trials = 2
    hist = problem.run(trials)
    assert hist.status == "completed", hist.message
    assert len(hist) == trials
    assert np.all(np.isfinite(hist.error_norms))
    assert np.all(hist.error_norms > 0)
    row = trial_metrics(problem, hist[-1])
    assert np.isfinite(row["error_norm"])


#: the problems run reduced above that also run at their own defaults (all but the PX4
#: ones, whose defaults fly SITL: their reduced settings are the offline ones)
AT_DEFAULTS = [p for p in PROBLEM_FILES
               if p.stem in REDUCED and _defaults(p).get("plant") != "sitl"]


@pytest.mark.slow
@pytest.mark.parametrize("path", AT_DEFAULTS, ids=[p.stem for p in AT_DEFAULTS])
def test_a_reduced_problem_also_runs_at_its_defaults(path):
    """Two trials at the problem file's own grid and horizon (every other problem ran at
    its defaults above)."""
    hist = build_problem(path, trials=2).run(2)
    assert hist.status == "completed", hist.message
    assert len(hist) == 2 and np.all(np.isfinite(hist.error_norms))


def test_docking_learns_to_dock():
    """Dock position error and dock speed fall below 5 cm and 5 cm/s within 3 trials."""
    problem = build_problem(ROOT / "problems" / "docking.py", trials=3)
    hist = problem.run(3)
    assert hist.status == "completed", hist.message
    rows = [trial_metrics(problem, r) for r in hist.records]
    assert rows[0]["dock_position_error"] > 0.1  # the mismatch is felt on trial 0
    assert rows[-1]["dock_position_error"] < 0.05
    assert rows[-1]["dock_speed"] < 0.05
    assert hist.error_norms[-1] < 0.5 * hist.error_norms[0]
    assert rows[-1]["rotor_speed_max"] <= problem.domain.vehicle.omega_max + 1e-6


def test_docking_law_setting():
    from ilc_opt import NormOptimal
    from ilc_opt.laws.constrained import ConstrainedNormOptimal

    p = build_problem(ROOT / "problems" / "docking.py", law="noilc")
    assert isinstance(p.law, NormOptimal)
    p = build_problem(ROOT / "problems" / "docking.py")
    assert isinstance(p.law, ConstrainedNormOptimal)
    names = {g.name for g in p.law.constraints}
    assert {"rotor_limits", "dock:charger"} <= names
    with pytest.raises(ValueRangeError, match="law=bogus"):
        build_problem(ROOT / "problems" / "docking.py", law="bogus")


def test_problem_file_without_build(tmp_path):
    f = tmp_path / "nobuild.py"
    f.write_text('"""No build here."""\nX = 1\n')
    with pytest.raises(ProblemFileError, match=r"nobuild\.py.*build"):
        build_problem(f)


def test_problem_file_with_syntax_error(tmp_path):
    f = tmp_path / "broken.py"
    f.write_text("def build(**overrides:\n    return None\n")
    with pytest.raises(ProblemFileError, match=r"broken\.py") as info:
        build_problem(f)
    assert "SyntaxError" in str(info.value)


def test_missing_problem_file(tmp_path):
    with pytest.raises(ProblemFileError, match=r"missing\.py.*does not exist"):
        build_problem(tmp_path / "missing.py")


def test_build_returning_wrong_type(tmp_path):
    f = tmp_path / "wrong.py"
    f.write_text("def build(**overrides):\n    return 42\n")
    with pytest.raises(ProblemFileError, match=r"wrong\.py.*int"):
        build_problem(f)


@pytest.mark.parametrize("stem", ["opl_inspection", "docking", "user_lti"])
def test_unknown_setting_names_the_key(stem):
    with pytest.raises(ValueRangeError, match="no_such_key") as info:
        build_problem(ROOT / "problems" / f"{stem}.py", no_such_key=1)
    assert isinstance(info.value, IlcError)
    assert "known" in str(info.value)


def test_bad_setting_value_names_the_key():
    with pytest.raises(ValueRangeError, match="mass_scale=heavy"):
        build_problem(ROOT / "problems" / "docking.py", mass_scale="heavy")


def test_string_settings_are_converted():
    p = build_problem(ROOT / "problems" / "docking.py", trials="3", gust_sigma="0")
    assert p.trials == 3 and p.settings["gust_sigma"] == 0.0


def test_loading_does_not_change_sys_path():
    before = list(sys.path)
    for path in PROBLEM_FILES:
        load_problem_module(path)
    build_problem(ROOT / "problems" / "docking.py")
    assert sys.path == before


@pytest.mark.parametrize("path", PROBLEM_FILES, ids=[p.stem for p in PROBLEM_FILES])
def test_problem_file_has_description_and_build(path):
    tree = ast.parse(path.read_text())
    assert ast.get_docstring(tree), f"{path.name}: no module docstring"
    assert any(isinstance(n, ast.FunctionDef) and n.name == "build" for n in tree.body)
