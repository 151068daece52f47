"""Result storage (atomic trial files, summary, resume) and the plots."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import matplotlib.image as mpimg
import numpy as np
import pytest

from ilc_opt import plots
from ilc_opt.core.reference import Reference
from ilc_opt.domains.quadrotor import UNITS, plot_flight_path_3d, plot_rotor_speeds
from ilc_opt.domains.quadrotor.tasks import WAYPOINT_ERROR_MAX
from ilc_opt.errors import IlcError
from ilc_opt.io.results import ResultsError, ResultStore, json_safe, trial_filename
from ilc_opt.laws import PType
from ilc_opt.laws.base import LawUpdate
from ilc_opt.learning.runner import TrialRecord, run_trials
from ilc_opt.problems.domain import ERROR_NORM
from ilc_opt.qp.solvers import SolveRecord

N, NU, NY, NX, DT = 60, 4, 3, 12, 0.05
REQUIRED = ("trial", "error_norm", "p2p_error_max", "update_seconds", "solver", "status")


def make_reference() -> Reference:
    t = np.arange(N) * DT
    vals = np.c_[np.sin(t), np.cos(t), -1.0 - 0.2 * t]
    mask = np.zeros((N, NY), dtype=bool)
    mask[:, 2] = True
    mask[[15, 40, N - 1], 0] = True  # point-to-point targets on channel 0
    return Reference(vals, mask, ("x", "y", "z"))


def make_records(ref: Reference, n: int = 3, seed: int = 0) -> list[TrialRecord]:
    rng = np.random.default_rng(seed)
    out = []
    for j in range(n):
        y = ref.values + 0.5**j * rng.standard_normal((N, NY))
        e = ref.error(y)
        u_next = rng.standard_normal((N, NU))
        update = LawUpdate(
            u_next, {"rebuilt": np.bool_(j == 0), "weird": object(), "gain": np.arange(3.0)},
            solve=SolveRecord("osqp", "solved", max_violation=float(np.float64(1e-7)),
                              objective=np.nan),
            violation_pred={"rotor_speed": float(np.float32(0.01 * j))}, y_pred=y + 0.1)
        out.append(TrialRecord(
            trial=j, u=rng.standard_normal((N, NU)), y=y, e=e,
            error_norm=float(np.linalg.norm(e)), channel_norms=ref.channel_norms(e),
            p2p_error_max=float(np.abs(e[ref.mask]).max()),
            u_next=u_next, x=rng.standard_normal((N + 1, NX)),
            signals=rng.standard_normal((N, 4)) if j != 1 else None,
            update=update, timings={"plant": 0.01, "linearize": 0.002, "update": 0.003 * (j + 1)},
            true_error_norm=0.9 * float(np.linalg.norm(e)) if j != 2 else None,
            learned_error_norm=0.8 * float(np.linalg.norm(e)),
        ))
    return out


@pytest.fixture
def saved(tmp_path: Path) -> tuple[ResultStore, Reference, list[TrialRecord]]:
    ref = make_reference()
    recs = make_records(ref)
    store = ResultStore(tmp_path / "run")
    store.write_meta("fake", {"gain": np.float64(0.5), "bad": np.inf},
                     {"outputs": ["x", "y", "z"], "inputs": ["U1", "U2", "U3", "U4"]}, ref, DT)
    for r in recs:
        store.save_trial(r, {"waypoint_error_max": np.float32(0.1) * r.trial,
                             "dock_speed": float("nan")})
    return store, ref, recs


# ------------------------------------------------------------------ round trip
def test_round_trip_exact(saved) -> None:
    store, ref, recs = saved
    hist = ResultStore(store.directory).load_history()
    assert len(hist) == 3
    for a, b in zip(recs, hist.records, strict=True):
        assert b.trial == a.trial
        for name in ("u", "y", "e", "u_next", "x", "channel_norms"):
            np.testing.assert_array_equal(getattr(b, name), getattr(a, name))
        if a.signals is None:
            assert b.signals is None
        else:
            np.testing.assert_array_equal(b.signals, a.signals)
        assert b.error_norm == a.error_norm and b.p2p_error_max == a.p2p_error_max
        assert b.true_error_norm == a.true_error_norm  # None stays None
        assert b.learned_error_norm == a.learned_error_norm
        np.testing.assert_array_equal(b.update.y_pred, a.update.y_pred)
        np.testing.assert_array_equal(b.update.info["gain"], a.update.info["gain"])
        assert b.update.solve.solver == "osqp" and isinstance(b.update.info["weird"], str)
        assert np.isnan(b.update.solve.objective)  # null in the file
        assert b.update.violation_pred == a.update.violation_pred
        assert b.update.u_next is b.u_next and b.safety is None
        assert b.timings == a.timings
    r2 = store.load_reference()
    np.testing.assert_array_equal(r2.values, ref.values)
    np.testing.assert_array_equal(r2.mask, ref.mask)
    assert r2.labels == ref.labels


def test_summary_rows_and_json(saved) -> None:
    store, _, recs = saved
    store.set_status("completed", "3 trials")
    text = store.summary_path.read_text()
    assert "NaN" not in text and "Infinity" not in text
    summ = json.loads(text, parse_constant=lambda c: pytest.fail(f"non-JSON constant {c}"))
    assert summ == store.summary()
    assert summ["problem"] == "fake" and summ["dt"] == DT
    assert summ["settings"] == {"gain": 0.5, "bad": None}
    assert summ["status"] == "completed" and summ["message"] == "3 trials"
    assert [row["trial"] for row in summ["trials"]] == [0, 1, 2]
    for row, rec in zip(summ["trials"], recs, strict=True):
        assert set(REQUIRED) <= set(row)
        assert row["error_norm"] == pytest.approx(rec.error_norm)
        assert row["solver"] == "osqp" and row["status"] == "solved"
        assert row["update_seconds"] == pytest.approx(rec.timings["update"])
        assert row["dock_speed"] is None
        assert row["waypoint_error_max"] == pytest.approx(0.1 * rec.trial)
    hist = store.load_history()
    assert (hist.status, hist.message) == ("completed", "3 trials")


def test_json_safe() -> None:
    out = json_safe({1: np.arange(3), "f": np.float32(np.nan), "t": (np.int64(2), None),
                     "o": object})
    assert out["1"] == [0, 1, 2] and out["f"] is None and out["t"] == [2, None]
    assert isinstance(out["o"], str)
    json.dumps(out, allow_nan=False)


# ------------------------------------------------------------------ interruption / errors
def test_leftover_temp_file_is_ignored(saved) -> None:
    store, _, _ = saved
    (store.directory / ".tmp-abc.part").write_bytes(b"PK\x03\x04 half a zip")
    assert len(store.load_history()) == 3
    assert [r["trial"] for r in ResultStore(store.directory).summary()["trials"]] == [0, 1, 2]


def test_failed_write_leaves_no_partial_file(saved, monkeypatch) -> None:
    store, ref, recs = saved
    before = store.trial_path(2).read_bytes()

    def boom(*args, **kwargs):
        raise OSError("disk full")

    monkeypatch.setattr(np, "savez", boom)
    with pytest.raises(OSError, match="disk full"):
        store.save_trial(recs[2])
    monkeypatch.undo()
    assert store.trial_path(2).read_bytes() == before
    assert not [p for p in store.directory.iterdir() if p.name.startswith(".tmp-")]


def test_missing_trial_file_is_reported(saved) -> None:
    store, _, _ = saved
    store.trial_path(1).unlink()
    with pytest.raises(ResultsError, match=trial_filename(1)):
        store.load_history()


def test_corrupt_and_foreign_files_are_reported(saved) -> None:
    store, _, _ = saved
    path = store.trial_path(2)
    path.write_bytes(path.read_bytes()[:100])
    with pytest.raises(ResultsError, match=trial_filename(2)):
        store.load_history()
    np.savez(path, u=np.zeros((N, NU)))
    with pytest.raises(ResultsError, match="missing arrays"):
        store.load_history()
    np.savez(path, trial=np.array(2), error_norm=np.array(1.0), p2p_error_max=np.array(1.0),
             u=np.zeros((N + 5, NU)), y=np.zeros((N + 5, NY)), e=np.zeros((N + 5, NY)),
             channel_norms=np.zeros(NY))
    with pytest.raises(ResultsError, match=trial_filename(2)):
        store.load_history()


def test_empty_or_missing_directory(tmp_path: Path) -> None:
    with pytest.raises(ResultsError, match="does not exist"):
        ResultStore(tmp_path / "nope").load_history()
    (tmp_path / "empty").mkdir()
    store = ResultStore(tmp_path / "empty")
    with pytest.raises(ResultsError, match="no results"):
        store.load_history()
    assert len(store.load_history(allow_empty=True)) == 0
    with pytest.raises(ResultsError, match="summary"):
        store.summary()
    assert issubclass(ResultsError, IlcError)


def test_resume_after_interruption(tmp_path: Path) -> None:
    """A run killed after trial 2 resumes from the files and ends like an uninterrupted one."""
    ref = Reference.full(np.linspace(0.0, 1.0, 20)[:, None], labels=("y",))

    def plant(u: np.ndarray) -> np.ndarray:
        return 0.8 * u

    law = PType(1.0)
    full = run_trials(None, plant, ref, law, trials=6, u0=np.zeros((20, 1)))

    store = ResultStore(tmp_path / "run")
    store.write_meta("resume", {}, {"outputs": ["y"]}, ref, 0.1)
    run_trials(None, plant, ref, law, trials=3, u0=np.zeros((20, 1)),
               callback=store.callback())
    # the summary lost its last row (killed between trial file and summary write)
    summ = store.summary()
    summ["trials"] = summ["trials"][:-1]
    store.summary_path.write_text(json.dumps(summ))

    again = ResultStore(tmp_path / "run")
    hist = again.load_history()
    assert len(hist) == 3
    done = run_trials(None, plant, ref, law, trials=6, u0=np.zeros((20, 1)), history=hist,
                      callback=again.callback())
    np.testing.assert_allclose(done.error_norms, full.error_norms)
    assert [r["trial"] for r in again.summary()["trials"]] == list(range(6))
    assert len(ResultStore(tmp_path / "run").load_history()) == 6


def test_clear(saved) -> None:
    store, _, _ = saved
    (store.directory / "notes.txt").write_text("mine")
    (store.directory / "error_norms.png").write_bytes(b"a figure the store never wrote")
    store.clear()
    assert not store.has_results() and not store.reference_path.exists()
    assert not store.manifest_path.exists()
    assert sorted(p.name for p in store.directory.iterdir()) == ["error_norms.png", "notes.txt"]


def test_manifest_lists_what_the_store_wrote(saved) -> None:
    store, _, recs = saved
    man = json.loads(store.manifest_path.read_text())
    assert man["files"] == ["reference.npz", "summary.json"] and man["trials"] == len(recs)
    assert ResultStore(store.directory).owned_files() == {
        "reference.npz", "summary.json", *(trial_filename(r.trial) for r in recs)}
    assert man["run"]["problem"] == "fake" and man["run"]["settings"] == {"gain": 0.5,
                                                                          "bad": None}
    # a manifest cannot point outside its directory
    outside = store.directory.parent / "victim.txt"
    outside.write_text("keep")
    man["files"] += ["../victim.txt", str(outside)]
    store.manifest_path.write_text(json.dumps(man))
    ResultStore(store.directory).clear()
    assert outside.read_text() == "keep"


def test_long_runs_rewrite_the_summary_less_often(tmp_path: Path, monkeypatch) -> None:
    """Past SUMMARY_EVERY_TRIAL rows the summary is rewritten every k-th trial (k = rows //
    SUMMARY_EVERY_TRIAL): its lag stays below k, set_status catches up from the files."""
    from ilc_opt.io import results

    monkeypatch.setattr(results, "SUMMARY_EVERY_TRIAL", 4)
    ref = make_reference()
    rec = make_records(ref, 1)[0]
    store = ResultStore(tmp_path / "run")
    store.write_meta("long", {}, {"outputs": ["x", "y", "z"]}, ref, DT)
    seen = []
    for j in range(14):
        store.save_trial(dataclasses.replace(rec, trial=j))
        seen.append(len(store.summary()["trials"]))
    assert seen == [1, 2, 3, 4, 5, 6, 7, 8, 8, 10, 10, 12, 12, 12]
    store.set_status("completed")
    assert [r["trial"] for r in store.summary()["trials"]] == list(range(14))
    assert len(ResultStore(store.directory).load_history()) == 14


def test_prepare_fresh_and_check_resume_compare_the_run(saved) -> None:
    store, _, _ = saved
    same = ("fake", {"gain": 0.5, "bad": np.inf})
    assert ResultStore(store.directory).check_resume(*same) == []
    with pytest.raises(ResultsError, match=r"gain: recorded 0.5, now 0.25"):
        ResultStore(store.directory).check_resume("fake", {"gain": 0.25, "bad": np.inf})
    with pytest.raises(ResultsError, match=r"problem: recorded 'fake', now 'other'"):
        ResultStore(store.directory).prepare_fresh("other", {})
    assert ResultStore(store.directory).check_resume("fake", {}, force=True) == [
        "bad: recorded None, not a setting now", "gain: recorded 0.5, not a setting now"]
    assert len(ResultStore(store.directory).load_history()) == 3  # refusals changed nothing
    with pytest.raises(ResultsError, match=r"would delete its 3 trial\(s\)"):
        ResultStore(store.directory).prepare_fresh(*same)  # same run: its trials would go
    ResultStore(store.directory).prepare_fresh(*same, force=True)  # replaced
    assert not store.has_results()


def test_lock_is_exclusive_and_dies_with_its_holder(tmp_path: Path) -> None:
    import signal
    import subprocess
    import sys

    d = tmp_path / "run"
    code = ("import sys, time; from ilc_opt.io._lock import directory_lock\n"
            f"with directory_lock({str(d)!r}):\n    print('held', flush=True); time.sleep(120)")
    proc = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
    try:
        assert proc.stdout.readline().strip() == "held"
        with pytest.raises(ResultsError, match=f"in use by another run .process {proc.pid}."):
            with ResultStore(d).locked():
                pass
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait()
    with ResultStore(d).locked():  # kill -9 left no stale lock
        with pytest.raises(ResultsError, match=f"process {__import__('os').getpid()}"):
            with ResultStore(d).locked():
                pass


# ------------------------------------------------------------------ plots
def check_png(path: Path, min_bytes: int = 8000) -> None:
    assert path.is_file() and path.stat().st_size > min_bytes
    img = mpimg.imread(path)
    h, w = img.shape[:2]
    assert w >= 900 and h >= 400  # ~7 in wide at 150 dpi
    assert img[..., :3].std() > 0.02  # not blank


@pytest.mark.slow
def test_plots_produce_pngs(saved, tmp_path: Path) -> None:
    store, ref, _ = saved
    hist = store.load_history()
    t = np.arange(N) * DT
    figs = {
        "norms": plots.plot_error_norms(hist, tmp_path / "norms.png", point_to_point=True),
        "rows": plots.plot_error_norms(store.summary(), tmp_path / "rows.png",
                                       metrics=(ERROR_NORM, WAYPOINT_ERROR_MAX)),
        "outputs": plots.plot_outputs(hist, ref, DT, path=tmp_path / "outputs.png"),
        "path3d": plot_flight_path_3d(
            {0: np.c_[t, 0.1 * t, -5 - t], 2: np.c_[t, 0.0 * t, -5 - 0.9 * t]},
            tmp_path / "path3d.png", pylons=[(0.0, 0.0, -8.0), (3.0, 0.0, -8.0)],
            conductor=[((0.0, 0.0, -8.0), (3.0, 0.0, -8.0))], tube_radius=0.5,
            waypoints=[(1.0, 0.0, -6.0)], dock=(2.0, 0.0, -7.8)),
        "rotors": plot_rotor_speeds(
            t, {0: 400 + 30 * np.sin(t[:, None] * np.arange(1, 5)), 2: np.full((N, 4), 400.0)},
            omega_max=450.0, omega_min=300.0, path=tmp_path / "rotors.png"),
        "surface": plots.plot_error_surface(hist, DT, path=tmp_path / "surface.png"),
        "surface_ch": plots.plot_error_surface(hist, DT, channel="z", labels=ref.labels,
                                               path=tmp_path / "surface_ch.png"),
    }
    for name, fig in figs.items():
        assert fig.axes, name
        check_png(tmp_path / f"{name}.png")


def test_plot_outputs_draws_only_tracked_reference(saved) -> None:
    store, ref, _ = saved
    fig = plots.plot_outputs(store.load_history(), ref, DT, trials=(0, -1), units=UNITS)
    axes = [ax for ax in fig.axes if ax.get_visible()]
    assert [ax.get_ylabel() for ax in axes] == ["x [m]", "z [m]"]  # y is untracked
    labels0 = [ln.get_label() for ln in axes[0].get_lines()]
    assert labels0 == ["trial 0", "trial 2", "target"]  # p2p channel: markers only
    assert "reference" in [ln.get_label() for ln in axes[1].get_lines()]


def test_plots_leave_global_state_alone(saved) -> None:
    import matplotlib

    backend = matplotlib.get_backend()
    store, _, _ = saved
    plots.plot_error_norms(store.load_history())
    assert matplotlib.get_backend() == backend


def test_a_note_joins_the_summary_but_cannot_replace_its_own_entries(tmp_path):
    store = ResultStore(tmp_path)
    store.write_meta("demo", {"a": 1})
    store.note("stages", [{"time_scale": 1.5, "fastest": float("inf")}])
    summary = store.summary()
    assert summary["stages"] == [{"time_scale": 1.5, "fastest": None}]
    store.set_status("completed", "done")
    assert store.summary()["stages"][0]["time_scale"] == 1.5  # kept by later writes
    for key in ("trials", "status", "settings", "problem"):
        with pytest.raises(ResultsError, match=f"'{key}' is an entry of the summary"):
            store.note(key, 1)
