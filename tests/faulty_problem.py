"""Test problem for the hardening tests: problems/user_lti.py whose plant fails on purpose.

``--set fail=RuntimeError --set fail_at=2`` makes trial 2 raise that exception type inside
the plant (``IlcError``, ``KeyboardInterrupt`` and the built-in types by name);
``fail=swallowed_sigint`` sends the process a SIGINT on that trial and swallows the
KeyboardInterrupt, as a library's ``__del__`` or an ``except BaseException`` would.
"""

from __future__ import annotations

import builtins
import os
import signal
import time
from pathlib import Path

from ilc_opt.errors import IlcError
from ilc_opt.problems.problem import apply_settings, load_problem_module

_LTI = load_problem_module(Path(__file__).resolve().parents[1] / "problems" / "user_lti.py")

DEFAULTS = {**_LTI.DEFAULTS, "fail": "none", "fail_at": 0}


class FaultyPlant:
    """The problem's plant, raising ``error`` on trial ``at``."""

    def __init__(self, plant, error: str, at: int) -> None:
        self.plant, self.error, self.at = plant, error, at

    def run(self, u, trial):
        if trial == self.at and self.error == "swallowed_sigint":
            try:
                os.kill(os.getpid(), signal.SIGINT)
                time.sleep(0.5)  # the handler runs here
            except KeyboardInterrupt:
                pass
        elif trial == self.at and self.error != "none":
            kind = IlcError if self.error == "IlcError" else getattr(builtins, self.error)
            raise kind(f"rotor 3 lost on trial {trial}")
        return self.plant.run(u, trial)


def build(**overrides):
    s = apply_settings(DEFAULTS, overrides)
    problem = _LTI.build(**{k: v for k, v in s.items() if k not in ("fail", "fail_at")})
    problem.plant = FaultyPlant(problem.plant, s["fail"], s["fail_at"])
    problem.name, problem.settings = "faulty", s
    return problem
