"""Application domains built on the generic core.

Each subpackage is one domain: its models, its problem builders and a
:class:`ilc_opt.problems.domain.Domain` object (metrics, units, plots) that problems of the domain
pass to :class:`ilc_opt.problems.problem.Problem`. The generic modules of :mod:`ilc_opt` never
import a domain; a domain imports the generic core only. This package imports no domain.
"""

__all__: list[str] = []
