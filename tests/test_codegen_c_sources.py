"""The hand-written C shipped with the package: no C kept in Python strings, every C file
shipped as package data, every file (and the texts the package compiles from it) built
with ``-Wall -Wextra -Werror``, and the C solvers' test cases run under AddressSanitizer
and UndefinedBehaviorSanitizer."""

from __future__ import annotations

import fnmatch
import json
import os
import re
import subprocess
import sys
import tempfile
import tomllib
import warnings
import xml.etree.ElementTree as ET
from collections.abc import Callable
from pathlib import Path

import pytest
from concurrent_cases import run_selected

from ilc_opt import _codegen
from ilc_opt.laws import _riccati_c
from ilc_opt.qp import riccati_ipm

REPO = Path(__file__).resolve().parents[1]
PKG = Path(_codegen.__file__).resolve().parent
CC = _codegen._compiler()
needs_cc = pytest.mark.skipif(CC is None, reason="no C compiler")

#: every shipped C file (relative to the package) and the texts the package compiles from
#: it at sizes fixed at compile time: the vector paths (nu + nx a multiple of 4), the plain
#: loops, and for the interior point the stages beyond its vector registers (n > 32) and
#: beyond its masked Cholesky (n > 64)
VARIANTS: dict[str, Callable[[], dict[str, str]]] = {
    "laws/noilc_riccati.c": lambda: {
        "12-4-4": _riccati_c.source(12, 4, 4),
        "5-3-2": _riccati_c.source(5, 3, 2),
    },
    "qp/riccati_ipm.c": lambda: {
        "12-4": riccati_ipm.source(12, 4),
        "5-2": riccati_ipm.source(5, 2),
        "32-5": riccati_ipm.source(32, 5),
        "67-3": riccati_ipm.source(67, 3),
    },
}


def _shipped() -> list[str]:
    return sorted(str(p.relative_to(PKG)) for ext in ("*.c", "*.h") for p in PKG.rglob(ext))


def test_no_c_source_is_kept_in_python_files():
    c_like = re.compile(r'#\s*include\s*[<"]|__attribute__\s*\(\(|\bstatic inline\b')
    bad = [str(p.relative_to(REPO)) for p in PKG.rglob("*.py")
           if c_like.search(p.read_text(encoding="utf-8"))]
    assert not bad, f"C source in Python files: {bad}"


def test_every_c_file_is_package_data_and_has_its_variants():
    assert _shipped() == sorted(VARIANTS)
    data = tomllib.loads((REPO / "pyproject.toml").read_text())["tool"]["setuptools"]
    patterns = data["package-data"]
    for rel in _shipped():
        parent, name = rel.rsplit("/", 1)
        package = "ilc_opt." + parent.replace("/", ".")
        assert any(fnmatch.fnmatch(name, pat) for pat in patterns.get(package, [])), rel
        # read as the binding modules read it (importlib.resources), the same text
        assert _codegen.c_source(package, name) == (PKG / rel).read_text(encoding="utf-8")


def _build(tmp_path: Path, text: str, flags: tuple[str, ...]) -> subprocess.CompletedProcess:
    assert CC is not None
    src = tmp_path / "src.c"
    src.write_text(text)
    return subprocess.run([CC, *flags, str(src), "-o", str(tmp_path / "lib.so"), "-lm"],
                          capture_output=True, text=True, timeout=300)


#: the project's flags of the hand-written kernels, every warning an error
WARN_FLAGS = (*_codegen.NATIVE_FLAGS, "-Wall", "-Wextra", "-Werror")


def _build_warning_free(text: str) -> subprocess.CompletedProcess:
    """``text`` built with :data:`WARN_FLAGS` in a directory of its own."""
    with tempfile.TemporaryDirectory() as tmp:
        return _build(Path(tmp), text, WARN_FLAGS)


@pytest.fixture(scope="module")
def shipped_builds(request) -> dict[str, subprocess.CompletedProcess]:
    """The selected files as shipped, built two at a time (:mod:`concurrent_cases`)."""
    return run_selected(request, "test_c_file_builds_without_warnings", lambda p: p["rel"],
                        lambda rel: _build_warning_free((PKG / rel).read_text(encoding="utf-8")))


@pytest.fixture(scope="module")
def specialised_builds(request) -> dict[tuple[str, str], subprocess.CompletedProcess]:
    """The selected specialised texts, built two at a time (:mod:`concurrent_cases`)."""
    return run_selected(request, "test_specialised_c_texts_build_without_warnings",
                        lambda p: (p["rel"], p["size"]),
                        lambda key: _build_warning_free(VARIANTS[key[0]]()[key[1]]))


@needs_cc
@pytest.mark.parametrize("rel", sorted(VARIANTS))
def test_c_file_builds_without_warnings(rel, shipped_builds):
    """The file as shipped (no sizes fixed: the run-time paths only)."""
    proc = shipped_builds[rel]
    assert proc.returncode == 0, proc.stderr


@needs_cc
@pytest.mark.slow
@pytest.mark.parametrize("rel, size", [(rel, size) for rel, fun in sorted(VARIANTS.items())
                                       for size in fun()])
def test_specialised_c_texts_build_without_warnings(rel, size, specialised_builds):
    """The texts compiled with the sizes fixed (3-7 s each for the interior point)."""
    proc = specialised_builds[rel, size]
    assert proc.returncode == 0, proc.stderr


# ---------------------------------------------------------------------------- sanitizers
#: added to the project's flags; -O1 (the last -O wins) in place of -O3: instrumented at
#: -O3, riccati_ipm.c takes 20-35 s per stage size to compile (at -O1 6-9 s), and -O1
#: keeps more of the memory accesses the sanitizers check (the same C paths: the sizes
#: fixed at compile time, the vector-extension and plain-loop branches)
SANITIZE = ("-fsanitize=address,undefined", "-fno-sanitize-recover=all",
            "-fno-omit-frame-pointer", "-O1")
ASAN_EXIT, UBSAN_EXIT = 86, 87
#: the C solvers' cases run under the sanitizers: every entry point of both files on small
#: problems, in as few instrumented libraries as cover their paths (each interior-point
#: library takes ~6 s to build at -O1, most of this test's time). The interior point in
#: three: the generic one (stage sizes at run time; also on stages beyond 32 and 64
#: variables, the plain-loop branches), the one for stages of 6 states and 2 inputs (8
#: variables: the vector paths) and the one for 12 and 2 (14: the plain loops at compiled
#: sizes, soft rows with their slacks); through them ripm_create/solve/free, the
#: factorisation's failure, ripm_active and ripm_eqp with and without corrections, and
#: the backend's guess-then-interior-point path. The NOILC sweep: compiled sizes with and
#: without S, its failure, and the run-time sizes of the generic library.
CASES = (
    "tests/qp/test_riccati_ipm.py::test_specialised_library_equals_the_generic_one[0]",
    "tests/qp/test_riccati_ipm.py::test_a_non_convex_input_block_fails_with_its_stage_and_"
    "falls_back",
    "tests/qp/test_riccati_ipm.py::test_the_interior_points_active_set_reproduces_its_optimum",
    "tests/qp/test_riccati_ipm.py::test_the_backend_tries_the_last_active_set_first",
    "tests/qp/test_riccati_ipm.py::test_corrected_guesses_are_accepted_only_at_the_optimum",
    "tests/qp/test_riccati_ipm.py::test_the_generic_library_takes_the_large_stage_paths_too",
    "tests/qp/test_riccati_ipm_agreement.py::test_stage_ipm_matches_clarabel_and_piqp_on_"
    "constrained_cases[0-riccati_ipm]",
    "tests/qp/test_riccati_ipm_agreement.py::test_stage_ipm_update_refills_the_same_layout"
    "[riccati_ipm]",
    "tests/laws/test_laws.py::test_compiled_riccati_equals_numpy_and_lifted",
    "tests/laws/test_laws.py::test_compiled_riccati_names_the_sample_where_H_is_not_positive_"
    "definite",
    "tests/test_codegen.py::test_riccati_kernel_is_built_once_and_falls_back_without_a_compiler",
)
#: the interior-point libraries those cases build: the generic one and two specialised
IPM_LIBRARIES = 3

CANARY = r"""
#include <stdlib.h>
int canary_heap(int n) { int *a = malloc(sizeof(int) * n); a[n] = 1; int v = a[0]; free(a);
                         return v; }
int canary_ub(int a) { return a + 2147483647; }
"""


def _runtime(name: str) -> str | None:
    """The compiler's path of the library ``name``, or None where it has none."""
    assert CC is not None
    path = subprocess.run([CC, f"-print-file-name={name}"], capture_output=True,
                          text=True).stdout.strip()
    return path if os.path.isabs(path) and os.path.exists(path) else None


def _sanitizer_env(preload: str, logs: Path, **extra: str) -> dict[str, str]:
    """The environment of a Python run under the sanitizers: ASan's reports to
    ``logs.<pid>`` (UBSan's go to stderr all the same), a report fatal with its own exit
    code, no leak check (the interpreter keeps memory to its exit by design)."""
    env = {k: v for k, v in os.environ.items() if k != "ILC_OPT_CODEGEN"}
    path = [str(PKG.parent), str(REPO / "tests"), env.get("PYTHONPATH", "")]
    common = f"log_path={logs}:exitcode="
    env.update(LD_PRELOAD=preload, PYTHONPATH=os.pathsep.join(p for p in path if p),
               ASAN_OPTIONS=f"detect_leaks=0:{common}{ASAN_EXIT}",
               UBSAN_OPTIONS=f"print_stacktrace=1:halt_on_error=1:{common}{UBSAN_EXIT}",
               **extra)
    return env


def _reports(logs: Path) -> str:
    found = sorted(logs.parent.glob(logs.name + ".*"))
    return "\n".join(p.read_text(errors="replace") for p in found)


@needs_cc
@pytest.mark.slow
def test_c_solvers_run_their_cases_clean_under_asan_and_ubsan(tmp_path):
    """The solver libraries built with ``-fsanitize=address,undefined`` (every UB check
    fatal) and loaded into a Python whose allocator ASan intercepts (``LD_PRELOAD`` of the
    compiler's libasan: the NumPy buffers the C reads and writes get redzones too), running
    a representative subset of the C solvers' test cases in a subprocess (:data:`CASES`:
    15 cases, 3 + 5 instrumented libraries; about 35 s, most of it compiling at -O1: at
    -O0 it would take half that, but there several cases stop early on a failed
    assertion and the rest of their solves would go unchecked).

    First the set-up is shown to work (a heap overflow and a signed overflow in a library
    built the same way are caught), then the cases must end without a sanitizer report,
    the libraries they loaded must be the instrumented ones, and every case must end
    passed or on a failed assertion, never on an error (a failed assertion is reported as
    a warning, not as this test's failure: the instrumented build rounds differently from
    -O3, and the numbers are checked by the uninstrumented runs of the same tests)."""
    libasan = _runtime("libasan.so")
    if libasan is None:
        pytest.skip(f"{CC} has no libasan.so to preload (e.g. clang's runtime is not found "
                    "this way)")
    # libstdc++ right after it: otherwise ASan cannot intercept __cxa_throw (libstdc++ is
    # loaded after its start) and aborts on the first C++ exception (matplotlib's ft2font
    # throws one on import)
    preload = " ".join(p for p in (libasan, _runtime("libstdc++.so.6")) if p)
    canary_dir = tmp_path / "canary"
    canary_dir.mkdir()
    probe = _build(canary_dir, CANARY, ("-fPIC", "-shared", *SANITIZE))
    if probe.returncode != 0:
        pytest.skip(f"{CC} cannot build with {' '.join(SANITIZE)}: {probe.stderr[-500:]}")
    env = _sanitizer_env(preload, tmp_path / "canary-log")
    ok = subprocess.run([sys.executable, "-c", "import ctypes"], env=env,
                        capture_output=True, text=True, timeout=60)
    if ok.returncode != 0:
        pytest.skip(f"Python does not start with the ASan runtime preloaded: {ok.stderr[-500:]}")
    lib = canary_dir / "lib.so"
    for call, code, report in (("canary_heap(4)", ASAN_EXIT, "heap-buffer-overflow"),
                               ("canary_ub(5)", UBSAN_EXIT, "signed integer overflow")):
        run = subprocess.run([sys.executable, "-c", f"import ctypes; ctypes.CDLL({str(lib)!r})."
                              + call], env=env, capture_output=True, text=True, timeout=60)
        text = _reports(tmp_path / "canary-log") + run.stderr
        assert run.returncode == code and report in text, (call, run.returncode, text[-2000:])
        for p in tmp_path.glob("canary-log.*"):
            p.unlink()

    report, junit = tmp_path / "report.json", tmp_path / "junit.xml"
    logs = tmp_path / "sanitizer-log"
    env = _sanitizer_env(preload, logs, ILC_OPT_CACHE=str(tmp_path / "cache"),
                         ILC_OPT_TEST_SANITIZE_FLAGS=" ".join(SANITIZE),
                         ILC_OPT_TEST_SANITIZE_REPORT=str(report))
    # --capture=sys: the test's own file descriptor 2 stays stderr, so a UBSan report
    # that ends the process is not lost with the capture
    cmd = [sys.executable, "-m", "pytest", "-p", "sanitize_plugin", "-p", "no:cacheprovider",
           "-q", "-rN", "--capture=sys", f"--junitxml={junit}", *CASES]
    proc = subprocess.run(cmd, cwd=REPO, env=env, capture_output=True, text=True, timeout=900)
    out = proc.stdout + proc.stderr
    assert not _reports(logs), _reports(logs)[-6000:]
    assert "AddressSanitizer" not in out and "runtime error:" not in out, out[-6000:]
    # 0: all passed, 1: some assertion failed; a sanitizer's report exits with its own code
    assert proc.returncode in (0, 1), (proc.returncode, out[-6000:])

    cases = ET.parse(junit).getroot().iter("testcase")
    outcome: dict[str, str] = {}
    for case in cases:
        name = f"{case.get('classname')}::{case.get('name')}"
        kids = {child.tag: child for child in case}
        if "error" in kids:
            outcome[name] = "error"
        elif "failure" in kids:
            text = (kids["failure"].get("message") or "") + (kids["failure"].text or "")
            outcome[name] = "assert" if "AssertionError" in text else "failure"
        else:
            outcome[name] = "skipped" if "skipped" in kids else "passed"
    ran = [n for n, o in outcome.items() if o in ("passed", "assert")]
    assert len(ran) == len(outcome) == 15, outcome  # CASES, the parametrised ones expanded
    assert not [n for n, o in outcome.items() if o in ("error", "failure")], outcome
    failed = [n for n, o in outcome.items() if o == "assert"]
    if failed:
        warnings.warn(f"under the sanitizers (no sanitizer report) these cases failed an "
                      f"assertion: {failed}", stacklevel=1)

    # the instrumented libraries of both solvers were the ones loaded
    seen = json.loads(report.read_text())
    assert seen["asan_runtime"] and seen["flags"] == list(SANITIZE)
    names = [Path(p).name for p in seen["libraries"]]
    for prefix in ("ilc_riccati_ipm_", "ilc_noilc_riccati_"):
        assert any(n.startswith(prefix) for n in names), names
    assert sum(n.startswith("ilc_riccati_ipm_") for n in names) == IPM_LIBRARIES, names
    for path in seen["libraries"]:
        blob = Path(path).read_bytes()
        assert b"__asan_report_" in blob and b"__ubsan_handle_" in blob, path
