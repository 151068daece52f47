"""Sphinx configuration of the ilc_opt documentation (API reference and theory pages).

Build with ``sphinx-build -W -b html docs build/html``; the test suite does the same
(``tests/test_docs.py``) with warnings as errors.
"""

from __future__ import annotations

import os
import sys

sys.path.insert(0, os.path.abspath(".."))

project = "ilc_opt"
author = "ilc_opt developers"
copyright = "2026, ilc_opt developers"  # noqa: A001
release = "0.1.0"

extensions = [
    "sphinx.ext.autodoc",
    "sphinx.ext.mathjax",
    "numpydoc",
]

exclude_patterns = ["_build", "build", "figures", "examples", "*.md"]
source_suffix = {".rst": "restructuredtext"}
root_doc = "index"

autodoc_member_order = "bysource"
autodoc_typehints = "none"
autodoc_default_options = {"show-inheritance": False}
numpydoc_show_class_members = False
numpydoc_class_members_toctree = False
numpydoc_xref_param_type = False

html_theme = "alabaster"
html_static_path: list[str] = []
