"""The page "Working with results" (docs/results.rst) runs: its example script on a short
run of the default study gives the tables the page shows (docs/examples/working_with_results.py)."""

from __future__ import annotations

from types import ModuleType

import numpy as np
import pytest

from ilc_opt.io.results import ResultStore
from ilc_opt.problems.problem import build_problem

pytest.importorskip("pandas", reason="the page's views need pandas (the analysis extra)")
pytest.importorskip("xarray", reason="the page's views need xarray (the analysis extra)")


@pytest.fixture(scope="module")
def page(example) -> ModuleType:
    return example("working_with_results")


@pytest.mark.slow
def test_the_page_examples_on_a_run_of_the_default_study(page, repo_root, default_study_run,
                                                        tmp_path, capsys):
    study = repo_root / "problems" / "opl_inspection.py"
    out = default_study_run  # three trials on the 0.04 s grid
    table = page.trial_table(out)
    assert list(table.index) == [0, 1, 2]
    assert "waypoint_error_max [m]" in table and "violation_rotor_limits [rad/s]" in table
    np.testing.assert_array_equal(table["error_norm"],
                                  [r["error_norm"] for r in ResultStore(out).summary()["trials"]])
    errors = page.prediction_errors(out)
    assert list(errors.index) == [1, 2] and list(errors.columns) == ["x", "y", "z", "psi"]
    assert ((errors > 0) & (errors < 0.2)).all().all()  # metres and radians, noisy plant
    dock = build_problem(study, dt=0.04).domain.task.metrics_spec.docks[0]
    assert dock.sample * 0.04 == pytest.approx(34.0)  # the page's dock time
    arrival = page.dock_arrival(out)
    np.testing.assert_allclose(arrival[["x", "y", "z"]].iloc[-1], dock.position, atol=0.1)
    assert arrival["speed"].iloc[-1] < 0.1
    page.main(out, tmp_path / "outputs.png")
    printed = capsys.readouterr().out
    assert "trial_table:" in printed and "dock_arrival:" in printed
    assert (tmp_path / "outputs.png").read_bytes()[:4] == b"\x89PNG"
