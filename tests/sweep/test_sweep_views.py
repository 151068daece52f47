"""The rows of a sweep as a DataFrame (``SweepResult.to_pandas()``): equal to the rows and
to ``rows.csv`` row by row, one typed column per swept setting, units of the metric
columns -- on a sweep of the default study."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from ilc_opt.sweep import problem_defaults, read_rows, run_sweep

pd = pytest.importorskip("pandas", reason="the table views need pandas (the analysis extra)")

INSPECTION = Path(__file__).resolve().parents[2] / "problems" / "opl_inspection.py"


@pytest.mark.slow
def test_sweep_table_equals_its_rows_and_rows_csv(tmp_path):
    out = tmp_path / "sweep"
    res = run_sweep(INSPECTION, {"law": ["noilc", "constrained"], "mass_scale": [1.0, 1.2]},
                    trials=1, workers=2, out=out, settings={"dt": 0.04}, progress=False,
                    plots=False)
    df = res.to_pandas()
    on_disk = {r["id"]: r for r in read_rows(out, problem_defaults(INSPECTION))}
    assert len(df) == len(res.rows) == len(on_disk) == 4
    assert list(df.columns) == list(res.rows[0])
    for k, row in enumerate(res.rows):  # in grid order; rows.csv in the order they finished
        assert row == on_disk[row["id"]]  # what the sweep returned is what it wrote
        for key, value in row.items():
            cell = df.iloc[k][key]
            assert (cell is None or pd.isna(cell)) if value is None else cell == value, key
    # the variant columns are typed, one per swept setting
    assert df["mass_scale"].dtype == np.float64 and set(df["law"]) == {"noilc", "constrained"}
    assert df.groupby("law")["final_error_norm"].count().to_dict() == {"constrained": 2,
                                                                        "noilc": 2}
    units = df.attrs["units"]
    assert units["final_waypoint_error_max"] == units["first_waypoint_error_max"] == "m"
    assert units["final_violation_rotor_limits"] == "rad/s" and "final_error_norm" not in units
    assert df.attrs["settings"] == {"dt": 0.04}
