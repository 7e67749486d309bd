"""Interrupts at safe points (`evaluation.interrupts`): the context manager itself, then both CLIs
with a signal arriving in the middle of a simulation step, where numba may be compiling (an
interrupt there came out of climb-eval as exit status 1 in CI)."""

from __future__ import annotations

import signal
from pathlib import Path

import pytest

from climb_env.sim.core import ClimbCore
from climb_env.vec_env import ClimbVecEnv
from evaluation import cli
from evaluation.interrupts import Terminated, interrupts_at_safe_points, signals_held
from evaluation.output import verify_run
from tests.train.test_train_faults import INTERRUPTED, VECTOR_STEP, new_run
from train.cli import main as train_main
from train.run_store import read_manifest

FAST = ["--config", "paper", "--seed", "3", "--no-progress", "--set", "episode_seconds=1"]


def test_a_signal_waits_for_the_check_and_handlers_come_back():
    before = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    ran_on = False
    with pytest.raises(KeyboardInterrupt):
        with interrupts_at_safe_points() as check:
            check()  # nothing noted: no effect
            signal.raise_signal(signal.SIGINT)
            ran_on = True
            check()
    assert ran_on
    assert {s: signal.getsignal(s) for s in before} == before


def test_sigterm_is_raised_as_terminated_with_its_number():
    with pytest.raises(Terminated) as caught:
        with interrupts_at_safe_points() as check:
            signal.raise_signal(signal.SIGTERM)
            check()
    assert caught.value.signum == signal.SIGTERM


def test_a_second_signal_raises_at_once():
    reached = []
    with pytest.raises(KeyboardInterrupt):
        with interrupts_at_safe_points():
            signal.raise_signal(signal.SIGINT)
            reached.append(1)
            signal.raise_signal(signal.SIGINT)
            reached.append(2)
    assert reached == [1]


def test_a_signal_never_checked_is_raised_when_the_block_ends():
    with pytest.raises(KeyboardInterrupt):
        with interrupts_at_safe_points():
            signal.raise_signal(signal.SIGINT)
    with interrupts_at_safe_points() as check:  # one checked is not raised again
        signal.raise_signal(signal.SIGINT)
        with pytest.raises(KeyboardInterrupt):
            check()


def test_a_held_signal_goes_to_the_safe_point_handler():
    with interrupts_at_safe_points() as check:
        with signals_held():
            signal.raise_signal(signal.SIGINT)
        with pytest.raises(KeyboardInterrupt):
            check()


def _interrupting(real, calls: dict, at: int):
    """`real` wrapped: the `at`-th call sends SIGINT to the process halfway through."""
    def step(self, *args):
        calls["started"] += 1
        if calls["started"] == at:
            signal.raise_signal(signal.SIGINT)
        result = real(self, *args)
        calls["finished"] += 1
        return result
    return step


def test_climb_eval_takes_a_sigint_inside_a_step_after_that_step(tmp_path, monkeypatch, capsys):
    calls = {"started": 0, "finished": 0}
    monkeypatch.setattr(ClimbCore, "step", _interrupting(ClimbCore.step, calls, at=60))
    out = tmp_path / "out"
    status = cli.main(["--policy", "random", "--episodes", "50", "--envs", "1", "--out", str(out), *FAST])
    assert status == 130
    assert calls == {"started": 60, "finished": 60}  # the step ran to its end; no step began after it
    doc = verify_run(out)
    assert 1 <= doc["episodes_done"] < 50
    err = capsys.readouterr().err
    assert f"interrupted; {doc['episodes_done']} finished episode(s) are in {out}" in err


def test_climb_train_takes_a_sigint_inside_a_step_after_that_step(tmp_path, monkeypatch, capsys):
    calls = {"started": 0, "finished": 0}
    # A rollout is 32 vector steps: the 40th is in the second, after the first checkpoint.
    monkeypatch.setattr(ClimbVecEnv, "step_wait", _interrupting(ClimbVecEnv.step_wait, calls, at=40))
    out = tmp_path / "run"
    assert train_main(new_run(out, "eval.interval=0", "total_timesteps=100000")) == 130
    assert calls == {"started": 40, "finished": 40}
    line = [x for x in capsys.readouterr().err.splitlines() if x.startswith("climb-train:")]
    match = INTERRUPTED.match(line[-1])
    assert match and read_manifest(Path(match.group(3))).timesteps == int(match.group(1)) == 40 * VECTOR_STEP


def test_an_ignored_signal_stays_ignored():
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        with interrupts_at_safe_points() as check:
            assert signal.getsignal(signal.SIGINT) is signal.SIG_IGN
            signal.raise_signal(signal.SIGINT)
            check()
        with signals_held():
            assert signal.getsignal(signal.SIGINT) is signal.SIG_IGN
        assert signal.getsignal(signal.SIGINT) is signal.SIG_IGN
    finally:
        signal.signal(signal.SIGINT, previous)
