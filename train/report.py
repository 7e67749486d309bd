"""A markdown table of `climb-eval` results side by side (mean and 95% interval per metric).

    python -m train.report NAME=metrics.json [NAME=metrics.json ...]
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

from evaluation.metrics import METRIC_KEYS


def _cell(s: dict) -> str:
    if s["mean"] is None:
        return "-"
    ci = "" if s["low"] is None else f" [{s['low']:.3g}, {s['high']:.3g}]"
    return f"{s['mean']:.4g}{ci}"


def comparison_table(results: dict[str, Path]) -> str:
    """One row per metric of `METRIC_KEYS`, one column per named metrics.json."""
    docs = {name: json.loads(Path(path).read_text()) for name, path in results.items()}
    lines = ["| metric | " + " | ".join(f"{n} ({d['episodes_done']} ep.)" for n, d in docs.items()) + " |",
             "|---" * (len(docs) + 1) + "|"]
    for key in METRIC_KEYS:
        lines.append(f"| {key} | " + " | ".join(_cell(d["intervals"][key]) for d in docs.values()) + " |")
    return "\n".join(lines)


if __name__ == "__main__":
    print(comparison_table(dict(arg.split("=", 1) for arg in sys.argv[1:])))
