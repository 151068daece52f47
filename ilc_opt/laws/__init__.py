"""Learning laws (P/D/PD/PID-type, gradient, norm-optimal, Newton, constrained)."""

from .base import LawUpdate, LearningLaw
from .gradient import Gradient
from .lifted import noilc_lifted
from .newton import Newton
from .norm_optimal import LiftedNormOptimal, NormOptimal
from .riccati import RiccatiGains, noilc_feedforward, noilc_riccati, riccati_gains
from .simple import DType, PDType, PIDType, PType

__all__ = [
    "LearningLaw",
    "LawUpdate",
    "PType",
    "DType",
    "PDType",
    "PIDType",
    "Gradient",
    "NormOptimal",
    "LiftedNormOptimal",
    "Newton",
    "noilc_riccati",
    "noilc_lifted",
    "riccati_gains",
    "noilc_feedforward",
    "RiccatiGains",
]
