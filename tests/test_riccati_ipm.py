"""The compiled Riccati interior point (``riccati_ipm``): its own failure modes, its
specialised library against the generic one, and the switch that turns compiling off.
Its agreement with Riccati NOILC, HPIPM, Clarabel and PIQP is in ``test_stage_ipm.py``."""

from __future__ import annotations

import numpy as np
import pytest
from test_qp import _random_constrained

from ilc_opt.qp import NormOptimalQP, QPSolver
from ilc_opt.qp.backends import RiccatiIpmBackend
from ilc_opt.qp.ocp_layout import OcpLayout
from ilc_opt.qp.riccati_ipm import RiccatiIpm, common_stage, ripm_available
from ilc_opt.qp.solvers import choose_solvers

pytestmark = pytest.mark.skipif(not ripm_available(), reason="no C compiler")

TOLS = {"tol_stat": 1e-10, "tol_eq": 1e-10, "tol_ineq": 1e-10, "tol_comp": 1e-14}


def _qp(seed=0):
    ltv, mask, Q, R, S, e, u, groups = _random_constrained(seed)
    qp = NormOptimalQP(ltv, groups, mask.any(axis=1))
    qp.fill(ltv, e, u, Q, R, S)
    return qp


def _solve_buffers(qp, specialise):
    layout = OcpLayout(qp)
    ocp = layout.new_ocp()
    layout.fill(ocp, qp)
    code, it, info = RiccatiIpm(ocp, specialise=specialise).solve(**TOLS)
    return code, it, layout.extract(ocp, qp)


@pytest.mark.parametrize("seed", [0, 1])
def test_specialised_library_equals_the_generic_one(seed):
    """The stage kernels compiled for fixed (nx, nu) take the same steps as the run-time
    sized ones: same iterations, the same cost to 1e-12 and the same solution to the
    accuracy the QP's conditioning allows (only the rounding order differs)."""
    qp = _qp(seed)
    c1, it1, (z1, y1) = _solve_buffers(qp, True)
    c2, it2, (z2, y2) = _solve_buffers(qp, False)
    assert c1 == c2 == 0 and it1 == it2
    J1, J2 = qp.objective(z1), qp.objective(z2)
    assert abs(J1 - J2) <= 1e-12 * max(1.0, abs(J2))
    assert np.linalg.norm(z1 - z2) <= 1e-5 * np.linalg.norm(z2)


def test_common_stage_is_the_most_frequent_size():
    nx = np.array([0, 12, 12, 16, 16, 16, 12])
    nu = np.array([4, 4, 4, 4, 4, 4, 0])
    assert common_stage(nx, nu) == (16, 4)
    assert common_stage(np.array([0, 3]), np.array([2, 0])) == (0, 0)


def test_a_non_convex_input_block_fails_with_its_stage_and_falls_back():
    """A large negative input weight at one sample: the factorisation reports the stage, the
    chain records that status and PIQP (which checks convexity itself) is asked next."""
    qp = _qp(0)
    k = qp.N // 2
    layout = OcpLayout(qp)
    ocp = layout.new_ocp()
    layout.fill(ocp, qp)
    ocp.R[ocp.off["R"][k]] = -1e6
    code, _, info = RiccatiIpm(ocp).solve(**TOLS)
    assert code == 4 and info["stage"] == k
    # through the backend and the solver chain, on a QP whose P says the same
    bad = _qp(0)
    col = k * bad.n_stage  # du_k[0]
    j = bad.P.indptr[col + 1] - 1
    assert bad.P.indices[j] == col
    bad.P.data[j] = -1e6
    res = QPSolver(RiccatiIpmBackend(), fallback=["piqp"]).solve(bad)
    first = res.record.attempts[0]
    assert first["solver"] == "riccati_ipm" and first["status"] == "factorisation_failed"


def test_compiling_switched_off_leaves_auto_at_hpipm(monkeypatch):
    qp = _qp(0)
    assert choose_solvers(qp)[0] == "riccati_ipm"
    monkeypatch.setenv("ILC_OPT_CODEGEN", "0")
    assert not ripm_available()
    assert "riccati_ipm" not in choose_solvers(qp)
    with pytest.raises(Exception, match="C compiler"):
        QPSolver("riccati_ipm")
