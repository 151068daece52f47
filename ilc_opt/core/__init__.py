"""The modelling layer: models, trial linearisations, references, feedback, plants, constraints.

* :mod:`.model` (symbolic discrete-time models), :mod:`.integrators` (their discretisation),
  :mod:`.ltv` (the exact linearisation along a trial), :mod:`.linear_model` (LTI matrices);
* :mod:`.reference` (what is tracked), :mod:`.weights` (cost weights over time);
* :mod:`.feedback` (controllers closed symbolically with a model), :mod:`.filters`
  (zero-phase smoothing of a measured trial), :mod:`.plants` (whatever runs a trial);
* :mod:`.constraints` (the constraint groups of an update) and :mod:`.safety` (its trust
  region, back-off margins and acceptance test), which the QP builder and the laws use;
* :mod:`.sizing` (the memory a run needs).

The layer imports only the foundations at the package root (``ilc_opt.errors`` and the
private helpers ``ilc_opt._validate``, ``ilc_opt._vec``, ``ilc_opt._codegen``).
"""

__all__: list[str] = []
