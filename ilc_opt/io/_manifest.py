"""What a results directory's runs wrote and what they ran (private to the result store).

``manifest.json`` in a results directory lists the files that runs of the store wrote
there (``files``, names relative to the directory) and the identity of the run
(``run``: problem name, problem file, the SHA-256 of its text and the settings). The
store removes only listed files, so a directory shared with other files (a figures
folder, notes) keeps them, and a resume or a fresh run compares its own identity with
the recorded one before touching anything.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from .._json import json_text

__all__ = ["MANIFEST_FILE", "run_identity", "identity_differences", "read_manifest",
           "canonical"]

MANIFEST_FILE = "manifest.json"
#: a manifest larger than this is treated as unreadable (a real one is a few kB)
MAX_MANIFEST_BYTES = 1 << 20


def canonical(obj: Any) -> Any:
    """``obj`` as it reads back from JSON (tuples become lists, non-finite numbers None)."""
    return json.loads(json_text(obj))


def run_identity(problem: str, settings: Mapping[str, Any] | None,
                 problem_file: str | Path | None = None) -> dict[str, Any]:
    """The identity of a run: problem name, settings and, given the file, its path and the
    SHA-256 of its content (a problem file edited between two runs is a different run)."""
    ident: dict[str, Any] = {"problem": str(problem), "settings": canonical(dict(settings or {}))}
    if problem_file is not None:
        p = Path(problem_file)
        ident["problem_file"] = str(p.resolve())
        ident["problem_sha256"] = hashlib.sha256(p.read_bytes()).hexdigest()
    return ident


def identity_differences(old: Mapping[str, Any], new: Mapping[str, Any]) -> list[str]:
    """Human-readable differences between a recorded and a new run identity ([] if none).

    A different problem name is reported alone; otherwise a changed problem file (when
    both hashes are known) and every setting that was added, removed or changed.
    """
    if old.get("problem") != new.get("problem"):
        return [f"problem: recorded {old.get('problem')!r}, now {new.get('problem')!r}"]
    out = []
    h_old, h_new = old.get("problem_sha256"), new.get("problem_sha256")
    if h_old and h_new and h_old != h_new:
        out.append(f"problem file {new.get('problem_file')!r}: content changed since the "
                   "recorded run")
    s_old = old["settings"] if isinstance(old.get("settings"), Mapping) else {}
    s_new = new.get("settings") or {}
    for key in sorted(set(s_old) | set(s_new)):
        if key not in s_old:
            out.append(f"{key}: not recorded, now {s_new[key]!r}")
        elif key not in s_new:
            out.append(f"{key}: recorded {s_old[key]!r}, not a setting now")
        elif s_old[key] != s_new[key]:
            out.append(f"{key}: recorded {s_old[key]!r}, now {s_new[key]!r}")
    return out


def read_manifest(directory: Path) -> dict[str, Any] | None:
    """The parsed manifest of ``directory``, or None when it is missing, unreadable or
    larger than :data:`MAX_MANIFEST_BYTES`."""
    path = Path(directory) / MANIFEST_FILE
    try:
        if path.stat().st_size > MAX_MANIFEST_BYTES:  # untrusted: never parse a huge one
            return None
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError):
        return None
    if not isinstance(data, dict) or not isinstance(data.get("files", []), list):
        return None
    return data
