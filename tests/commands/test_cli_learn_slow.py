"""``ilc-opt run PROBLEM --set learn_slow=...`` (issue 27 item 3): a timed task learned
slow, then faster, from the command line.

The timed move of ``tests/data/timed_move.py`` (a 2 N force limit only its plant knows,
feasible on the plant from ``time_scale = sqrt(2) = 1.414``): from 1.6 by the factor 0.9
the stages are 1.6 and 1.44, within the plant's limit, and 1.296, clipped; each is a results
directory of its own, the progress lines name their scale and ``summary.json`` records the
stages and the fastest scale flown within the limits. ``learn_slow=on`` starts at the
scale at which the model meets the law's 3 N and the plant's declared 2 N clip (1.416),
flies it within the limits and the next one (1.274) clipped: 1.416 is the fastest. A
problem without a ``time_scale`` and bad values are refused in one line.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

DATA = Path(__file__).resolve().parents[1] / "data"
MOVE = str(DATA / "timed_move.py")


@pytest.mark.slow
def test_learn_slow_flies_each_scale_into_its_directory_and_records_the_stages(cli, tmp_path):
    out = tmp_path / "run"
    rc, stdout, _ = cli("run", MOVE, "--set", "learn_slow=1.6", "--out", out, "--no-plots")
    assert rc == 0, stdout
    summary = json.loads((out / "summary.json").read_text())
    slow = summary["learn_slow"]
    assert [round(st["time_scale"], 4) for st in slow["stages"]] == [1.6, 1.44, 1.296]
    assert [st["within_limits"] for st in slow["stages"]] == [True, True, False]
    assert [st["trials"] for st in slow["stages"]] == [3, 3, 3]
    assert slow["fastest"] == pytest.approx(1.44) and slow["requested"] == 1.0
    assert summary["status"] == "completed" and "1.44 is the fastest" in summary["message"]
    assert summary["settings"]["learn_slow"] == "1.6"
    for scale, n in (("1.6", 160), ("1.44", 144), ("1.296", 130)):  # N = 2 s x scale / dt
        stage = json.loads((out / f"time_scale_{scale}" / "summary.json").read_text())
        assert stage["settings"]["time_scale"] == pytest.approx(float(scale))
        assert len(stage["trials"]) == 3
        assert sum(f"time_scale {scale}  trial" in line for line in stdout.splitlines()) == 3
        assert (out / f"time_scale_{scale}" / "trial_002.npz").is_file()
        # the carried input is time-warped onto the stage's own horizon
        with np.load(out / f"time_scale_{scale}" / "trial_000.npz") as f:
            assert f["u"].shape == (n, 1)
    assert "learn_slow: time_scale 1.6, 1.44, 1.296 flown" in stdout


def test_learn_slow_on_starts_where_the_model_meets_its_limits(cli, tmp_path):
    out = tmp_path / "on"
    rc, stdout, _ = cli("run", MOVE, "--set", "learn_slow=on", "--set", "learn_slow_trials=3",
                        "--out", out, "--no-plots", "--quiet")
    summary = json.loads((out / "summary.json").read_text())
    stages = summary["learn_slow"]["stages"]
    assert rc == 0 and len(stages) == 2 and stages[0]["trials"] == 3
    # the plant's 2 N clip counted: sqrt(2) to the bisection's 0.01, flown within it
    assert stages[0]["time_scale"] == pytest.approx(np.sqrt(2.0), abs=0.01)
    assert [st["within_limits"] for st in stages] == [True, False]
    assert summary["learn_slow"]["fastest"] == pytest.approx(stages[0]["time_scale"])
    assert "1.416 is the fastest within the limits" in summary["message"]


@pytest.mark.parametrize("args, message", [
    (("--set", "learn_slow=fast"), "learn_slow=fast: expected on, off or the time_scale"),
    (("--set", "learn_slow=0.5"), "the start must be a time_scale >= the requested 1"),
    (("--set", "learn_slow=1.5", "--set", "learn_slow_trials=0"),
     "learn_slow_trials=0: expected an integer >= 1"),
    (("--set", "learn_slow=1.5", "--resume"), "--resume is not supported"),
])
def test_bad_learn_slow_values_are_refused_in_one_line(cli, tmp_path, args, message):
    rc, _, err = cli("run", MOVE, *args, "--out", tmp_path / "bad", "--no-plots", "--quiet")
    assert rc == 2 and message in err and len(err.strip().splitlines()) == 1


def test_a_problem_without_a_time_scale_cannot_learn_slow(cli, tmp_path):
    rc, _, err = cli("run", DATA / "two_link_arm.py", "--set", "learn_slow=on", "--out",
                     tmp_path / "arm", "--no-plots", "--quiet")
    assert rc == 2 and "has no time_scale setting (it is no timed task)" in err
