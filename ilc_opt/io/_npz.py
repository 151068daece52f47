"""The NumPy archives of a result directory, read whole, by member, or only their headers
(private module; :mod:`ilc_opt.io.results` writes them).

Every reader opens the file itself (``np.load`` leaks its handle when the zip is corrupt)
and loads with ``allow_pickle=False``; an unreadable file raises :class:`ResultsError`
naming it.
"""

from __future__ import annotations

import zipfile
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from ..errors import IlcError

__all__ = ["ResultsError", "INFO_PREFIX", "EXTRA_PREFIX", "read_npz", "npz_names",
           "npz_header"]

#: the name prefix of a trial file's numeric arrays of the update's ``info``
INFO_PREFIX = "info."
#: the name prefix of a trial file's plant-side series (``TrialRecord.extras``)
EXTRA_PREFIX = "extra."

_READ_ERRORS = (OSError, ValueError, EOFError, zipfile.BadZipFile, KeyError, TypeError,
                AttributeError)


class ResultsError(IlcError, ValueError):
    """A results directory is missing, empty or inconsistent; the message names the file."""


def read_npz(path: Path, keys: Sequence[str] | None = None) -> dict[str, np.ndarray]:
    """The arrays ``keys`` (default all) of an npz file, or ResultsError naming the file."""
    try:
        with open(path, "rb") as fh, np.load(fh, allow_pickle=False) as data:
            return {k: data[k] for k in data.files if keys is None or k in keys}
    except _READ_ERRORS as exc:
        raise ResultsError(f"{path}: cannot be read as a results file ({exc})") from None


def npz_names(path: Path) -> list[str]:
    """The array names of an npz file (its zip directory only, no data read)."""
    try:
        with zipfile.ZipFile(path) as zf:
            return [n.removesuffix(".npy") for n in zf.namelist()]
    except _READ_ERRORS as exc:
        raise ResultsError(f"{path}: cannot be read as a results file ({exc})") from None


def npz_header(path: Path, key: str) -> tuple[tuple[int, ...], np.dtype]:
    """Shape and dtype of the array ``key`` of an npz file (its header only, no data)."""
    try:
        with zipfile.ZipFile(path) as zf, zf.open(f"{key}.npy") as fh:
            version = np.lib.format.read_magic(fh)
            read = {(1, 0): np.lib.format.read_array_header_1_0,
                    (2, 0): np.lib.format.read_array_header_2_0}.get(version)
            if read is None:
                raise ValueError(f"npy format version {version} of {key!r}")
            shape, _, dtype = read(fh)
    except _READ_ERRORS as exc:
        raise ResultsError(f"{path}: cannot be read as a results file ({exc})") from None
    return tuple(int(n) for n in shape), np.dtype(dtype)
