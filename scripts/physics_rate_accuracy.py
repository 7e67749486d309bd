"""How far the flight at a physics rate strays from a fine one (the choice of `physics_rate`).

The cascade runs at the physics rate (SPEC §7), so a coarser rate is a coarser controller as
well as a coarser RK4 step. This flies the same episodes (same seed, same policy) at several
rates and prints the largest UAV position gap to a reference run at `--reference` Hz:
the paper's baseline for 20 s, and random waypoint actions until the first episode ends.

    python scripts/physics_rate_accuracy.py [--rates 250 500 1000] [--reference 2000] [--seeds 0 1 2]
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

import climb_env
from agents.baseline import FormationBaseline

CONFIG = Path(__file__).resolve().parents[1] / "configs" / "paper.yaml"


def positions(rate: float, seed: int, policy: str, steps: int) -> np.ndarray:
    """(T, N, 3) UAV positions after each control step of one episode at `rate` Hz physics."""
    env = climb_env.parallel_env(CONFIG, physics_rate=rate)
    obs, _ = env.reset(seed=seed)
    baseline = FormationBaseline(env) if policy == "baseline" else None
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(steps):
        if not env.agents:
            break
        actions = baseline.act(obs) if baseline else {a: rng.uniform(-1, 1, 4) for a in env.agents}
        obs, *_ = env.step(actions)
        out.append(env.core.state[:, :3].reshape(env.core.n_agents, 3).copy())
    return np.array(out)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rates", type=float, nargs="+", default=[250.0, 500.0, 1000.0])
    parser.add_argument("--reference", type=float, default=2000.0)
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument("--steps", type=int, default=500, help="control steps (25 Hz) per episode")
    args = parser.parse_args()
    print(f"largest UAV position gap (mm) to {args.reference:g} Hz physics, configs/paper.yaml")
    print(f"{'policy':9s} {'seed':>4s} " + " ".join(f"{r:>9g} Hz" for r in args.rates))
    for policy in ("baseline", "random"):
        for seed in args.seeds:
            ref = positions(args.reference, seed, policy, args.steps)
            gaps = []
            for rate in args.rates:
                x = positions(rate, seed, policy, args.steps)
                n = min(len(x), len(ref))
                gaps.append(1000.0 * float(np.abs(x[:n] - ref[:n]).max()))
            print(f"{policy:9s} {seed:4d} " + " ".join(f"{g:12.2f}" for g in gaps) + f"   ({len(ref)} steps)")


if __name__ == "__main__":
    main()
