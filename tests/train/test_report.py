"""`train.report`: climb-eval documents side by side, old and paired ones included."""

from __future__ import annotations

import json
from pathlib import Path

from evaluation.metrics import METRIC_KEYS
from train.report import comparison_table


def _summary(value: float) -> dict:
    return {"intervals": {key: {"mean": value, "low": value - 0.1, "high": value + 0.1} for key in METRIC_KEYS}}


def _row(table: str, key: str) -> list[str]:
    line = next(row for row in table.splitlines() if row.startswith(f"| {key} |"))
    return [cell.strip() for cell in line.strip("|").split("|")][1:]


def test_a_metric_the_document_predates_shows_as_a_dash(tmp_path: Path) -> None:
    old = _summary(0.25) | {"episodes_done": 3}
    del old["intervals"]["filter_activity"]
    (tmp_path / "old.json").write_text(json.dumps(old))
    table = comparison_table({"old": tmp_path / "old.json"})
    assert _row(table, "filter_activity") == ["-"]
    assert _row(table, "crash_rate") == ["0.25 [0.15, 0.35]"]


def test_a_paired_document_gives_one_column_per_policy(tmp_path: Path) -> None:
    doc = {"episodes_done": 8, "policies": ["baseline", "baseline-plus"],
           "per_policy": {"baseline": _summary(0.5) | {"episodes_done": 4},
                          "baseline-plus": _summary(0.125) | {"episodes_done": 4}}}
    (tmp_path / "paired.json").write_text(json.dumps(doc))
    (tmp_path / "single.json").write_text(json.dumps(_summary(0.75) | {"episodes_done": 2}))
    table = comparison_table({"run": tmp_path / "paired.json", "ppo": tmp_path / "single.json"})
    header = table.splitlines()[0]
    assert "run/baseline (4 ep.)" in header and "run/baseline-plus (4 ep.)" in header and "ppo (2 ep.)" in header
    assert [cell.split(" ")[0] for cell in _row(table, "occlusion_rate")] == ["0.5", "0.125", "0.75"]
