"""Compiled model functions: the generated C gives the interpreter's numbers, is cached
on disk by expression hash, and the setting turns it off."""

from __future__ import annotations

import numpy as np
import pytest

from ilc_opt import _codegen
from ilc_opt.core.feedback import closed_loop, lqr_hover
from ilc_opt.domains.quadrotor import quadrotor

pytestmark = pytest.mark.skipif(_codegen._compiler() is None, reason="no C compiler")


def _model():
    quad = quadrotor(dt=0.02)
    x0 = quad.hover_state([0.0, 0.0, -1.0])
    fb = lqr_hover(quad, x0, quad.hover_input(), Q=[10, 10, 1, 5, 5, 5, 1, 1, 1, 2, 2, 2],
                   R=[1, 50, 50, 50])
    return closed_loop(quad, fb), x0, quad


def test_compiled_simulate_and_linearize_equal_the_interpreter(tmp_path, monkeypatch):
    monkeypatch.setenv("ILC_OPT_CACHE", str(tmp_path))
    cl, x0, quad = _model()
    N = 300
    exog = {f"ref_{lab}": np.full(N, x0[i]) for i, lab in enumerate(quad.state_labels)}
    U = 0.3 * np.sin(np.linspace(0, 6, N))[:, None] * np.ones((1, cl.nu))
    cl.codegen = False
    tr0 = cl.simulate(x0, U, w=exog)
    lin0 = cl.linearize(tr0)
    cl.codegen = True
    tr1 = cl.simulate(x0, U, w=exog)
    lin1 = cl.linearize(tr1)
    # the whole trial (the loop over the samples included) is compiled
    assert cl._fn[f"simulate_{N}"].class_name() == "External"
    lin_keys = [k for k in cl._fn if k.startswith("linearize_")]
    assert len(lin_keys) == 1 and cl._fn[lin_keys[0]].class_name() == "External"
    libs = sorted(p.name for p in tmp_path.glob("*.so"))
    assert len(libs) == 2
    np.testing.assert_allclose(tr1.x, tr0.x, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(tr1.y, tr0.y, rtol=1e-12, atol=1e-12)
    for a, b in ((lin1.A, lin0.A), (lin1.B, lin0.B), (lin1.C, lin0.C), (lin1.D, lin0.D)):
        np.testing.assert_allclose(a, b, rtol=1e-11, atol=1e-12)
    # a second model with the same expressions reuses the cached libraries
    cl2, _, _ = _model()
    cl2.codegen = True
    cl2.simulate(x0, U, w=exog)
    assert sorted(p.name for p in tmp_path.glob("*.so")) == libs
    assert cl2._fn[f"simulate_{N}"].class_name() == "External"


def test_setting_and_missing_compiler_fall_back_to_the_interpreter(tmp_path, monkeypatch):
    monkeypatch.setenv("ILC_OPT_CACHE", str(tmp_path))
    monkeypatch.setenv("ILC_OPT_CODEGEN", "0")
    assert not _codegen.use_codegen(10**6)
    monkeypatch.setenv("ILC_OPT_CODEGEN", "auto")
    assert _codegen.use_codegen(_codegen.AUTO_MIN_N) and not _codegen.use_codegen(10)
    assert _codegen.use_codegen(10, setting=True)
    monkeypatch.setenv("CC", str(tmp_path / "no-such-compiler"))
    cl, x0, _ = _model()
    f = cl.step_function()
    assert _codegen.compiled(f) is f
    assert not list(tmp_path.glob("*.so"))


def test_riccati_kernel_is_built_once_and_falls_back_without_a_compiler(tmp_path, monkeypatch):
    from ilc_opt import LTV
    from ilc_opt.laws import noilc_riccati
    from ilc_opt.laws._riccati_c import kernel

    monkeypatch.setenv("ILC_OPT_CACHE", str(tmp_path))
    ltv = LTV.random(N=30, nx=4, nu=2, ny=2, seed=4)
    rng = np.random.default_rng(2)
    e, u = rng.standard_normal((30, 2)), np.zeros((30, 2))
    Q = np.broadcast_to(np.eye(2), (30, 2, 2))
    R = 0.1 * Q
    assert kernel(4, 2, 2) is not None
    libs = sorted(p.name for p in tmp_path.glob("*.so"))
    assert len(libs) == 1
    du_c = noilc_riccati(ltv, e, u, Q, R, compiled=True)  # the library for its sizes
    assert kernel(4, 2, 2) is not None
    assert sorted(p.name for p in tmp_path.glob("*.so")) == libs
    # another size: a library of its own; the generic one gives the same update
    assert kernel() is not None and len(list(tmp_path.glob("*.so"))) == 2
    from ilc_opt.laws._riccati_c import riccati_c

    du_g, bad = riccati_c(kernel(), ltv.A, ltv.B, ltv.C, ltv.D, Q, R, None, e, u)
    assert bad == -1
    np.testing.assert_allclose(du_g, du_c, rtol=1e-12, atol=1e-14)
    monkeypatch.setenv("CC", str(tmp_path / "no-such-compiler"))
    monkeypatch.setenv("ILC_OPT_CACHE", str(tmp_path / "empty"))
    assert kernel() is None
    du_n = noilc_riccati(ltv, e, u, Q, R, compiled=True)  # the NumPy sweep runs instead
    np.testing.assert_allclose(du_c, du_n, rtol=1e-12, atol=1e-14)


def test_a_compile_is_announced_once_and_a_cached_library_is_not(tmp_path, monkeypatch):
    import warnings

    from ilc_opt.errors import CompileNote

    monkeypatch.setenv("ILC_OPT_CACHE", str(tmp_path))
    source = "int ilc_probe(void) { return 7; }\n"
    with pytest.warns(CompileNote) as notes:
        assert _codegen.shared_library("ilc_probe", source, what="a probe") is not None
    assert [str(n.message) for n in notes] == [
        f"compiling a probe with {_codegen._compiler()} (a few seconds, once per machine: "
        f"the library is kept in {tmp_path})"]
    with warnings.catch_warnings(record=True) as again:
        warnings.simplefilter("always")
        assert _codegen.shared_library("ilc_probe", source, what="a probe") is not None
    assert again == []  # found in the cache: loaded without a word
