"""The one registry of learning laws by name: the ``law`` setting of every problem file.

``--set law=NAME`` of any problem selects :func:`make_law` ``(NAME, **params)``; the names
are the laws' own :attr:`~ilc_opt.laws.base.LearningLaw.name`:

========================  ==============================================================
``noilc``                 :class:`NormOptimal` (Riccati sweep)
``noilc_lifted``          :class:`LiftedNormOptimal` (dense closed form, small N)
``constrained``           :class:`ConstrainedNormOptimal` (sparse QP)
``gradient``              :class:`Gradient` with the fixed step ``beta``
``gradient_optimal``      :class:`Gradient` with the optimal step (``beta="optimal"``)
``newton``                :class:`Newton`
``ptype``, ``dtype``,     :class:`PType`, :class:`DType`, :class:`PDType`,
``pdtype``, ``pidtype``   :class:`PIDType`
``none``                  :class:`NoLearning` (the feedback-only baseline)
========================  ==============================================================
"""

from __future__ import annotations

import inspect
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any

from ..errors import ValueRangeError
from .base import LearningLaw
from .constrained import ConstrainedNormOptimal
from .gradient import Gradient
from .newton import Newton
from .norm_optimal import LiftedNormOptimal, NormOptimal
from .simple import DType, NoLearning, PDType, PIDType, PType

__all__ = ["LawEntry", "LAWS", "law_names", "make_law"]


@dataclass(frozen=True)
class LawEntry:
    """A registered law: its ``factory`` (a law class) and ``fixed`` keyword values."""

    factory: Callable[..., LearningLaw]
    fixed: Mapping[str, Any] = field(default_factory=dict)

    def parameters(self) -> tuple[str, ...]:
        """The keyword parameters the factory takes (without the fixed ones)."""
        sig = inspect.signature(self.factory)
        return tuple(p for p in sig.parameters if p not in self.fixed)


#: name -> law; the name is the law's ``name`` (``gradient_optimal`` is ``gradient``)
LAWS: Mapping[str, LawEntry] = MappingProxyType({
    "noilc": LawEntry(NormOptimal),
    "noilc_lifted": LawEntry(LiftedNormOptimal),
    "constrained": LawEntry(ConstrainedNormOptimal),
    "gradient": LawEntry(Gradient),
    "gradient_optimal": LawEntry(Gradient, {"beta": "optimal"}),
    "newton": LawEntry(Newton),
    "ptype": LawEntry(PType),
    "dtype": LawEntry(DType),
    "pdtype": LawEntry(PDType),
    "pidtype": LawEntry(PIDType),
    "none": LawEntry(NoLearning),
})


def law_names() -> tuple[str, ...]:
    """The registered law names (the accepted values of a ``law`` setting)."""
    return tuple(LAWS)


def make_law(name: str, /, **params: Any) -> LearningLaw:
    """The law registered as ``name``, built from the keywords of ``params`` it takes.

    A problem file passes every weight and gain its settings define (``Q``, ``R``,
    ``beta``, ``gamma``, ``constraints``, ...) in one call; each law takes the keywords of
    its constructor and ignores the others, so the same call serves every law name.

    Raises
    ------
    ValueRangeError
        If ``name`` is not registered, a keyword is a parameter of no registered law (a
        typo), or the law needs a parameter that was not given.
    """
    entry = LAWS.get(name)
    if entry is None:
        raise ValueRangeError(f"--set law={name}: expected one of {list(LAWS)}")
    known = {p for e in LAWS.values() for p in e.parameters()}
    unknown = sorted(set(params) - known)
    if unknown:
        raise ValueRangeError(f"law {name!r}: no registered law takes {unknown}")
    taken = entry.parameters()
    kwargs = {k: v for k, v in params.items() if k in taken}
    sig = inspect.signature(entry.factory)
    missing = [p.name for p in sig.parameters.values()
               if p.default is inspect.Parameter.empty and p.name not in kwargs
               and p.name not in entry.fixed
               and p.kind not in (p.VAR_POSITIONAL, p.VAR_KEYWORD)]
    if missing:
        raise ValueRangeError(f"law {name!r}: needs {missing}")
    return entry.factory(**entry.fixed, **kwargs)
