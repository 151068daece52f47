"""Result storage: the trial history on disk, written atomically, read back for resume/plots.

A results directory holds

``trial_000.npz``, ``trial_001.npz``, ...
    One file per finished trial: its arrays, the update computed from it and the
    safeguards' report, typed fields read back as they were written
    (:mod:`ilc_opt.io.trial_file`). Only numeric and boolean arrays and strings are
    stored, so files load with ``allow_pickle=False``.
``reference.npz``
    The reference ``values``, ``mask`` and ``labels`` of the run.
``summary.json``
    ``{"format", "problem", "dt", "settings", "labels", "metrics", "units", "status",
    "message", "trials"}`` (plus ``problem_file`` and ``problem_sha256`` when the run named
    its file) where ``trials`` is one row per finished trial (see :func:`trial_row`) and
    ``metrics`` the problem's metric registry
    (:meth:`ilc_opt.problems.domain.MetricRegistry.to_list`: name, label, unit, ... of every
    metric in the rows). Non-finite
    numbers are written as ``null``. It is derived data: rows are also kept in the trial
    files, so the summary is rebuilt correctly after any interruption.
``manifest.json``
    The files the store wrote here and the identity of the run (problem, file hash,
    settings): the store deletes only listed files, and :meth:`ResultStore.prepare_fresh` /
    :meth:`ResultStore.check_resume` compare a new run with the recorded one.
``.ilc-opt.lock``
    The lock file of :meth:`ResultStore.locked` (one writer per directory).

A results directory is data: nothing here is ever imported or executed.

Every file is written to a temporary file in the same directory, flushed and fsync'ed, then
moved into place with :func:`os.replace`; a run killed mid-trial therefore leaves trial
files ``0..k-1`` complete and at most an ignored temporary file (``.tmp-*``).
"""

from __future__ import annotations

import contextlib
import json
import re
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from .._json import finite_or_none, json_safe, json_text
from ..core.reference import Reference
from ..errors import IlcError
from ..learning.runner import TrialHistory, TrialRecord
from ..learning.views import figure
from ._atomic import TMP_PREFIX, atomic_write, atomic_write_text
from ._lock import LOCK_FILE, DirectoryLocked, directory_lock
from ._manifest import MANIFEST_FILE, identity_differences, read_manifest, run_identity
from .trial_file import (
    ResultsError,
    json_entry,
    read_npz,
    record_arrays,
    record_from_arrays,
)
from .views import stored_frame, stored_trajectories

__all__ = ["ResultStore", "ResultsError", "json_safe", "trial_row", "SUMMARY_FILE",
           "REFERENCE_FILE", "MANIFEST_FILE", "LOCK_FILE", "trial_filename"]

SUMMARY_FILE = "summary.json"
REFERENCE_FILE = "reference.npz"
#: 2: trial files hold the typed update and safeguard report (io.trial_file)
FORMAT_VERSION = 2
#: the summary is rewritten after every trial up to this many trials (see save_trial)
SUMMARY_EVERY_TRIAL = 1000
_TRIAL_RE = re.compile(r"^trial_(\d{3,})\.npz$")


def trial_filename(trial: int) -> str:
    """File name of trial ``trial`` (``trial_007.npz``)."""
    return f"trial_{int(trial):03d}.npz"


# ------------------------------------------------------------------ rows
def trial_row(record: TrialRecord, metrics: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """Summary row of one trial (JSON-safe): the record's own row
    (:meth:`~ilc_opt.learning.runner.TrialRecord.row`), then every entry of ``metrics``
    (which override its keys). Not-applicable or non-finite values are None."""
    row = record.row()
    row.update(json_safe(dict(metrics or {})))
    return row


# ------------------------------------------------------------------ atomic I/O
def _write_npz(path: Path, arrays: Mapping[str, Any]) -> None:
    atomic_write(path, lambda fh: np.savez(fh, **arrays))


def _write_json(path: Path, obj: Any) -> None:
    atomic_write_text(path, json_text(obj, indent=1) + "\n")


# ------------------------------------------------------------------ the store
class ResultStore:
    """A results directory: save trials as they finish, load them back.

    Parameters
    ----------
    directory : str or Path
        Created (with parents) on the first write; reading a missing directory raises
        :class:`ResultsError`.

    Notes
    -----
    The store deletes only files it wrote (listed in ``manifest.json``) and only in
    :meth:`clear`. A run should hold :meth:`locked` while it writes, and start with
    :meth:`prepare_fresh` (refuses to replace other files or a different run) or
    :meth:`check_resume` (refuses to continue a different run).
    """

    def __init__(self, directory: str | Path) -> None:
        self.directory = Path(directory)
        self._meta: dict[str, Any] | None = None
        self._rows: dict[int, dict[str, Any]] | None = None
        self._files: set[str] | None = None
        self._trials_owned = 0
        self._run: dict[str, Any] | None = None

    def __repr__(self) -> str:
        return f"ResultStore({str(self.directory)!r})"

    # ---------------------------------------------------------- paths
    @property
    def summary_path(self) -> Path:
        return self.directory / SUMMARY_FILE

    @property
    def reference_path(self) -> Path:
        return self.directory / REFERENCE_FILE

    def trial_path(self, trial: int) -> Path:
        """Path of the file of trial ``trial``."""
        return self.directory / trial_filename(trial)

    def trial_files(self) -> dict[int, Path]:
        """Finished trial files by trial index (temporary files are ignored)."""
        if not self.directory.is_dir():
            return {}
        found: dict[int, Path] = {}
        for p in self.directory.iterdir():
            m = _TRIAL_RE.match(p.name)
            if m and p.is_file():
                found[int(m.group(1))] = p
        return dict(sorted(found.items()))

    def has_results(self) -> bool:
        """True when the directory holds a summary or at least one trial file."""
        return self.summary_path.is_file() or bool(self.trial_files())

    @property
    def manifest_path(self) -> Path:
        return self.directory / MANIFEST_FILE

    def owned_files(self) -> set[str]:
        """Names of the files the store's runs wrote here (from ``manifest.json``: the
        listed ``files`` and the trial files ``0..trials-1`` that exist).

        The manifest is untrusted data: its trial count only bounds the indices of the
        trial files found in the directory, so a hand-edited count (``10**9``) costs
        nothing.
        """
        self._load_manifest()
        return (self._files or set()) | {p.name for j, p in self.trial_files().items()
                                         if j < self._trials_owned}

    def _load_manifest(self) -> None:
        if self._files is None:
            man = read_manifest(self.directory) or {}
            self._files = {str(f) for f in man.get("files", []) if _plain_name(str(f))}
            count = man.get("trials", 0)
            self._trials_owned = (count if isinstance(count, int) and not isinstance(count, bool)
                                  and count > 0 else 0)
            run = man.get("run")
            self._run = dict(run) if isinstance(run, Mapping) else None

    def _owns(self, name: str) -> bool:
        """Whether a run of the store wrote ``name`` (see :meth:`owned_files`)."""
        self._load_manifest()
        m = _TRIAL_RE.match(name)
        if m:
            return int(m.group(1)) < self._trials_owned
        return name in (self._files or set())

    def recorded_identity(self) -> dict[str, Any] | None:
        """The recorded run identity (manifest, else the summary of an older store)."""
        self._load_manifest()
        if self._run is not None:
            return dict(self._run)
        summ = self._summary_or_none()
        if summ is None or summ.get("problem") is None:
            return None
        return {k: summ[k] for k in ("problem", "settings", "problem_file", "problem_sha256")
                if k in summ}

    # ---------------------------------------------------------- locking and guards
    @contextlib.contextmanager
    def locked(self) -> Iterator[ResultStore]:
        """Hold the directory's exclusive lock (one writing run at a time).

        Raises
        ------
        ResultsError
            Another process holds it; the message names its process id. The lock is
            released by the system however the holder ends (also ``kill -9``).
        """
        if self.directory.exists() and not self.directory.is_dir():
            raise ResultsError(f"{self.directory}: exists and is not a directory")
        try:
            with directory_lock(self.directory):
                yield self
        except DirectoryLocked as exc:
            raise ResultsError(
                f"{self.directory}: in use by another run (process {exc.holder or '?'}); "
                "wait for it to end or choose another --out") from None

    def prepare_fresh(
        self,
        problem_name: str,
        settings: Mapping[str, Any] | None = None,
        problem_file: str | Path | None = None,
        *,
        force: bool = False,
        may_write: Iterable[str] = (),
    ) -> None:
        """Make the directory ready for a new run, or refuse.

        Refuses (unless ``force``) when the directory holds files with the names the run
        writes (trial files, summary, reference and ``may_write``, e.g. plots) that no run
        of the store wrote, or the results of a run of another problem, another problem
        file content or other settings; the message names the files or the differences.
        A previous run with the same identity is refused too when it has trials (they
        would be lost; the message says how many): ``--resume`` continues it, ``force``
        replaces it. Then :meth:`clear`.
        """
        names = {SUMMARY_FILE, REFERENCE_FILE, *may_write}
        present = {p.name for p in self._entries() if _TRIAL_RE.match(p.name) or p.name in names}
        owned = {name for name in present if self._owns(name)}
        foreign = sorted(present - owned)
        if foreign and not force:
            shown = ", ".join(foreign[:5]) + (f" and {len(foreign) - 5} more"
                                              if len(foreign) > 5 else "")
            raise ResultsError(
                f"{self.directory}: holds {shown}, not written by a run recorded in "
                f"{MANIFEST_FILE}; refusing to replace them (choose another --out, or "
                "--force)")
        old = self.recorded_identity() if owned else None
        if old is not None and not force:
            diffs = identity_differences(
                old, run_identity(problem_name, settings, problem_file))
            if diffs:
                raise ResultsError(
                    f"{self.directory}: holds {self._describe()} that differs from this one "
                    f"({'; '.join(diffs)}); choose another --out, --resume it with its "
                    "settings, or --force to replace it")
        trials = sum(1 for name in owned if _TRIAL_RE.match(name))
        if trials and not force:
            raise ResultsError(
                f"{self.directory}: holds {self._describe()}; a fresh run would delete its "
                f"{trials} trial(s): --resume to continue it, choose another --out, or "
                "--force to replace it")
        self.clear(also=foreign)

    def check_resume(
        self,
        problem_name: str,
        settings: Mapping[str, Any] | None = None,
        problem_file: str | Path | None = None,
        *,
        force: bool = False,
    ) -> list[str]:
        """Check that a resume continues the recorded run; return the differences.

        Raises
        ------
        ResultsError
            Nothing to resume, or (unless ``force``) the recorded problem, problem file
            content or settings differ from these; the message names every difference.
        """
        self._require_dir()
        if not self.trial_files():
            raise ResultsError(f"{self.directory}: nothing to resume (no trial_*.npz files)")
        old = self.recorded_identity()
        if old is None:
            if not force:
                raise ResultsError(
                    f"{self.directory}: no record of the run's problem and settings "
                    f"({MANIFEST_FILE} and {SUMMARY_FILE} unreadable); --force to resume "
                    "anyway")
            return []
        diffs = identity_differences(old, run_identity(problem_name, settings, problem_file))
        if diffs and not force:
            raise ResultsError(
                f"{self.directory}: --resume of {self._describe()} with a different setup "
                f"({'; '.join(diffs)}); resume with the recorded problem and settings, or "
                "--force to continue with these")
        return diffs

    def claim(self, names: Iterable[str]) -> None:
        """Record ``names`` as written by this store (call before writing them).

        Trial files are recorded as a count (``trial_000`` up to the highest claimed), so
        the manifest stays small however many trials a run has.
        """
        new = {str(n) for n in names if not self._owns(str(n))}
        if not new:
            return
        for name in list(new):
            m = _TRIAL_RE.match(name)
            if m:
                self._trials_owned = max(self._trials_owned, int(m.group(1)) + 1)
                new.discard(name)
        self._files = (self._files or set()) | new
        self._write_manifest()

    # ---------------------------------------------------------- writing
    def write_meta(
        self,
        problem_name: str,
        settings: Mapping[str, Any] | None = None,
        labels: Mapping[str, Sequence[str]] | None = None,
        reference: Reference | None = None,
        dt: float | None = None,
        metrics: Sequence[Mapping[str, Any]] | None = None,
        problem_file: str | Path | None = None,
        units: Mapping[str, str] | None = None,
    ) -> None:
        """Record what is being run (call at the start of a run, also when resuming).

        ``labels`` maps kinds to label lists, e.g. ``{"inputs": [...], "outputs": [...],
        "states": [...], "signals": [...]}``; ``reference`` goes to ``reference.npz``;
        ``metrics`` is the metric registry of the rows (``MetricRegistry.to_list()``);
        ``problem_file`` (its path and content hash) joins the run's identity; ``units``
        (label -> unit, :meth:`ilc_opt.problems.problem.Problem.signal_units`) label the plots of
        ``ilc-opt plot`` without the problem file.
        The status becomes ``"running"`` until :meth:`set_status`.
        """
        ident = run_identity(problem_name, settings, problem_file)
        self._load_manifest()
        self._run = ident
        self.claim([SUMMARY_FILE] + ([REFERENCE_FILE] if reference is not None else []))
        if reference is not None:
            labs = np.array(list(reference.labels), dtype=str) if reference.labels else (
                np.zeros(0, dtype="<U1"))
            _write_npz(self.reference_path, {
                "values": np.asarray(reference.values, dtype=float),
                "mask": np.asarray(reference.mask, dtype=bool),
                "labels": labs,
            })
        meta = self._load_meta()
        meta.update({
            **{k: v for k, v in ident.items() if k != "settings"},
            "dt": finite_or_none(dt),
            "settings": json_safe(dict(settings or {})),
            "labels": json_safe({k: list(v) for k, v in (labels or {}).items()}),
            "metrics": json_safe(list(metrics or [])),
            "units": {str(k): str(v) for k, v in dict(units or {}).items()},
            "status": "running",
            "message": "",
        })
        self._write_summary()

    def set_status(self, status: str, message: str = "") -> None:
        """Record how the run ended (``completed``/``diverged``/``failed``/...).

        The rows are re-read from the trial files, so a run interrupted between writing a
        trial file and its summary row still ends with a summary of every trial on disk.
        """
        meta = self._load_meta()
        meta["status"], meta["message"] = str(status), str(message)
        self._rows = None
        self._write_summary()

    def note(self, key: str, value: Any) -> None:
        """Record ``value`` (JSON-safe) under ``key`` in ``summary.json`` beside the run's
        own entries (e.g. the stages of a run that learned slow, then sped up).

        Raises
        ------
        ResultsError
            ``key`` is one of the summary's own entries.
        """
        meta = self._load_meta()
        if key in ("trials", "problem", "settings", "problem_file", "problem_sha256", "dt",
                   "labels", "metrics", "units", "status", "message", "format"):
            raise ResultsError(f"{self.summary_path}: {key!r} is an entry of the summary "
                               "itself")
        meta[key] = json_safe(value)
        self._write_summary()

    def save_trial(self, record: TrialRecord, metrics: Mapping[str, Any] | None = None) -> None:
        """Write ``trial_{j:03d}.npz`` atomically, then rewrite ``summary.json``.

        ``metrics`` are extra per-trial values for the summary row (see :func:`trial_row`).
        Saving a trial index again replaces it. Beyond :data:`SUMMARY_EVERY_TRIAL` trials
        the summary is rewritten every ``k``-th trial, ``k = trials // SUMMARY_EVERY_TRIAL``
        (and by :meth:`set_status`), so a long run's cost stays linear in its length; the
        trial files are authoritative either way.
        """
        row = trial_row(record, metrics)
        self.claim([trial_filename(record.trial)])
        _write_npz(self.trial_path(record.trial), record_arrays(record, row))
        rows = self._load_rows()
        rows[int(record.trial)] = row
        n = len(rows)
        if n <= SUMMARY_EVERY_TRIAL or n % (n // SUMMARY_EVERY_TRIAL) == 0:
            self._write_summary()

    def callback(
        self, metrics: Callable[[TrialRecord], Mapping[str, Any]] | None = None,
    ) -> Callable[[TrialRecord, TrialHistory], None]:
        """A :func:`~ilc_opt.learning.runner.run_trials` callback saving every finished trial."""

        def save(record: TrialRecord, history: TrialHistory) -> None:
            self.save_trial(record, metrics(record) if metrics is not None else None)

        return save

    def clear(self, also: Iterable[str] = ()) -> None:
        """Delete the files the store wrote (``manifest.json`` lists them), leftover
        temporary files and the manifest; other files are kept unless named in ``also``."""
        if not self.directory.is_dir():
            return
        also = {str(n) for n in also}
        for p in self._entries():
            if self._owns(p.name) or p.name in also or p.name.startswith(TMP_PREFIX):
                p.unlink(missing_ok=True)
        self.manifest_path.unlink(missing_ok=True)
        self._meta, self._rows, self._files, self._run = None, None, set(), None
        self._trials_owned = 0

    # ---------------------------------------------------------- reading
    def summary(self) -> dict[str, Any]:
        """The parsed ``summary.json``."""
        self._require_dir()
        if not self.summary_path.is_file():
            raise ResultsError(f"{self.summary_path}: no summary (not a results directory?)")
        try:
            data = json.loads(self.summary_path.read_text(encoding="utf-8"))
        except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
            raise ResultsError(f"{self.summary_path}: cannot be read ({exc})") from None
        if not isinstance(data, dict) or not isinstance(data.get("trials", []), list):
            raise ResultsError(f"{self.summary_path}: not a results summary")
        return data

    def load_reference(self) -> Reference:
        """The run's :class:`~ilc_opt.core.reference.Reference` from ``reference.npz``."""
        self._require_dir()
        if not self.reference_path.is_file():
            raise ResultsError(f"{self.reference_path}: no reference saved for this run")
        data = read_npz(self.reference_path)
        missing = [k for k in ("values", "mask") if k not in data]
        if missing:
            raise ResultsError(f"{self.reference_path}: missing arrays {missing}")
        try:
            return Reference(data["values"], data["mask"],
                             tuple(str(s) for s in data.get("labels", [])))
        except IlcError as exc:
            raise ResultsError(f"{self.reference_path}: inconsistent reference ({exc})") from None

    def load_record(self, trial: int) -> TrialRecord:
        """One trial read back from its file."""
        path = self.trial_path(trial)
        if not path.is_file():
            raise ResultsError(f"{path}: trial {trial} has no results file")
        return record_from_arrays(path, read_npz(path), trial)

    def finished_trial_files(self, *, allow_empty: bool = False) -> dict[int, Path]:
        """The files of the finished trials ``0..k-1`` by trial index.

        Raises
        ------
        ResultsError
            The directory is missing or has no trial files (unless ``allow_empty``), or a
            trial file of ``0..k-1`` is missing while later ones exist.
        """
        self._require_dir()
        files = self.trial_files()
        if not files and not allow_empty:
            raise ResultsError(f"{self.directory}: no results (no trial_*.npz files)")
        expected = list(range(len(files)))
        if list(files) != expected:
            gap = min(set(expected) - set(files))
            raise ResultsError(
                f"{self.trial_path(gap)}: missing, but later trials exist "
                f"(found trials {', '.join(map(str, files))})"
            )
        return files

    # ---------------------------------------------------------- views
    def to_pandas(self) -> Any:
        """One row per trial as :class:`pandas.DataFrame` indexed by ``trial``: the rows
        of ``summary.json`` (no trial file is opened), units in ``df.attrs["units"]``
        (:func:`ilc_opt.io.views.stored_frame`)."""
        return stored_frame(self.summary())

    def to_xarray(self) -> Any:
        """The trajectories of every finished trial as an :class:`xarray.Dataset` of Dask
        arrays that read the trial files on access
        (:func:`ilc_opt.io.views.stored_trajectories`)."""
        return stored_trajectories(self.finished_trial_files(), self._summary_or_none() or {})

    def plot(self, name: str = "error_norms") -> Any:
        """One figure of the standard set ``ilc-opt plot`` draws, returned, not written:
        ``name`` is a file stem of :data:`ilc_opt.plots.report.STORED_FIGURES`
        (:func:`ilc_opt.plots.report.stored_figure`)."""
        return figure("report.stored_figure", self.directory, name)

    def load_history(self, *, allow_empty: bool = False) -> TrialHistory:
        """All finished trials in order, with the status and message of the summary.

        Raises
        ------
        ResultsError
            The directory is missing or has no trial files (unless ``allow_empty``), a
            trial file of ``0..k-1`` is missing, a file is unreadable, or shapes differ
            between trials or from the saved reference. The message names the file.
        """
        files = self.finished_trial_files(allow_empty=allow_empty)
        records = [record_from_arrays(p, read_npz(p), j) for j, p in files.items()]
        self._check_consistent(records)
        status, message = "completed", ""
        if self.summary_path.is_file():
            summ = self._summary_or_none()
            if summ is None:  # derived data: the trials above are what counts
                status, message = "unknown", f"{SUMMARY_FILE} unreadable"
            else:
                status = str(summ.get("status") or "completed")
                message = str(summ.get("message") or "")
        return TrialHistory(records=records, status=status, message=message)

    # ---------------------------------------------------------- internals
    def _entries(self) -> list[Path]:
        if not self.directory.is_dir():
            return []
        return [p for p in self.directory.iterdir() if p.is_file() or p.is_symlink()]

    def _summary_or_none(self) -> dict[str, Any] | None:
        try:
            return self.summary()
        except ResultsError:
            return None

    def _describe(self) -> str:
        old = self.recorded_identity() or {}
        summ = self._summary_or_none() or {}
        status = summ.get("status") or "unfinished"
        return (f"a {status} run of {old.get('problem')!r} with {len(self.trial_files())} "
                "trial(s)")

    def _write_manifest(self) -> None:
        _write_json(self.manifest_path, {"format": FORMAT_VERSION, "run": self._run,
                                         "files": sorted(self._files or ()),
                                         "trials": self._trials_owned})

    def _require_dir(self) -> None:
        if not self.directory.is_dir():
            raise ResultsError(f"{self.directory}: results directory does not exist")

    def _check_consistent(self, records: list[TrialRecord]) -> None:
        if not records:
            return
        first = records[0]
        for rec in records[1:]:
            for name in ("u", "y", "e"):
                a, b = getattr(first, name), getattr(rec, name)
                if a.shape != b.shape:
                    raise ResultsError(
                        f"{self.trial_path(rec.trial)}: {name} has shape {b.shape}, but "
                        f"{trial_filename(first.trial)} has {a.shape} (files of different runs?)"
                    )
        if self.reference_path.is_file():
            ref = self.load_reference()
            if ref.mask.shape != first.y.shape:
                raise ResultsError(
                    f"{self.reference_path}: shape {ref.mask.shape} does not match the trials' "
                    f"y shape {first.y.shape} ({trial_filename(first.trial)})"
                )

    def _load_meta(self) -> dict[str, Any]:
        if self._meta is None:
            meta: dict[str, Any] = {"format": FORMAT_VERSION, "problem": None, "dt": None,
                                    "settings": {}, "labels": {}, "metrics": [],
                                    "status": "running", "message": ""}
            old = self._summary_or_none() if self.summary_path.is_file() else None
            if old is not None:
                meta.update({k: v for k, v in old.items() if k != "trials"})
            else:  # missing or unreadable summary: rebuilt from the manifest + trial files
                meta.update(self.recorded_identity() or {})
            self._meta = meta
        return self._meta

    def _load_rows(self) -> dict[int, dict[str, Any]]:
        """Rows of the trials on disk (from the trial files, which are authoritative)."""
        if self._rows is None:
            rows: dict[int, dict[str, Any]] = {}
            for j, p in self.trial_files().items():
                row = json_entry(p, read_npz(p, ("row_json",)), "row_json")
                rows[j] = row if row else {"trial": j}
            self._rows = rows
        return self._rows

    def _write_summary(self) -> None:
        meta = self._load_meta()
        rows = self._load_rows()
        body = {**meta, "trials": [rows[j] for j in sorted(rows)]}
        _write_json(self.summary_path, body)


# ------------------------------------------------------------------ record <-> arrays
def _plain_name(name: str) -> bool:
    """A file name without directory parts (a manifest never points outside its directory)."""
    return bool(name) and name not in (".", "..") and "/" not in name and "\\" not in name
