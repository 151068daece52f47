"""The sentence a persistent violation ends with: a slower task only where the model says
slowing down helps."""

from __future__ import annotations

from ilc_opt.problems.feasibility import time_scale_note


def test_the_note_asks_for_a_slower_task_only_where_the_model_meets_the_limits_slower():
    slower = time_scale_note(["rotor_limits"], 1.6, stop=4.0, start=1.0)
    assert "time_scale >= 1.6" in slower and "--set time_scale" in slower
    # the model meets the limits at the speed flown: the plant's scatter breaks them
    here = time_scale_note(["cable:span_1"], 1.0, stop=4.0, start=1.0)
    assert "time_scale >=" not in here and "not a slower task" in here
    assert "does not predict" in here and "'cable:span_1'" in here
    never = time_scale_note(["rotor_limits"], None, stop=4.0, start=1.0)
    assert "not met even at time_scale 4" in never
