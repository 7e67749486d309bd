"""Fault injection on climb-train: interrupts (SIGINT, SIGKILL) at random moments, two processes on
one folder, damaged checkpoint and log files, a full disk, a folder that already holds a run.

Each case asserts the exact outcome: the exit code, the one line on stderr, and that nothing saved
was lost or changed (a byte snapshot of the folder) unless the user asked for it.
"""

from __future__ import annotations

import errno
import os
import random
import re
import shutil
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from evaluation.run_folder import TEMP_SUFFIX, Transaction
from train.cli import main
from train.run_store import CHECKPOINT_DIR, read_manifest, verify_checkpoint

ROOT = Path(__file__).resolve().parents[2]
#: A tiny run (as tests/train/test_train.py): 2 envs x 5 UAVs x 32 steps = 320 agent-steps a rollout.
TINY = [
    "n_envs=2", "n_steps=32", "batch_size=64", "n_epochs=1", "net_arch=[8]",
    "total_timesteps=640", "checkpoint_interval=320", "eval.interval=320", "eval.episodes=2",
    "eval.seconds=1.0", "eval.wall_pool_size=2", "progress_bar=false",
    "env_overrides.episode_seconds=1.0", "env_overrides.wall_pool_size=2",  # an episode ends in every rollout
    "env_overrides.wall.length=60.0",
]
ROLLOUT = 320
VECTOR_STEP = 10  #: agent-steps of one step of the vector env
INTERRUPTED = re.compile(r"^climb-train: interrupted: checkpoint of (\d+) agent-steps saved in (.+); "
                         r"continue with --resume (.+)$")


def sets(*extra: str) -> list[str]:
    return [arg for s in [*TINY, *extra] for arg in ("--set", s)]


def new_run(out: Path, *extra: str) -> list[str]:
    return ["--config", str(ROOT / "configs/train/ppo.yaml"), "--out", str(out), *sets(*extra)]


def snapshot(folder: Path) -> dict[str, bytes]:
    """Every file's bytes, but the lock files and TensorBoard's logs."""
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*"))
            if p.is_file() and p.name != ".run.lock" and "tb" not in p.relative_to(folder).parts}


def temporaries(folder: Path) -> list[Path]:
    return sorted(folder.rglob(f".*{TEMP_SUFFIX}"))


def curve_timesteps(folder: Path) -> list[int]:
    return [int(line.split(",")[0]) for line in (folder / "curve.csv").read_text().splitlines()[1:]]


def one_error_line(capsys: pytest.CaptureFixture) -> str:
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1, lines
    return lines[0]


@pytest.fixture(scope="module")
def base_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A finished tiny run of 640 agent-steps (checkpoints at 320 and 640)."""
    out = tmp_path_factory.mktemp("base") / "run"
    assert main(new_run(out)) == 0
    return out


@pytest.fixture
def run_copy(base_run: Path, tmp_path: Path) -> Path:
    copy = tmp_path / "run"
    shutil.copytree(base_run, copy)
    return copy


# ------------------------------------------------------------------ a folder holding a run
def test_out_holding_a_run_is_refused_and_left_alone(run_copy: Path, capsys: pytest.CaptureFixture) -> None:
    before = snapshot(run_copy)
    assert main(new_run(run_copy)) == 2
    line = one_error_line(capsys)
    assert line == (f"climb-train: error: output folder {run_copy} holds a run (manifest.json exists): "
                    "use --resume to continue it, --overwrite to replace it, or choose a new folder")
    assert snapshot(run_copy) == before


def test_overwrite_replaces_the_run(run_copy: Path) -> None:
    assert curve_timesteps(run_copy) == [320, 640]
    assert main([*new_run(run_copy, "total_timesteps=320", "eval.interval=0"), "--overwrite"]) == 0
    assert read_manifest(run_copy).timesteps == 320
    assert curve_timesteps(run_copy) == [320]  # the old curve is gone, not appended to
    assert not (run_copy / "eval.csv").exists()
    assert len(list((run_copy / "tb").iterdir())) == 1
    assert temporaries(run_copy) == []


def test_resume_works_from_another_directory_and_place(run_copy: Path, tmp_path: Path,
                                                      monkeypatch: pytest.MonkeyPatch) -> None:
    moved = tmp_path / "elsewhere" / "moved"
    shutil.move(run_copy, moved)
    monkeypatch.chdir(tmp_path)
    assert main(["--resume", str(moved), "--set", "total_timesteps=960"]) == 0
    assert read_manifest(moved).timesteps == 960
    assert curve_timesteps(moved) == [320, 640, 960]
    assert (moved / "config.yaml").read_text().startswith("env_config: env.yaml\n")


@pytest.mark.parametrize(
    ("argv", "message"),
    [(["--resume", "{run}", "--out", "{run}"], "--resume DIR takes the run's own config: drop --out, --overwrite and --config"),
     (["--set", "total_timesteps=10"], "--out DIR is required for a new run (or --resume DIR)")],
)
def test_contradictory_arguments(run_copy: Path, capsys: pytest.CaptureFixture, argv: list[str], message: str) -> None:
    assert main([a.format(run=run_copy) for a in argv]) == 2
    assert one_error_line(capsys) == f"climb-train: error: {message}"


def test_resume_without_a_checkpoint_is_refused(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    folder = tmp_path / "started"
    folder.mkdir()
    (folder / "config.yaml").write_text("n_envs: 2\n")  # a run killed before its first checkpoint
    assert main(["--resume", str(folder)]) == 2
    assert one_error_line(capsys) == (f"climb-train: error: {folder}/checkpoint/manifest.json is missing: "
                                      f"{folder} has no complete checkpoint to resume")


# ------------------------------------------------------------------ damaged files
def _truncate(data: bytes) -> bytes:
    return data[: len(data) // 2]


def _flip(data: bytes) -> bytes:
    """100 bytes (fewer in a small file) inverted in the middle of the file."""
    n = min(100, max(len(data) // 4, 1))
    mid = len(data) // 2 - n // 2
    return data[:mid] + bytes(b ^ 0xFF for b in data[mid:mid + n]) + data[mid + n:]


DAMAGES = {"truncated": _truncate, "flipped": _flip, "deleted": None}
CKPT = f"{CHECKPOINT_DIR}/"


@pytest.mark.parametrize("damage", sorted(DAMAGES))
@pytest.mark.parametrize(
    ("name", "messages"),
    [
        (f"{CKPT}model.zip", {"*": r"{ckpt}/model\.zip does not match the checkpoint's manifest \(SHA-256 differs\)",
                              "deleted": r"{ckpt}/model\.zip is missing \(the checkpoint of 640 agent-steps lists it\)"}),
        (f"{CKPT}vecnormalize.pkl", {"*": r"{ckpt}/vecnormalize\.pkl does not match the checkpoint's manifest",
                                     "deleted": r"{ckpt}/vecnormalize\.pkl is missing"}),
        (f"{CKPT}policy.pt", {"*": r"{ckpt}/policy\.pt does not match the checkpoint's manifest",
                              "deleted": r"{ckpt}/policy\.pt is missing"}),
        (f"{CKPT}env.yaml", {"*": r"{ckpt}/env\.yaml", "deleted": r"{ckpt}/env\.yaml"}),
        (f"{CKPT}config.yaml", {"*": r"{ckpt}/config\.yaml", "deleted": r"{ckpt}/config\.yaml"}),
        (f"{CKPT}manifest.json", {"*": r"{ckpt}/manifest\.json is damaged \(.*\): not a climb-train-checkpoint/1 manifest",
                                  "deleted": r"{ckpt}/manifest\.json is missing: .* has no complete checkpoint to resume"}),
        ("curve.csv", {"*": r"{run}/curve\.csv no longer holds the rows logged up to the checkpoint of 640 agent-steps"}),
        ("eval.csv", {"*": r"{run}/eval\.csv no longer holds the rows logged up to the checkpoint of 640 agent-steps"}),
    ],
)
def test_damaged_file_refuses_resume_naming_it(run_copy: Path, capsys: pytest.CaptureFixture, name: str,
                                              messages: dict[str, str], damage: str) -> None:
    path = run_copy / name
    if DAMAGES[damage] is None:
        path.unlink()
    else:
        path.write_bytes(DAMAGES[damage](path.read_bytes()))
    before = snapshot(run_copy)
    assert main(["--resume", str(run_copy), "--set", "total_timesteps=960"]) == 2
    line = one_error_line(capsys)
    pattern = messages.get(damage, messages["*"]).format(run=re.escape(str(run_copy)),
                                                         ckpt=re.escape(str(run_copy / CHECKPOINT_DIR)))
    assert line.startswith("climb-train: error: ") and re.search(pattern, line), line
    assert snapshot(run_copy) == before
    assert temporaries(run_copy) == []


def test_rows_logged_after_the_checkpoint_are_dropped_on_resume(run_copy: Path, capsys: pytest.CaptureFixture) -> None:
    """A run killed after logging 960 but before checkpointing it: the row goes, 960 is logged once."""
    with open(run_copy / "curve.csv", "a") as f:
        f.write("960,1.0,2.0\n9")  # a row past the checkpoint and a torn one
    assert main(["--resume", str(run_copy), "--set", "total_timesteps=960"]) == 0
    assert "resuming from 640 agent-steps (2 log row(s) written after that checkpoint dropped)" in capsys.readouterr().out
    steps = curve_timesteps(run_copy)
    assert steps == [320, 640, 960]
    assert "960,1.0,2.0" not in (run_copy / "curve.csv").read_text()


# ------------------------------------------------------------------ a full disk
def _disk_full_for(monkeypatch: pytest.MonkeyPatch, names: set[str] | None) -> None:
    """Writes of `names` (None: every file) through evaluation.run_folder fail with ENOSPC."""
    original = Transaction.write

    def write(self: Transaction, name: str, fill) -> None:  # noqa: ANN001
        if names is not None and name not in names:
            return original(self, name, fill)

        def full(f) -> None:  # noqa: ANN001
            f.write(b"partial")
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        return original(self, name, full)

    monkeypatch.setattr(Transaction, "write", write)


def test_full_disk_at_start_changes_nothing(run_copy: Path, capsys: pytest.CaptureFixture,
                                            monkeypatch: pytest.MonkeyPatch) -> None:
    before = snapshot(run_copy)
    _disk_full_for(monkeypatch, None)
    assert main(["--resume", str(run_copy), "--set", "total_timesteps=960"]) == 2
    line = one_error_line(capsys)
    assert re.fullmatch(rf"climb-train: error: cannot write {re.escape(str(run_copy))}/\S+: No space left on device", line)
    assert snapshot(run_copy) == before
    assert temporaries(run_copy) == []


def test_full_disk_at_a_checkpoint_keeps_the_previous_one(run_copy: Path, capsys: pytest.CaptureFixture,
                                                          monkeypatch: pytest.MonkeyPatch) -> None:
    before = snapshot(run_copy / CHECKPOINT_DIR)
    _disk_full_for(monkeypatch, {"model.zip"})
    assert main(["--resume", str(run_copy), "--set", "total_timesteps=960"]) == 2
    line = one_error_line(capsys)
    assert line == f"climb-train: error: cannot write {run_copy / CHECKPOINT_DIR / 'model.zip'}: No space left on device"
    assert snapshot(run_copy / CHECKPOINT_DIR) == before  # the checkpoint of 640 is whole
    assert temporaries(run_copy) == []
    monkeypatch.undo()
    assert main(["--resume", str(run_copy), "--set", "total_timesteps=960", "--set", "eval.interval=0"]) == 0
    assert curve_timesteps(run_copy) == [320, 640, 960]


# ------------------------------------------------------------------ interrupts and a second process
def _start(out: Path) -> subprocess.Popen:
    """climb-train in a subprocess, long enough to be interrupted (checkpoints every rollout)."""
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    argv = [sys.executable, "-m", "train.cli", *new_run(out, "total_timesteps=100000000", "eval.interval=0")]
    return subprocess.Popen(argv, cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _wait_for_checkpoint(process: subprocess.Popen, out: Path) -> None:
    manifest = out / CHECKPOINT_DIR / "manifest.json"
    deadline = time.monotonic() + 600  # a wait limit on a loaded machine, not a timing assertion
    while not manifest.exists():
        if process.poll() is not None:
            raise AssertionError(f"climb-train ended early: {process.communicate()}")
        if time.monotonic() > deadline:
            process.kill()
            raise AssertionError("no checkpoint within the wait limit")
        time.sleep(0.2)


def _assert_resumes_without_duplicates(out: Path) -> None:
    done = read_manifest(out).timesteps
    kept = (out / "curve.csv").read_bytes()[: read_manifest(out).logs["curve.csv"].size]
    assert main(["--resume", str(out), "--set", f"total_timesteps={done + ROLLOUT}", "--set", "eval.interval=0"]) == 0
    assert read_manifest(out).timesteps == done + ROLLOUT
    assert (out / "curve.csv").read_bytes().startswith(kept)  # nothing logged before the checkpoint is lost
    steps = curve_timesteps(out)
    assert steps == sorted(set(steps)) and steps[-1] == done + ROLLOUT
    assert temporaries(out) == []


def test_sigint_at_a_random_moment_saves_and_a_second_process_is_refused(tmp_path: Path,
                                                                         capsys: pytest.CaptureFixture) -> None:
    out = tmp_path / "run"
    seed = random.randrange(2**32)
    process = _start(out)
    try:
        _wait_for_checkpoint(process, out)
        # A second process on the folder fails at once, whatever it asks for, and changes nothing.
        for argv in (["--resume", str(out)], [*new_run(out), "--overwrite"]):
            assert main(argv) == 2
            assert one_error_line(capsys) == (f"climb-train: error: output folder {out} is in use by another run "
                                              f"(pid {process.pid}): wait for it to end or choose another folder")
        time.sleep(random.Random(seed).uniform(0.0, 3.0))
        process.send_signal(signal.SIGINT)
        _, err = process.communicate(timeout=600)
    finally:
        process.kill()
    assert process.returncode == 130, (seed, err)
    assert "Traceback" not in err, (seed, err)
    lines = [line for line in err.splitlines() if line.startswith("climb-train:")]
    assert len(lines) == 1, (seed, err)
    match = INTERRUPTED.match(lines[0])
    assert match and match.group(2) == str(out / CHECKPOINT_DIR) and match.group(3) == str(out), (seed, lines)
    saved = int(match.group(1))
    manifest, _ = verify_checkpoint(out, ())
    assert manifest.timesteps == saved and saved >= ROLLOUT
    assert all(step <= saved for step in curve_timesteps(out))
    assert temporaries(out) == []
    _assert_resumes_without_duplicates(out)


def test_sigkill_at_a_random_moment_leaves_a_consistent_checkpoint(tmp_path: Path) -> None:
    out = tmp_path / "run"
    seed = random.randrange(2**32)
    process = _start(out)
    try:
        _wait_for_checkpoint(process, out)
        time.sleep(random.Random(seed).uniform(0.0, 3.0))
    finally:
        process.kill()
        process.communicate(timeout=600)
    manifest, _ = verify_checkpoint(out, ())  # model, statistics, policy, config and logs agree
    assert manifest.timesteps % 10 == 0 and manifest.timesteps >= ROLLOUT, seed
    _assert_resumes_without_duplicates(out)  # also sweeps the killed run's temporaries


def test_interrupt_while_loading_is_one_line(monkeypatch: pytest.MonkeyPatch, tmp_path: Path,
                                             capsys: pytest.CaptureFixture) -> None:
    def interrupted(*_args: object, **_kwargs: object) -> None:
        raise KeyboardInterrupt

    monkeypatch.setattr("train.session.run_training", interrupted)
    assert main(new_run(tmp_path / "never")) == 130
    assert one_error_line(capsys) == "climb-train: interrupted before training started: nothing new saved"


@pytest.mark.parametrize(
    ("option", "message"),
    [("env_overrides.n_agents=10000000000", r"n_agents must be <= 1024, got 10000000000"),
     ("env_overrides.geometry.shs_radius=1e9", r"geometry.shs_radius \(1000000000.0\) .* within safety.lost_distance"),
     ("env_overrides.n_agents=80", r"n_agents \(80\) cannot fit"),
     ("learning_rate=nan", r"'learning_rate' must be a finite number, got nan")],
)
def test_bad_scenario_is_one_error_line(tmp_path: Path, capsys: pytest.CaptureFixture, option: str, message: str) -> None:
    out = tmp_path / "never"
    assert main(new_run(out, option)) == 2
    line = one_error_line(capsys)
    assert line.startswith("climb-train: error: ") and re.search(message, line), line
    assert not out.exists()


def test_sigint_inside_torchs_zip_writer_is_held_until_the_model_is_serialised(tmp_path: Path) -> None:
    # The flake this pins down: Ctrl-C landing inside torch.save's zip writer came out as
    # "RuntimeError: unexpected pos" (exit 1, a traceback), not as an interrupt that saves.
    out = tmp_path / "run"
    script = textwrap.dedent(f"""
        import os, signal, sys
        import zipfile
        import torch
        from train.cli import main
        real_write, real_save = zipfile._ZipWriteFile.write, torch.save
        saving, writes = [], []

        def save(*args, **kwargs):
            saving.append(1)
            try:
                return real_save(*args, **kwargs)
            finally:
                saving.pop()

        def write_and_interrupt(self, data):
            if saving:
                writes.append(1)
                if len(writes) == 2:  # the first checkpoint's model.zip, inside torch's zip writer
                    os.kill(os.getpid(), signal.SIGINT)
            return real_write(self, data)

        torch.save, zipfile._ZipWriteFile.write = save, write_and_interrupt
        sys.exit(main({new_run(out, "total_timesteps=100000000", "eval.interval=0")!r}))
    """)
    proc = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=600,
                          cwd=ROOT, env={**os.environ, "PYTHONPATH": str(ROOT)})
    assert proc.returncode == 130, proc.stderr
    assert "Traceback" not in proc.stderr, proc.stderr
    lines = [line for line in proc.stderr.splitlines() if line.startswith("climb-train:")]
    assert len(lines) == 1 and INTERRUPTED.match(lines[0]), proc.stderr
    manifest, _ = verify_checkpoint(out, ())
    # Noted during the checkpoint at the first rollout's end, raised at the next step's safe point.
    assert manifest.timesteps == int(INTERRUPTED.match(lines[0]).group(1)) == ROLLOUT + VECTOR_STEP
    assert temporaries(out) == []
