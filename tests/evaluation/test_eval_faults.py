"""Fault injection on climb-eval: interrupts and kills at random moments, two processes on one
folder, damaged policy files and run files, a full disk. Each case asserts its exact outcome."""

from __future__ import annotations

import csv
import errno
import json
import os
import random
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import torch

from climb_env.config.schema import load_config
from climb_env.sim.task import observation_slices
from evaluation import cli
from evaluation.output import RunDamaged, verify_run
from evaluation.policy_file import build_payload, payload_digest, save_policy
from evaluation.run_folder import BACKUP_SUFFIX, JOURNAL_NAME, TEMP_SUFFIX

ROOT = Path(__file__).resolve().parents[2]
N_AGENTS = 5
#: Episodes of a run that is still going when the signal comes.
LONG = 2000
FAST = ["--config", "paper", "--seed", "3", "--no-progress", "--set", "episode_seconds=1"]


def temps(folder: Path) -> list[Path]:
    return sorted(folder.glob(f".*{TEMP_SUFFIX}"))


def assert_consistent(out: Path) -> dict:
    """metrics.json and steps.csv whole and holding the same episodes, row for row."""
    doc = verify_run(out)
    with open(out / "steps.csv") as f:
        rows = list(csv.DictReader(f))
    per_episode: dict[int, int] = {}
    for r in rows:
        per_episode[int(float(r["episode"]))] = per_episode.get(int(float(r["episode"])), 0) + 1
    assert per_episode == {e["episode"]: e["steps"] * N_AGENTS for e in doc["episodes"]}
    assert len(rows) == doc["steps_rows"] and doc["episodes_done"] == len(doc["episodes"])
    return doc


def eval_in_process(out: Path, *extra: str, policy: str = "random", episodes: int = 2) -> int:
    return cli.main(["--policy", policy, "--episodes", str(episodes), "--out", str(out), *FAST, *extra])


def start(out: Path, episodes: int = LONG) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "evaluation.cli", "--policy", "random", "--episodes", str(episodes), "--envs", "1",
         "--out", str(out), *FAST],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT,
        env={**os.environ, "PYTHONPATH": str(ROOT)},
    )


def wait_for_first_episode(proc: subprocess.Popen, out: Path) -> None:
    deadline = time.monotonic() + 900
    while not (out / "metrics.json").exists():
        assert proc.poll() is None, proc.stderr.read()
        assert time.monotonic() < deadline
        time.sleep(0.05)


# ---------------------------------------------------------------------------- interrupts
@pytest.mark.parametrize("moment", [0, 1])
def test_sigint_at_a_random_moment_keeps_the_finished_episodes(tmp_path, moment):
    out = tmp_path / "out"
    proc = start(out)
    wait_for_first_episode(proc, out)
    time.sleep(random.Random(moment).uniform(0.0, 1.5))
    proc.send_signal(signal.SIGINT)
    stdout, stderr = proc.communicate(timeout=600)
    doc = assert_consistent(out)
    assert temps(out) == []
    if proc.returncode == 0:  # it finished before the signal
        assert doc["episodes_done"] == LONG
    else:
        assert proc.returncode == 130, stderr
        assert f"interrupted; {doc['episodes_done']} finished episode(s) are in {out}" in stderr
        assert "Traceback" not in stderr, stderr
        assert 1 <= doc["episodes_done"] < LONG


@pytest.mark.parametrize("moment", [0, 1])
def test_sigkill_at_a_random_moment_leaves_a_consistent_folder(tmp_path, moment):
    out = tmp_path / "out"
    proc = start(out)
    wait_for_first_episode(proc, out)
    time.sleep(random.Random(10 + moment).uniform(0.0, 1.5))
    proc.kill()
    proc.communicate(timeout=600)
    assert proc.returncode in (-signal.SIGKILL, 0)
    # A killed run cannot clean up; the next run on the folder rolls back a commit the kill cut
    # between its renames, sweeps the temporaries, and refuses to touch the run itself.
    assert eval_in_process(out) == 2
    assert temps(out) == [] and list(out.glob(f".*{BACKUP_SUFFIX}")) == [] and not (out / JOURNAL_NAME).exists()
    before = {name: (out / name).read_bytes() for name in ("metrics.json", "steps.csv")}
    assert_consistent(out)
    assert eval_in_process(out) == 2
    assert {name: (out / name).read_bytes() for name in before} == before


def test_a_second_process_on_the_folder_fails_at_once_and_changes_nothing(tmp_path):
    out = tmp_path / "out"
    first = start(out)
    wait_for_first_episode(first, out)
    second = subprocess.run(
        [sys.executable, "-m", "evaluation.cli", "--policy", "random", "--episodes", "2", "--out", str(out),
         "--overwrite", *FAST],
        capture_output=True, text=True, cwd=ROOT, env={**os.environ, "PYTHONPATH": str(ROOT)}, timeout=900,
    )
    first.send_signal(signal.SIGINT)
    _, first_err = first.communicate(timeout=600)
    assert second.returncode == 2
    assert second.stderr.strip().splitlines() == [
        f"climb-eval: error: output folder {out} is in use by another run (pid {first.pid}): "
        "wait for it to end or choose another folder"
    ]
    doc = assert_consistent(out)
    assert first.returncode in (0, 130)
    assert doc["episodes_requested"] == LONG and [e["seed"] for e in doc["episodes"]] == [
        3 + e["episode"] for e in doc["episodes"]
    ]


# ---------------------------------------------------------------------------- run folders
@pytest.fixture(scope="module")
def finished_run(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("run") / "out"
    assert eval_in_process(out) == 0
    return out


def test_a_folder_holding_a_run_is_refused_unless_overwrite(finished_run, tmp_path, capsys):
    out = tmp_path / "copy"
    out.mkdir()
    for name in ("metrics.json", "steps.csv"):
        (out / name).write_bytes((finished_run / name).read_bytes())
    saved = (out / "metrics.json").read_bytes()
    assert eval_in_process(out, "--seed", "9") == 2
    err = capsys.readouterr().err.strip()
    assert err == (f"climb-eval: error: output folder {out} holds a run (metrics.json exists): "
                   "use --overwrite to replace it, or choose a new folder")
    assert (out / "metrics.json").read_bytes() == saved
    assert eval_in_process(out, "--seed", "9", "--overwrite") == 0
    doc = assert_consistent(out)
    assert [e["seed"] for e in doc["episodes"]] == [9, 10]


def _damaged_copy(src: Path, dst: Path, name: str, how: str) -> Path:
    dst.mkdir()
    for n in ("metrics.json", "steps.csv"):
        (dst / n).write_bytes((src / n).read_bytes())
    data = bytearray((dst / name).read_bytes())
    if how == "truncate":
        data = data[: len(data) // 2]
    elif name == "metrics.json":  # a digit of a number: still valid JSON
        at = data.index(b'"mean_distance": ') + len(b'"mean_distance": ') + 2
        data[at] = ord("0") + (data[at] - ord("0") + 1) % 10
    else:
        data[len(data) // 2] ^= 0x01
    (dst / name).write_bytes(bytes(data))
    return dst


@pytest.mark.parametrize(
    "name, how, message",
    [
        ("steps.csv", "flip", "steps.csv: does not match metrics.json (damaged, truncated or from another run)"),
        ("steps.csv", "truncate", "steps.csv: does not match metrics.json (damaged, truncated or from another run)"),
        ("metrics.json", "flip", "metrics.json: damaged (SHA-256 mismatch)"),
        ("metrics.json", "truncate", "metrics.json: damaged (not JSON"),
    ],
)
def test_damaged_run_files_are_found_by_verify(finished_run, tmp_path, capsys, name, how, message):
    assert cli.main(["--verify", str(finished_run)]) == 0
    capsys.readouterr()
    damaged = _damaged_copy(finished_run, tmp_path / "d", name, how)
    with pytest.raises(RunDamaged, match=message.replace("(", r"\(").replace(")", r"\)")):
        verify_run(damaged)
    assert cli.main(["--verify", str(damaged)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f"climb-eval: error: {damaged / name}: ")


def test_steps_of_another_run_do_not_pass(finished_run, tmp_path):
    other = tmp_path / "other"
    assert eval_in_process(other, "--seed", "20") == 0
    (other / "steps.csv").write_bytes((finished_run / "steps.csv").read_bytes())
    with pytest.raises(RunDamaged, match="from another run"):
        verify_run(other)


def test_a_full_disk_keeps_the_finished_episodes(tmp_path, monkeypatch, capsys):
    def no_space(*_a, **_k):
        raise OSError(errno.ENOSPC, "No space left on device")

    # steps.csv is copied forward from the second episode on: that write hits the full disk.
    monkeypatch.setattr(cli.shutil, "copyfileobj", no_space)
    out = tmp_path / "out"
    assert eval_in_process(out, "--envs", "1", episodes=3) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [f"climb-eval: error: cannot write {out / 'steps.csv'}: No space left on device "
                   f"(1 finished episode(s) kept in {out})"]
    assert assert_consistent(out)["episodes_done"] == 1
    assert temps(out) == []


# ---------------------------------------------------------------------------- policy files
def _policy_file(path: Path) -> dict:
    config = load_config("paper")
    obs_dim = observation_slices(config)["shs"].stop
    g = torch.Generator().manual_seed(0)
    layers = [(0.1 * torch.randn(8, obs_dim, generator=g), torch.zeros(8)), (0.1 * torch.randn(4, 8, generator=g),
                                                                             torch.zeros(4))]
    payload = build_payload(layers, "tanh", False, np.zeros(obs_dim), np.ones(obs_dim), 10.0, 1e-8, config)
    save_policy(path, payload)
    return payload


def test_a_sound_policy_file_runs(tmp_path):
    path = tmp_path / "policy.pt"
    _policy_file(path)
    assert eval_in_process(tmp_path / "out", policy=str(path), episodes=1) == 0
    assert assert_consistent(tmp_path / "out")["policy"] == str(path)


@pytest.mark.parametrize(
    "damage, message",
    [
        ("flip", "SHA-256 mismatch, the file was changed or damaged after saving"),
        ("truncate", "is not a readable policy file (truncated or damaged"),
        ("no_epsilon", "missing entry 'epsilon'"),
        ("n_agents", "--set n_agents=4 contradicts policy {path}, which was trained with n_agents=5: "
                     "a policy cannot adapt to it"),
        ("action_type", "--set action_type=velocity contradicts policy {path}, which was trained with "
                        "action_type=waypoint (without the --set, the policy's is applied)"),
    ],
)
def test_a_damaged_or_unfit_policy_file_is_one_error_line(tmp_path, capsys, damage, message):
    path = tmp_path / "policy.pt"
    payload = _policy_file(path)
    extra: list[str] = []
    if damage == "flip":
        data = bytearray(path.read_bytes())
        at = data.find(payload["layers"][0][0].numpy().tobytes())
        data[at + 17] ^= 0x10
        path.write_bytes(bytes(data))
    elif damage == "truncate":
        path.write_bytes(path.read_bytes()[:-200])
    elif damage == "no_epsilon":
        sealed = {k: v for k, v in payload.items() if k != "epsilon"}
        sealed["sha256"] = payload_digest(sealed)
        torch.save(sealed, path)
    elif damage == "n_agents":
        extra = ["--set", "n_agents=4"]
    else:
        extra = ["--set", "action_type=velocity"]
    out = tmp_path / "out"
    assert eval_in_process(out, *extra, policy=str(path), episodes=1) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("climb-eval: error: ") and str(path) in err[0]
    assert message.format(path=path) in err[0]
    assert not (out / "metrics.json").exists()


def test_a_shipped_policy_resolves_by_name(tmp_path):
    out = tmp_path / "out"
    assert eval_in_process(out, policy="ppo_waypoint", episodes=1) == 0
    assert json.loads((out / "metrics.json").read_text())["policy"] == "ppo_waypoint"
