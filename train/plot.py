"""The training curve of a run: episode return (curve.csv) and held-out metrics (eval.csv).

    python -m train.plot RUN_DIR OUT.png [STEPS=LABEL ...]   (vertical marks, e.g. a resume with new weights)
"""

from __future__ import annotations

import csv
import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402


def _read(path: Path) -> dict[str, list[float]]:
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    return {k: [float(r[k]) for r in rows] for k in (rows[0] if rows else {})}


def plot_run(run_dir: str | Path, out: str | Path, marks: dict[int, str] | None = None) -> None:
    """Plot the per-UAV episode return during training and the held-out evaluation metrics.

    `marks` draws a labelled vertical line at those agent-steps on every panel.
    """
    run_dir = Path(run_dir)
    curve = _read(run_dir / "curve.csv")
    eval_file = run_dir / "eval.csv"
    held_out = _read(eval_file) if eval_file.exists() else {}
    fig, axes = plt.subplots(1, 2 if held_out else 1, figsize=(11 if held_out else 6, 4), squeeze=False)
    ax = axes[0, 0]
    ax.plot([t / 1e6 for t in curve["timesteps"]], curve["ep_return_mean"], label="training walls (last 200 episodes)")
    if held_out:
        ax.plot([t / 1e6 for t in held_out["timesteps"]], held_out.get("episode_return", held_out.get("mean_return")), "o-", label="held-out walls")
    ax.set_xlabel("agent-steps (millions)")
    ax.set_ylabel("per-UAV episode return")
    ax.set_title("PPO, shared policy")
    ax.legend()
    ax.grid(alpha=0.3)
    if held_out:
        ax = axes[0, 1]
        steps = [t / 1e6 for t in held_out["timesteps"]]
        for key in ("occlusion_rate", "separation_violation_rate", "target_violation_rate", "collision_rate"):
            ax.plot(steps, held_out[key], "o-", label=key)
        ax.set_xlabel("agent-steps (millions)")
        ax.set_ylabel("rate")
        ax.set_title("held-out walls (deterministic policy)")
        ax.legend(fontsize=8)
        ax.grid(alpha=0.3)
    for ax in axes.ravel():
        for steps, label in (marks or {}).items():
            ax.axvline(steps / 1e6, color="gray", ls="--", lw=1)
            ax.text(steps / 1e6, ax.get_ylim()[1], f" {label}", va="top", fontsize=7, color="gray")
    fig.tight_layout()
    fig.savefig(out, dpi=90)
    plt.close(fig)


if __name__ == "__main__":
    plot_run(sys.argv[1], sys.argv[2], {int(k): v for k, v in (m.split("=", 1) for m in sys.argv[3:])})
