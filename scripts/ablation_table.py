"""Markdown tables of paired `climb-eval` runs: one row per policy, crash counts first, and the ratios
that the safety issue's targets are stated in.

    python scripts/ablation_table.py LABEL=DIR [LABEL=DIR ...] [--ratio A/B ...] [--paired]

Each DIR is a `climb-eval` run of one policy or a paired run (`--policy ... --policy ...`); a row is
`LABEL: policy`. `--ratio
'filter on: baseline-plus/filter on: baseline'` prints that row's means over the other's, per metric.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

#: The columns of the table, in the order the issue lists its targets.
COLUMNS = ("crash_rate", "occlusion_rate", "separation_violation_rate", "target_violation_rate", "shs_containment",
           "attitude_rate_rms", "reconstruction_error", "min_clearance", "filter_activity", "tracking_rmse")


def rows_of(label: str, folder: Path) -> dict[str, dict]:
    """`LABEL: policy` -> {"episodes": n, "crashed": k, metric: mean} for every policy of a run."""
    doc = json.loads((folder / "metrics.json").read_text())
    if "per_policy" not in doc:  # a run of one policy: its metrics are the document's own
        doc = {"per_policy": {doc["policy"]: doc}, "episodes": [{**e, "policy": doc["policy"]} for e in doc["episodes"]]}
    out = {}
    for policy, own in doc["per_policy"].items():
        episodes = [e for e in doc["episodes"] if e["policy"] == policy]
        crashed = sum(1 for e in episodes if e["metrics"]["crash_rate"])
        out[f"{label}: {policy}"] = {"episodes": own["episodes_done"], "crashed": crashed, **own["metrics"]}
    return out


def _fmt(value: float | None) -> str:
    return "-" if value is None else f"{value:.4g}"


def table(rows: dict[str, dict]) -> str:
    lines = ["| row | episodes | crashed | " + " | ".join(COLUMNS[1:]) + " |", "|---" * (len(COLUMNS) + 2) + "|"]
    for name, r in rows.items():
        lines.append(f"| {name} | {r['episodes']} | {r['crashed']} | "
                     + " | ".join(_fmt(r.get(k)) for k in COLUMNS[1:]) + " |")
    return "\n".join(lines)


def paired_table(label: str, folder: Path) -> str:
    """The run's paired differences to its first policy: difference [95 % interval] verdict, per column."""
    doc = json.loads((folder / "metrics.json").read_text())
    paired = doc["paired"]
    lines = [f"| {label}: vs {paired['reference']} | pairs | " + " | ".join(COLUMNS) + " |",
             "|---" * (len(COLUMNS) + 2) + "|"]
    for policy, metrics in paired["comparisons"].items():
        cells = []
        for key in COLUMNS:
            m = metrics.get(key)
            cells.append("-" if m is None or m["difference"] is None else
                         f"{m['difference']:+.3g} [{m['low']:+.3g}, {m['high']:+.3g}] {m['verdict']}")
        lines.append(f"| {policy} | {paired['pairs'][policy]} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("runs", nargs="+", help="LABEL=DIR")
    p.add_argument("--ratio", action="append", default=[], help="'ROW A/ROW B'")
    p.add_argument("--paired", action="store_true", help="also each run's paired differences to its first policy")
    args = p.parse_args()
    rows: dict[str, dict] = {}
    for spec in args.runs:
        label, folder = spec.split("=", 1)
        rows.update(rows_of(label, Path(folder)))
    print(table(rows))
    for spec in args.runs if args.paired else []:
        label, folder = spec.split("=", 1)
        if "paired" in json.loads((Path(folder) / "metrics.json").read_text()):
            print("\n" + paired_table(label, Path(folder)))
    for spec in args.ratio:
        a, b = spec.split("/")
        ratios = {k: rows[a][k] / rows[b][k] for k in COLUMNS[1:]
                  if rows[a].get(k) is not None and rows[b].get(k)}
        print(f"\n{a} over {b}: " + ", ".join(f"{k} {v:.3g}x" for k, v in ratios.items()))


if __name__ == "__main__":
    main()
