"""Shared fixtures of the test suite.

Tests that take more than a few seconds carry ``@pytest.mark.slow``; ``make test-fast`` runs
the rest (``pytest -m "not slow"``), ``make test`` runs everything.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from ilc_opt.linear_model import LinearModel

REPO_ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="session")
def repo_root() -> Path:
    """The repository's root directory (holds ``docs/``, ``problems/``, ``ilc_opt/``)."""
    return REPO_ROOT


@pytest.fixture
def double_integrator() -> LinearModel:
    """A sampled double integrator (dt = 0.1 s, position output, no feed-through)."""
    return LinearModel([[1.0, 0.1], [0.0, 1.0]], [[0.005], [0.1]], [[1.0, 0.0]], dt=0.1)
