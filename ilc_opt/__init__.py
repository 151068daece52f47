"""ilc_opt: model-based iterative learning control with CasADi, Riccati sweeps and OSQP."""

from .errors import *  # noqa: F403
from .ltv import LTV, Signal
from .reference import Reference

__version__ = "0.1.0"
