"""Test problem for the sweep tests: problems/user_lti.py plus a delay and a failure switch."""

from __future__ import annotations

import time
from pathlib import Path

from ilc_opt.problems.problem import apply_settings, load_problem_module

_LTI = load_problem_module(Path(__file__).resolve().parents[1] / "problems" / "user_lti.py")

DEFAULTS = {**_LTI.DEFAULTS, "delay": 0.0, "explode": 0}


def build(**overrides):
    s = apply_settings(DEFAULTS, overrides)
    if s["explode"]:
        raise RuntimeError(f"boom: explode={s['explode']} requested")
    time.sleep(s["delay"])  # a slower variant, so a sweep can be killed half-way
    rest = {k: v for k, v in s.items() if k not in ("delay", "explode")}
    return _LTI.build(**rest)
