"""The standard plots of a run write only the files they declare.

A fresh run removes the plots of the last one by the names :func:`plot_files` declares
(:data:`CORE_PLOT_FILES` and the domain's ``plot_files``), so a plot written under any
other name would outlive the run it belongs to. Each domain's ``draw_plots`` is run on a
real short run of ``ilc-opt run`` (the directory then holds the store's files and declared
plots only), and on that run's trials alone into an empty directory (every file it writes
goes through ``ctx.out`` and is declared).
"""

from __future__ import annotations

from pathlib import Path

import pytest

from ilc_opt.io.metrics import signal_lookup
from ilc_opt.io.results import LOCK_FILE, MANIFEST_FILE, ResultStore
from ilc_opt.plots import default_trials
from ilc_opt.plots.report import CORE_PLOT_FILES, plot_files
from ilc_opt.problems.domain import PlotContext
from ilc_opt.problems.problem import build_problem

REPO = Path(__file__).resolve().parents[2]
#: problem file, reduced settings, the domain plots that run must draw (of those declared)
CASES = {
    "opl_inspection": (REPO / "problems" / "opl_inspection.py", {"dt": 0.04},
                       {"flight_path_3d.png", "rotor_speeds.png"}),
    # the PX4 domain against the model of PX4's cascade (no SITL): no motor outputs logged
    "px4_inspection": (REPO / "problems" / "px4_inspection.py",
                       {"plant": "model", "variant": "short"}, {"flight_path_3d.png"}),
    "two_link_arm": (REPO / "tests" / "data" / "two_link_arm.py", {}, set()),
}


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(CASES))
def test_domain_plots_write_only_the_declared_files(tmp_path, cli, name):
    path, settings, drawn = CASES[name]
    problem = build_problem(path, **settings)
    declared = tuple(problem.domain.plot_files)
    assert drawn <= set(declared)
    # the whole standard set, as ``ilc-opt run`` draws it
    run = tmp_path / "run"
    sets = [a for k, v in settings.items() for a in ("--set", f"{k}={v}")]
    rc, _, err = cli("run", path, "--trials", "2", *sets, "--out", run, "--quiet")
    assert rc == 0, err
    store = ResultStore(run)
    data = {"summary.json", "reference.npz", MANIFEST_FILE, LOCK_FILE,
            *(p.name for p in run.glob("trial_*.npz"))}
    plots = {p.name for p in run.iterdir()} - data
    assert plots <= set(plot_files(problem)) and plots <= store.owned_files()
    assert drawn | {"error_norms.png", "outputs.png"} <= plots
    # the domain's plots of that run alone, into an empty directory
    history = store.load_history()
    alone = tmp_path / "domain"
    alone.mkdir()
    named: list[str] = []

    def out(file: str) -> Path:
        named.append(file)
        return alone / file

    problem.domain.draw_plots(PlotContext(
        history=history, reference=problem.reference, dt=problem.dt,
        trials=default_trials(len(history)),
        values=lambda record: signal_lookup(problem, record), out=out, title=name))
    on_disk = {p.name for p in alone.iterdir()}
    assert on_disk == set(named)  # every file through ctx.out
    assert drawn <= on_disk <= set(declared)
    assert not set(declared) & set(CORE_PLOT_FILES)  # a domain cannot claim a core name
