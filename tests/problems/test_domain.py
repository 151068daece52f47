"""The domain extension point, the one time base and the one law registry.

* A second domain (``tests/data/two_link_arm.py``: a user's nonlinear CasADi arm with
  torque and torque-rate limits and its own metrics) runs through ``ilc-opt run`` and a
  Dask sweep; its summary, rows and report carry its own metrics only, violations in
  their groups' units, and nothing of the quadrotor domain.
* ``Problem.dt`` is the model's: ``LinearModel(..., dt=0.1)`` gives 0.1 in the summary,
  the plots and the log-spacing check; a filter, law or domain built for another dt is
  refused; no sample time defaults silently.
* Every problem file takes its law from the registry; laws check their weights when
  built, and their names are the registry's.
"""

from __future__ import annotations

import contextlib
import inspect
import io
import json
from pathlib import Path

import numpy as np
import pytest

from ilc_opt import (
    LAWS,
    LTV,
    ConstrainedNormOptimal,
    Gradient,
    LinearModel,
    MetricRegistry,
    MetricSpec,
    ModelError,
    NormOptimal,
    PIDType,
    Problem,
    Reference,
    ShapeError,
    SimulatedPlant,
    ValueRangeError,
    ZeroPhaseLowpass,
    law_names,
    make_law,
    metric_registry,
)
from ilc_opt.commands import cli
from ilc_opt.problems.problem import build_problem, load_problem_module

REPO = Path(__file__).resolve().parents[2]
ARM = REPO / "tests" / "data" / "two_link_arm.py"
PROBLEM_FILES = sorted((REPO / "problems").glob("*.py"))
QUAD_WORDS = ("rotor", "waypoint", "cable", "dock")


# ------------------------------------------------------------------ a second domain
@pytest.fixture(scope="module")
def arm_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("arm")
    text = io.StringIO()
    with contextlib.redirect_stdout(text):
        assert cli.main(["run", str(ARM), "--trials", "6", "--out", str(out)]) == 0
    return out, json.loads((out / "summary.json").read_text()), text.getvalue()


def test_arm_progress_line_shows_its_brief_metrics(arm_run):
    lines = [ln for ln in arm_run[2].splitlines() if ln.startswith("trial")]
    assert len(lines) == 6
    assert all("error norm" in ln and "tip max" in ln and " m " in ln for ln in lines)
    assert not any(w in arm_run[2] for w in QUAD_WORDS)


def test_arm_summary_has_only_its_own_metrics(arm_run):
    out, summ, _ = arm_run
    reg = MetricRegistry.from_list(summ["metrics"])
    # the constrained law has the safeguards: predicted violation and back-off per group;
    # its QP updates report the active rows per group and the trust-region radius
    assert list(reg) == ["error_norm", "true_error_norm", "learned_error_norm",
                         "p2p_error_max", "update_seconds", "violation_torque",
                         "violation_torque_rate", "predicted_violation_torque",
                         "backoff_torque", "predicted_violation_torque_rate",
                         "backoff_torque_rate", "active_torque", "active_torque_rate",
                         "active_trust_region", "trust_radius", "tip_error_max",
                         "joint_speed_max"]
    assert reg["backoff_torque_rate"].unit == "N m/sample"
    assert reg["violation_torque"].unit == "N m"
    assert reg["violation_torque_rate"].unit == "N m/sample"
    assert reg["tip_error_max"].unit == "m" and reg["joint_speed_max"].unit == "rad/s"
    for row in summ["trials"]:
        assert not [k for k in row if any(w in k for w in QUAD_WORDS)], row
        assert set(reg) <= set(row)
    # the law learns the tip motion, and the plant's torques respect both limits
    tips = [r["tip_error_max"] for r in summ["trials"]]
    assert tips[-1] < 0.1 * tips[0]
    for j in range(1, 6):
        u = np.load(out / f"trial_{j:03d}.npz")["u"]
        assert np.abs(u).max() <= 3.0 + 1e-6
        assert np.abs(np.diff(u, axis=0)).max() <= 0.25 + 1e-6
    assert max(r["violation_torque"] for r in summ["trials"]) <= 1e-6
    names = {p.name for p in out.glob("*.png")}
    assert {"metrics.png", "violations.png", "outputs.png", "constraints.png",
            "activity.png"} <= names
    assert not names & {"flight_path_3d.png", "rotor_speeds.png"}


def test_arm_violation_is_measured_in_the_groups_units():
    """A trial beyond the limits shows its violation in N m and N m/sample."""
    from ilc_opt import trial_metrics
    from ilc_opt.learning.runner import TrialRecord

    p = build_problem(ARM)
    N = p.reference.N
    u = np.zeros((N, 2))
    u[N // 2:, 0] = 3.5  # 0.5 N m above the bound, a 3.5 N m step in one sample
    meas = p.plant.run(u, 0)
    rec = TrialRecord(trial=0, u=u, y=meas.y, e=p.reference.error(meas.y), error_norm=1.0,
                      channel_norms=np.ones(2), p2p_error_max=1.0, x=meas.x)
    row = trial_metrics(p, rec)
    assert row["violation_torque"] == pytest.approx(0.5)
    assert row["violation_torque_rate"] == pytest.approx(3.5 - 0.25)


def test_arm_sweep_report_has_only_its_own_columns(tmp_path):
    from ilc_opt.sweep import read_metrics, read_rows, run_sweep

    res = run_sweep(ARM, {"R": [1e-3, 1e-2]}, trials=2, workers=1, out=tmp_path,
                    progress=False, plots=False)
    assert res.failed == []
    cols = list(res.rows[0])
    metric_cols = [c for c in cols if c.startswith(("first_", "final_"))]
    assert metric_cols == [f"{tag}_{m}" for tag in ("first", "final")
                           for m in metric_registry(build_problem(ARM))]
    assert not [c for c in cols if any(w in c for w in QUAD_WORDS)]
    report = (tmp_path / "report.md").read_text()
    assert "torque violation [N m]" in report and "torque_rate violation [N m/sample]" in report
    assert "tip max [m]" in report
    assert not any(w in report for w in QUAD_WORDS)
    for section in report.split("## ")[1:3]:  # tracking, constraint groups
        table = [line for line in section.splitlines() if line.startswith("|")]
        assert len(table) == 4 and len({line.count("|") for line in table}) == 1
    assert list(read_metrics(tmp_path)) == list(res.metrics)
    assert {r["id"] for r in read_rows(tmp_path)} == {r["id"] for r in res.rows}


def test_problem_refuses_an_incomplete_domain():
    class Partial:
        metrics = ()
        dt = 0.1

        def measure(self, record, values):
            return {}

    with pytest.raises(ValueRangeError, match=r"lacks \['units', 'plot_files', 'draw_plots'\]"):
        _problem(domain=Partial())


def test_metric_registry_rejects_duplicates_and_bad_specs():
    with pytest.raises(ValueRangeError, match="twice"):
        MetricRegistry([MetricSpec("a", "a"), MetricSpec("a", "b")])
    with pytest.raises(ValueRangeError, match="identifier"):
        MetricSpec("not a name", "x")
    with pytest.raises(ValueRangeError, match="worse"):
        MetricSpec("a", "a", worse="median")  # type: ignore[arg-type]
    lo = MetricSpec("speed_min", "speed min", "rad/s", worse="min")
    assert lo.worst([3.0, 1.0, 2.0]) == 1.0 and lo.header == "speed min [rad/s]"
    reg = MetricRegistry([lo])
    assert MetricRegistry.from_list(json.loads(json.dumps(reg.to_list())))["speed_min"] == lo


# ------------------------------------------------------------------ one time base
def _lti(dt: float = 0.1) -> LinearModel:
    return LinearModel([[0.9, dt], [0.0, 0.8]], [[0.0], [dt]], [[1.0, 0.0]], dt=dt)


def _problem(**kw) -> Problem:
    model = _lti()
    r = np.sin(np.linspace(0, np.pi, 30))[:, None]
    args = dict(name="lti01", model=model, plant=SimulatedPlant(model, x0=np.zeros(2)),
                reference=Reference.full(r, model.output_labels), law=NormOptimal(),
                x0=np.zeros(2))
    return Problem(**{**args, **kw})


def test_problem_dt_is_the_models_everywhere(tmp_path):
    p = _problem()
    assert p.dt == 0.1
    src = tmp_path / "lti01.py"
    src.write_text(
        "import numpy as np\n"
        "from ilc_opt import LinearModel, NormOptimal, Problem, Reference, SimulatedPlant\n"
        "def build(**kw):\n"
        "    m = LinearModel([[0.9, 0.1], [0.0, 0.8]], [[0.0], [0.1]], [[1.0, 0.0]],"
        " dt=0.1)\n"
        "    r = np.sin(np.linspace(0, np.pi, 30))[:, None]\n"
        "    return Problem(name='lti01', model=m, plant=SimulatedPlant(m, x0=np.zeros(2)),\n"
        "                   reference=Reference.full(r, m.output_labels), law=NormOptimal(),\n"
        "                   x0=np.zeros(2))\n")
    out = tmp_path / "res"
    assert cli.main(["run", str(src), "--trials", "2", "--out", str(out), "--quiet"]) == 0
    assert json.loads((out / "summary.json").read_text())["dt"] == 0.1
    # the plots' time axis spans N * dt = 3 s
    from ilc_opt.io.results import ResultStore
    from ilc_opt.plots import plot_outputs

    store = ResultStore(out)
    fig = plot_outputs(store.load_history(), store.load_reference(),
                       store.summary()["dt"])
    assert fig.axes[0].get_xlim()[1] == pytest.approx(2.9, rel=0.1)
    # a log is read on the model's spacing: one at another rate does not cover the trial
    from ilc_opt.io.logs.update import update_from_log

    N = p.reference.N
    for spacing, ok in ((0.1, True), (0.02, False)):
        log = tmp_path / f"log_{spacing}.csv"
        y = p.plant.run(np.zeros((N, 1)), 0).y
        lines = ["time,u0,y0"] + [f"{k * spacing},0.0,{y[k, 0]}" for k in range(N)]
        log.write_text("\n".join(lines) + "\n")
        if ok:
            update_from_log(p, log, tmp_path / "next.csv")
        else:
            with pytest.raises(ValueRangeError, match="covers .* the trial needs"):
                update_from_log(p, log, tmp_path / "next.csv")


def test_problem_refuses_a_second_time_base():
    with pytest.raises(ValueRangeError, match="differs from the model"):
        _problem(dt=0.02)
    with pytest.raises(ValueRangeError, match="output filter is built for dt=0.02"):
        _problem(output_filter=ZeroPhaseLowpass(1.0, 0.02))
    with pytest.raises(ValueRangeError, match="law is built for dt=0.05"):
        _problem(law=PIDType(1.0, 0.1, 0.0, dt=0.05))
    with pytest.raises(ValueRangeError, match="domain is built for dt=0.02"):
        from ilc_opt.domains.quadrotor import QuadrotorDomain, quadrotor

        _problem(domain=QuadrotorDomain(vehicle=quadrotor("euler", dt=0.02)))
    assert _problem(output_filter=ZeroPhaseLowpass(1.0, 0.1)).dt == 0.1
    model_free = _problem(model=None, law=PIDType(1.0, 0.1, 0.0), dt=0.25)
    assert model_free.dt == 0.25
    with pytest.raises(ValueRangeError, match="dt is required"):
        _problem(model=None)


def test_no_silent_sample_time_defaults():
    with pytest.raises(ModelError, match="dt"):
        LinearModel([[0.5]], [[1.0]], [[1.0]])
    ltv = LTV.from_lti(np.eye(1), np.eye(1), np.eye(1), None, 5)
    assert ltv.dt is None
    ref = Reference.full(np.ones((5, 1)))
    with pytest.raises(ValueRangeError, match="sample time"):
        PIDType(1.0, 1.0, 0.0).update(np.zeros((5, 1)), np.ones((5, 1)), ref, ltv)
    assert "dt" not in inspect.signature(Problem).parameters or (
        inspect.signature(Problem).parameters["dt"].default is None)


# ------------------------------------------------------------------ one law family
@pytest.mark.parametrize("path", PROBLEM_FILES, ids=lambda f: f.stem)
def test_every_problem_file_takes_its_law_from_the_registry(path):
    mod = load_problem_module(path)
    assert not hasattr(mod, "LAWS") or mod.LAWS is LAWS
    text = path.read_text()
    assert any(name in text for name in ("make_law", "inspection_problem", "px4_problem"))
    p = build_problem(path, trials=1)
    assert p.law.name in LAWS
    with pytest.raises(ValueRangeError, match="law=bogus") as err:
        build_problem(path, law="bogus")
    assert "constrained" in str(err.value) and "noilc" in str(err.value)


def test_registry_names_are_the_laws_names():
    params = dict(Q=1.0, R=1e-2, gamma=0.5, alpha=0.5, kp=0.5, ki=0.1, kd=0.1, dt=0.1)
    for name in law_names():
        law = make_law(name, **params)
        assert law.name == (name if name != "gradient_optimal" else "gradient"), name
    assert make_law("gradient_optimal").beta == "optimal"
    with pytest.raises(ValueRangeError, match="no registered law takes"):
        make_law("noilc", Qq=1.0)
    with pytest.raises(ValueRangeError, match="needs"):
        make_law("ptype")


def test_norm_optimal_laws_share_their_defaults():
    a = inspect.signature(NormOptimal).parameters
    b = inspect.signature(ConstrainedNormOptimal).parameters
    for w in ("Q", "R", "S"):
        assert a[w].default == b[w].default, w


@pytest.mark.parametrize("build", [
    lambda: NormOptimal(R=-1.0),
    lambda: NormOptimal(R=0.0, S=0.0),
    lambda: NormOptimal(Q=[[1.0, 2.0], [2.0, 1.0]]),
    lambda: ConstrainedNormOptimal(R=np.nan),
    lambda: ConstrainedNormOptimal(Q=[-1.0, 1.0]),
    lambda: Gradient(Q=-2.0),
    lambda: NormOptimal(R=np.ones((2, 3))),
], ids=["R<0", "R+S=0", "Q-indefinite", "R-nan", "Q-negative-entry", "gradient-Q<0",
        "R-not-square"])
def test_laws_check_their_weights_when_built(build):
    with pytest.raises((ValueRangeError, ShapeError)):
        build()
