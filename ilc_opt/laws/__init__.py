"""Learning laws (P/D/PD/PID-type, gradient, norm-optimal, Newton, constrained) and the
registry that maps the ``law`` setting of a problem to one (:func:`make_law`)."""

from .base import LawUpdate, LearningLaw
from .constrained import ConstrainedNormOptimal
from .gradient import Gradient
from .lifted import noilc_lifted
from .newton import Newton
from .norm_optimal import LiftedNormOptimal, NormOptimal
from .registry import LAWS, law_names, make_law
from .riccati import RiccatiGains, noilc_feedforward, noilc_riccati, riccati_gains
from .simple import DType, NoLearning, PDType, PIDType, PType

__all__ = [
    "LearningLaw",
    "LawUpdate",
    "PType",
    "DType",
    "PDType",
    "PIDType",
    "NoLearning",
    "Gradient",
    "NormOptimal",
    "LiftedNormOptimal",
    "ConstrainedNormOptimal",
    "Newton",
    "LAWS",
    "law_names",
    "make_law",
    "noilc_riccati",
    "noilc_lifted",
    "riccati_gains",
    "noilc_feedforward",
    "RiccatiGains",
]
