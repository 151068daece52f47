"""What a run reads and writes: the result store, its summary rows, logged trials.

* :mod:`.results` -- the trial history on disk (written atomically, read back for resume
  and plots), with the private helpers :mod:`._atomic` (atomic writes), :mod:`._json`
  (plain JSON values), :mod:`._lock` (a directory lock) and :mod:`._manifest` (what a
  results directory's runs wrote);
* :mod:`.metrics` -- the per-trial summary metrics (the rows of ``summary.json``);
* :mod:`.logs` -- logged trials: flight-log readers, the trial format, exports and the
  update from a logged trial.

The layer imports :mod:`ilc_opt.problems` and the layers below it.
"""

__all__: list[str] = []
