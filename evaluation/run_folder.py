"""A run folder that cannot be clobbered: the guard shared by `climb-eval` and `climb-train`.

Torch-free and numpy-free (standard library only), so either CLI can import it first.

API
---
``RunFolder(path, markers, *, overwrite=False, resume=False, resumable=True, products=())``
    `markers` are the file names whose presence shows that the folder holds a run (e.g.
    ``("metrics.json", "steps.csv")``); `products` are further files the run writes (plots).
    Use it as a context manager (or call `open()` / `close()`):

    >>> with RunFolder("runs/eval", ("metrics.json", "steps.csv")) as folder:   # doctest: +SKIP
    ...     folder.write_text("metrics.json", text)
    ...     with folder.transaction() as tx:           # several files, renamed together
    ...         tx.write_text("steps.csv", csv)
    ...         tx.write_text("metrics.json", text)
    ...     with folder.staged("model.zip") as tmp:    # a library that writes to a path
    ...         model.save(tmp)                        # (its OSError: a RunFolderError)

    `open()` creates the folder, takes an exclusive, non-blocking `fcntl.flock` on its lock file
    ``.run.lock`` (a second process fails at once with `RunFolderBusy`, naming the folder and the
    holder's pid), removes temporary files left by a killed run, then checks the markers: a
    present marker raises `RunFolderOccupied` naming the folder and the file, suggesting
    ``--resume`` (if `resumable`), ``--overwrite`` or a new folder. ``overwrite=True`` deletes the
    markers and products instead (the first marker first: it is the run's commit record);
    ``resume=True`` requires a run to be present. While open, SIGTERM raises `evaluation.interrupts.Terminated` (a
    `KeyboardInterrupt`) in the main thread, so `finally` blocks and context managers unwind as
    for Ctrl-C. `close()` removes this process's temporary files and releases the lock; the lock
    file itself stays (removing it would race with a process opening it).

Writes
    Every file goes to a unique temporary name in the same folder (``.<name>.<random>.climb-tmp``),
    is flushed and fsync'ed, then renamed over the target with `os.replace` (atomic on POSIX) and
    the folder fsync'ed. A transaction renames all its files only after every one was written,
    with SIGINT and SIGTERM blocked during the renames, so an interrupt never separates them. A
    transaction of several files is also safe from SIGKILL and power loss inside the renames: it
    first links each old target to a backup (``.<name>.<random>.climb-prev``) and writes a journal
    (``.commit.climb-journal``, naming targets and backups); removing the journal after the renames
    is its commit point. A folder left with a journal (a kill between two renames) is rolled back
    to the previous commit by the next `open()`, which then sweeps the temporaries and backups.
    `Transaction.committed` tells whether the commit happened, also when an interrupt held back
    during the renames is raised right after. An exception before the renames removes the
    temporary files and leaves every target as it was.
    ``atomic_write_bytes(path, data)`` does the same for one file outside a held folder.

Errors
    All are `RunFolderError` (a `RuntimeError`) with a one-line message naming the folder or file;
    OS errors while writing (a full disk, a read-only folder) become `RunFolderError` with the
    OS's reason (``.errno`` keeps the code).
"""

from __future__ import annotations

import contextlib
import fcntl
import json
import os
import secrets
import shutil
import signal
import tempfile
import threading
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import BinaryIO

from evaluation.interrupts import raise_for, signals_held

LOCK_NAME = ".run.lock"
TEMP_SUFFIX = ".climb-tmp"
#: A several-file commit under way: the targets it renames over and their old contents' backups.
JOURNAL_NAME = ".commit.climb-journal"
BACKUP_SUFFIX = ".climb-prev"


def _current_umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


#: Files get the usual mode (0666 less the umask), not mkstemp's private 0600.
FILE_MODE = 0o666 & ~_current_umask()


class RunFolderError(RuntimeError):
    """A run folder cannot be used or written; the message is one line naming it."""

    def __init__(self, message: str, errno: int | None = None) -> None:
        super().__init__(message)
        self.errno = errno


class RunFolderBusy(RunFolderError):
    """Another process holds the folder's lock."""


class RunFolderOccupied(RunFolderError):
    """The folder holds a run and neither overwrite nor resume was asked for."""


def _os_error(action: str, path: Path, exc: OSError) -> RunFolderError:
    reason = exc.strerror or str(exc)
    return RunFolderError(f"{action} {path}: {reason}", errno=exc.errno)


def _fsync_dir(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


class Transaction:
    """Files staged under temporary names, renamed over their targets together by `commit`."""

    def __init__(self, folder: RunFolder) -> None:
        self._folder = folder
        self._staged: list[tuple[Path, Path]] = []  # (temporary, target), in the order written
        #: True once every staged file is renamed over its target (even if an interrupt follows).
        self.committed = False

    def path(self, name: str) -> Path:
        """A fresh temporary path for `name`; whatever is written there replaces `name` at commit."""
        target = self._folder.target(name)
        fd, tmp = self._folder._make_temp(name)
        os.close(fd)
        self._staged.append((Path(tmp), target))
        return Path(tmp)

    def write(self, name: str, fill: Callable[[BinaryIO], None]) -> None:
        """Stage `name` with the bytes `fill(f)` writes to the open binary file `f`."""
        tmp = self.path(name)
        try:
            with open(tmp, "wb") as f:
                fill(f)
        except OSError as exc:
            raise _os_error("cannot write", self._folder.target(name), exc) from None

    def write_bytes(self, name: str, data: bytes) -> None:
        self.write(name, lambda f: f.write(data))

    def write_text(self, name: str, text: str) -> None:
        self.write_bytes(name, text.encode("utf-8"))

    def commit(self) -> None:
        """fsync every staged file, then rename them all with SIGINT/SIGTERM held back."""
        for tmp, target in self._staged:
            try:
                fd = os.open(tmp, os.O_RDONLY)
                try:
                    os.fsync(fd)
                finally:
                    os.close(fd)
            except OSError as exc:
                raise _os_error("cannot write", target, exc) from None
        journal = self._journal() if len(self._staged) > 1 else None
        with signals_held():
            try:
                for tmp, target in self._staged:
                    os.replace(tmp, target)
                    self._folder._temps.discard(tmp)
                self._staged.clear()
                if journal is not None:
                    _fsync_dir(self._folder.path)
                    os.unlink(journal)  # the commit point
                self.committed = True
                self._folder._drop_backups()
                _fsync_dir(self._folder.path)
            except OSError as exc:
                raise _os_error("cannot write", self._folder.path, exc) from None

    def _journal(self) -> Path:
        """Link each existing target to a backup and write the journal naming them (fsync'ed): what
        `RunFolder.open` needs to roll back a commit cut between two renames."""
        folder = self._folder.path
        entries = []
        try:
            for _, target in self._staged:
                backup = None
                if target.exists():
                    backup = f".{target.name}.{secrets.token_hex(6)}{BACKUP_SUFFIX}"
                    try:
                        os.link(target, folder / backup)
                    except OSError:  # a filesystem without hard links: a copy does
                        shutil.copy2(target, folder / backup)
                entries.append([target.name, backup])
        except OSError as exc:
            raise _os_error("cannot write", folder, exc) from None
        atomic_write_bytes(folder / JOURNAL_NAME, json.dumps(entries).encode())
        return folder / JOURNAL_NAME

    def discard(self) -> None:
        for tmp, _ in self._staged:
            self._folder._remove_temp(tmp)
        self._staged.clear()


class RunFolder:
    """An output folder held for one run: lock, clobber guard and atomic writes (module docstring)."""

    def __init__(
        self,
        path: str | os.PathLike[str],
        markers: Sequence[str],
        *,
        overwrite: bool = False,
        resume: bool = False,
        resumable: bool = True,
        products: Sequence[str] = (),
    ) -> None:
        if overwrite and resume:
            raise ValueError("overwrite and resume exclude each other")
        if not markers:
            raise ValueError("a run folder needs at least one marker file name")
        self.path = Path(path)
        self.markers = tuple(markers)
        self.products = tuple(products)
        self.overwrite = overwrite
        self.resume = resume
        self.resumable = resumable
        self._lock_fd: int | None = None
        self._temps: set[Path] = set()
        self._old_sigterm: object = None

    # ------------------------------------------------------------ opening and closing
    def __enter__(self) -> RunFolder:
        self.open()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def open(self) -> RunFolder:
        """Create, lock, sweep stale temporaries, check for a run (see the module docstring)."""
        try:
            self.path.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise _os_error("cannot create output folder", self.path, exc) from None
        if not self.path.is_dir():
            raise RunFolderError(f"output folder {self.path}: not a directory")
        self._lock()
        try:
            self._roll_back_cut_commit()
            self._sweep_stale_temps()
            self._check_run()
            self._install_sigterm()
        except BaseException:
            self._unlock()
            raise
        return self

    def recover(self) -> None:
        """Roll back a commit a kill cut in the folder and sweep its temporaries, under its lock
        (RunFolderBusy if a run holds it), without checking for a run or keeping the folder: for a
        reader that verifies the files before opening the folder. Nothing if there is no folder."""
        if not self.path.is_dir():
            return
        self._lock()
        try:
            self._roll_back_cut_commit()
            self._sweep_stale_temps()
        finally:
            self._unlock()

    def close(self) -> None:
        """Remove this process's temporary files, restore SIGTERM, release the lock."""
        for tmp in list(self._temps):
            self._remove_temp(tmp)
        self._restore_sigterm()
        self._unlock()

    def existing_run(self) -> Path | None:
        """The first marker file present in the folder, or None."""
        for name in self.markers:
            candidate = self.path / name
            if candidate.exists():
                return candidate
        return None

    def _lock(self) -> None:
        lock_path = self.path / LOCK_NAME
        try:
            fd = os.open(lock_path, os.O_RDWR | os.O_CREAT, 0o644)
        except OSError as exc:
            raise _os_error("cannot lock output folder", self.path, exc) from None
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = os.pread(fd, 32, 0).decode("ascii", "replace").strip()
            os.close(fd)
            by = f" (pid {holder})" if holder.isdigit() else ""
            raise RunFolderBusy(
                f"output folder {self.path} is in use by another run{by}: wait for it to end or choose another folder"
            ) from None
        except OSError as exc:
            os.close(fd)
            raise _os_error("cannot lock output folder", self.path, exc) from None
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{os.getpid()}\n".encode("ascii"), 0)
        self._lock_fd = fd

    def _unlock(self) -> None:
        if self._lock_fd is not None:
            os.close(self._lock_fd)  # closing the descriptor releases the flock
            self._lock_fd = None

    def _roll_back_cut_commit(self) -> None:
        """Put back the targets a killed run's commit had renamed over (its journal names them and
        their backups): the folder returns to its previous commit."""
        journal = self.path / JOURNAL_NAME
        if not journal.exists():
            return
        try:
            entries = json.loads(journal.read_text())
            for name, backup in entries:
                target = self.target(name)
                if backup is not None and (Path(backup).name != backup or not backup.endswith(BACKUP_SUFFIX)):
                    raise ValueError(f"not a backup's name: {backup!r}")
                if backup is None:
                    target.unlink(missing_ok=True)  # the commit created it
                elif (self.path / backup).exists():
                    os.replace(self.path / backup, target)
            _fsync_dir(self.path)
            journal.unlink()
            _fsync_dir(self.path)
        except OSError as exc:
            raise _os_error("cannot roll back the cut commit in", self.path, exc) from None
        except (ValueError, TypeError) as exc:
            raise RunFolderError(
                f"{journal}: damaged ({exc}): remove it by hand to keep the files as they are"
            ) from None

    def _drop_backups(self) -> None:
        for backup in self.path.glob(f".*{BACKUP_SUFFIX}"):
            with contextlib.suppress(FileNotFoundError):
                backup.unlink()

    def _sweep_stale_temps(self) -> None:
        # Only temporaries and backups of a dead run can exist here: we hold the lock.
        for stale in self.path.glob(f".*{TEMP_SUFFIX}"):
            with contextlib.suppress(FileNotFoundError):
                stale.unlink()
        self._drop_backups()

    def _check_run(self) -> None:
        found = self.existing_run()
        if self.resume:
            if found is None:
                raise RunFolderError(
                    f"output folder {self.path}: no run to resume (none of {', '.join(self.markers)})"
                )
            return
        if found is None:
            return
        if not self.overwrite:
            options = ("--resume to continue it, " if self.resumable else "") + "--overwrite to replace it"
            raise RunFolderOccupied(
                f"output folder {self.path} holds a run ({found.name} exists): use {options}, or choose a new folder"
            )
        for name in self.markers + self.products:
            try:
                (self.path / name).unlink(missing_ok=True)
            except OSError as exc:
                raise _os_error("cannot remove the old run's", self.path / name, exc) from None

    def _install_sigterm(self) -> None:
        if threading.current_thread() is not threading.main_thread():
            return
        if signal.getsignal(signal.SIGTERM) is signal.SIG_DFL:
            self._old_sigterm = signal.signal(signal.SIGTERM, raise_for)

    def _restore_sigterm(self) -> None:
        if self._old_sigterm is not None:
            signal.signal(signal.SIGTERM, self._old_sigterm)  # type: ignore[arg-type]
            self._old_sigterm = None

    # ------------------------------------------------------------ writing
    def target(self, name: str) -> Path:
        """The path of `name` in the folder; `name` must be a plain file name."""
        if self._lock_fd is None:
            raise RuntimeError(f"run folder {self.path} is not open")
        if not name or Path(name).name != name or name in (".", "..", LOCK_NAME):
            raise ValueError(f"not a plain file name for a run folder: {name!r}")
        return self.path / name

    def _make_temp(self, name: str) -> tuple[int, str]:
        try:
            fd, tmp = tempfile.mkstemp(prefix=f".{name}.", suffix=TEMP_SUFFIX, dir=self.path)
            os.fchmod(fd, FILE_MODE)
        except OSError as exc:
            raise _os_error("cannot write", self.path / name, exc) from None
        self._temps.add(Path(tmp))
        return fd, tmp

    def _remove_temp(self, tmp: Path) -> None:
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()
        self._temps.discard(tmp)

    @contextlib.contextmanager
    def transaction(self) -> Iterator[Transaction]:
        """Stage several files; on a normal exit they are renamed together, on an exception dropped."""
        tx = Transaction(self)
        try:
            yield tx
            tx.commit()
        finally:
            tx.discard()

    @contextlib.contextmanager
    def staged(self, name: str) -> Iterator[Path]:
        """A temporary path to write `name` through (for libraries that take a path). An OSError
        the library raises while writing it (a full disk) is a RunFolderError naming `name`."""
        with self.transaction() as tx:
            tmp = tx.path(name)
            try:
                yield tmp
            except OSError as exc:
                raise _os_error("cannot write", self.target(name), exc) from None

    def write_bytes(self, name: str, data: bytes) -> None:
        """Replace `name` atomically with `data`."""
        with self.transaction() as tx:
            tx.write_bytes(name, data)

    def write_text(self, name: str, text: str) -> None:
        """Replace `name` atomically with `text` (UTF-8)."""
        self.write_bytes(name, text.encode("utf-8"))

    def write_with(self, name: str, fill: Callable[[BinaryIO], None]) -> None:
        """Replace `name` atomically with the bytes `fill(f)` writes to a binary file."""
        with self.transaction() as tx:
            tx.write(name, fill)


def atomic_write_bytes(path: str | os.PathLike[str], data: bytes) -> None:
    """Replace the file `path` atomically with `data`, outside a held `RunFolder` (a single file).

    The same unique-temporary, fsync and `os.replace` as `RunFolder`; the temporary is removed on
    any failure and the old file is left whole. OS errors become `RunFolderError` naming `path`.
    """
    target = Path(path)
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.", suffix=TEMP_SUFFIX, dir=target.parent)
        os.fchmod(fd, FILE_MODE)
    except OSError as exc:
        raise _os_error("cannot write", target, exc) from None
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, target)
        _fsync_dir(target.parent)
    except OSError as exc:
        raise _os_error("cannot write", target, exc) from None
    finally:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
