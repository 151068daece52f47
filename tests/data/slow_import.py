"""A small problem whose own code is slow: ``build()`` sleeps ``--set sleep=SECONDS``.

The mass-spring-damper of ``problems/user_lti.py`` (one second, ten samples a second); the
sleep stands for a problem file that computes a large task or reads data before it
returns.
"""

from __future__ import annotations

import time
from pathlib import Path

from ilc_opt.problems.problem import apply_settings, load_problem_module

_LTI = load_problem_module(Path(__file__).resolve().parents[2] / "problems" / "user_lti.py")

DEFAULTS = {**_LTI.DEFAULTS, "T": 1.0, "dt": 0.1, "sleep": 0.0}


def build(**overrides):
    s = apply_settings(DEFAULTS, overrides)
    time.sleep(s.pop("sleep"))
    return _LTI.build(**s)
