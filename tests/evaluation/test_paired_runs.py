"""scripts/paired_runs.py: separate runs paired by seed give what one paired climb-eval run gives."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import pytest

from evaluation import cli

ROOT = Path(__file__).resolve().parents[2]
RUN = ["--config", "paper", "--episodes", "3", "--no-progress", "--set", "episode_seconds=1"]


def _script():
    spec = importlib.util.spec_from_file_location("paired_runs", ROOT / "scripts" / "paired_runs.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    base = tmp_path_factory.mktemp("paired")
    assert cli.main(["--policy", "baseline", "--policy", "random", "--seed", "40", "--out", str(base / "both"), *RUN]) == 0
    assert cli.main(["--policy", "baseline", "--seed", "40", "--out", str(base / "a"), *RUN]) == 0
    assert cli.main(["--policy", "random", "--seed", "40", "--out", str(base / "b"), *RUN]) == 0
    assert cli.main(["--policy", "random", "--seed", "41", "--out", str(base / "later"), *RUN]) == 0
    return base


def _row(table: str, metric: str) -> str:
    return next(line for line in table.splitlines() if line.startswith(f"| {metric} |"))


def test_separate_runs_give_the_paired_runs_comparison(runs, capsys):
    script = _script()
    assert script.main([f"A={runs / 'a'}", f"B={runs / 'b'}", "--metrics", "mean_distance,attitude_rate_rms"]) == 0
    table = capsys.readouterr().out
    paired = json.loads((runs / "both" / "metrics.json").read_text())["paired"]["comparisons"]["random"]
    for metric in ("mean_distance", "attitude_rate_rms"):
        c = paired[metric]
        expected = f"{script._fmt(c['difference'])} [{script._fmt(c['low'])}, {script._fmt(c['high'])}], {c['verdict']}"
        assert expected in _row(table, metric), (metric, table)
    assert "B (3 pairs)" in table


def test_runs_pair_on_the_seeds_they_share(runs, capsys):
    assert _script().main([f"A={runs / 'a'}", f"B={runs / 'later'}", "--metrics", "mean_distance"]) == 0
    assert "B (2 pairs)" in capsys.readouterr().out


def test_bad_specs_name_the_culprit(runs):
    script = _script()
    with pytest.raises(SystemExit, match="is a paired run of"):
        script.main([f"A={runs / 'both'}", f"B={runs / 'b'}"])
    with pytest.raises(SystemExit, match="no policy 'nope'"):
        script.main([f"A={runs / 'both'}#nope", f"B={runs / 'b'}"])
    with pytest.raises(SystemExit, match="expected LABEL=DIR"):
        script.main([str(runs / "a"), f"B={runs / 'b'}"])
