"""Shared fixtures of the test suite.

Tests that take more than a few seconds carry ``@pytest.mark.slow``; ``make test-fast`` runs
the rest (``pytest -m "not slow"``), ``make test`` runs everything.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from ilc_opt.linear_model import LinearModel
from ilc_opt.ltv import LTV

REPO_ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="session")
def repo_root() -> Path:
    """The repository's root directory (holds ``docs/``, ``problems/``, ``ilc_opt/``)."""
    return REPO_ROOT


@pytest.fixture
def double_integrator() -> LinearModel:
    """A sampled double integrator (dt = 0.1 s, position output, no feed-through)."""
    return LinearModel([[1.0, 0.1], [0.0, 1.0]], [[0.005], [0.1]], [[1.0, 0.0]], dt=0.1)


@pytest.fixture
def random_ltv() -> LTV:
    """A random LTV system, N = 30, nx = 3, nu = ny = 2, with feed-through D."""
    return LTV.random(30, 3, 2, 2, with_d=True, seed=0)


@pytest.fixture
def rng() -> np.random.Generator:
    """A seeded random generator, fresh for every test."""
    return np.random.default_rng(1234)
