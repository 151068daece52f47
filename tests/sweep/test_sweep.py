"""Batch studies on Dask: sweep rows, aggregation, resume after a kill, failures, equality
with ``ilc-opt run`` (problems/user_lti.py, 2-3 trials; tests/sweep_problem.py adds a delay
and a failure switch)."""

from __future__ import annotations

import json
import logging
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from ilc_opt.commands import cli
from ilc_opt.errors import IlcError
from ilc_opt.sweep import (
    ROWS_FILE,
    SweepError,
    aggregate,
    expand_variants,
    plot_sweep,
    problem_defaults,
    read_rows,
    run_sweep,
)

ROOT = Path(__file__).resolve().parents[2]
LTI = ROOT / "problems" / "user_lti.py"
TEST_PROBLEM = ROOT / "tests" / "sweep_problem.py"


@pytest.fixture(scope="module")
def client():
    """An existing 2-worker cluster, used through ``--scheduler`` / ``scheduler=``."""
    from distributed import Client, LocalCluster

    cluster = LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                           dashboard_address=":0", silence_logs=logging.ERROR)
    c = Client(cluster)
    yield c
    c.close()
    cluster.close()


@pytest.fixture(scope="module")
def lti_sweep(tmp_path_factory):
    """2 x 2 grid x 2 seeds of user_lti on a fresh 2-worker LocalCluster."""
    out = tmp_path_factory.mktemp("lti_sweep")
    res = run_sweep(LTI, {"plant_mass": ["1.0", "1.3"], "R": [1e-6, 1e-4]}, seeds=2,
                    trials=3, workers=2, out=out, progress=False)
    return res, out


def test_variants_ids_are_stable_and_checked():
    d = problem_defaults(LTI)
    a, grid, fixed = expand_variants(d, {"plant_mass": ["1.10", "1.3"]}, seeds=3,
                                     settings={"seed": "5", "R": "1e-4"})
    b, _, _ = expand_variants(d, {"plant_mass": [1.1, 1.3]}, seeds=3, settings={"R": 1e-4,
                                                                               "seed": 5})
    assert [v.id for v in a] == [v.id for v in b]
    assert a[0].id == "plant_mass=1.1|seed=5" and [v.seed for v in a[:3]] == [5, 6, 7]
    assert a[0].settings(fixed) == {"R": 1e-4, "plant_mass": 1.1, "seed": 5}
    assert grid == {"plant_mass": [1.1, 1.3]}
    with pytest.raises(IlcError, match="unknown setting"):
        expand_variants(d, {"nonsense": [1]})
    with pytest.raises(SweepError, match="give the seeds once"):
        expand_variants(d, {"seed": [1, 2]}, seeds=2)
    with pytest.raises(SweepError, match="repeated"):
        expand_variants(d, {"R": ["1e-4", "0.0001"]})
    with pytest.raises(SweepError, match="no 'seed' setting"):
        expand_variants({"a": 1.0}, {"a": [1, 2]}, seeds=2)
    assert cli.main(["sweep", str(LTI), "--grid", "bogus=1,2"]) == 2


@pytest.mark.slow
def test_rows_aggregate_report(lti_sweep):
    res, out = lti_sweep
    assert res.scheduler.startswith("LocalCluster(2 ")
    assert len(res.rows) == 2 * 2 * 2 and res.computed == 8 and res.reused == 0
    assert len({r["id"] for r in res.rows}) == 8
    assert all(r["status"] == "completed" and r["trials_run"] == 3 for r in res.rows)
    for r in res.rows:
        norms = json.loads(r["error_norms"])
        assert len(norms) == 3
        assert norms[0] == r["first_error_norm"] and norms[-1] == r["final_error_norm"]
        assert "final_waypoint_error_max" not in r  # only the problem's own metrics
    # seeds change the noise, hence the result
    s0 = [r for r in res.rows if r["seed"] == 0]
    s1 = [r for r in res.rows if r["seed"] == 1]
    assert all(a["final_error_norm"] != b["final_error_norm"] for a, b in zip(s0, s1,
                                                                             strict=True))
    # the CSV on disk round-trips exactly
    disk = {r["id"]: r for r in read_rows(out, problem_defaults(LTI))}
    assert set(disk) == {r["id"] for r in res.rows}
    for r in res.rows:
        assert disk[r["id"]]["final_error_norm"] == r["final_error_norm"]
        assert disk[r["id"]]["plant_mass"] == r["plant_mass"]
    # aggregation: median / worst over the seeds of each variant
    agg = {a["variant"]: a for a in res.aggregate}
    assert len(agg) == 4
    for key, a in agg.items():
        vals = [r["final_error_norm"] for r in res.rows if r["variant"] == key]
        assert a["runs"] == 2 and a["failed"] == 0
        assert a["final_error_norm_median"] == pytest.approx(np.median(vals), rel=1e-15)
        assert a["final_error_norm_worst"] == max(vals)
    from_disk = {a["variant"]: a for a in aggregate(read_rows(out, problem_defaults(LTI)))}
    assert from_disk == agg
    for name in ("report.csv", "report.md", "sweep.json",
                 "sweep_final_error_norm_vs_plant_mass.png", "sweep_final_error_norm_vs_R.png"):
        assert (out / name).is_file(), name
    assert "plant_mass" in (out / "report.md").read_text()
    figs = plot_sweep(res, metric="final_error_norm")
    assert set(figs) == {"plant_mass", "R"}


@pytest.mark.slow
def test_sweep_row_equals_ilc_opt_run(lti_sweep, tmp_path):
    res, _ = lti_sweep
    row = next(r for r in res.rows if r["id"] == "R=0.0001,plant_mass=1.3|seed=1")
    out = tmp_path / "run"
    assert cli.main(["run", str(LTI), "--trials", "3", "--set", "plant_mass=1.3",
                     "--set", "R=1e-4", "--set", "seed=1", "--out", str(out),
                     "--no-plots", "--quiet"]) == 0
    summary = json.loads((out / "summary.json").read_text())
    norms = [t["error_norm"] for t in summary["trials"]]
    assert norms == pytest.approx(json.loads(row["error_norms"]), rel=1e-12)
    assert summary["trials"][-1]["error_norm"] == pytest.approx(row["final_error_norm"],
                                                                rel=1e-12)
    assert summary["trials"][-1]["p2p_error_max"] == pytest.approx(row["final_p2p_error_max"],
                                                                   rel=1e-12)


@pytest.mark.slow
def test_failing_variant_is_recorded(client, tmp_path, capsys):
    out = tmp_path / "fail"
    code = cli.main(["sweep", str(TEST_PROBLEM), "--grid", "explode=0,1", "--seeds", "2",
                     "--trials", "2", "--scheduler", client.scheduler.address,
                     "--out", str(out), "--quiet", "--no-plots"])
    assert code == 1
    err = capsys.readouterr().err
    assert "boom: explode=1 requested" in err
    rows = read_rows(out, problem_defaults(TEST_PROBLEM))
    assert len(rows) == 4
    bad = [r for r in rows if r["explode"] == 1]
    good = [r for r in rows if r["explode"] == 0]
    assert all(r["status"] == "failed" and "boom: explode=1 requested" in r["error"]
               and r["trials_run"] == 0 and r["final_error_norm"] is None for r in bad)
    assert all(r["status"] == "completed" and r["trials_run"] == 2 for r in good)
    agg = {a["explode"]: a for a in aggregate(rows)}
    assert agg[1]["failed"] == 2 and agg[1]["final_error_norm_median"] is None
    assert agg[0]["failed"] == 0 and agg[0]["final_error_norm_median"] is not None
    assert "boom" in (out / "report.md").read_text()
    # the cluster is used unchanged
    assert len(client.scheduler_info()["workers"]) == 2


def _data_rows(path: Path) -> int:
    try:
        text = path.read_text()
    except FileNotFoundError:
        return 0
    return max(0, text.count("\n") - 1)


@pytest.mark.slow
def test_kill_then_resume(client, tmp_path, capsys):
    out = tmp_path / "killed"
    args = ["sweep", str(TEST_PROBLEM), "--grid", "plant_mass=1.0,1.1,1.2,1.3,1.4,1.5",
            "--seeds", "2", "--trials", "2", "--set", "delay=0.3", "--out", str(out),
            "--quiet", "--no-plots"]
    proc = subprocess.Popen([sys.executable, "-m", "ilc_opt.commands.cli", *args, "--workers", "1"],
                            cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            start_new_session=True,
                            env={**os.environ, "MPLBACKEND": "Agg"})
    try:
        deadline = time.monotonic() + 90
        while _data_rows(out / ROWS_FILE) < 2 and time.monotonic() < deadline:
            assert proc.poll() is None, "sweep ended before it could be killed"
            time.sleep(0.02)
    finally:
        os.killpg(proc.pid, signal.SIGKILL)  # the driver, its scheduler and workers
        proc.wait(timeout=30)
    before = {r["id"]: r for r in read_rows(out)}
    assert 1 <= len(before) < 12
    with open(out / ROWS_FILE, "a") as fh:  # as if killed while writing a row
        fh.write('"plant_mass=9.9|seed=0","plant_mass=9.9",0,9.9,compl')
    capsys.readouterr()
    code = cli.main([*args, "--resume", "--scheduler", client.scheduler.address])
    assert code == 0
    assert f"({12 - len(before)} computed, {len(before)} reused)" in capsys.readouterr().out
    after = read_rows(out)
    ids = [r["id"] for r in after]
    assert len(ids) == 12 and len(set(ids)) == 12
    assert (out / ROWS_FILE).read_text().count("\n") == 13  # header + 12, no duplicates
    for key, row in before.items():  # finished rows were not recomputed
        match = next(r for r in after if r["id"] == key)
        assert match["finished_at"] == row["finished_at"]
        assert match["worker"] == row["worker"]
    # resuming a finished sweep computes nothing and needs no cluster
    res = run_sweep(TEST_PROBLEM, {"plant_mass": [1.0, 1.1, 1.2, 1.3, 1.4, 1.5]}, seeds=2,
                    trials=2, settings={"delay": 0.3}, out=out, resume=True, progress=False,
                    plots=False)
    assert res.computed == 0 and res.reused == 12 and res.scheduler == ""
    # a different sweep in the same directory is refused
    with pytest.raises(SweepError, match="trials differs"):
        run_sweep(TEST_PROBLEM, {"plant_mass": [1.0]}, seeds=2, trials=3,
                  settings={"delay": 0.3}, out=out, resume=True, progress=False)


@pytest.mark.slow
def test_unguarded_script_runs_a_local_sweep(tmp_path):
    """Worker processes do not re-run a script without ``if __name__ == "__main__"``."""
    script = tmp_path / "unguarded.py"
    script.write_text(
        "print('top-level ran', flush=True)\n"
        "from ilc_opt.sweep import run_sweep\n"
        f"res = run_sweep({str(LTI)!r}, {{'plant_mass': [1.0, 1.2]}}, trials=2, workers=2,\n"
        "                progress=False)\n"
        "print('rows', len(res.rows), [r['status'] for r in res.rows])\n")
    proc = subprocess.run([sys.executable, str(script)], cwd=tmp_path, capture_output=True,
                          text=True, timeout=120, env={**os.environ, "MPLBACKEND": "Agg"})
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert proc.stdout.count("top-level ran") == 1
    assert "rows 2 ['completed', 'completed']" in proc.stdout
