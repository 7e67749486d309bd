"""What `climb-eval` writes: the steps.csv rows, the metrics.json document, the table, the plots.

A run of one policy has steps.csv's `CSV_COLUMNS` and metrics.json's per-metric "metrics"
(means) and "intervals"; a paired run of several (`evaluation.paired`) has a first steps.csv
column `policy` (the index into metrics.json's "policies"), and in metrics.json "per_policy"
(each label's episodes_done, metrics and intervals), "paired" and episodes tagged with "policy".
"""

from __future__ import annotations

import hashlib
import io
import json
from pathlib import Path
from typing import Any

import numpy as np

from evaluation.metrics import BETTER, HIGHER, METRIC_KEYS, EpisodeRecord, summarize
from evaluation.paired import paired_section
from evaluation.run_folder import JOURNAL_NAME, RunFolder

CSV_COLUMNS = (
    "episode", "step", "time", "uav", "x", "y", "z", "yaw", "set_x", "set_y", "set_z",
    "distance", "nearest_uav", "wall_clearance", "occluded", "in_fov", "reward",
)
PLOT_FILES = ("episode_0.png", "metrics.png")
POLICY_COLUMN = "policy"


def csv_header(paired: bool = False) -> bytes:
    """steps.csv's first line; a paired run's starts with the policy column."""
    return (",".join((POLICY_COLUMN, *CSV_COLUMNS) if paired else CSV_COLUMNS) + "\n").encode()


def csv_rows(rec: EpisodeRecord, episode: int, control_dt: float, policy: int | None = None) -> bytes:
    """One episode's rows of steps.csv (one per UAV-step), encoded; `policy`: its index in a paired run."""
    T, N = rec.positions.shape[:2]
    sets = rec.set_points if rec.set_points is not None else np.full((T, N, 3), np.nan)
    steps = np.arange(1, T + 1)
    rows = np.column_stack([
        *([np.full(T * N, policy)] if policy is not None else []),
        np.full(T * N, episode), np.repeat(steps, N), np.repeat(steps * control_dt, N), np.tile(np.arange(N), T),
        rec.positions.reshape(-1, 3), rec.yaws.reshape(-1), sets.reshape(-1, 3), rec.distance.reshape(-1),
        rec.nearest_uav.reshape(-1), rec.wall_clearance.reshape(-1), rec.occluded.reshape(-1),
        rec.in_fov.reshape(-1), rec.rewards.reshape(-1),
    ])
    buffer = io.StringIO()
    np.savetxt(buffer, rows, delimiter=",", fmt="%.6g")
    return buffer.getvalue().encode()


def document_digest(doc: dict) -> str:
    """SHA-256 of metrics.json's content without its own digest (canonical JSON)."""
    body = {k: v for k, v in doc.items() if k != "sha256"}
    return hashlib.sha256(json.dumps(body, sort_keys=True, separators=(",", ":")).encode()).hexdigest()


def _summary(episodes: list[dict]) -> dict:
    summary = summarize([e["metrics"] for e in episodes])
    return {"metrics": {k: summary[k]["mean"] for k in METRIC_KEYS}, "intervals": summary}


def results_document(run: dict[str, Any], episodes: list[dict], steps_rows: int, steps_sha256: str,
                     policies: list[str] | None = None) -> dict:
    """metrics.json: the run's inputs (`run`), per-episode metrics (sorted by episode), their
    means and intervals, the number and SHA-256 of the steps.csv bytes that go with them, and
    its own SHA-256 (`verify_run` checks both). With the labels of several `policies` (episodes
    tagged with "policy"): each one's means and intervals under "per_policy", and "paired"."""
    if policies is None:
        episodes = sorted(episodes, key=lambda e: e["episode"])
        results = _summary(episodes)
    else:
        episodes = sorted(episodes, key=lambda e: (policies.index(e["policy"]), e["episode"]))
        mine = {label: [e for e in episodes if e["policy"] == label] for label in policies}
        results = {
            "policies": list(policies),
            "per_policy": {label: {"episodes_done": len(own), **_summary(own)} for label, own in mine.items()},
            "paired": paired_section(policies, episodes),
        }
    doc = {
        **run,
        "episodes_done": len(episodes),
        "steps_rows": steps_rows,
        "steps_sha256": steps_sha256,
        **results,
        "episodes": episodes,
    }
    doc["sha256"] = document_digest(doc)
    return doc


class RunDamaged(ValueError):
    """A run folder whose metrics.json or steps.csv is damaged or does not match the other."""


def verify_run(path: Path) -> dict:
    """metrics.json of the run in `path`, after checking its digest and that steps.csv is the
    one it was written with (same bytes, so the same episodes); RunDamaged naming the file."""
    metrics, steps = path / "metrics.json", path / "steps.csv"
    if (path / JOURNAL_NAME).exists():
        raise RunDamaged(f"{path}: a commit was cut short by a kill ({JOURNAL_NAME} is there): the next climb-eval "
                         "run on the folder rolls it back to the previous episode")
    try:
        doc = json.loads(metrics.read_bytes())
    except OSError as exc:
        raise RunDamaged(f"{metrics}: cannot read it ({exc.strerror or exc})") from None
    except ValueError as exc:
        raise RunDamaged(f"{metrics}: damaged (not JSON: {exc})") from None
    if not isinstance(doc, dict) or doc.get("sha256") != document_digest(doc):
        raise RunDamaged(f"{metrics}: damaged (SHA-256 mismatch)")
    try:
        data = steps.read_bytes()
    except OSError as exc:
        raise RunDamaged(f"{steps}: cannot read it ({exc.strerror or exc})") from None
    if hashlib.sha256(data).hexdigest() != doc["steps_sha256"]:
        raise RunDamaged(f"{steps}: does not match {metrics.name} (damaged, truncated or from another run)")
    return doc


def print_table(doc: dict) -> None:
    """The means and 95% intervals, crash_rate first (a paired run: `print_paired_table`)."""
    from rich.console import Console
    from rich.table import Table

    if "paired" in doc:
        print_paired_table(doc)
        return
    table = Table(title=f"{doc['policy']} on {doc['config']}: {doc['episodes_done']} episode(s), mean and 95% interval")
    table.add_column("metric")
    table.add_column("mean", justify="right")
    table.add_column("95% interval", justify="right")
    for key in METRIC_KEYS:
        s = doc["intervals"][key]
        mean = "-" if s["mean"] is None else f"{s['mean']:.4g}"
        ci = "-" if s["low"] is None else f"[{s['low']:.4g}, {s['high']:.4g}]"
        table.add_row(key, mean, ci)
    Console().print(table)


def _number(x: float | None) -> str:
    return "-" if x is None else f"{x:.4g}"


def _difference_cell(c: dict, pairs: int) -> str:
    if c["difference"] is None:
        return "-"
    ci = "" if c["low"] is None else f" [{c['low']:+.3g}, {c['high']:+.3g}]"
    n = "" if c["n"] == pairs else f" (n={c['n']})"
    return f"{c['difference']:+.4g}{ci}{n}"


_VERDICT_STYLE = {"better": "green", "worse": "red"}
#: Columns for a paired table printed to a file or pipe (rich's default of 80 wraps every cell).
PIPED_WIDTH = 200


def print_paired_table(doc: dict) -> None:
    """Each policy's means side by side and, for each after the first, the paired difference to
    the first with its 95% bootstrap interval and the verdict (`evaluation.paired`)."""
    from rich.console import Console
    from rich.markup import escape
    from rich.table import Table

    labels, paired = doc["policies"], doc["paired"]
    reference = labels[0]
    pairs = paired["pairs"]
    table = Table(title=f"{escape(', '.join(labels))} on {escape(doc['config'])}, the same seeds: means; difference "
                        f"to {escape(reference)}, paired, with its 95% bootstrap interval over episodes")
    table.add_column("metric", no_wrap=True)
    table.add_column("better", justify="center")
    for label in labels:
        table.add_column(f"{escape(label)} ({doc['per_policy'][label]['episodes_done']} ep.)", justify="right")
    for label in labels[1:]:
        table.add_column(escape(f"{label} - {reference}"), justify="right")
        table.add_column("verdict")
    for key in METRIC_KEYS:
        better = BETTER[key]
        cells = [key, "-" if better is None else ("higher" if better == HIGHER else "lower")]
        cells += [_number(doc["per_policy"][label]["metrics"][key]) for label in labels]
        for label in labels[1:]:
            c = paired["comparisons"][label][key]
            word = c["verdict"] or "-"
            style = _VERDICT_STYLE.get(word)
            cells += [_difference_cell(c, pairs[label]), f"[{style}]{word}[/{style}]" if style else word]
        table.add_row(*cells)
    console = Console()
    (console if console.is_terminal else Console(width=PIPED_WIDTH)).print(table)


def write_plots(folder: RunFolder, rec: EpisodeRecord, episodes: list[dict], cfg: Any) -> None:
    """episode_0.png (the first episode over time) and metrics.png (each metric per episode)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t = np.arange(1, len(rec.positions) + 1) * cfg.control_dt
    dist = np.linalg.norm(rec.positions - rec.climber[:, None, :], axis=-1)
    n = rec.positions.shape[1]
    diff = rec.positions[:, :, None, :] - rec.positions[:, None, :, :]
    pair = np.linalg.norm(diff, axis=-1) + np.where(np.eye(n, dtype=bool), np.inf, 0.0)
    fig, ax = plt.subplots(3, 1, figsize=(8, 8), sharex=True)
    ax[0].plot(t, dist, lw=1)
    ax[0].axhline(cfg.geometry.dc, color="k", ls="--", lw=1, label="dc")
    ax[0].axhline(cfg.geometry.shs_radius, color="k", ls=":", lw=1, label="l")
    ax[0].set_ylabel("distance to climber [m]")
    ax[0].legend(loc="upper right", fontsize=8)
    ax[1].plot(t, pair.min(axis=(1, 2)), color="C3", lw=1)
    ax[1].axhline(cfg.geometry.da, color="k", ls="--", lw=1, label="da")
    ax[1].set_ylabel("closest UAV pair [m]")
    ax[1].legend(loc="upper right", fontsize=8)
    ax[2].plot(t, (~rec.occluded & rec.in_fov).sum(axis=1), color="C2", lw=1)
    ax[2].set_ylabel("cameras seeing the climber")
    ax[2].set_xlabel("t [s]")
    fig.suptitle("episode 0")
    fig.tight_layout()
    _save_figure(fig, folder, "episode_0.png")

    keys = [k for k in METRIC_KEYS if any(e["metrics"][k] is not None for e in episodes)]
    policies = list(dict.fromkeys(e.get("policy") for e in episodes))  # [None] for a run of one policy
    cols = 4
    rows = -(-len(keys) // cols)
    fig, axes = plt.subplots(rows, cols, figsize=(3 * cols, 2.2 * rows))
    for a, key in zip(axes.flat, keys):
        for policy in policies:
            own = [e for e in episodes if e.get("policy") == policy]
            vals = [np.nan if e["metrics"][key] is None else e["metrics"][key] for e in own]
            a.plot([e["episode"] for e in own], vals, "o-", ms=3, label=policy)
        a.set_title(key, fontsize=8)
        a.tick_params(labelsize=7)
    for a in list(axes.flat)[len(keys):]:
        a.axis("off")
    if len(policies) > 1:
        fig.legend(*axes.flat[0].get_legend_handles_labels(), loc="lower right", fontsize=7)
    fig.supxlabel("episode", fontsize=8)
    fig.tight_layout()
    _save_figure(fig, folder, "metrics.png")


def _save_figure(fig: Any, folder: RunFolder, name: str) -> None:
    """`fig` as the PNG `name` of `folder`, atomically (a full disk: RunFolderError naming it), then closed."""
    import matplotlib.pyplot as plt

    try:
        with folder.staged(name) as tmp:
            fig.savefig(tmp, dpi=110, format="png")
    finally:
        plt.close(fig)
