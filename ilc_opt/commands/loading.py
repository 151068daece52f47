"""Building a command's problem, with a note on stderr when the problem's own code is slow.

Importing a problem file and running its ``build()`` is the problem's code, not the
toolkit's: a file that computes a large task, reads data or compiles at import can take
tens of seconds before the first line of output. :func:`load_problem` builds the problem
with :func:`~ilc_opt.problems.problem.build_problem` and, when that takes longer than
:data:`SLOW_IMPORT_SECONDS`, prints one note on stderr while it waits, saying which file
is being imported and that the time is spent in its own code.
"""

from __future__ import annotations

import sys
import threading
from pathlib import Path
from typing import Any

from ..problems.problem import Problem, build_problem

__all__ = ["SLOW_IMPORT_SECONDS", "load_problem", "slow_import_note"]

#: seconds of importing and building a problem after which the note is printed
SLOW_IMPORT_SECONDS = 5.0


def slow_import_note(path: Path, seconds: float) -> str:
    """The note printed when building the problem of ``path`` has taken ``seconds``."""
    return (f"ilc-opt: note: importing {path} and running its build() has taken "
            f"{seconds:g} s so far; this is the problem file's own code (it has not "
            "finished yet)")


def load_problem(path: Path, overrides: dict[str, Any], *, quiet: bool = False) -> Problem:
    """``build_problem(path, **overrides)``; unless ``quiet``, one note on stderr (from a
    timer thread, while the import and ``build()`` still run) once they have taken
    :data:`SLOW_IMPORT_SECONDS` (read at the call)."""
    after = SLOW_IMPORT_SECONDS
    timer = threading.Timer(after, lambda: print(slow_import_note(path, after),
                                                 file=sys.stderr, flush=True))
    timer.daemon = True
    if not quiet:
        timer.start()
    try:
        return build_problem(path, **overrides)
    finally:
        timer.cancel()
