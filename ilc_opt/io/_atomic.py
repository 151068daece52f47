"""Atomic file writes shared by the result store, the sweep and the CLI (private module).

A file is written to a temporary file in its own directory, flushed and fsync'd, then
moved into place with :func:`os.replace` and the directory fsync'd: a reader (or a run
resumed after a kill) sees either the old file or the complete new one, never a part, and
a full disk leaves the old file as it was. Neither writer ever follows a symbolic link
at the output's name: :func:`atomic_write` creates its temporary file exclusively
(``O_EXCL``) and renames it over the name, :func:`open_append` opens with ``O_NOFOLLOW``.
:func:`check_output_file` refuses, before any work, an output name that cannot be a file
(empty, a directory, a FIFO); :func:`check_outputs` refuses an output path that is
(through symlinks or hard links) one of the inputs of the same command or another of its
outputs.
"""

from __future__ import annotations

import io
import os
import stat
import tempfile
from collections.abc import Callable, Mapping
from pathlib import Path

from ..errors import OutputPathError

__all__ = ["TMP_PREFIX", "atomic_write", "atomic_write_text", "open_append",
           "check_output_file", "check_output_dir", "check_not_input", "check_outputs",
           "same_file"]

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


def open_append(path: Path) -> io.TextIOWrapper:
    """Open ``path`` (created 0644 if missing) for appending UTF-8 text without following a
    symbolic link; a link or a non-regular file at ``path`` raises OutputPathError."""
    path = Path(path)
    flags = (os.O_WRONLY | os.O_APPEND | os.O_CREAT | getattr(os, "O_NOFOLLOW", 0)
             | getattr(os, "O_NONBLOCK", 0))
    try:
        fd = os.open(path, flags, 0o644)
    except OSError as exc:
        if path.is_symlink() or (path.exists() and not path.is_file()):
            raise OutputPathError(f"{path}: is a symbolic link or not a regular file; "
                                  "refusing to write through it (remove it)") from None
        raise exc
    if not stat.S_ISREG(os.fstat(fd).st_mode):
        os.close(fd)
        raise OutputPathError(f"{path}: not a regular file; refusing to write to it")
    return io.TextIOWrapper(os.fdopen(fd, "ab"), encoding="utf-8", newline="")


def check_output_file(path: str | Path, option: str = "--out") -> Path:
    """Return ``Path(path)`` if a file can be written there, else raise OutputPathError.

    Refused before any work: an empty name, an existing directory or other non-regular
    file (a symbolic link is fine: it is replaced, its target is never written), and a
    parent that is a file.
    """
    if str(path).strip() == "":
        raise OutputPathError(f"{option} '': empty file name")
    p = Path(path)
    if not p.is_symlink() and p.exists() and not p.is_file():
        kind = "a directory" if p.is_dir() else "not a regular file"
        raise OutputPathError(f"{option} {str(p)!r}: is {kind}; give a file name")
    parent = p.parent
    while not parent.exists() and parent != parent.parent:
        parent = parent.parent
    if parent.exists() and not parent.is_dir():
        raise OutputPathError(f"{option} {str(p)!r}: {str(parent)!r} is a file, not a "
                              "directory")
    return p


def check_output_dir(text: str | None, default: Path, option: str = "--out") -> Path:
    """The output directory ``text`` (``default`` when None); an empty name, which would
    mean the current directory, is refused."""
    if text is None:
        return default
    if str(text).strip() == "":
        raise OutputPathError(f"{option} '': empty directory name (use {option} . for the "
                              "current directory)")
    return Path(text)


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


def check_outputs(outputs: list[tuple[str, str | Path]],
                  inputs: Mapping[str, str | Path | None]) -> None:
    """Refuse ``(option, path)`` outputs of one command that are one of its ``inputs``
    (:func:`check_not_input`) or the same file as an earlier output (one would silently
    replace the other)."""
    for i, (option, out) in enumerate(outputs):
        check_not_input(out, inputs, option=option)
        for other, earlier in outputs[:i]:
            if same_file(out, earlier):
                raise OutputPathError(
                    f"{option} {str(out)!r}: is also {other} ({str(earlier)!r}); every "
                    "output needs its own file")
