"""Performance harness (``ilc-opt bench``): smoke tests of the structure, never of timings."""

from __future__ import annotations

import json
import math
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import ilc_opt
from ilc_opt.commands import bench
from ilc_opt.commands.cli import main

REPO = Path(__file__).resolve().parents[2]

TINY = (120, 240)
PHASES = {"simulate", "linearize", "noilc_riccati", "p2p_noilc_riccati", "qp_setup",
          "qp_refill", "qp_update", "qp_solve", "constrained_update", "trial_cycle"}
RECORD_KEYS = {"case", "N", "phase", "seconds_median", "seconds_min", "repeats", "peak_mb"}


def _check_doc(doc: dict, sizes: tuple[int, ...]) -> None:
    assert set(doc) >= {"machine", "records", "exponents", "targets"}
    machine = doc["machine"]
    for key in ("cpu", "cores", "python", "numpy", "casadi", "osqp", "date"):
        assert key in machine
    records = doc["records"]
    assert records
    for r in records:
        assert RECORD_KEYS <= set(r)
        assert r["case"] == bench.CASE
        assert isinstance(r["N"], int) and r["repeats"] >= 1
        assert r["seconds_min"] <= r["seconds_median"]
        assert r["seconds_min"] > 0 and math.isfinite(r["seconds_median"])
        assert r["peak_mb"] is None or r["peak_mb"] >= 0
    for N in sizes:
        assert {r["phase"] for r in records if r["N"] == N} == PHASES | {"lifted_noilc"}
    lifted = [r for r in records if r["phase"] == "lifted_noilc"]
    assert sorted(r["N"] for r in lifted) == sorted(sizes)
    assert set(doc["exponents"]) == PHASES | {"lifted_noilc"}
    solve = next(r for r in records if r["phase"] == "qp_solve")
    assert all(s in ("riccati_ipm", "hpipm", "osqp", "clarabel", "piqp")
               for s in solve["info"]["solvers"])
    assert len(solve["info"]["factorisations"]) == len(solve["info"]["solvers"])
    # every installed backend solved the same QP, side by side
    from ilc_opt.qp import available_solvers

    for N in sizes:
        rows = [b for b in doc["backends"] if b["N"] == N]
        expected = [n for s in available_solvers()
                    for n in ((s, "riccati_ipm/ipm") if s == "riccati_ipm" else (s,))]
        assert [b["solver"] for b in rows] == expected
        # both riccati_ipm paths reach the same optimum
        by = {b["solver"]: b for b in rows}
        if "riccati_ipm" in by:
            J1, J2 = by["riccati_ipm"]["objective"], by["riccati_ipm/ipm"]["objective"]
            assert abs(J1 - J2) <= 1e-8 * max(1.0, abs(J2))
        accepted = [b for b in rows if b["accepted"]]
        assert accepted
        J = [b["objective"] for b in accepted]
        assert max(J) - min(J) <= 1e-4 * max(1.0, abs(min(J)))
    # ratios to the measured machine limits on the timed phases
    rates = doc["machine"]["rates"]
    assert rates["flops_per_s"] > 1e8 and rates["bytes_per_s"] > 1e8
    for r in records:
        if r["phase"] in ("simulate", "qp_solve", "constrained_update", "trial_cycle"):
            assert r["limit_s"] > 0 and r["ratio"] == pytest.approx(
                r["seconds_median"] / r["limit_s"])
    for t in doc["targets"]:
        assert t["met"] in (True, False, None) and "target" in t


@pytest.mark.slow
def test_run_bench_tiny_writes_the_documented_json(tmp_path, capsys):
    path = tmp_path / "bench.json"
    records = bench.run_bench(quick=True, json_path=str(path), sizes=TINY, repeats=1,
                              qp_trials=1)
    doc = json.loads(path.read_text())
    _check_doc(doc, TINY)
    assert len(records) == len(doc["records"])
    out = capsys.readouterr().out
    assert "trial_cycle" in out and "targets:" in out and "machine:" in out
    assert "backends on the same QP" in out and "ratio of the median" in out


@pytest.mark.slow
def test_cli_bench_quick_smoke(tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(bench, "QUICK_SIZES", TINY)
    path = tmp_path / "quick.json"
    assert main(["bench", "--quick", "--json", str(path)]) == 0
    doc = json.loads(path.read_text())
    _check_doc(doc, TINY)
    assert doc["settings"]["quick"] is True
    assert "qp_solve" in capsys.readouterr().out


def test_fit_exponents_recovers_power_laws():
    recs = [{"phase": p, "N": n, "seconds_median": c * n**k}
            for p, c, k in (("lin", 1e-6, 1.0), ("cubic", 1e-9, 3.0)) for n in (100, 400, 1600)]
    recs.append({"phase": "single", "N": 100, "seconds_median": 1.0})
    exps = bench.fit_exponents(recs)
    assert exps["lin"] == pytest.approx(1.0) and exps["cubic"] == pytest.approx(3.0)
    assert "single" not in exps


def test_bench_problem_is_the_study_file_stretched_to_the_horizon():
    for N in (120, 1800, 4000):
        problem = bench.bench_problem(N)
        assert problem.reference.N == N and problem.name == "opl_inspection"
    study = bench.bench_problem(1800)  # the study's own horizon: its own geometry
    task = study.domain.task.task
    dock = [g for g in task.segments if g.name == "charger"][0]
    np.testing.assert_allclose(dock.position, [15.0, 2.0, -1.0])
    case = bench.bench_case(150)
    assert case.reference.mask.shape == (150, 4) and case.reference.mask.any()
    assert {g.name for g in case.groups} >= {"rotor_limits", "cable:span_1", "dock:charger"}
    traj = case.plant(np.zeros((150, case.model.nu)))
    assert np.all(np.isfinite(traj.y))


def test_the_bench_case_comes_from_the_package_not_the_repository(tmp_path):
    """A copy of the package alone, away from the repository (no ``problems/`` beside it or
    in the working directory), builds the bench case from the problem file it ships."""
    site = tmp_path / "site"
    shutil.copytree(Path(ilc_opt.__file__).parent, site / "ilc_opt",
                    ignore=shutil.ignore_patterns("__pycache__"))
    work = tmp_path / "work"
    work.mkdir()
    code = ("import ilc_opt\n"
            "from ilc_opt.commands import bench\n"
            "case = bench.bench_case(120)\n"
            "print(ilc_opt.__file__)\n"
            "print(case.N, int(case.reference.mask.sum()), sorted(g.name for g in case.groups))\n")
    env = {**os.environ, "PYTHONPATH": str(site), "MPLBACKEND": "Agg"}
    proc = subprocess.run([sys.executable, "-c", code], cwd=work, env=env, capture_output=True,
                          text=True, check=False, timeout=120)
    assert proc.returncode == 0, proc.stderr
    where, found = proc.stdout.strip().splitlines()
    assert Path(where).is_relative_to(site) and not (work / "problems").exists()
    here = bench.bench_case(120)
    assert found == (f"{here.N} {int(here.reference.mask.sum())} "
                     f"{sorted(g.name for g in here.groups)}")


def test_the_repository_study_is_the_bench_study():
    """``problems/opl_inspection.py`` is the file the bench ships, not a copy of it."""
    link = REPO / "problems" / "opl_inspection.py"
    assert link.resolve() == Path(str(bench.PROBLEM_FILE)).resolve()


def test_blas_threads_restores_the_setting():
    libs = bench._blas_threads._libs()
    before = [int(get()) for get, _ in libs]
    with bench._blas_threads(1) as ctx:
        assert all(int(get()) == 1 for get, _ in libs)
        assert ctx.found == bool(libs)
    assert [int(get()) for get, _ in libs] == before


def test_import_and_cli_help_load_no_numerical_library():
    """Start-up stays cheap: the package root and ``ilc-opt --help`` import neither NumPy,
    SciPy nor CasADi (their import is what costs the time; see docs/performance.md)."""
    import subprocess
    import sys

    code = ("import sys, ilc_opt, ilc_opt.commands.cli\n"
            "try:\n    ilc_opt.commands.cli.main(['--help'])\nexcept SystemExit:\n    pass\n"
            "heavy = [m for m in ('numpy', 'scipy', 'casadi', 'matplotlib') if m in sys.modules]\n"
            "print('HEAVY', heavy)\n"
            "assert ilc_opt.Reference.__name__ == 'Reference'\n"
            "assert ilc_opt.qp.QPSolver.__name__ == 'QPSolver'\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout
    assert "HEAVY []" in out


def test_factorisations_counts_one_per_interior_point_iteration_and_guess_tried():
    from ilc_opt.qp.solvers import SolveRecord

    def f(iterations: int, **extra) -> int:
        return bench.factorisations(SolveRecord("riccati_ipm", "solved", iterations,
                                                extra=extra))

    assert f(2, path="active_set", corrections=0) == 1
    assert f(3, path="active_set", corrections=1) == 2
    assert f(13, path="interior_point", guess_status="guess_not_optimal",
             guess_corrections=2) == 16
    assert f(13, path="interior_point") == 13
    assert f(7) == 7
