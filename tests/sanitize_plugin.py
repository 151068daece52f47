"""pytest plugin of the sanitizer run in ``tests/test_codegen_c_sources.py``
(``-p sanitize_plugin``).

Before collection (the test modules build the C libraries on import) it appends the flags
in ``ILC_OPT_TEST_SANITIZE_FLAGS`` to the flags the compiled solvers are built with
(``NATIVE_FLAGS`` as the two binding modules read it at each build), and at the end writes
to ``ILC_OPT_TEST_SANITIZE_REPORT`` (JSON) those flags and the paths of the solver
libraries the process has loaded, so the caller can check that the instrumented builds
were the ones run. Not a test module: only that run loads it.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

_PREFIXES = ("ilc_riccati_ipm_", "ilc_noilc_riccati_")


def _flags() -> tuple[str, ...]:
    return tuple(os.environ["ILC_OPT_TEST_SANITIZE_FLAGS"].split())


def pytest_configure(config) -> None:
    from ilc_opt.laws import _riccati_c
    from ilc_opt.qp import riccati_ipm

    extra = _flags()
    for mod in (_riccati_c, riccati_ipm):
        mod.NATIVE_FLAGS = (*mod.NATIVE_FLAGS, *extra)


def pytest_sessionfinish(session, exitstatus) -> None:
    maps = Path("/proc/self/maps").read_text().splitlines()
    mapped = sorted({ln.split(None, 5)[5] for ln in maps if len(ln.split(None, 5)) == 6})
    libs = [p for p in mapped if Path(p).name.startswith(_PREFIXES)]
    asan = any("libasan" in Path(p).name for p in mapped)
    Path(os.environ["ILC_OPT_TEST_SANITIZE_REPORT"]).write_text(
        json.dumps({"flags": list(_flags()), "libraries": libs, "asan_runtime": asan}))
