"""An exclusive, non-blocking lock on a directory (private module).

The lock is an ``fcntl.flock`` (``msvcrt.locking`` on Windows) on a lock file inside the
directory, so it is released by the operating system when its holder exits in any way,
including ``kill -9``: a killed run never leaves a stale lock behind. The file holds the
holder's process id, for the message of whoever finds it locked.

The lock file is opened without following a symbolic link (``O_NOFOLLOW``) and must be a
regular file: a link planted at its name is refused, so taking the lock never truncates
or writes another file.
"""

from __future__ import annotations

import contextlib
import os
import stat
import sys
from collections.abc import Iterator
from pathlib import Path

from ..errors import OutputPathError

__all__ = ["LOCK_FILE", "DirectoryLocked", "directory_lock"]

#: name of the lock file in a locked directory
LOCK_FILE = ".ilc-opt.lock"


class DirectoryLocked(Exception):
    """The directory is locked by another process; ``holder`` is its process id text."""

    def __init__(self, directory: Path, holder: str) -> None:
        super().__init__(f"{directory}: locked by process {holder or '?'}")
        self.directory, self.holder = directory, holder


def _try_lock(fd: int) -> bool:
    if sys.platform == "win32":  # pragma: no cover - Windows
        import msvcrt

        try:
            msvcrt.locking(fd, msvcrt.LK_NBLCK, 1)
        except OSError:
            return False
        return True
    import fcntl

    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        return False
    return True


@contextlib.contextmanager
def directory_lock(directory: str | Path) -> Iterator[Path]:
    """Hold the exclusive lock of ``directory`` (created if missing) while in the block.

    Raises
    ------
    DirectoryLocked
        Another process holds it (the call does not wait).
    OutputPathError
        The lock file is a symbolic link or not a regular file (it is left as it is).
    """
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    path = directory / LOCK_FILE
    flags = os.O_RDWR | os.O_CREAT | getattr(os, "O_NOFOLLOW", 0) | getattr(os, "O_NONBLOCK", 0)
    try:
        fd = os.open(path, flags, 0o644)
    except OSError as exc:
        if path.is_symlink() or not path.is_file():
            raise OutputPathError(f"{path}: the lock file is a symbolic link or not a regular "
                                  "file; refusing to follow it (remove it)") from None
        raise exc
    try:
        if not stat.S_ISREG(os.fstat(fd).st_mode):
            raise OutputPathError(f"{path}: the lock file is not a regular file; refusing "
                                  "to use it (remove it)")
        if not _try_lock(fd):
            os.lseek(fd, 0, os.SEEK_SET)
            holder = os.read(fd, 64).decode("ascii", "replace").strip()
            raise DirectoryLocked(directory, holder)
        os.ftruncate(fd, 0)
        os.lseek(fd, 0, os.SEEK_SET)
        os.write(fd, f"{os.getpid()}\n".encode("ascii"))
        yield path
    finally:
        os.close(fd)  # closing the descriptor releases the lock
