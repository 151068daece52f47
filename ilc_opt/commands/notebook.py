"""Helpers shared by the example notebooks in ``notebooks/``.

The notebooks find the repository (to load the problem files in ``problems/``), read the
run size from the environment and show the pyplot-free figures of :mod:`ilc_opt.plots`
inline, optionally saving them as PNG. Two environment variables steer them:

``ILC_OPT_NOTEBOOK_SIZE``
    ``"full"`` (default) or ``"small"`` (a quick run with fewer trials and coarser sweeps).
``ILC_OPT_NOTEBOOK_FIGDIR``
    If set, :func:`show` also saves every named figure as ``<prefix><name>.png`` there.

The module keeps no state: the environment is read on every call.
"""

from __future__ import annotations

import os
from io import BytesIO
from pathlib import Path
from typing import TYPE_CHECKING

from ..errors import ValueRangeError

if TYPE_CHECKING:
    from matplotlib.figure import Figure

__all__ = [
    "FIGDIR_ENV",
    "SIZE_ENV",
    "SIZES",
    "notebook_size",
    "repo_root",
    "show",
]

SIZE_ENV = "ILC_OPT_NOTEBOOK_SIZE"
"""Environment variable holding the notebook run size."""

FIGDIR_ENV = "ILC_OPT_NOTEBOOK_FIGDIR"
"""Environment variable naming the directory :func:`show` saves figures to."""

SIZES = ("full", "small")
"""The accepted values of ``ILC_OPT_NOTEBOOK_SIZE``; the first is the default."""

_DISPLAY_DPI = 100


def repo_root(start: Path | None = None) -> Path:
    """Return the repository root: the first directory upwards holding ``pyproject.toml``.

    Parameters
    ----------
    start : Path or None, optional
        Directory to start the search from (itself included); the current working
        directory when None.

    Returns
    -------
    Path
        The resolved directory that contains ``pyproject.toml``.

    Raises
    ------
    FileNotFoundError
        If neither ``start`` nor any of its parents holds a ``pyproject.toml``.
    """
    here = (Path.cwd() if start is None else Path(start)).resolve()
    for cand in (here, *here.parents):
        if (cand / "pyproject.toml").is_file():
            return cand
    raise FileNotFoundError(
        f"no pyproject.toml in {here} or any parent directory: run the notebook from "
        "inside the ilc_opt repository"
    )


def notebook_size() -> str:
    """Return the notebook run size from ``ILC_OPT_NOTEBOOK_SIZE`` (default ``"full"``).

    Returns
    -------
    str
        ``"full"`` or ``"small"``.

    Raises
    ------
    ValueRangeError
        If the variable is set to anything other than ``"full"`` or ``"small"``.
    """
    size = os.environ.get(SIZE_ENV, SIZES[0])
    if size not in SIZES:
        raise ValueRangeError(
            f"{SIZE_ENV}={size!r}: expected one of {', '.join(repr(s) for s in SIZES)}"
        )
    return size


def show(fig: Figure, name: str | None = None, prefix: str = "") -> Figure | None:
    """Show an ilc_opt figure inline as PNG and optionally save it to the figure directory.

    The figures of :mod:`ilc_opt.plots` carry an Agg canvas and are not managed by pyplot,
    so they are rendered to PNG (100 dpi) and passed to :func:`IPython.display.display`.
    When ``ILC_OPT_NOTEBOOK_FIGDIR`` is set and ``name`` is given, the figure is also saved
    as ``$ILC_OPT_NOTEBOOK_FIGDIR/<prefix><name>.png`` (150 dpi, directory created).

    Parameters
    ----------
    fig : matplotlib.figure.Figure
        The figure to show.
    name : str or None, optional
        File stem of the saved figure; without a name nothing is saved.
    prefix : str, optional
        Prepended to ``name`` in the file name, e.g. ``"02_"``.

    Returns
    -------
    Figure or None
        None when the figure was displayed (so a trailing ``show(...)`` in a cell does not
        show it twice); ``fig`` itself when IPython is not installed or not running.
    """
    figdir = os.environ.get(FIGDIR_ENV)
    if figdir and name:
        from ..plots import save_figure

        save_figure(fig, Path(figdir) / f"{prefix}{name}.png")
    try:
        from IPython import get_ipython
        from IPython.display import Image, display
    except ImportError:
        return fig
    if get_ipython() is None:
        return fig
    buf = BytesIO()
    fig.savefig(buf, format="png", dpi=_DISPLAY_DPI)
    display(Image(buf.getvalue()))
    return None
