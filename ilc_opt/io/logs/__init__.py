"""Logged trials: flight-log readers, the trial format, resampling and exports.

* :mod:`.trial_log` -- :class:`TrialData` (a logged trial on the uniform trial grid),
  :class:`Series`, :class:`TrialLayout` and the resampling rules;
* :mod:`.csv_log`, :mod:`.ulog` (PX4, ``pyulog``), :mod:`.rosbag` (ROS 2, ``rosbags``) --
  readers into :class:`TrialData`;
* :mod:`.csv_log` is the toolkit's one CSV reader (trial logs, ``--applied`` inputs,
  exports read back);
* :mod:`.export` -- the next input and its prediction as CSV (the one writer of the
  ``ilc-opt update --out`` file), ``.npz`` or a ROS 2 bag;
* :mod:`.reading` -- :class:`LogReading`, how to read a log (the options ``ilc-opt update``
  and ``ilc-opt identify`` share);
* :mod:`.update` -- read any log, learn, predict, check limits; :func:`update_from_log` is
  the whole of ``ilc-opt update``.

The optional log libraries are imported only when a reader needs them
(``pip install ilc_opt[logs]``).
"""

from .export import NextTrial, export_next, read_export
from .reading import LogReading
from .trial_log import Series, TrialData, TrialLayout, assemble_trial, resample
from .update import (
    LogUpdate,
    complete_controller_states,
    learn_from_trial,
    predicted_violations,
    read_trial,
    update_from_log,
)

__all__ = ["NextTrial", "export_next", "read_export", "LogReading", "Series", "TrialData",
           "TrialLayout", "assemble_trial", "resample", "complete_controller_states",
           "learn_from_trial", "predicted_violations", "read_trial", "LogUpdate",
           "update_from_log"]
