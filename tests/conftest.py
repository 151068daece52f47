"""Shared fixtures of the test suite.

Tests that take more than a few seconds carry ``@pytest.mark.slow``; ``make test-fast`` runs
the rest (``pytest -m "not slow"``), ``make test`` runs everything.
"""

from __future__ import annotations

import importlib.util
import sys
from collections.abc import Callable, Iterator
from pathlib import Path
from types import ModuleType

import pytest

from ilc_opt.core.linear_model import LinearModel

REPO_ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="session")
def repo_root() -> Path:
    """The repository's root directory (holds ``docs/``, ``problems/``, ``ilc_opt/``)."""
    return REPO_ROOT


@pytest.fixture(scope="session")
def example() -> Iterator[Callable[[str], ModuleType]]:
    """Import the example script ``docs/examples/<name>.py`` as a module: ``example(name)``.
    Each is registered in ``sys.modules`` (dataclasses resolve their module by name) until
    the session ends."""
    loaded: list[str] = []

    def load(name: str) -> ModuleType:
        path = REPO_ROOT / "docs" / "examples" / f"{name}.py"
        spec = importlib.util.spec_from_file_location(f"ilc_opt_docs_example_{name}", path)
        assert spec is not None and spec.loader is not None
        module = importlib.util.module_from_spec(spec)
        sys.modules[spec.name] = module
        loaded.append(spec.name)
        spec.loader.exec_module(module)
        return module

    try:
        yield load
    finally:
        for name in loaded:
            sys.modules.pop(name, None)


@pytest.fixture(scope="session")
def default_study_run(tmp_path_factory) -> Path:
    """Three trials of the default study (``problems/opl_inspection.py``, the inspection
    flight) on its 0.04 s grid, run once by ``ilc-opt run --quiet`` for the tests that read
    a real results directory: they read it, never write into it."""
    from ilc_opt.commands.cli import main

    out = tmp_path_factory.mktemp("default_study") / "opl_inspection"
    assert main(["run", str(REPO_ROOT / "problems" / "opl_inspection.py"), "--trials", "3",
                 "--set", "dt=0.04", "--out", str(out), "--quiet"]) == 0
    return out


@pytest.fixture
def double_integrator() -> LinearModel:
    """A sampled double integrator (dt = 0.1 s, position output, no feed-through)."""
    return LinearModel([[1.0, 0.1], [0.0, 1.0]], [[0.005], [0.1]], [[1.0, 0.0]], dt=0.1)


@pytest.fixture
def cli(capsys):
    """Run ``ilc-opt ARGS`` in-process: (exit code, stdout, stderr)."""
    from ilc_opt.commands.cli import main

    def run(*args: object) -> tuple[int, str, str]:
        try:
            rc = main([str(a) for a in args])
        except SystemExit as exc:  # argparse errors
            rc = int(exc.code or 0)
        out, err = capsys.readouterr()
        return rc, out, err

    return run


@pytest.fixture(scope="session")
def run_sitl() -> Path:
    """PX4 SITL's ``run-sitl`` (``ILC_OPT_PX4_SITL``, which ``.ci/run`` sets, or the
    ``PATH``); the test is skipped, saying why, where PX4 SITL or pymavlink is not
    installed."""
    pytest.importorskip("pymavlink", reason="flying PX4 needs pymavlink (the px4 extra)")
    pytest.importorskip("pyulog", reason="reading PX4's flight logs needs pyulog")
    from ilc_opt.domains.quadrotor.px4.sitl import SitlError, find_run_sitl

    try:
        return find_run_sitl()
    except SitlError as exc:
        pytest.skip(f"PX4 SITL not found: {exc}")
