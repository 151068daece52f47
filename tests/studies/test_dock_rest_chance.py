"""The dock-at-rest study with a stated violation probability (issue 27 item 4).

``--set dock_rest_p=0.01`` on ``problems/binding_dock_rest.py``: the learner estimates the
non-repeating std of the rest rows as the plant has it (replays of the converged input
with new gust and noise seeds, on the true states: the innovations' std is
``sqrt(2 / (2 - beta))`` times the replays'), says that the 20 mm/s band is too narrow
for the noise to promise 1 % (the margin ``t_{0.99, dof}`` times that std exceeds the cap
of half the half-width, the cap the learned margin is held at too, so the flights are those
of the default study until a flight leaves the band by less than the margin: the
safeguards count that as met, the default's hard group does not), and counts the
violated trials beside the stated probability.
With 4000 replays per seed (``scripts/chance_dock_rest.py``) the converged input left the
band in 2.7 %, 3.7 % and 5.4 % of them (seeds 0-2), and with every rest row's repeating
part at the band's centre, the least any input can reach, in 1.7 %, 1.5 % and 1.6 %: 1 %
per trial is below this band's noise floor.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from ilc_opt.core.safety import ChanceRate
from ilc_opt.problems.problem import build_problem

PROBLEM = Path(__file__).resolve().parents[2] / "problems" / "binding_dock_rest.py"
GROUP = "recharge:charger_rest"
REPLAYS = 200


@pytest.mark.slow
def test_dock_rest_with_a_stated_probability_measures_the_noise_and_its_rate():
    problem = build_problem(PROBLEM, dock_rest_p=0.01)
    hist = problem.run()
    assert hist.status == "completed", hist.message
    last = hist.records[-1]
    rate = last.safety.chance[GROUP]
    assert rate.p == 0.01 and rate.trials == len(hist) - 2  # from trial 2 on
    assert last.row()["chance"][GROUP]["violated"] == rate.violated
    warned = [w for r in hist.records for w in r.update.warnings]
    assert any(w.startswith(f"group {GROUP!r}: its stated probability 0.01 needs a back-off")
               and "too narrow for the noise" in w for w in warned)
    # the cap binds for the chance margin as for the learned one: the default study's
    # trials, up to the first flight that leaves the band; within the chance group's noise
    # band that counts as met (the default's hard group counts it and shrinks the region)
    default = build_problem(PROBLEM).run()
    first = next(r.trial for r in hist.records[1:] if r.safety.measured_violation[GROUP] > 0)
    np.testing.assert_array_equal(hist.error_norms[:first + 1],
                                  default.error_norms[:first + 1])
    assert hist[first].safety.limit_violation[GROUP] == 0.0
    assert default[first].safety.limit_violation[GROUP] > 0.0
    assert (hist[first].safety.radius_action, default[first].safety.radius_action) == (
        "grow", "shrink")

    # replays of the converged input, new gust and noise seeds, on the true states
    group = next(g for g in problem.constraints if g.name == GROUP)
    cols = [problem.model.state_labels.index(lab) for lab in group.labels]
    samples = np.asarray(group.samples)
    rows = np.array([problem.plant.run(last.u_next, 100_000 + j).x[samples][:, cols]
                     @ group.H.T for j in range(REPLAYS)])
    noise = (rows - rows.mean(axis=0)).std(axis=0).mean(axis=0)  # per row, over samples
    innovation = np.sqrt(2.0 / (2.0 - problem.trial_gain)) * noise
    for lab in ("dx", "dy", "dz"):
        k = group.labels.index(lab)
        assert last.safety.noise_std[GROUP][k] == pytest.approx(innovation[k], rel=0.3), lab
    half = 0.5 * (group.upper - group.lower)
    left = np.abs(rows - 0.5 * (group.upper + group.lower)) > half + 1e-12
    replayed = ChanceRate(0.01, int(left.any(axis=(1, 2)).sum()), REPLAYS)
    print(f"replayed: {replayed.violated}/{REPLAYS} trials left the band "
          f"({replayed.rate:.1%}; 95 % interval of 1 %: {replayed.interval()})")
