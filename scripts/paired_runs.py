"""Pair the episodes of separate `climb-eval` runs by seed and print the paired comparison.

    python scripts/paired_runs.py LABEL=DIR[#POLICY] LABEL=DIR[#POLICY] ... [--metrics a,b,...]

The first run is the reference; every other one is compared with it on the seeds both finished,
with the same statistics as a paired `climb-eval` run (`evaluation.paired`: the mean paired
difference, its 95 % BCa bootstrap interval, a verdict). `#POLICY` picks one policy of a paired
run. So a new policy can be compared with baselines run earlier on the same seeds without running
them again. Each run folder is verified first (`evaluation.output.verify_run`); runs of different
scenarios are refused, and overrides that differ are printed (a filter-off run against a
filter-on one is a legitimate comparison, but it should be a visible one).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from evaluation.metrics import METRIC_KEYS
from evaluation.output import RunDamaged, verify_run
from evaluation.paired import paired_section

DEFAULT_METRICS = ("crash_rate", "occlusion_rate", "separation_violation_rate", "target_violation_rate",
                   "shs_containment", "attitude_rate_rms", "reconstruction_error", "filter_activity",
                   "term_line_of_sight", "term_separation", "term_target_distance")


def episodes_of(spec: str) -> tuple[str, dict, list[dict]]:
    """(label, the run's scenario and overrides, its episodes of the chosen policy) for `LABEL=DIR[#POLICY]`."""
    label, sep, where = spec.partition("=")
    if not sep or not label:
        raise SystemExit(f"paired_runs: {spec!r}: expected LABEL=DIR[#POLICY]")
    folder, _, policy = where.partition("#")
    try:
        doc = verify_run(Path(folder))
    except RunDamaged as exc:
        raise SystemExit(f"paired_runs: {label}: {exc}") from None
    policies = doc.get("policies") or [doc["policy"]]
    if len(policies) > 1 and not policy:
        raise SystemExit(f"paired_runs: {label}: {folder} is a paired run of {policies}: add #POLICY")
    chosen = policy or policies[0]
    if chosen not in policies:
        raise SystemExit(f"paired_runs: {label}: no policy {chosen!r} in {folder} (it has {policies})")
    episodes = [e for e in doc["episodes"] if e.get("policy", chosen) == chosen]
    return label, {"config": doc["config"], "overrides": doc["overrides"]}, episodes


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("runs", nargs="+", help="LABEL=DIR[#POLICY], the reference first")
    parser.add_argument("--metrics", default=",".join(DEFAULT_METRICS))
    args = parser.parse_args(argv)
    if len(args.runs) < 2:
        parser.error("give a reference run and at least one other")
    metrics = args.metrics.split(",")
    unknown = [m for m in metrics if m not in METRIC_KEYS]
    if unknown:
        parser.error(f"--metrics: unknown {unknown} (known: {', '.join(METRIC_KEYS)})")
    runs = [episodes_of(spec) for spec in args.runs]
    ref_label, ref_run, _ = runs[0]
    for label, run, _ in runs[1:]:
        if run["config"] != ref_run["config"]:
            raise SystemExit(f"paired_runs: {label} ran {run['config']}, {ref_label} {ref_run['config']}")
        if run["overrides"] != ref_run["overrides"]:
            print(f"note: {label} ran with overrides {run['overrides']}, {ref_label} with {ref_run['overrides']}",
                  file=sys.stderr)
    # Episodes are keyed by seed, so runs that started at other seeds pair where they overlap.
    episodes = [{"policy": label, "episode": e["seed"], "metrics": e["metrics"]} for label, _, eps in runs for e in eps]
    labels = [label for label, _, _ in runs]
    section = paired_section(labels, episodes)
    means = {label: {m: _mean([e["metrics"][m] for e in eps]) for m in metrics} for label, _, eps in runs}
    head = f"| metric | {ref_label} | " + " | ".join(
        f"{label} ({section['pairs'][label]} pairs): mean, difference [95 % CI], verdict" for label in labels[1:])
    print(head + " |")
    print("|---" * len(labels) + "|---|")
    for m in metrics:
        cells = [_fmt(means[ref_label][m])]
        for label in labels[1:]:
            c = section["comparisons"][label][m]
            interval = "" if c["low"] is None else f" [{_fmt(c['low'])}, {_fmt(c['high'])}]"
            cells.append(f"{_fmt(means[label][m])}, {_fmt(c['difference'])}{interval}, {c['verdict'] or '-'}")
        print(f"| {m} | " + " | ".join(cells) + " |")
    return 0


def _mean(values: list) -> float | None:
    kept = [v for v in values if v is not None]
    return sum(kept) / len(kept) if kept else None


def _fmt(value: float | None) -> str:
    return "-" if value is None else f"{value:.4g}"


if __name__ == "__main__":
    sys.exit(main())
