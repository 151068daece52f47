"""Exception and warning types of ilc_opt.

Every error a user can trigger with bad input derives from :class:`IlcError`, so a
caller can catch the toolkit's errors in one place. Messages name the offending
argument (and its shape, label or segment) so the fix is obvious without a traceback.

What the toolkit reports without stopping goes through :mod:`warnings` as an
:class:`IlcWarning` (a result that needs a look, e.g. a learned input that collapses at
the end of the trial) or a :class:`CompileNote` (a one-off compile of a few seconds is
under way); ``ilc-opt`` prints them as ``ilc-opt: warning: ...`` and ``ilc-opt: note: ...``.
"""

from __future__ import annotations

__all__ = [
    "Interrupted",
    "IlcError",
    "ShapeError",
    "LabelError",
    "ValueRangeError",
    "ModelError",
    "ConstraintError",
    "SolverError",
    "InfeasibleError",
    "TaskError",
    "ProblemFileError",
    "OutputPathError",
    "IlcWarning",
    "CompileNote",
]


class IlcError(Exception):
    """Base class of every error raised by ilc_opt."""


class ShapeError(IlcError, ValueError):
    """An array argument has the wrong shape."""


class LabelError(IlcError, KeyError):
    """A state, input, output or signal label is unknown."""

    def __str__(self) -> str:  # KeyError quotes its message; keep it readable
        return str(self.args[0]) if self.args else ""


class ValueRangeError(IlcError, ValueError):
    """A value is non-finite, negative where it must be positive, or out of range."""


class ModelError(IlcError):
    """A model cannot be built from the given symbols or functions."""


class ConstraintError(IlcError, ValueError):
    """A constraint group is malformed (dimensions, labels, samples)."""


class SolverError(IlcError, RuntimeError):
    """A QP solver failed; ``status`` and ``solver`` say how, ``groups`` what is suspect."""

    def __init__(
        self,
        message: str,
        *,
        solver: str = "",
        status: str = "",
        groups: tuple[str, ...] = (),
    ) -> None:
        super().__init__(message)
        self.solver = solver
        self.status = status
        self.groups = tuple(groups)


class InfeasibleError(SolverError):
    """The hard constraint groups cannot all be met; ``groups`` names the conflicting ones."""


class TaskError(IlcError, ValueError):
    """A task is inconsistent; the message lists every problem found."""

    def __init__(self, problems: list[str]) -> None:
        self.problems = list(problems)
        super().__init__("invalid task:\n  - " + "\n  - ".join(self.problems))


class ProblemFileError(IlcError):
    """A problem file cannot be loaded or its ``build`` failed, or the study fails the
    check before its first trial (:func:`ilc_opt.learning.precheck.check_first_update`)."""


class OutputPathError(IlcError, ValueError):
    """An output path cannot be used: it resolves to an input, or is not writable."""


class Interrupted(KeyboardInterrupt):
    """Ctrl-C ended a command after it saved something; the message says what and where
    (a plain KeyboardInterrupt: nothing was saved)."""


class IlcWarning(UserWarning):
    """Something in a result needs a look (the message says what and the remedy)."""


class CompileNote(IlcWarning):
    """A C library is being compiled (a few seconds, once per machine: it is cached on
    disk, :func:`ilc_opt._codegen.shared_library`)."""
