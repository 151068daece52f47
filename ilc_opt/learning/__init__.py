"""Trials and learning: one learning step, the trial runner and its analysis.

* :mod:`.learn` -- one learning step, from a measured trial to the next trial's input
  (shared by the runner and ``ilc-opt update``);
* :mod:`.runner` -- run a trial, measure, linearise, learn, repeat (:func:`run_trials`);
* :mod:`.precheck` -- the check before the first trial (one update of a copy of the law on
  the model's own trial);
* :mod:`.resolved` -- a re-solved update (``law.resolve()``) carried into the next trials;
* :mod:`.tail` -- a learned input that collapses at the end of the trial, where it no
  longer acts on the tracked outputs;
* :mod:`.repeatability` -- how much of a trial's error repeats (one input flown twice);
* :mod:`.analysis` -- convergence of linear laws in lifted form.

The layer imports :mod:`ilc_opt.core`, :mod:`ilc_opt.qp` and :mod:`ilc_opt.laws`.
"""

__all__: list[str] = []
