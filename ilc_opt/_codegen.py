"""Compiled C: CasADi functions and hand-written kernels, built with the machine's compiler,
cached on disk.

:func:`shared_library` compiles a C source to a shared library once per machine: libraries
are cached under ``$ILC_OPT_CACHE`` (default ``~/.cache/ilc_opt/codegen``), named by the
SHA-256 of the source text, the compiler command and its flags. :func:`compiled` turns a
CasADi ``Function`` into an ``external`` one loaded from the library of the C code CasADi
generates for it (``cc -O3 -shared``); the Riccati sweep of
:mod:`ilc_opt.laws._riccati_c` is built the same way. Without a compiler, or when
compilation fails, the interpreted form is used (the caller caches the result per model).

The setting :func:`codegen_mode` reads ``ILC_OPT_CODEGEN``: ``"0"`` (never), ``"1"``
(always) or ``"auto"`` (default: from :data:`AUTO_MIN_N` samples on, where the
interpreter's cost outweighs the one-off compile of a second or two).
:class:`~ilc_opt.core.model.Model` compiles the whole trial function (the loop over the samples
included), once per model and horizon (timings: docs/performance.md).

The hand-written kernels are C files shipped as package data (``*.c`` beside the modules
that bind them), read by :func:`c_source`.
"""

from __future__ import annotations

import hashlib
import os
import platform
import shutil
import subprocess
import tempfile
import warnings
from collections.abc import Callable, Sequence
from functools import cache
from importlib import resources
from pathlib import Path
from typing import TypeVar

import casadi as ca

from .errors import CompileNote, ValueRangeError

__all__ = ["AUTO_MIN_N", "NATIVE_FLAGS", "c_source", "cache_dir", "casadi_source", "codegen_mode",
           "compiled", "load_compiled", "shared_library", "use_codegen"]

T = TypeVar("T")

#: ``auto`` mode compiles for trials of at least this many samples
AUTO_MIN_N = 1000
#: flags of CasADi's generated code: -O3 evaluates the quadrotor's trial simulation faster
#: than -O2 with bit-identical results (no -march=native or reassociation here: those
#: change the rounding)
_FLAGS = ("-O3", "-fPIC", "-shared")
#: flags of the hand-written numerical kernels (the Riccati sweep, the interior point): this
#: machine's instructions, reassociation allowed so dot products and row updates vectorise
NATIVE_FLAGS = ("-O3", "-march=native", "-fno-math-errno", "-fno-trapping-math",
                "-fno-signed-zeros", "-fassociative-math", "-fPIC", "-shared")


def codegen_mode() -> str:
    """``'0'``, ``'1'`` or ``'auto'`` from ``ILC_OPT_CODEGEN`` (default ``'auto'``; also
    ``off/false/no`` and ``on/true/yes``); any other value raises ValueRangeError."""
    text = os.environ.get("ILC_OPT_CODEGEN", "auto")
    v = text.strip().lower()
    mode = {"off": "0", "false": "0", "no": "0", "on": "1", "true": "1", "yes": "1"}.get(v, v)
    if mode not in ("0", "1", "auto"):
        raise ValueRangeError(f"ILC_OPT_CODEGEN={text[:40]!r}: expected 0, 1 or auto "
                              "(or off/on)")
    return mode


def use_codegen(N: int, setting: bool | None = None) -> bool:
    """Whether a trial of N samples should use compiled functions (``setting`` overrides
    the environment)."""
    if setting is not None:
        return bool(setting)
    mode = codegen_mode()
    if mode == "1":
        return True
    if mode == "auto":
        return N >= AUTO_MIN_N
    return False


def cache_dir() -> Path:
    """Where compiled libraries are kept."""
    base = os.environ.get("ILC_OPT_CACHE")
    return Path(base) if base else Path.home() / ".cache" / "ilc_opt" / "codegen"


@cache
def c_source(package: str, name: str) -> str:
    """The text of the C file ``name`` shipped with ``package`` (package data, e.g.
    ``c_source("ilc_opt.qp", "riccati_ipm.c")``), read once per process."""
    return resources.files(package).joinpath(name).read_text(encoding="utf-8")


def _compiler() -> str | None:
    return os.environ.get("CC") or shutil.which("cc") or shutil.which("gcc")


def _cpu_identity() -> str:
    """What ``-march=native`` compiles for: the machine type and the first CPU's feature
    flags (``/proc/cpuinfo``; empty where that does not exist)."""
    try:
        with open("/proc/cpuinfo") as fh:
            flags = next((ln for ln in fh if ln.startswith("flags")), "")
    except OSError:
        flags = ""
    return f"{platform.machine()}|{flags.strip()}"


def shared_library(name: str, source: str, flags: Sequence[str] = _FLAGS,
                   libs: Sequence[str] = (), what: str = "") -> Path | None:
    """Compile the C ``source`` to ``<cache_dir>/<name>_<hash>.so`` once and return its path.

    A compile that runs is announced first, once, as a :class:`~ilc_opt.errors.CompileNote`
    warning naming ``what`` is compiled (default ``name``), so the seconds it takes are
    not spent in silence; a library found in the cache is loaded without a word.

    The hash is the SHA-256 of the source, the compiler command, ``flags`` and ``libs``
    (with ``-march=native`` also of the CPU's identity, so a cache shared between machines
    never hands one the other's instructions), so an unchanged source is compiled once per
    machine and any change builds a new library.
    Returns None without a compiler or when compilation fails (the caller falls back to its
    interpreted form). The library appears atomically (built in a temporary directory,
    then renamed), so concurrent processes see all of it or nothing.
    """
    cc = _compiler()
    if cc is None:
        return None
    key = hashlib.sha256()
    key.update(source.encode())
    key.update("\0".join((cc, *flags, *libs)).encode())
    if "-march=native" in flags:
        key.update(_cpu_identity().encode())
    so = cache_dir() / f"{name}_{key.hexdigest()[:24]}.so"
    if so.exists():
        return so
    if shutil.which(cc) is not None:  # a compiler that exists: it will take a while
        warnings.warn(f"compiling {what or name} with {cc} (a few seconds, once per "
                      f"machine: the library is kept in {so.parent})", CompileNote,
                      stacklevel=2)
    try:
        so.parent.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryDirectory(dir=so.parent) as tmp:
            src = Path(tmp) / f"{name}.c"
            src.write_text(source)
            out = Path(tmp) / so.name
            subprocess.run([cc, *flags, str(src), "-o", str(out), *libs], check=True,
                           capture_output=True, timeout=300)
            os.replace(out, so)
    except (OSError, subprocess.SubprocessError):
        return None
    return so


def load_compiled(name: str, source: str, opener: Callable[[str], T],
                  flags: Sequence[str] = _FLAGS, libs: Sequence[str] = (),
                  errors: tuple[type[BaseException], ...] = (OSError, AttributeError),
                  what: str = "") -> T | None:
    """``opener(path)`` of the library :func:`shared_library` builds from ``source``
    (``what`` names it in the compile note), or None without a compiler, when compilation
    fails or when ``opener`` raises one of ``errors`` (a library that does not load, a
    missing symbol)."""
    path = shared_library(name, source, flags, libs, what)
    if path is None:
        return None
    try:
        return opener(str(path))
    except errors:
        return None


def casadi_source(fun: ca.Function) -> str:
    """The C code CasADi generates for ``fun`` (its entry point is named ``fun.name()``)."""
    gen = ca.CodeGenerator(f"{fun.name()}.c", {"with_header": False})
    gen.add(fun)
    return str(gen.dump())


def compiled(fun: ca.Function) -> ca.Function:
    """``fun`` as a compiled external function, or ``fun`` itself if that is impossible."""
    ext = load_compiled(fun.name(), casadi_source(fun),
                        lambda path: ca.external(fun.name(), path), errors=(RuntimeError,),
                        what=f"the CasADi function {fun.name()!r}")
    return fun if ext is None else ext
