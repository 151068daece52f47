"""The views of a stored run (ilc_opt.io.views through ``ResultStore``): ``to_xarray()``
equals the trial files bit for bit, ``to_pandas()`` equals ``summary.json`` row by row --
on a run of the default study (``ilc-opt run problems/opl_inspection.py``) and on a store
written by its own writer --; both open lazily (1000 trials); ``plot()`` is the figure
``ilc-opt run`` wrote."""

from __future__ import annotations

import dataclasses
import io
import json
import tracemalloc

import numpy as np
import pytest

from ilc_opt.core.reference import Reference
from ilc_opt.errors import ValueRangeError
from ilc_opt.io.results import ResultsError, ResultStore, trial_filename, trial_row
from ilc_opt.io.trial_file import record_arrays
from ilc_opt.io.views import STORED_SERIES
from ilc_opt.laws.base import LawUpdate
from ilc_opt.learning.runner import TrialHistory, TrialRecord
from ilc_opt.learning.views import TRAJECTORIES
from ilc_opt.qp.introspect import QPIntrospection
from ilc_opt.qp.kkt import KKTResiduals
from ilc_opt.qp.solvers import SolveRecord

pd = pytest.importorskip("pandas", reason="the table views need pandas (the analysis extra)")
xr = pytest.importorskip("xarray", reason="the trajectory views need xarray "
                                          "(the analysis extra)")

N, NU, NY, NX, DT = 30, 2, 3, 4, 0.05


def _record(ref: Reference, j: int, rng: np.random.Generator, **fields) -> TrialRecord:
    """Trial ``j``: its update a QP solve that predicts outputs, two signals and (every
    other trial) its state change."""
    y = ref.values + 0.5**j * rng.standard_normal((N, NY))
    e = ref.error(y)
    u_next = rng.standard_normal((N, NU))
    intro = QPIntrospection(du=u_next, dx=rng.standard_normal((N + 1, NX)),
                            slack=np.zeros(0), groups={},
                            kkt=KKTResiduals(1e-9, 1e-9, 1e-9, 0.0), solver="osqp")
    update = LawUpdate(u_next=u_next, solve=SolveRecord("osqp", "solved"), y_pred=y + 0.1,
                       signals_pred={"a": rng.standard_normal(N), "b": rng.standard_normal(N)},
                       active_rows={"lim": j}, introspection=intro if j % 2 == 0 else None)
    base = dict(trial=j, u=rng.standard_normal((N, NU)), y=y, e=e,
                error_norm=float(np.linalg.norm(e)), channel_norms=ref.channel_norms(e),
                p2p_error_max=float(np.abs(e[ref.mask]).max()),
                u_next=u_next, x=rng.standard_normal((N + 1, NX)),
                signals=rng.standard_normal((N, 2)), update=update,
                timings={"plant": 0.01, "update": 0.002},
                extras={"omega1": rng.standard_normal(N), "omega2": rng.standard_normal(N)})
    return TrialRecord(**{**base, **fields})


LABELS = {"inputs": ["f1", "f2"], "outputs": ["px", "py", "pz"],
          "states": ["q1", "q2", "q3", "q4"], "signals": ["a", "b"]}
UNITS = {"px": "m", "f1": "N", "omega1": "rad/s"}


def _reference() -> Reference:
    t = np.arange(N) * DT
    return Reference(np.c_[np.sin(t), np.cos(t), t], np.ones((N, NY), dtype=bool),
                     ("px", "py", "pz"))


def _history() -> TrialHistory:
    """Four trials: trial 1 without signals and extras, the last without a next input
    (a run that ended before its update)."""
    rng, ref = np.random.default_rng(3), _reference()
    records = []
    for j in range(4):
        fields = {"signals": None, "extras": {}} if j == 1 else {}
        if j == 3:
            fields.update(u_next=None, update=None)
        records.append(_record(ref, j, rng, **fields))
    return TrialHistory(records)


@pytest.fixture
def written(tmp_path) -> ResultStore:
    """The trials of :func:`_history` through the store's writer."""
    store = ResultStore(tmp_path / "run")
    store.write_meta("fake", {"gain": 0.5}, LABELS, _reference(), DT,
                     metrics=[{"name": "error_norm", "label": "error norm", "unit": "m"},
                              {"name": "active_lim", "label": "active", "unit": "rows",
                               "kind": "activity"}],
                     units=UNITS)
    for r in _history().records:
        store.save_trial(r, {"speed": 0.1 * r.trial if r.trial else None})
    store.set_status("completed", "four trials")
    return ResultStore(store.directory)


def _assert_trajectories_equal_the_files(store: ResultStore) -> None:
    """Every series of every trial file, in the dataset, bit for bit (and NaN where a
    trial file lacks a series another has)."""
    ds = store.to_xarray()
    for j, path in store.finished_trial_files().items():
        with np.load(path, allow_pickle=False) as data:
            stored = {k: data[k] for k in data.files}
        one = ds.sel(trial=j)
        for name, key in STORED_SERIES.items():
            if key in stored:
                got = one[name].values
                assert got.dtype == stored[key].dtype and got.shape == stored[key].shape
                assert got.tobytes() == stored[key].tobytes(), (j, name)
            elif name in ds:
                assert np.isnan(one[name].values).all(), (j, name)
        extras = [k for k in stored if k.startswith("extra.")]
        for k in extras:
            col = one["extras"].sel(extra=k.removeprefix("extra.")).values
            assert col.tobytes() == stored[k].tobytes(), (j, k)
        if not extras and "extras" in ds:
            assert np.isnan(one["extras"].values).all()


def _assert_table_equals_the_summary(store: ResultStore) -> None:
    """Every row of ``summary.json``, cell by cell (null: a missing value)."""
    summary = json.loads(store.summary_path.read_text())
    df = store.to_pandas()
    assert list(df.index) == [r["trial"] for r in summary["trials"]]
    for row in summary["trials"]:
        got = df.loc[row["trial"]]
        for key, value in row.items():
            if key == "trial":
                continue
            cell = got[key]
            if value is None:
                assert cell is None or pd.isna(cell), (row["trial"], key)
            else:
                assert cell == value, (row["trial"], key, cell, value)
        missing = set(df.columns) - set(row)
        assert all(got[k] is None or pd.isna(got[k]) for k in missing)
    assert (df.attrs["problem"], df.attrs["status"]) == (summary["problem"],
                                                         summary["status"])


# ------------------------------------------------------------------ the default study
@pytest.mark.slow
def test_default_study_trajectories_equal_the_trial_files(default_study_run):
    store = ResultStore(default_study_run)
    _assert_trajectories_equal_the_files(store)
    ds = store.to_xarray()
    summary = store.summary()
    assert list(ds.input.values) == summary["labels"]["inputs"]
    assert list(ds.state.values) == summary["labels"]["states"]
    assert [summary["units"][lab] for lab in ds.output.values] == list(ds.output_unit.values)
    assert ds.attrs["dt"] == 0.04 and ds.sizes["time"] == 900 and ds.sizes["state_time"] == 901
    # the update's predicted signals carry the labels the law stored
    assert list(ds.predicted_signal.values[:4]) == ["U1", "U2", "U3", "U4"]
    assert {"u", "u_next", "y", "e", "x", "signals", "y_pred", "e_pred", "dx_pred",
            "signals_pred"} <= set(ds.data_vars)
    # a lazy dataset: nothing read until used, then the same values as load_history
    assert all(ds[v].chunks is not None for v in ds.data_vars)
    history = store.load_history()
    np.testing.assert_array_equal(ds.y.values, np.stack([r.y for r in history.records]))


@pytest.mark.slow
def test_default_study_table_equals_the_summary(default_study_run):
    store = ResultStore(default_study_run)
    _assert_table_equals_the_summary(store)
    df = store.to_pandas()
    registry = {m["name"]: m["unit"] for m in store.summary()["metrics"]}
    assert df.attrs["units"]["waypoint_error_max"] == "m"
    assert df.attrs["units"] == {k: u for k, u in registry.items() if u and k in df.columns}
    assert {"violation_rotor_limits", "active_dock_charger", "trust_radius", "solver",
            "update_seconds"} <= set(df.columns)


@pytest.mark.slow
def test_default_study_plot_is_the_figure_the_run_wrote(default_study_run):
    store = ResultStore(default_study_run)
    for name in ("error_norms", "outputs", "violations"):
        buf = io.BytesIO()
        store.plot(name).savefig(buf, format="png", dpi=150)
        assert buf.getvalue() == (default_study_run / f"{name}.png").read_bytes(), name
    assert store.plot("estimates") is None  # the run estimated nothing


# ------------------------------------------------------------------ the store's writer
def test_written_trajectories_equal_the_trial_files(written):
    _assert_trajectories_equal_the_files(written)
    ds = written.to_xarray()
    assert list(ds.extra.values) == ["omega1", "omega2"]
    assert list(ds.extra_unit.values) == ["rad/s", ""]
    assert list(ds.predicted_signal.values) == ["a", "b"]
    assert list(ds.input_unit.values) == ["N", ""]
    assert np.isnan(ds.u_next.sel(trial=3).values).all()  # no update after the last trial
    assert np.isnan(ds.signals.sel(trial=1).values).all()
    assert np.isnan(ds.dx_pred.sel(trial=1).values).all()  # an update without a QP solve
    assert ds.attrs["status"] == "completed" and ds.attrs["message"] == "four trials"


def test_a_run_in_memory_and_stored_holds_the_same_series(written):
    """The history's dataset (its records' arrays and their updates' predictions) equals
    the stored run's variable by variable, bit for bit, NaN where a trial lacks one."""
    stored = written.to_xarray()
    history = _history()
    memory = history.to_xarray(units=UNITS, dt=DT)
    assert set(memory.data_vars) == set(stored.data_vars)
    assert list(memory.predicted_signal.values) == list(stored.predicted_signal.values)
    for name in memory.data_vars:
        a, b = memory[name].values, stored[name].values
        assert a.dtype == b.dtype and a.shape == b.shape, name
        assert a.tobytes() == b.tobytes(), name
    np.testing.assert_array_equal(memory.time.values, stored.time.values)
    assert history[0].update.introspection is not None
    assert memory.dx_pred.sel(trial=0).values.tobytes() == \
        history[0].update.introspection.dx.tobytes()


def test_written_table_equals_the_summary(written):
    _assert_table_equals_the_summary(written)
    df = written.to_pandas()
    assert df.attrs["units"] == {"error_norm": "m", "active_lim": "rows"}
    assert df["active_lim"].tolist()[:3] == [0, 1, 2]
    assert np.isnan(df.loc[3, "active_lim"])  # no update after the last trial
    assert np.isnan(df.loc[0, "speed"]) and df.loc[2, "speed"] == pytest.approx(0.2)


def test_the_table_reads_no_trial_file(written):
    for path in written.trial_files().values():
        path.unlink()
    assert list(ResultStore(written.directory).to_pandas().index) == [0, 1, 2, 3]


def test_the_dataset_reads_a_trial_file_when_used(written):
    ds = written.to_xarray()
    # replaced after opening: the dataset notices when it reads that file
    path = written.trial_path(2)
    with np.load(path) as data:
        arrays = {k: data[k] for k in data.files}
    np.savez(path, **{**arrays, "u": np.zeros((N + 5, NU))})
    np.testing.assert_array_equal(ds.u.sel(trial=1).values, written.load_record(1).u)
    with pytest.raises(ResultsError, match=rf"{trial_filename(2)}: array 'u' is of shape"):
        ds.u.sel(trial=2).values  # noqa: B018 - reading is the test


def test_bad_directories_raise_results_errors_naming_the_file(written, tmp_path):
    with pytest.raises(ResultsError, match="does not exist"):
        ResultStore(tmp_path / "none").to_xarray()
    with pytest.raises(ResultsError, match="no summary"):
        ResultStore(tmp_path).to_pandas()
    written.trial_path(2).write_bytes(b"PK\x03\x04 not a zip")
    with pytest.raises(ResultsError, match=rf"{trial_filename(2)}: cannot be read"):
        written.to_xarray()
    written.trial_path(1).unlink()
    with pytest.raises(ResultsError, match=rf"{trial_filename(1)}: missing, but later"):
        written.to_xarray()
    with pytest.raises(ValueRangeError, match="figure 'surface': expected one of"):
        ResultStore(written.directory).plot("surface")


def test_every_trajectory_has_its_trial_file_array():
    assert set(STORED_SERIES) == {s.name for s in TRAJECTORIES} - {"extras"}


# ------------------------------------------------------------------ a long run
@pytest.mark.slow
def test_a_thousand_trials_open_without_loading_the_trajectories(written):
    """1000 trials: the table costs the summary only (about 1 MB), the dataset the zip
    directories of the files, one header per series and its task graph -- a few kB per
    trial however long the trajectories are (the figures of a 1000-trial run are in the
    docs). Trials 4..999 are trial 0 again, in the trial-file format the writer uses
    (:func:`~ilc_opt.io.trial_file.record_arrays` of the record and its summary row), but
    written plainly: the writer's two fsyncs per file and its rewrites of the summary are
    what it guarantees (``test_results.py``), not what the views cost; the manifest claims
    them at once and the summary is written from the files once, by ``set_status``."""
    record = written.load_record(0)
    written.claim([trial_filename(j) for j in range(4, 1000)])
    for j in range(4, 1000):
        again = dataclasses.replace(record, trial=j)
        np.savez(written.trial_path(j), **record_arrays(again, trial_row(again)))
    written.set_status("completed")
    store = ResultStore(written.directory)
    store.to_pandas(), store.to_xarray()  # imports and caches outside the measurement
    tracemalloc.start()
    df = ResultStore(written.directory).to_pandas()
    table_peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.reset_peak()
    ds = ResultStore(written.directory).to_xarray()
    dataset_peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    assert len(df) == 1000 and ds.sizes["trial"] == 1000
    assert table_peak < 4e6 and dataset_peak < 1000 * 10e3, (table_peak, dataset_peak)
    np.testing.assert_array_equal(ds.y.sel(trial=999).values, record.y)
