"""The documentation builds: Sphinx (autodoc + numpydoc) over docs/ with warnings as errors.

Skipped when Sphinx or numpydoc is not installed (they come with the ``docs`` and ``test``
extras).
"""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import pytest

pytest.importorskip("sphinx")
pytest.importorskip("numpydoc")


@pytest.mark.slow
def test_sphinx_html_builds_without_warnings(repo_root: Path, tmp_path: Path) -> None:
    out = tmp_path / "html"
    proc = subprocess.run(
        [sys.executable, "-m", "sphinx", "-W", "--keep-going", "-q", "-b", "html",
         "-d", str(tmp_path / "doctrees"), str(repo_root / "docs"), str(out)],
        capture_output=True, text=True, timeout=300,
    )
    assert proc.returncode == 0, f"sphinx-build failed:\n{proc.stdout}\n{proc.stderr}"
    for page in ("index", "theory/riccati", "theory/qp", "theory/thesis_corrections",
                 "tutorial_arm", "api/laws"):
        assert (out / f"{page}.html").is_file(), page
    laws = (out / "api" / "laws.html").read_text()
    assert "NormOptimal" in laws and "Examples" in laws  # autodoc + numpydoc sections


def test_docs_cite_no_file_outside_the_repository(repo_root: Path) -> None:
    roots = [repo_root / d for d in ("ilc_opt", "problems", "notebooks", "tests", "docs")]
    files = [repo_root / "README.md"] + [
        p for r in roots for p in r.rglob("*") if p.suffix in {".py", ".rst", ".md", ".ipynb"}
    ]
    # a citation of the seed reference or of the shared folder; spelled apart so this file
    # does not match, and as a whole word (not inside a longer identifier)
    outside = re.compile(r"\b" + "SP" + r"EC\b|\.\./" + "shared")
    bad = [str(p.relative_to(repo_root)) for p in files
           if outside.search(p.read_text(encoding="utf-8"))]
    assert not bad, f"files citing a document outside the repository: {bad}"
