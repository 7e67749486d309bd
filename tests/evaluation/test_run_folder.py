"""evaluation.run_folder: the clobber guard, the lock, atomic writes and temp-file cleanup."""

from __future__ import annotations

import errno
import os
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from evaluation import run_folder
from evaluation.run_folder import (
    LOCK_NAME,
    TEMP_SUFFIX,
    RunFolder,
    RunFolderBusy,
    RunFolderError,
    RunFolderOccupied,
)
from evaluation.interrupts import Terminated
from evaluation.output import RunDamaged, verify_run

MARKERS = ("metrics.json", "steps.csv")
ROOT = Path(__file__).resolve().parents[2]


def temps(folder: Path) -> list[Path]:
    return sorted(folder.glob(f".*{TEMP_SUFFIX}"))


def test_fresh_folder_is_created_written_and_left_clean(tmp_path):
    out = tmp_path / "a" / "b"
    with RunFolder(out, MARKERS) as folder:
        folder.write_text("metrics.json", "{}")
        folder.write_with("steps.csv", lambda f: f.write(b"x\n1\n"))
        with folder.staged("model.zip") as tmp:
            assert tmp.parent == out and tmp.name.endswith(TEMP_SUFFIX)
            tmp.write_bytes(b"zip")
    assert (out / "metrics.json").read_text() == "{}"
    assert (out / "steps.csv").read_bytes() == b"x\n1\n"
    assert (out / "model.zip").read_bytes() == b"zip"
    assert temps(out) == []
    assert sorted(p.name for p in out.iterdir()) == sorted([LOCK_NAME, "metrics.json", "steps.csv", "model.zip"])


@pytest.mark.parametrize("resumable", [True, False])
def test_a_folder_holding_a_run_is_refused_naming_it_and_the_file(tmp_path, resumable):
    (tmp_path / "steps.csv").write_text("old")
    with pytest.raises(RunFolderOccupied) as info:
        RunFolder(tmp_path, MARKERS, resumable=resumable).open()
    message = str(info.value)
    assert str(tmp_path) in message and "steps.csv exists" in message
    assert "--overwrite" in message and "new folder" in message
    assert ("--resume" in message) is resumable
    assert "\n" not in message
    assert (tmp_path / "steps.csv").read_text() == "old"
    # The refusal released the lock: the same folder opens with overwrite.
    with RunFolder(tmp_path, MARKERS, overwrite=True):
        pass


def test_overwrite_removes_markers_and_products_only(tmp_path):
    for name in ("metrics.json", "steps.csv", "episode_0.png", "notes.txt"):
        (tmp_path / name).write_text(name)
    with RunFolder(tmp_path, MARKERS, overwrite=True, products=("episode_0.png",)) as folder:
        assert folder.existing_run() is None
    assert sorted(p.name for p in tmp_path.iterdir()) == [LOCK_NAME, "notes.txt"]


def test_resume_needs_a_run_and_keeps_it(tmp_path):
    with pytest.raises(RunFolderError, match="no run to resume"):
        RunFolder(tmp_path, MARKERS, resume=True).open()
    (tmp_path / "metrics.json").write_text("kept")
    with RunFolder(tmp_path, MARKERS, resume=True) as folder:
        assert folder.existing_run() == tmp_path / "metrics.json"
    assert (tmp_path / "metrics.json").read_text() == "kept"
    with pytest.raises(ValueError):
        RunFolder(tmp_path, MARKERS, resume=True, overwrite=True)


def test_a_second_holder_fails_at_once_then_succeeds_after_close(tmp_path):
    first = RunFolder(tmp_path, MARKERS).open()
    with pytest.raises(RunFolderBusy) as info:
        RunFolder(tmp_path, MARKERS).open()
    assert str(tmp_path) in str(info.value) and f"pid {os.getpid()}" in str(info.value)
    first.close()
    RunFolder(tmp_path, MARKERS).open().close()


def test_a_second_process_fails_at_once_with_one_line(tmp_path):
    holder = RunFolder(tmp_path, MARKERS).open()
    try:
        code = f"from evaluation.run_folder import RunFolder; RunFolder({str(tmp_path)!r}, ('metrics.json',)).open()"
        proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60,
                              env={**os.environ, "PYTHONPATH": str(ROOT)})
    finally:
        holder.close()
    assert proc.returncode == 1
    last = proc.stderr.strip().splitlines()[-1]
    assert last.startswith("evaluation.run_folder.RunFolderBusy: output folder") and "in use by another run" in last


@pytest.mark.parametrize("failure", [ValueError("boom"), KeyboardInterrupt(), OSError(errno.ENOSPC, "No space left on device")])
def test_a_failed_write_leaves_the_target_and_no_temporary(tmp_path, failure):
    with RunFolder(tmp_path, MARKERS) as folder:
        folder.write_text("metrics.json", "v1")

        def fill(f):
            f.write(b"partial")
            raise failure

        expected = RunFolderError if isinstance(failure, OSError) else type(failure)
        with pytest.raises(expected) as info:
            with folder.transaction() as tx:
                tx.write_text("steps.csv", "new")
                tx.write("metrics.json", fill)
        if isinstance(failure, OSError):
            assert info.value.errno == errno.ENOSPC
            assert "metrics.json" in str(info.value) and "No space left" in str(info.value)
        assert temps(tmp_path) == []
    assert (tmp_path / "metrics.json").read_text() == "v1"
    assert not (tmp_path / "steps.csv").exists()


def test_close_removes_temporaries_of_an_unfinished_staging(tmp_path):
    folder = RunFolder(tmp_path, MARKERS).open()
    tx = run_folder.Transaction(folder)
    tx.path("model.zip").write_bytes(b"half")
    assert len(temps(tmp_path)) == 1
    folder.close()
    assert temps(tmp_path) == []


def test_stale_temporaries_of_a_killed_run_are_swept_at_open(tmp_path):
    stale = tmp_path / f".steps.csv.abc123{TEMP_SUFFIX}"
    stale.write_text("junk")
    (tmp_path / ".hidden-user-file").write_text("mine")
    with RunFolder(tmp_path, MARKERS):
        pass
    assert not stale.exists() and (tmp_path / ".hidden-user-file").exists()


@pytest.mark.parametrize("earlier_commit", [True, False])
def test_a_kill_between_two_renames_is_rolled_back_at_the_next_open(tmp_path, earlier_commit):
    # A process that dies (os._exit: no cleanup, as SIGKILL) right after the first rename of a commit.
    script = textwrap.dedent(f"""
        import os
        from evaluation import run_folder
        real_replace = os.replace
        with run_folder.RunFolder({str(tmp_path)!r}, ("metrics.json",)) as folder:
            if {earlier_commit!r}:
                with folder.transaction() as tx:
                    tx.write_text("steps.csv", "s1")
                    tx.write_text("metrics.json", "m1")

            def replace_then_die(src, dst):
                real_replace(src, dst)
                if not str(dst).endswith("climb-journal"):
                    os._exit(9)

            run_folder.os.replace = replace_then_die
            with folder.transaction() as tx:
                tx.write_text("steps.csv", "s2")
                tx.write_text("metrics.json", "m2")
    """)
    proc = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=60,
                          env={**os.environ, "PYTHONPATH": str(ROOT)})
    assert proc.returncode == 9, proc.stderr
    # The cut state: the new steps.csv beside the old metrics.json, and the journal.
    assert (tmp_path / "steps.csv").read_text() == "s2"
    assert (tmp_path / run_folder.JOURNAL_NAME).exists()
    with pytest.raises(RunDamaged, match="a commit was cut short by a kill"):
        verify_run(tmp_path)
    if earlier_commit:  # a reader's recovery (for verifying before opening) does the same roll-back
        RunFolder(tmp_path, MARKERS).recover()
        assert (tmp_path / "steps.csv").read_text() == "s1" and not (tmp_path / run_folder.JOURNAL_NAME).exists()
    with RunFolder(tmp_path, MARKERS, resume=earlier_commit) as folder:
        if earlier_commit:
            assert (tmp_path / "steps.csv").read_text() == "s1" and (tmp_path / "metrics.json").read_text() == "m1"
        else:
            assert not (tmp_path / "steps.csv").exists() and not (tmp_path / "metrics.json").exists()
        assert sorted(p.name for p in tmp_path.iterdir()) == sorted(
            [LOCK_NAME] + (["metrics.json", "steps.csv"] if earlier_commit else []))
        with folder.transaction() as tx:  # a commit that is not cut leaves no journal and no backup
            tx.write_text("steps.csv", "s3")
            tx.write_text("metrics.json", "m3")
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted([LOCK_NAME, "metrics.json", "steps.csv"])


@pytest.mark.parametrize("journal", ['[["steps.csv", "../outside.climb-prev"]]', '{"not": "a list"}', "[[1, 2"])
def test_a_damaged_journal_is_refused_naming_it_and_nothing_moves(tmp_path, journal):
    (tmp_path / "steps.csv").write_text("s1")
    (tmp_path.parent / "outside.climb-prev").write_text("not mine to move")
    (tmp_path / run_folder.JOURNAL_NAME).write_text(journal)
    with pytest.raises(RunFolderError, match=r"commit\.climb-journal: damaged .*remove it by hand"):
        RunFolder(tmp_path, MARKERS, resume=True).open()
    assert (tmp_path / "steps.csv").read_text() == "s1"
    assert (tmp_path.parent / "outside.climb-prev").read_text() == "not mine to move"
    assert (tmp_path / run_folder.JOURNAL_NAME).read_text() == journal


def test_an_interrupt_during_the_renames_is_held_until_all_are_done(tmp_path):
    # In a fresh process, so that the code runs in the main thread (where Python handles signals).
    script = textwrap.dedent(f"""
        import os, signal
        from pathlib import Path
        from evaluation import run_folder
        real_replace = os.replace
        calls = []

        def replace_and_interrupt(src, dst):
            if Path(dst).name == run_folder.JOURNAL_NAME:  # written before the renames
                return real_replace(src, dst)
            calls.append(Path(dst).name)
            if len(calls) == 1:
                os.kill(os.getpid(), signal.SIGINT)
            real_replace(src, dst)

        with run_folder.RunFolder({str(tmp_path)!r}, ("metrics.json",)) as folder:
            run_folder.os.replace = replace_and_interrupt
            try:
                with folder.transaction() as tx:
                    tx.write_text("steps.csv", "s")
                    tx.write_text("metrics.json", "m")
            except KeyboardInterrupt:
                print("interrupted after", ",".join(calls))
    """)
    proc = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=60,
                          env={**os.environ, "PYTHONPATH": str(ROOT)})
    assert proc.stdout.strip() == "interrupted after steps.csv,metrics.json", proc.stderr
    assert (tmp_path / "steps.csv").read_text() == "s" and (tmp_path / "metrics.json").read_text() == "m"
    assert temps(tmp_path) == []


def test_sigterm_unwinds_and_removes_temporaries(tmp_path):
    script = textwrap.dedent(f"""
        import sys, time
        from evaluation.interrupts import Terminated
        from evaluation.run_folder import RunFolder
        with RunFolder({str(tmp_path)!r}, ("metrics.json",)) as folder:
            folder.write_text("metrics.json", "v1")
            try:
                with folder.staged("metrics.json") as tmp:
                    tmp.write_text("v2-partial")
                    print("ready", flush=True)
                    time.sleep(60)
            except Terminated as exc:
                print("terminated", exc.signum, flush=True)
                sys.exit(143)
    """)
    proc = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE, text=True,
                            env={**os.environ, "PYTHONPATH": str(ROOT)})
    assert proc.stdout.readline().strip() == "ready"
    proc.send_signal(signal.SIGTERM)
    out, _ = proc.communicate(timeout=60)
    assert proc.returncode == 143 and out.strip() == f"terminated {int(signal.SIGTERM)}"
    assert (tmp_path / "metrics.json").read_text() == "v1"
    assert temps(tmp_path) == []


def test_sigterm_handler_is_restored_after_close(tmp_path):
    before = signal.getsignal(signal.SIGTERM)
    with RunFolder(tmp_path, MARKERS):
        if before is signal.SIG_DFL:
            assert signal.getsignal(signal.SIGTERM) is not signal.SIG_DFL
    assert signal.getsignal(signal.SIGTERM) is before
    assert issubclass(Terminated, KeyboardInterrupt)


@pytest.mark.parametrize("name", ["../x", "a/b", "", LOCK_NAME, ".."])
def test_only_plain_file_names_are_written(tmp_path, name):
    with RunFolder(tmp_path, MARKERS) as folder:
        with pytest.raises(ValueError):
            folder.write_text(name, "x")


def test_unwritable_parent_is_one_clear_error(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("")
    with pytest.raises(RunFolderError) as info:
        RunFolder(blocker / "out", MARKERS).open()
    assert str(blocker / "out") in str(info.value)


@settings(max_examples=30, deadline=None)
@given(st.lists(st.tuples(st.sampled_from(["a.txt", "b.txt", "c.bin"]), st.binary(max_size=64), st.booleans()),
                min_size=1, max_size=12))
def test_the_folder_holds_the_last_successful_write_of_each_name(tmp_path_factory, writes):
    out = tmp_path_factory.mktemp("prop")
    expected: dict[str, bytes] = {}
    with RunFolder(out, ("never",)) as folder:
        for name, data, fails in writes:
            def fill(f, data=data, fails=fails):
                f.write(data)
                if fails:
                    raise ValueError("injected")
            try:
                folder.write_with(name, fill)
                expected[name] = data
            except ValueError:
                pass
    assert {p.name: p.read_bytes() for p in out.iterdir() if p.name != LOCK_NAME} == expected
