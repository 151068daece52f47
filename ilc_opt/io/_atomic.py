"""Atomic file writes shared by the result store, the sweep and the CLI (private module).

A file is written to a temporary file in its own directory, flushed and fsync'd, then
moved into place with :func:`os.replace` and the directory fsync'd: a reader (or a run
resumed after a kill) sees either the old file or the complete new one, never a part, and
a full disk leaves the old file as it was. :func:`check_not_input` refuses an output path
that is (through symlinks or hard links) one of the inputs of the same command.
"""

from __future__ import annotations

import io
import os
import tempfile
from collections.abc import Callable, Mapping
from pathlib import Path

from ..errors import OutputPathError

__all__ = ["TMP_PREFIX", "atomic_write", "atomic_write_text", "check_not_input", "same_file"]

#: prefix of the temporary files (readers skip files that start with it)
TMP_PREFIX = ".tmp-"


def _fsync_dir(directory: Path) -> None:
    try:
        fd = os.open(directory, os.O_RDONLY)
    except OSError:  # e.g. Windows: directories cannot be opened
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def atomic_write(path: Path, write: Callable[[io.BufferedWriter], object]) -> None:
    """Write ``path`` by calling ``write(fh)`` on a temporary binary file, then replace.

    A symlink at ``path`` is replaced by the new file (its target is never written).
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=TMP_PREFIX, suffix=".part", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as fh:
            if hasattr(os, "fchmod"):  # mkstemp creates 0600; results are shareable data
                os.fchmod(fh.fileno(), 0o644)
            write(fh)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise
    _fsync_dir(path.parent)


def atomic_write_text(path: Path, text: str) -> None:
    """Atomically write ``text`` (UTF-8) to ``path``."""
    data = text.encode("utf-8")
    atomic_write(path, lambda fh: fh.write(data))


def same_file(a: str | Path, b: str | Path) -> bool:
    """Whether ``a`` and ``b`` name one file: equal after resolving symlinks, or the same
    inode (hard links, bind mounts). A path that does not exist is compared resolved."""
    a, b = Path(a), Path(b)
    try:
        if a.resolve() == b.resolve():
            return True
    except (OSError, RuntimeError):  # symlink loop: compare what exists
        pass
    try:
        return os.path.samefile(a, b)
    except OSError:
        return False


def check_not_input(output: str | Path, inputs: Mapping[str, str | Path | None],
                    option: str = "--out") -> None:
    """Raise :class:`~ilc_opt.errors.OutputPathError` if ``output`` is one of ``inputs``.

    ``inputs`` maps a description (``"the trial log"``) to a path; None entries are
    skipped. Writing the output would otherwise destroy the input it is computed from.
    """
    for what, path in inputs.items():
        if path is not None and same_file(output, path):
            raise OutputPathError(
                f"{option} {str(output)!r}: is {what} ({str(path)!r}); refusing to overwrite "
                "an input (choose another output file)")
