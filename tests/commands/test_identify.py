"""``ilc-opt run`` with estimation, ``--set model_from``, ``--set prelearn`` and
``ilc-opt identify`` on a mass-spring-damper whose parameters are known."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from ilc_opt.commands.cli import main
from ilc_opt.errors import ValueRangeError
from ilc_opt.problems.problem import build_problem

MSD = Path(__file__).resolve().parents[1] / "data" / "estimated_msd.py"
TRUE = {"m": 1.3, "k": 5.0, "c": 0.3}


def test_a_run_records_its_estimates_and_a_later_run_starts_from_them(tmp_path, capsys):
    out = tmp_path / "first"
    assert main(["run", str(MSD), "--out", str(out), "--no-plots"]) == 0
    assert "fit m 1.3" in capsys.readouterr().out
    rows = json.loads((out / "summary.json").read_text())["trials"]
    last = rows[-1]["estimate"]["parameters"]
    assert last["m"]["identified"] and last["m"]["std"] > 0
    assert last["m"]["value"] == pytest.approx(1.3, rel=1e-3)
    again = build_problem(MSD, model_from=str(out), estimate="off")
    assert again.model is not None and again.estimation is None
    assert again.model.params().tolist() == pytest.approx(
        [last[k]["value"] for k in ("m", "k", "c")], rel=1e-12)
    assert again.settings["model_from"] == str(out)
    # the plant keeps the true values; starting from the corrected model the first update
    # is as good as the third of the nominal run
    nominal = build_problem(MSD, estimate="off").run(2)
    corrected = again.run(2)
    assert corrected.error_norms[1] < 0.5 * nominal.error_norms[1]
    with pytest.raises(ValueRangeError, match="holds no parameter estimate"):
        nominal_dir = tmp_path / "nominal"
        assert main(["run", str(MSD), "--out", str(nominal_dir), "--no-plots",
                     "--set", "estimate=off"]) == 0
        build_problem(MSD, model_from=str(nominal_dir))


def _log(path: Path, problem, u: np.ndarray, trial: int) -> Path:
    """A CSV flight log of one trial of ``problem`` flown with ``u``: time, f, q, dq."""
    meas = problem.plant.run(u, trial)
    t = np.arange(len(u)) * problem.dt
    rows = ["time,f,q,dq"] + [f"{t[k]:.17g},{u[k, 0]:.17g},{meas.y[k, 0]:.17g},"
                              f"{meas.x[k, 1]:.17g}" for k in range(len(u))]
    path.write_text("\n".join(rows) + "\n", encoding="utf-8")
    return path


def test_identify_fits_logged_trials_and_a_run_starts_from_the_file(tmp_path, capsys):
    problem = build_problem(MSD, noise=0.0)  # noisy logged states bias one-step residuals
    N = problem.reference.N
    logs = [_log(tmp_path / f"flight_{j}.csv", problem,
                 (j + 1) * np.sin(np.linspace(0.0, 9.0, N))[:, None], j) for j in range(2)]
    params = tmp_path / "params.json"
    argv = ["identify", str(MSD), "--out", str(params), "--set", "noise=0"]
    for log in logs:
        argv += ["--trial", str(log)]
    assert main(argv) == 0
    out = capsys.readouterr().out
    assert "fit of 2 trial(s)" in out and f"wrote {params}" in out
    body = json.loads(params.read_text())
    assert body["format"] == "ilc_opt.parameters/1" and len(body["sources"]) == 2
    fitted = body["estimate"]["parameters"]
    for lab, v in TRUE.items():  # every state logged: one-step residuals
        assert fitted[lab]["value"] == pytest.approx(v, rel=1e-6), lab
    started = build_problem(MSD, model_from=str(params))
    assert started.model.params() == pytest.approx([fitted[k]["value"] for k in "mkc"])
    # refusing to overwrite a log, and a problem that declares nothing to estimate
    assert main(["identify", str(MSD), "--trial", str(logs[0]), "--out", str(logs[0])]) == 2
    assert "refusing to overwrite an input" in capsys.readouterr().err
    assert main(["identify", str(MSD), "--trial", str(logs[0]), "--out",
                 str(tmp_path / "p.json"), "--set", "estimate=off"]) == 2
    assert "declares no parameters to estimate" in capsys.readouterr().err


def test_prelearn_starts_from_the_input_learnt_on_the_model(tmp_path):
    plain = build_problem(MSD, estimate="off")
    pre = build_problem(MSD, estimate="off", prelearn="3")
    assert plain.u0 is None and pre.u0 is not None and pre.settings["prelearn"] == 3
    first = [p.run(1).error_norms[0] for p in (plain, pre)]
    # the model's mass is 1.0 against the plant's 1.3: a feed-forward as good as the model
    assert first[1] < 0.5 * first[0]
    with pytest.raises(ValueRangeError, match="prelearn=-1: expected a trial count"):
        build_problem(MSD, prelearn="-1")
    assert main(["run", str(MSD), "--out", str(tmp_path / "r"), "--no-plots", "--quiet",
                 "--set", "prelearn=2", "--set", "trials=1"]) == 0
    rows = json.loads((tmp_path / "r" / "summary.json").read_text())
    assert rows["settings"]["prelearn"] == 2
