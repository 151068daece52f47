"""A new constraint kind is one class: the kinds below are defined here and nowhere else,
and the QP builder, the constrained law with its safeguards, the introspection of an
update, the metrics and the constraint plots take them through the protocol of
:class:`~ilc_opt.core.constraints.ConstraintGroup` alone."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from ilc_opt.core.constraints import ConstraintGroup, GroupRows, group_violation
from ilc_opt.errors import ConstraintError
from ilc_opt.io.metrics import metric_registry, signal_lookup, trial_metrics
from ilc_opt.laws import make_law
from ilc_opt.plots.constraints import plot_constraints
from ilc_opt.problems.problem import build_problem
from ilc_opt.qp.builder import NormOptimalQP
from ilc_opt.qp.introspect import configuration_warnings

ARM = Path(__file__).resolve().parents[1] / "data" / "two_link_arm.py"


@dataclass(frozen=True)
class SpeedBall(ConstraintGroup):
    """``||(s_a(t), s_b(t))||_2 <= radius``, imposed as the inscribed regular polygon with
    ``facets`` sides: ``(cos th_i, sin th_i) . s_t <= radius cos(pi / facets)``,
    ``th_i = 2 pi i / facets`` (every point meeting the rows is inside the ball). The
    violation is the Euclidean excess ``max(0, max_t ||s_t|| - radius)``."""

    labels: tuple[str, ...] = ()
    radius: float = 1.0
    facets: int = 8
    samples: tuple[int, ...] | None = None

    def rows(self, N: int) -> GroupRows:
        th = 2.0 * np.pi * np.arange(self.facets) / self.facets
        H = np.stack([np.cos(th), np.sin(th)], axis=1)
        return self.make_rows(N, [(lab, 0) for lab in self.labels], H,
                              range(N) if self.samples is None else self.samples,
                              -np.inf, self.radius * np.cos(np.pi / self.facets))

    def row_names(self, k: int) -> tuple[str, ...]:
        return tuple(f"facet {i}" for i in range(k))

    def violation(self, S: np.ndarray, idx: np.ndarray) -> float:
        return float(max(0.0, np.max(np.linalg.norm(S[idx], axis=1)) - self.radius))

    def configuration_warnings(self) -> list[str]:
        if self.radius > 0:
            return []
        return [f"group {self.name!r}: radius 0 holds {', '.join(self.labels)} at 0"]


@dataclass(frozen=True)
class Curvature(ConstraintGroup):
    """``|s(t+1) - 2 s(t) + s(t-1)| <= limit`` per label (terms at offsets -1, 0, 1;
    samples 1..N-2 by default); the default violation (from the rows) is kept."""

    labels: tuple[str, ...] = ()
    limit: float = np.inf

    def rows(self, N: int) -> GroupRows:
        n = len(self.labels)
        terms = [(lab, o) for o in (-1, 0, 1) for lab in self.labels]
        H = np.hstack([np.eye(n), -2.0 * np.eye(n), np.eye(n)])
        return self.make_rows(N, terms, H, range(1, N - 1), -self.limit, self.limit)


RADIUS, FACETS, CURVE = 1.1, 12, 0.06


def _arm_with_new_kinds(trials: int):
    base = build_problem(ARM, trials=trials)
    s = base.settings
    groups = [*base.constraints,
              SpeedBall("joint_speed", labels=("dq1", "dq2"), radius=RADIUS, facets=FACETS,
                        unit="rad/s"),
              Curvature("torque_curvature", labels=("tau1", "tau2"), limit=CURVE,
                        unit="N m/sample^2")]
    law = make_law(s["law"], Q=s["q_weight"], R=s["R"], constraints=groups)
    return dataclasses.replace(base, law=law, constraints=groups)


@pytest.fixture(scope="module")
def arm_new_kinds():
    problem = _arm_with_new_kinds(6)
    return problem, problem.run()


def test_the_rows_of_a_new_kind_are_its_own():
    ball = SpeedBall("b", labels=("a", "b"), radius=2.0, facets=4, samples=(0, 2))
    gr = ball.rows(3)
    assert gr.terms == (("a", 0), ("b", 0)) and gr.k == 4 and gr.samples.tolist() == [0, 2]
    assert np.all(np.isneginf(gr.lower)) and np.allclose(gr.upper, np.sqrt(2.0))
    sig = {"a": np.array([1.0, 0.0, 3.0]), "b": np.array([0.0, 0.0, 4.0])}
    rows, lo, hi = ball.row_values(sig.__getitem__, 3)
    assert np.allclose(rows[1], [3.0, 4.0, -3.0, -4.0])
    assert group_violation(ball, sig.__getitem__, 3) == pytest.approx(3.0)  # |(3, 4)| - 2
    assert not ball.is_target(3)
    curve = Curvature("c", labels=("a",), limit=0.5)
    # the default violation comes from the rows: |3 - 0 + 1| - 0.5 at the middle sample
    assert group_violation(curve, sig.__getitem__, 3) == pytest.approx(3.5)
    with pytest.raises(ConstraintError, match="'c'.*samples must lie in 1..1"):
        dataclasses.replace(curve).make_rows(3, [("a", -1), ("a", 1)], [[1.0, 1.0]],
                                             (0,), 0.0, 1.0)
    assert configuration_warnings([ball, dataclasses.replace(ball, radius=0.0)]) == [
        "group 'b': radius 0 holds a, b at 0"]


def test_the_builder_assembles_a_new_kind_with_a_negative_offset():
    from ilc_opt import LinearModel

    ltv = LinearModel([[1.0, 0.1], [0.0, 1.0]], [[0.005], [0.1]], [[1.0, 0.0]],
                      dt=0.1).ltv(12)
    g = Curvature("c", labels=("u0",), limit=0.1)
    qp = NormOptimalQP(ltv, [g])
    # N nx dynamics rows, then one row per sample 1..N-2 on du_{t-1}, du_t, du_{t+1}
    rows = qp.A.tocsr()[12 * 2:]
    assert rows.shape[0] == 10
    assert all(set(rows[i].indices) == {qp.du_index(t) for t in (i, i + 1, i + 2)}
               for i in range(10))


def test_a_constrained_law_holds_a_new_kind_on_the_plant(arm_new_kinds):
    problem, history = arm_new_kinds
    # the speed ball binds: without it the arm swings faster than the radius
    free = build_problem(ARM, trials=6).run()
    speed = [np.hypot(*(signal_lookup(problem, r)(lab) for lab in ("dq1", "dq2"))).max()
             for r in free.records]
    assert max(speed) > RADIUS + 0.1
    for rec in history.records:
        values = signal_lookup(problem, rec)
        # measured on the plant (the heavier second mass), not only predicted
        dq = np.stack([values("dq1"), values("dq2")], axis=1)
        assert np.linalg.norm(dq, axis=1).max() <= RADIUS, rec.trial
        assert np.abs(np.diff(rec.u, 2, axis=0)).max() <= CURVE + 1e-9, rec.trial
        row = trial_metrics(problem, rec)
        assert row["violation_joint_speed"] == 0.0
        assert row["violation_torque_curvature"] == pytest.approx(0.0, abs=1e-9)
    # the learning still works within the limits, and the ball's rows are active
    assert history.error_norms[-1] < 0.5 * history.error_norms[0]
    act = [rec.update.introspection.groups["joint_speed"].n_active for rec in history.records]
    assert max(act) > 0


def test_introspection_metrics_and_plots_list_a_new_kind(arm_new_kinds, tmp_path):
    problem, history = arm_new_kinds
    intro = problem.law.resolve().introspection
    g = intro.groups["joint_speed"]
    assert g.unit == "rad/s" and g.rows.shape == (problem.reference.N, FACETS)
    assert np.all(g.rows <= g.upper + 1e-6)
    assert intro.groups["torque_curvature"].samples.tolist() == list(
        range(1, problem.reference.N - 1))
    names = set(metric_registry(problem))
    assert {"violation_joint_speed", "violation_torque_curvature",
            "active_joint_speed", "backoff_joint_speed"} <= names
    fig = plot_constraints(history, problem.constraints,
                           lambda rec: signal_lookup(problem, rec), problem.dt,
                           input_labels=problem.model.input_labels,
                           path=tmp_path / "constraints.png")
    titles = [ax.get_title() for ax in fig.axes if ax.get_visible()]
    assert any(t.startswith("joint_speed") for t in titles)
    assert any(t.startswith("torque_curvature") for t in titles)
    ax = next(a for a in fig.axes if a.get_title().startswith("joint_speed"))
    legend = [t.get_text() for t in ax.get_legend().get_texts()]
    assert legend[:2] == ["facet 0", "facet 1"]
    assert (tmp_path / "constraints.png").is_file()


def test_a_kind_without_rows_is_refused_by_name():
    from ilc_opt import LinearModel

    @dataclass(frozen=True)
    class NoRows(ConstraintGroup):
        labels: tuple[str, ...] = ("u0",)

    @dataclass(frozen=True)
    class BadRows(NoRows):
        def rows(self, N: int) -> GroupRows:
            return "rows"  # type: ignore[return-value]

    ltv = LinearModel([[1.0]], [[1.0]], [[1.0]], dt=1.0).ltv(5)
    with pytest.raises(ConstraintError, match="'none'.*does not define its rows"):
        NormOptimalQP(ltv, [NoRows("none")])
    with pytest.raises(ConstraintError, match="'bad'.*not GroupRows"):
        NormOptimalQP(ltv, [BadRows("bad")])
