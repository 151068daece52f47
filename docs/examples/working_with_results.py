"""Working with results: the table and the trajectories of a run of the default study
(docs/results.rst).

Run the study, then this script on its result directory::

    .venv/bin/ilc-opt run problems/opl_inspection.py --trials 4 --out results/opl_inspection
    .venv/bin/python docs/examples/working_with_results.py results/opl_inspection [PNG]

It needs the ``analysis`` extra (pandas and xarray). The test suite runs it on a shorter
run (``tests/test_results_page.py``).
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from ilc_opt.io.results import ResultStore


def trial_table(directory: Path):
    """Per trial: the error, the worst waypoint error and the measured violation of each
    constraint group, with their units."""
    df = ResultStore(directory).to_pandas()
    columns = ["error_norm", "waypoint_error_max",
               *[c for c in df.columns if c.startswith("violation_")]]
    units = df.attrs["units"]
    return df[columns].rename(columns={c: f"{c} [{units[c]}]" for c in columns if c in units})


def prediction_errors(directory: Path):
    """How well each update predicted the next trial: the largest ``|y_{j+1} - y_pred_j|``
    of every output (the update after trial j predicts trial j+1)."""
    ds = ResultStore(directory).to_xarray()
    predicted = ds.y_pred.shift(trial=1)  # row j: what the update after trial j-1 predicted
    return abs(ds.y - predicted).max("time").isel(trial=slice(1, None)).to_pandas()


def dock_arrival(directory: Path, dock_time: float = 34.0):
    """Position and speed of every trial at the dock time, read from the states."""
    ds = ResultStore(directory).to_xarray()
    at_dock = ds.x.sel(state_time=dock_time, method="nearest")
    speed = np.sqrt((at_dock.sel(state=["dx", "dy", "dz"]) ** 2).sum("state"))
    return at_dock.sel(state=["x", "y", "z"]).to_pandas().assign(speed=speed.values)


def main(directory: str | Path, plot: str | Path | None = None) -> None:
    """Print the three tables; with ``plot``, save the run's outputs figure there."""
    directory = Path(directory)
    for what in (trial_table, prediction_errors, dock_arrival):
        print(f"{what.__name__}:\n{what(directory).round(4).to_string()}\n")
    if plot is not None:
        ResultStore(directory).plot("outputs").savefig(plot)


if __name__ == "__main__":
    main(*sys.argv[1:3])
