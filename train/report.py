"""A markdown table of `climb-eval` results side by side (mean and 95% interval per metric).

    python -m train.report NAME=metrics.json [NAME=metrics.json ...]
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

from evaluation.metrics import METRIC_KEYS


def _cell(s: dict | None) -> str:
    if s is None or s["mean"] is None:  # a metric the document predates, or no episode measured it
        return "-"
    ci = "" if s["low"] is None else f" [{s['low']:.3g}, {s['high']:.3g}]"
    return f"{s['mean']:.4g}{ci}"


def _columns(name: str, doc: dict) -> dict[str, dict]:
    """A single-policy document is one column; a paired one gives a column per policy ("NAME/label")."""
    if "per_policy" not in doc:
        return {name: doc}
    return {f"{name}/{label}": own for label, own in doc["per_policy"].items()}


def comparison_table(results: dict[str, Path]) -> str:
    """One row per metric of `METRIC_KEYS`, one column per named metrics.json (per policy of a paired one)."""
    docs = {}
    for name, path in results.items():
        docs.update(_columns(name, json.loads(Path(path).read_text())))
    lines = ["| metric | " + " | ".join(f"{n} ({d['episodes_done']} ep.)" for n, d in docs.items()) + " |",
             "|---" * (len(docs) + 1) + "|"]
    for key in METRIC_KEYS:
        lines.append(f"| {key} | " + " | ".join(_cell(d["intervals"].get(key)) for d in docs.values()) + " |")
    return "\n".join(lines)


if __name__ == "__main__":
    print(comparison_table(dict(arg.split("=", 1) for arg in sys.argv[1:])))
