"""The first ``resolve()`` after ``set_constraint`` that needs a solver variant says so
(issue 28, friction): the flexible joint's torque bound tightened to 0.26 N m makes the
re-solve compile the riccati_ipm QP solver for another stage size (about 5 s); one
:class:`~ilc_opt.errors.CompileNote` names it, the next re-solve compiles nothing.

Run in a fresh interpreter: the first update loads its libraries from the user's cache
(compiling them there if needed), then the cache moves to an empty directory, so the
variant the re-solve needs is compiled and announced whatever was compiled before."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from ilc_opt import _codegen

REPO = Path(__file__).resolve().parents[2]

SCRIPT = """
import json, os, sys, warnings
import numpy as np
from ilc_opt.errors import CompileNote
from ilc_opt.learning.learn import learn_step
from ilc_opt.problems.problem import build_problem

p = build_problem(sys.argv[1])
u0 = np.zeros((p.reference.N, p.model.nu))
learn_step(p.law, p.reference, u0, p.plant.run(u0, 0), model=p.model, x0=p.x0,
           model_exog=p.model_exog)
os.environ["ILC_OPT_CACHE"] = sys.argv[2]
g = p.law.constraints[0]
p.law.set_constraint(g.name, lower=0.2 * g.lower, upper=0.2 * g.upper)
notes = []
for _ in range(2):
    with warnings.catch_warnings(record=True) as w:
        warnings.simplefilter("always")
        p.law.resolve()
    notes.append([str(x.message) for x in w if issubclass(x.category, CompileNote)])
print(json.dumps(notes))
"""


@pytest.mark.slow
@pytest.mark.skipif(_codegen._compiler() is None, reason="no C compiler")
def test_the_first_resolve_that_compiles_a_solver_variant_announces_it_once(tmp_path):
    proc = subprocess.run(
        [sys.executable, "-c", SCRIPT, str(REPO / "tests" / "data" / "flexible_joint.py"),
         str(tmp_path)], capture_output=True, text=True, timeout=600, cwd=REPO)
    assert proc.returncode == 0, proc.stderr
    first, second = json.loads(proc.stdout.strip().splitlines()[-1])
    assert len(first) == 1 and second == [], (first, second)
    assert first[0].startswith("compiling the riccati_ipm QP solver for stages of ")
    assert f"once per machine: the library is kept in {tmp_path})" in first[0]
