"""The ``Examples`` sections of the package's docstrings, run as doctests (one test per
module that has any)."""

from __future__ import annotations

import doctest
import importlib
import pkgutil

import pytest

import ilc_opt


def _modules_with_examples() -> list[str]:
    names = []
    for info in pkgutil.walk_packages(ilc_opt.__path__, prefix="ilc_opt."):
        module = importlib.import_module(info.name)
        if any(t.examples for t in doctest.DocTestFinder().find(module)):
            names.append(info.name)
    return names


MODULES = _modules_with_examples()


def test_main_objects_have_examples() -> None:
    for name in ("ilc_opt.core.model", "ilc_opt.core.linear_model", "ilc_opt.core.ltv",
                 "ilc_opt.core.reference",
                 "ilc_opt.laws.norm_optimal", "ilc_opt.laws.gradient", "ilc_opt.laws.newton",
                 "ilc_opt.laws.riccati", "ilc_opt.laws.constrained", "ilc_opt.learning.runner",
                 "ilc_opt.problems.problem", "ilc_opt.core.plants", "ilc_opt.core.feedback"):
        assert name in MODULES, f"{name} has no Examples section"


@pytest.mark.parametrize("name", MODULES)
def test_doctests(name: str) -> None:
    module = importlib.import_module(name)
    flags = doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE
    result = doctest.testmod(module, optionflags=flags, verbose=False)
    assert result.attempted > 0
    assert result.failed == 0, f"{result.failed} doctest example(s) failed in {name}"
