"""Problems: what a study is, and the extension point of its application domain.

* :mod:`.domain` -- the :class:`Domain` protocol and the one registry of per-trial metrics;
* :mod:`.problem` -- :class:`Problem` and loading one from a problem file
  (:func:`build_problem`).

The layer imports :mod:`ilc_opt.learning` and the layers below it; it knows no domain.
"""

__all__: list[str] = []
