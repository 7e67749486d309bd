"""Wall generation and climber precomputation time (the env does both at each reset).

Prints medians over repeated calls, each with a new seed; no assertions (speed
is not a test). The first lines are the paper's scenario (configs/paper.yaml):
generate_wall, climber_trajectory for its 60 s episode at the control rate, and
a whole `env.reset(seed=s)`, whose every new seed draws a new wall.
Run: .venv/bin/python benchmarks/wall_generation.py
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import climb_env  # noqa: E402
from climb_env.geometry.climber import ClimberParams, climber_trajectory  # noqa: E402
from climb_env.config.schema import load_config  # noqa: E402
from climb_env.geometry.generator import generate_wall  # noqa: E402

PAPER = "configs/paper.yaml"  # printed as is, read from the repository root


def median_ms(fn, repeats: int = 50, first: int = 0) -> float:
    """Median wall-clock time of fn(k), k = first, first + 1, ... (ms)."""
    out = []
    for k in range(first, first + repeats):
        t0 = time.perf_counter()
        fn(k)
        out.append(time.perf_counter() - t0)
    return 1e3 * float(np.median(out))


def paper_scenario(repeats: int = 300) -> None:
    cfg = load_config(str(ROOT / PAPER))
    wall = generate_wall(0, cfg.wall)  # and the warm-up (imports, numba caches)
    ms = median_ms(lambda k: generate_wall(k, cfg.wall), repeats, first=1)
    print(f"generate_wall {PAPER} (seeds 1..{repeats}): median {ms:6.3f} ms  ({len(wall)} vertices)")
    times = np.arange(cfg.max_steps + 1) * cfg.control_dt  # as the env precomputes it
    ms = median_ms(lambda k: climber_trajectory(wall, cfg.climber, times, seed=k), repeats)
    print(f"climber_trajectory {PAPER} ({len(times)} steps): median {ms:6.3f} ms")
    env = climb_env.parallel_env(str(ROOT / PAPER))
    env.reset(seed=0)
    # New seeds: each reset generates its wall (none is in the env's wall cache).
    ms = median_ms(lambda k: env.reset(seed=k), repeats, first=1)
    print(f"env.reset(seed=s) {PAPER}, a new wall each: median {ms:6.3f} ms")


def main() -> None:
    paper_scenario()
    for label, kw in [
        ("default (120 m, e=0.1)", {}),
        ("default, e=0.05", {"e": 0.05}),
        ("default, e=0.01", {"e": 0.01}),
        ("500 m, 4x features", {"length": 500.0, "n_ridges": 12, "n_dihedrals": 12, "n_chimneys": 8,
                               "n_offwidths": 8, "n_overhangs": 8}),
    ]:
        ms = median_ms(lambda k: generate_wall(k, **kw), repeats=20 if kw.get("e") == 0.01 else 50)
        n = len(generate_wall(0, **kw))
        print(f"generate_wall {label:28s}: median {ms:7.2f} ms  ({n} vertices)")
    wall = generate_wall(0)
    times = np.arange(0.0, 300.0, 0.01)  # a 300 s episode at 100 Hz
    for profile in ("constant", "stop_and_go", "random"):
        ms = median_ms(lambda k: climber_trajectory(wall, ClimberParams(profile=profile), times, seed=k))
        print(f"climber_trajectory {profile:12s} (30000 steps): median {ms:6.2f} ms")


if __name__ == "__main__":
    main()
