"""The memory a run needs, estimated before the first trial (case 10 of the hardening
issue: a run that cannot fit in memory is refused before the plant is called)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from cli_cases import LTI

from ilc_opt.errors import ValueRangeError
from ilc_opt.problems.problem import build_problem, check_problem


def test_case10_api_refuses_before_the_first_trial():
    """N = 50 000 with a dense (lifted) law: 8 (N^2 + 2 N^2) bytes = 60 GB; refused before
    the plant is ever called."""
    from ilc_opt import LinearModel, Problem, Reference
    from ilc_opt.laws import LiftedNormOptimal

    N = 50_000
    model = LinearModel(np.array([[0.9]]), np.array([[0.1]]), np.array([[1.0]]),
                        np.array([[0.0]]), dt=0.01, state_labels=("x",), input_labels=("u",),
                        output_labels=("y",))
    calls = []
    problem = Problem(name="big", model=model, plant=lambda u: calls.append(1) or u,
                      reference=Reference.full(np.ones((N, 1)), ("y",)),
                      law=LiftedNormOptimal(Q=1.0, R=1e-3), trials=2, x0=np.zeros(1))
    with pytest.raises(ValueRangeError, match=r"problem 'big' \(N = 50000.*needs about "
                                              r"\d+\.\d GB of memory, the machine has"):
        problem.run()
    assert calls == []


def test_memory_estimate_covers_the_arrays_of_a_run():
    """The estimate is at least the bytes of a real trial's LTV and kept records, and
    within a small factor of them (it is a working-set model, not a bound)."""
    from ilc_opt.core.sizing import available_memory, estimate_run_memory
    from ilc_opt.learning.learn import linearize_trial

    problem = build_problem(LTI, T=2.0)
    history = problem.run(2)
    rec = history[-1]
    ltv = linearize_trial(problem.model, rec.u, problem.plant.run(rec.u, 1), problem.x0, None)
    held = sum(getattr(ltv, k).nbytes for k in "ABCD") + sum(
        getattr(r, k).nbytes for r in history.records for k in ("u", "u_next", "y", "e", "x"))
    m = problem.model
    est = estimate_run_memory(problem.reference.N, m.nx, m.nu, m.ny, 0, 2)
    assert held <= est <= 20 * held
    meminfo = dict(line.split(":", 1) for line in Path("/proc/meminfo").read_text().splitlines())
    assert 0 < available_memory() <= int(meminfo["MemTotal"].split()[0]) * 1024
    check_problem(problem, 2)  # a small problem passes
