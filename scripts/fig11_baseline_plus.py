"""Fig. 11 of the paper for both scripted policies on the same wall: set points and tracking of UAV 1.

    python scripts/fig11_baseline_plus.py --out docs/figures/fig11_baseline_plus.png \\
        [--config configs/paper.yaml] [--seed 0] [--uav 0]

Left: the paper's method (`baseline`): its set points jump when a corner enters or
leaves the SHS. Right: `baseline-plus`: the jerk-limited set points with their
velocity fed forward. Rows: x, y, z against the set point, then the body roll and
pitch rates p, q (the cameras' shake, `attitude_rate_rms` of climb-eval).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numba
import numpy as np

import climb_env
from agents.baseline import FormationBaseline
from agents.baseline_plus import BaselinePlus
from episode_record import record_episode

POLICIES = {"the paper's method (baseline)": FormationBaseline, "baseline-plus": BaselinePlus}


def record(config: str, seed: int, policy_class: type) -> dict[str, np.ndarray]:
    """One episode: times, positions, set points (world) and body rates of every UAV."""
    env = climb_env.parallel_env(config)
    obs, _ = env.reset(seed=seed)
    return record_episode(env, policy_class(env), obs)


def figure(records: dict[str, dict[str, np.ndarray]], uav: int, path: Path) -> None:
    fig, axes = plt.subplots(4, len(records), figsize=(12, 9), sharex=True, sharey="row")
    for col, (name, rec) in enumerate(records.items()):
        t = rec["t"]
        for k, label in enumerate(("x", "y", "z")):
            ax = axes[k, col]
            ax.plot(t, rec["set"][:, uav, k], "k--", lw=1.1, label=f"{label}* (set point)")
            ax.plot(t, rec["pos"][:, uav, k], color="C0", lw=1.1, label=label)
            ax.set_ylabel(f"{label} [m]")
            ax.grid(alpha=0.3)
            ax.legend(loc="best", fontsize=7)
        ax = axes[3, col]
        ax.plot(t, rec["rates"][:, uav, 0], lw=0.9, label="p")
        ax.plot(t, rec["rates"][:, uav, 1], lw=0.9, label="q")
        rms = float(np.sqrt((rec["rates"][:, :, :2] ** 2).mean()))
        ax.set_ylabel("body rate [rad/s]")
        ax.set_xlabel("t [s]")
        ax.grid(alpha=0.3)
        ax.legend(loc="best", fontsize=7)
        axes[0, col].set_title(f"{name}\n(p, q RMS over all UAVs {rms:.3f} rad/s)", fontsize=10)
    fig.suptitle(f"UAV {uav + 1}: position against its set point on the same wall (cf. the paper's Fig. 11)")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--out", type=Path, default=Path("docs/figures/fig11_baseline_plus.png"))
    p.add_argument("--config", default="configs/paper.yaml")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--uav", type=int, default=0, help="0-based index of the UAV shown")
    args = p.parse_args()
    numba.set_num_threads(1)
    n = climb_env.parallel_env(args.config).config.n_agents
    if not 0 <= args.uav < n:
        p.error(f"--uav must be in 0..{n - 1}, got {args.uav}")
    records = {name: record(args.config, args.seed, cls) for name, cls in POLICIES.items()}
    figure(records, args.uav, args.out)
    for name, rec in records.items():
        err = np.linalg.norm(rec["pos"] - rec["set"], axis=-1)
        print(f"{name}: tracking RMS {np.sqrt((err ** 2).mean()):.3f} m, "
              f"p/q RMS {np.sqrt((rec['rates'][:, :, :2] ** 2).mean()):.3f} rad/s, steps {len(rec['t'])}")
    print(f"figure in {args.out}")


if __name__ == "__main__":
    main()
