"""End-to-end and bad-input tests of the `climb-eval` CLI."""

from __future__ import annotations

import csv
import json

import pytest

from evaluation import cli as evaluate
from evaluation.metrics import METRIC_KEYS

SHORT = ["--set", "episode_seconds=2", "--no-progress"]


def run(tmp_path, *extra, policy="baseline"):
    return evaluate.main(["--policy", policy, "--config", "configs/paper.yaml", "--episodes", "2",
                          "--seed", "5", "--out", str(tmp_path / "out"), *SHORT, *extra])


def test_end_to_end_writes_every_metric(tmp_path, capsys):
    assert run(tmp_path, "--json", str(tmp_path / "copy.json"), "--video") == 0
    out = tmp_path / "out"
    doc = json.loads((out / "metrics.json").read_text())
    assert set(doc["metrics"]) == set(METRIC_KEYS)
    assert doc["episodes_done"] == 2 and [e["seed"] for e in doc["episodes"]] == [5, 6]
    assert doc["metrics"]["collision_rate"] == 0.0
    assert doc["metrics"]["tracking_rmse"] is not None and doc["metrics"]["tracking_rmse"] > 0
    assert json.loads((tmp_path / "copy.json").read_text()) == doc
    with open(out / "steps.csv") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 2 * 50 * 5  # 2 episodes x 2 s at 25 Hz x 5 UAVs
    assert {r["episode"] for r in rows} == {"0", "1"}
    for name in ("episode_0.png", "metrics.png", "episode_0.gif"):
        assert (out / name).stat().st_size > 0
    table = capsys.readouterr().out
    assert "separation_violation_rate" in table and "95% interval" in table


def test_random_policy_has_no_tracking_error(tmp_path):
    assert run(tmp_path, policy="random") == 0
    doc = json.loads((tmp_path / "out" / "metrics.json").read_text())
    assert doc["metrics"]["tracking_rmse"] is None
    assert set(doc["metrics"]) == set(METRIC_KEYS)


@pytest.mark.parametrize(
    "args, culprit",
    [
        (["--policy", "greedy"], "greedy"),
        (["--policy", "baseline", "--config", "configs/nope.yaml"], "nope.yaml"),
        (["--policy", "baseline", "--set", "geometry.dc=-1"], "geometry.dc"),
        (["--policy", "baseline", "--set", "nonsense"], "key=value"),
        (["--policy", "baseline", "--episodes", "0"], "--episodes"),
        (["--policy", "baseline", "--policy-option", "speed=2"], "speed"),
        (["--policy", "random", "--policy-option", "buffer=1"], "random"),
    ],
)
def test_bad_input_is_one_line_before_any_episode(tmp_path, capsys, args, culprit):
    out = tmp_path / "out"
    argv = ["--config", "configs/paper.yaml", "--out", str(out), *args] if "--config" not in args else ["--out", str(out), *args]
    assert evaluate.main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and culprit in err and err.startswith("climb-eval: error:")
    assert not (out / "metrics.json").exists()


def test_unwritable_output_and_bad_checkpoint(tmp_path, capsys):
    blocker = tmp_path / "file"
    blocker.write_text("")
    assert evaluate.main(["--policy", "baseline", "--out", str(blocker / "sub")]) == 2
    assert "output folder" in capsys.readouterr().err
    bad = tmp_path / "bad.pt"
    bad.write_bytes(b"not a checkpoint")
    assert evaluate.main(["--policy", str(bad), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "bad.pt" in err


def test_interrupt_keeps_finished_episodes(tmp_path, monkeypatch, capsys):
    from evaluation import runner

    real = runner.run_episodes

    def interrupted_after_one(*a, **k):
        for n, done in enumerate(real(*a, **k)):
            if n == 1:
                raise KeyboardInterrupt
            yield done

    monkeypatch.setattr(runner, "run_episodes", interrupted_after_one)
    assert run(tmp_path) == 130
    assert "interrupted; 1 finished episode(s)" in capsys.readouterr().err
    doc = json.loads((tmp_path / "out" / "metrics.json").read_text())
    assert doc["episodes_done"] == 1 and set(doc["metrics"]) == set(METRIC_KEYS)
    with open(tmp_path / "out" / "steps.csv") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == doc["steps_rows"] == doc["episodes"][0]["steps"] * 5
    assert sorted(p.name for p in (tmp_path / "out").iterdir()) == [".run.lock", "metrics.json", "steps.csv"]
