"""`climb-eval --json FILE`: where the extra copy of metrics.json may go, and its writes.

The copy is rewritten after every episode, so a wrong path would be clobbered again and
again. `check_json_target` refuses, before any episode runs, with one `JsonTargetError`
naming the path:

- a path inside the run's own output folder (`--out`), where metrics.json already is;
- a directory, or a path whose folder is missing or not writable;
- a path inside a run folder or a checkpoint, of climb-eval or climb-train: its folder holds
  one of `RUN_FOLDER_MARKS` (the lock every `RunFolder` leaves, a cut commit's journal, an
  eval run's steps.csv, a training run's logs and manifest, a checkpoint's files), or a
  folder above it one of `ENCLOSING_MARKS` (the lock, the journal, a training checkpoint:
  names no other program leaves, so a steps.csv in a home folder does not bar all below it).
  The folder counts through symbolic links as well as by name;
- an existing file (or a dangling symbolic link). `--overwrite` lets it replace one only if
  that file is an earlier `--json` copy: a whole climb-eval results document (its own
  SHA-256 checks) of at most `MAX_CHECKED_BYTES`. A scenario YAML, a policy file or any other
  file is never replaced.

`JsonCopy.write` writes the copy atomically (`evaluation.run_folder.atomic_write_bytes`) and
checks again before its first write, so a file another process created since is not
clobbered either.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

from evaluation.run_folder import JOURNAL_NAME, LOCK_NAME, RunFolderError, atomic_write_bytes

#: Files whose presence marks a folder as a run's or a checkpoint's. climb-eval: its markers
#: (`evaluation.cli.MARKERS`; steps.csv, since a bare metrics.json is what --json itself
#: writes). climb-train (`train.run_store.RUN_MARKERS`, `train.checkpoint`): the logs, the
#: manifest and the checkpoint files; not config.yaml, which a folder of scenarios holds too.
RUN_FOLDER_MARKS = (
    LOCK_NAME, JOURNAL_NAME, "steps.csv",
    "curve.csv", "eval.csv", "checkpoint/manifest.json",
    "manifest.json", "policy.pt", "model.zip", "vecnormalize.pkl",
)
#: What marks a folder above the --json file's as a run's: files only `RunFolder` and climb-train write.
ENCLOSING_MARKS = (LOCK_NAME, JOURNAL_NAME, "checkpoint/manifest.json")
#: An existing file larger than this is not read to see whether it is a results document.
MAX_CHECKED_BYTES = 1 << 30


class JsonTargetError(RunFolderError):
    """`--json` names a path the copy must not be written to; one line naming it."""


def _real(path: Path) -> Path:
    return Path(os.path.realpath(path))


def _run_folder_mark(folder: Path) -> Path | None:
    """The first of `RUN_FOLDER_MARKS` in `folder` or of `ENCLOSING_MARKS` in a folder above it, or None."""
    for candidate, marks in ((folder, RUN_FOLDER_MARKS), *((above, ENCLOSING_MARKS) for above in folder.parents)):
        for mark in marks:
            if os.path.lexists(candidate / mark):
                return candidate / mark
    return None


def is_results_document(path: Path) -> bool:
    """True if `path` holds a whole climb-eval metrics.json (its own SHA-256 checks)."""
    from evaluation.output import document_digest

    try:
        if not path.is_file() or path.stat().st_size > MAX_CHECKED_BYTES:
            return False
        doc = json.loads(path.read_bytes())
    except (OSError, ValueError):
        return False
    return isinstance(doc, dict) and doc.get("sha256") == document_digest(doc)


def check_json_target(path: Path, out: Path, overwrite: bool) -> None:
    """Refuse a `--json` path the copy must not go to (module docstring); JsonTargetError naming it."""
    real, real_out = _real(path), _real(out)
    if real == real_out or real_out in real.parents:
        raise JsonTargetError(f"--json {path}: inside the output folder --out {out}, which holds the run's own "
                              "metrics.json: choose a path outside it")
    if real.is_dir():
        raise JsonTargetError(f"--json {path}: is a directory; give a file path")
    if not (real.parent.is_dir() and os.access(real.parent, os.W_OK)):
        raise JsonTargetError(f"--json {path}: folder {path.parent} does not exist or is not writable")
    for folder in dict.fromkeys((Path(os.path.abspath(path.parent)), real.parent)):
        mark = _run_folder_mark(folder)
        if mark is not None:
            raise JsonTargetError(f"--json {path}: inside a run folder or checkpoint ({mark.parent} holds "
                                  f"{mark.name}): choose a path outside run folders")
    if os.path.lexists(path):
        if not overwrite:
            raise JsonTargetError(f"--json {path}: the file exists: choose a new file, or add --overwrite to "
                                  "replace an earlier --json copy")
        if not is_results_document(path):
            raise JsonTargetError(f"--json {path}: the file exists and is not a climb-eval results document "
                                  "(--overwrite replaces only an earlier --json copy): choose a new file")


class JsonCopy:
    """The `--json` copy of one run: checked again before its first write, then replaced atomically."""

    def __init__(self, path: Path, out: Path, overwrite: bool) -> None:
        self.path, self.out, self.overwrite = path, out, overwrite
        self.written = False  #: this run has written the file (later writes replace its own copy)

    def write(self, data: bytes) -> None:
        if not self.written:
            check_json_target(self.path, self.out, self.overwrite)
        atomic_write_bytes(self.path, data)
        self.written = True
