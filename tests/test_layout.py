"""The tests mirror the package (the rule of ``tests/README.md``).

* the tests of ``ilc_opt/<path>/<module>.py`` are in ``tests/<path>/``, in a file whose
  name holds the module's name (``tests/core/test_model.py``,
  ``tests/learning/test_runner_failures.py``) or, for a package as a whole, the package's
  (``tests/laws/test_laws.py``);
* the top folder holds the tests of the root modules and of the repository as a whole
  (architecture, docs, notebooks, tutorial); ``tests/studies/`` runs the problem files of
  ``problems/`` as studies; ``tests/data/`` holds problem files the tests load;
* basenames are unique across ``tests/`` (pytest imports a test file by its basename).
"""

from __future__ import annotations

from collections import Counter
from pathlib import Path

TESTS = Path(__file__).resolve().parent
PKG = TESTS.parent / "ilc_opt"
#: folders of tests/ that mirror no package, and what they hold
OTHER = {"studies": "the problem files run as studies", "data": "problem files of the tests"}


def _test_files() -> list[Path]:
    return sorted(TESTS.rglob("test_*.py"))


def _names(package: Path) -> set[str]:
    """The module and subpackage names of a package folder, and its own name."""
    return ({p.stem for p in package.glob("*.py") if p.stem != "__init__"}
            | {d.name for d in package.iterdir() if (d / "__init__.py").is_file()}
            | {package.name})


def test_every_test_folder_mirrors_a_package():
    folders = {p.parent.relative_to(TESTS) for p in _test_files()} - {Path(".")}
    bad = [str(f) for f in sorted(folders) if f.parts[0] not in OTHER
           and not (PKG / f / "__init__.py").is_file()]
    assert len(folders) >= 10 and bad == []


def test_every_test_file_names_a_module_of_its_package():
    bad = []
    for path in _test_files():
        where = path.parent.relative_to(TESTS)
        if where == Path(".") or where.parts[0] in OTHER:
            continue
        stem = path.stem.removeprefix("test_")
        if not any(name.strip("_") in stem for name in _names(PKG / where)):
            bad.append(str(path.relative_to(TESTS)))
    assert bad == []


def test_test_basenames_are_unique():
    counts = Counter(p.name for p in _test_files())
    assert [n for n, c in counts.items() if c > 1] == []
