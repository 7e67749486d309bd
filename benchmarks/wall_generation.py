"""Wall generation and climber precomputation time (the env does both at each reset).

Prints medians over repeated calls; no assertions (speed is not a test).
Run: .venv/bin/python benchmarks/wall_generation.py
"""

from __future__ import annotations

import time

import numpy as np

from climb_env.climber import ClimberParams, climber_trajectory
from climb_env.wallgen import generate_wall


def median_ms(fn, repeats: int = 50) -> float:
    out = []
    for k in range(repeats):
        t0 = time.perf_counter()
        fn(k)
        out.append(time.perf_counter() - t0)
    return 1e3 * float(np.median(out))


def main() -> None:
    generate_wall(0)  # warm-up (imports, caches)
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
