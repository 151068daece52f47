"""The views of a run in memory: ``TrialHistory.to_pandas()`` / ``.to_xarray()``,
``TrialRecord.to_xarray()``, ``.plot()`` and the HTML display, against the records they
come from (ilc_opt.learning.views and the runner's methods)."""

from __future__ import annotations

import sys

import numpy as np
import pytest

from ilc_opt import (
    ConstrainedNormOptimal,
    LinearModel,
    NormOptimal,
    Reference,
    SignalBounds,
    SimulatedPlant,
    run_trials,
)
from ilc_opt.errors import ShapeError
from ilc_opt.learning.runner import HistoryTable, TrialHistory
from ilc_opt.learning.views import (
    TRAJECTORIES,
    MissingExtra,
    frame,
    stack_trials,
    trajectories,
)

DT = 0.1


@pytest.fixture
def pandas():
    return pytest.importorskip("pandas", reason="the table views need pandas "
                                                "(the analysis extra)")


@pytest.fixture
def xarray():
    return pytest.importorskip("xarray", reason="the trajectory views need xarray "
                                                "(the analysis extra)")


@pytest.fixture(scope="module")
def run() -> tuple[LinearModel, Reference, TrialHistory]:
    """Six trials of norm-optimal ILC on a mass-spring-damper (2 states, 1 input, 1 output)
    whose plant reports its states and a plant-side series."""
    model = LinearModel([[1.0, DT], [-0.2, 0.9]], [[0.0], [DT]], [[1.0, 0.0]], dt=DT,
                        state_labels=("q", "dq"), input_labels=("f",), output_labels=("q",))
    ref = Reference.full(np.sin(np.linspace(0.0, np.pi, 40))[:, None], labels=("q",))
    history = run_trials(model, SimulatedPlant(model, x0=[0.0, 0.0]), ref,
                         NormOptimal(Q=1.0, R=1e-3), trials=6)
    for r in history.records:  # a plant-side series, as a plant's Measurement.extras
        r.extras = {"power": np.abs(r.u[:, 0] * r.x[:-1, 1])}
    return model, ref, history


# ------------------------------------------------------------------ tables
def test_history_table_is_one_summary_row_per_trial(run, pandas):
    _, _, history = run
    df = history.to_pandas(units={"error_norm": "m", "not a column": "s"})
    assert list(df.index) == [r.trial for r in history.records] and df.index.name == "trial"
    for r in history.records:
        row = r.row()
        got = df.loc[r.trial]
        for key, value in row.items():
            if key == "trial":
                continue
            assert (pandas.isna(got[key]) if value is None else got[key] == value), key
    assert df.attrs["units"] == {"error_norm": "m"}
    np.testing.assert_array_equal(df["error_norm"].to_numpy(), history.error_norms)
    assert history.table().equals(df)


def test_frame_keeps_every_key_in_the_order_it_first_appears(pandas):
    df = frame([{"trial": 0, "a": 1.0}, {"trial": 1, "b": "x", "a": None}], index=None,
               attrs={"problem": "p"})
    assert list(df.columns) == ["trial", "a", "b"]
    assert np.isnan(df["a"][1]) and pandas.isna(df["b"][0]) and df["b"][1] == "x"
    assert df.attrs == {"problem": "p", "units": {}}
    assert len(frame([])) == 0


# ------------------------------------------------------------------ trajectories
def test_history_trajectories_are_the_records_arrays(run, xarray):
    model, _, history = run
    units = {"q": "m", "dq": "m/s", "f": "N", "power": "W"}
    ds = history.to_xarray(model, units=units)
    assert ds.sizes == {"trial": 6, "time": 40, "state_time": 41, "input": 1, "output": 1,
                        "state": 2, "extra": 1}
    assert list(ds.state.values) == ["q", "dq"] and list(ds.state_unit.values) == ["m", "m/s"]
    assert list(ds.extra.values) == ["power"] and list(ds.extra_unit.values) == ["W"]
    np.testing.assert_allclose(ds.time.values, np.arange(40) * DT)
    assert ds.time.attrs["units"] == "s"
    for r in history.records:
        one = ds.sel(trial=r.trial)
        for name, arr in (("u", r.u), ("y", r.y), ("e", r.e), ("x", r.x)):
            assert one[name].values.tobytes() == arr.tobytes(), (r.trial, name)
        assert one["extras"].values[:, 0].tobytes() == r.extras["power"].tobytes()
        if r.u_next is None:
            assert np.isnan(one["u_next"].values).all()
        else:
            assert one["u_next"].values.tobytes() == r.u_next.tobytes()
    assert "signals" not in ds  # the model has no auxiliary signals (0 columns)
    # the next input of trial j is the input of trial j + 1
    np.testing.assert_array_equal(ds.u_next.isel(trial=slice(0, -1)).values,
                                  ds.u.isel(trial=slice(1, None)).values)
    one = history[3].to_xarray(model)
    assert one.sizes["trial"] == 1 and int(one.trial[0]) == 3
    assert one.u.values[0].tobytes() == history[3].u.tobytes()


def test_history_trajectories_hold_the_updates_predictions(run, xarray):
    """A constrained law's updates predict the next trial: its outputs and error, the
    bounded signal and (the QP solution) the state change, each bit for bit as the
    update holds it."""
    model, ref, _ = run
    force = SignalBounds(name="force", labels=("f",), lower=-0.5, upper=0.5, unit="N")
    history = run_trials(model, SimulatedPlant(model, x0=[0.0, 0.0]), ref,
                         ConstrainedNormOptimal(Q=1.0, R=1e-3, constraints=[force]), trials=3)
    ds = history.to_xarray(model, units={"f": "N"})
    assert {"y_pred", "e_pred", "dx_pred", "signals_pred"} <= set(ds.data_vars)
    assert list(ds.predicted_signal.values) == ["f"]
    assert list(ds.predicted_signal_unit.values) == ["N"]
    assert ds.dx_pred.dims == ("trial", "state_time", "state")
    updated = [r for r in history.records if r.update is not None]
    assert len(updated) == 3
    for r in updated:
        one, upd = ds.sel(trial=r.trial), r.update
        assert one.y_pred.values.tobytes() == upd.y_pred.tobytes()
        assert one.e_pred.values.tobytes() == upd.e_pred.tobytes()
        assert one.dx_pred.values.tobytes() == upd.introspection.dx.tobytes()
        assert one.signals_pred.values[:, 0].tobytes() == upd.signals_pred["f"].tobytes()
    # the prediction of trial j + 1 is the linearised model's: close to what it measured
    assert float(abs(ds.y.isel(trial=slice(1, None)).values
                     - ds.y_pred.isel(trial=slice(0, -1)).values).max()) < 1e-6
    assert "y_pred" not in run[2].to_xarray()  # norm-optimal ILC predicts nothing


def test_updates_predicting_different_signals_are_refused_naming_the_trials(run):
    model, ref, _ = run
    force = SignalBounds(name="force", labels=("f",), lower=-0.5, upper=0.5)
    history = run_trials(model, SimulatedPlant(model, x0=[0.0, 0.0]), ref,
                         ConstrainedNormOptimal(Q=1.0, R=1e-3, constraints=[force]), trials=2)
    upd = history[1].update
    upd.signals_pred = {"g": upd.signals_pred["f"]}
    with pytest.raises(ShapeError, match=r"trial 1: the update predicts signals \['g'\], "
                                         r"trial 0's \['f'\]"):
        history.to_xarray(model)


def test_trajectories_without_labels_are_numbered_in_samples(run, xarray):
    _, _, history = run
    ds = history.to_xarray()
    assert list(ds.input.values) == ["u0"] and list(ds.state.values) == ["x0", "x1"]
    assert ds.time.attrs["units"] == "sample" and ds.time.values[-1] == 39


def test_trajectories_refuse_inconsistent_shapes_naming_the_trial(run, xarray):
    model, _, history = run
    good = {"u": np.zeros((5, 1)), "y": np.zeros((5, 2))}
    with pytest.raises(ShapeError, match=r"trial 1: y has shape \(5, 3\), trial 0 has"):
        stack_trials({0: good, 1: {**good, "y": np.zeros((5, 3))}})
    series, _ = stack_trials({0: good})
    with pytest.raises(ShapeError, match=r"labels\['outputs'\]: 1 label\(s\) for the 2"):
        trajectories(series, [0], {"outputs": ["a"]})
    with pytest.raises(ShapeError, match=r"y: shape \(1, 7, 2\)"):
        trajectories({**series, "y": np.zeros((1, 7, 2))}, [0])
    with pytest.raises(ShapeError, match="no input u"):
        trajectories({"y": series["y"]}, [0])
    with pytest.raises(ShapeError, match=r"extras\['q'\] has shape \(4,\)"):
        stack_trials({0: {**good, "extras": {"p": np.zeros(5), "q": np.zeros(4)}}})
    series, _ = stack_trials({0: {**good, "extras": {"p": np.zeros(4)}}})
    with pytest.raises(ShapeError, match=r"extras: shape \(1, 4, 1\)"):
        trajectories(series, [0])
    with pytest.raises(ShapeError, match="labels"):  # the model's labels must fit
        history.to_xarray(LinearModel(np.eye(3), np.ones((3, 1)), np.ones((1, 3)), dt=DT))


def test_a_series_missing_in_some_trials_is_nan_there(xarray):
    a = {"u": np.ones((3, 1)), "signals": np.arange(6.0).reshape(3, 2),
         "extras": {"p": np.ones(3)}}
    b = {"u": np.ones((3, 1)), "extras": {"r": np.zeros(3)}}
    series, extras = stack_trials({4: a, 7: b})
    ds = trajectories(series, [4, 7], {"extras": extras})
    assert np.isnan(ds.signals.sel(trial=7).values).all()
    np.testing.assert_array_equal(ds.signals.sel(trial=4).values, a["signals"])
    assert list(ds.extra.values) == ["p", "r"]
    np.testing.assert_array_equal(ds.extras.sel(trial=4).values, [[1.0, np.nan]] * 3)
    assert {s.name for s in TRAJECTORIES} >= set(ds.data_vars)


# ------------------------------------------------------------------ figures
def test_history_plot_draws_the_error_norms(run):
    _, _, history = run
    fig = history.plot(title="six trials")
    (line,) = [ln for ln in fig.axes[0].get_lines() if ln.get_label() == "error norm"]
    np.testing.assert_array_equal(line.get_ydata(), history.error_norms)
    assert fig.axes[0].get_title() == "six trials"


def test_record_plot_draws_its_outputs_against_the_reference(run, tmp_path):
    _, ref, history = run
    fig = history[2].plot(ref, DT, path=tmp_path / "trial2.png")
    lines = {ln.get_label(): ln for ln in fig.axes[0].get_lines()}
    np.testing.assert_array_equal(lines["trial 2"].get_ydata(), history[2].y[:, 0])
    np.testing.assert_array_equal(lines["reference"].get_ydata(), ref.values[:, 0])
    assert (tmp_path / "trial2.png").stat().st_size > 5000


# ------------------------------------------------------------------ notebook display
def test_html_display_is_the_repr_over_the_trial_table(run):
    _, _, history = run
    page = history._repr_html_()
    assert page.startswith("<table>") and "TrialHistory(6 trial(s), completed" in page
    assert page.count("<tr>") == 1 + 6 and "error_norm" in page
    assert f"{history.error_norms[-1]:.4g}" in page
    rec = history[0]._repr_html_()
    assert "TrialRecord(trial 0" in rec and rec.count("<tr>") == 2


# ------------------------------------------------------------------ without the extra
def test_views_without_pandas_or_xarray_say_what_to_install(run, monkeypatch):
    _, _, history = run
    monkeypatch.setitem(sys.modules, "pandas", None)  # import pandas raises ImportError
    monkeypatch.setitem(sys.modules, "xarray", None)
    with pytest.raises(MissingExtra, match=r"needs pandas: install ilc_opt\[analysis\]"):
        history.to_pandas()
    with pytest.raises(MissingExtra, match=r"needs xarray: install ilc_opt\[analysis\]"):
        history.to_xarray()
    table = history.table()  # the printable table instead
    assert isinstance(table, HistoryTable) and len(table) == 6
