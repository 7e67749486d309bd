"""Formation planner speed and quality: heuristic us/call, NLP ms/call, J(heuristic)/J(NLP).

Run: `.venv/bin/python benchmarks/formation.py [--cases 1000] [--seed 0]`.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from agents.formation import formation_cost, heuristic_distances, optimal_distances, plan_formation  # noqa: E402
from climb_env.render import TopViewFrame, TopViewRenderer, render_top_view  # noqa: E402
from climb_env.geometry.shs import SHS  # noqa: E402


def _median_call_time(fn, repeats: int, number: int) -> float:
    """Median seconds per call over `repeats` timings of `number` calls each."""
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(number):
            fn()
        times.append((time.perf_counter() - t0) / number)
    return float(np.median(times))


def random_cases(count: int, seed: int) -> list[tuple[float, int, float, float]]:
    """alpha in (0.2, 2 pi - 0.2), n in 1..9, dc in [1, 10], da in [0.5, 6]."""
    rng = np.random.default_rng(seed)
    return [
        (float(rng.uniform(0.2, 2 * np.pi - 0.2)), int(rng.integers(1, 10)), float(rng.uniform(1, 10)), float(rng.uniform(0.5, 6)))
        for _ in range(count)
    ]


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--cases", type=int, default=1000)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)

    heuristic_distances(np.pi, 5, 5.0, 3.0)  # compile (or load) the numba kernel first
    print("heuristic, median us/call (alpha = 2.0, dc = 5, da = 3):")
    for n in (1, 5, 9):
        t = _median_call_time(lambda: heuristic_distances(2.0, n, 5.0, 3.0), repeats=21, number=2000)
        print(f"  n = {n}: {t * 1e6:7.2f} us")
    batch = np.random.default_rng(args.seed).uniform(0.2, 2 * np.pi - 0.2, 1024)
    t = _median_call_time(lambda: heuristic_distances(batch, 5, 5.0, 3.0), repeats=21, number=50)
    print(f"  n = 5, batch of 1024 sectors: {t * 1e6:7.1f} us ({t / batch.size * 1e9:.0f} ns per sector)")
    print("NLP, median ms/call:")
    for n in (1, 5, 9):
        t = _median_call_time(lambda: optimal_distances(2.0, n, 5.0, 3.0), repeats=7, number=5)
        print(f"  n = {n}: {t * 1e3:7.2f} ms")

    cases = random_cases(args.cases, args.seed)
    ratio = np.empty(len(cases))
    nlp_times = np.empty(len(cases))
    for k, (alpha, n, dc, da) in enumerate(cases):
        h = formation_cost(heuristic_distances(alpha, n, dc, da))
        t0 = time.perf_counter()
        o = formation_cost(optimal_distances(alpha, n, dc, da))
        nlp_times[k] = time.perf_counter() - t0
        ratio[k] = h / o
    worst = int(np.argmax(ratio))
    a, n, dc, da = cases[worst]
    print(f"J(heuristic)/J(NLP) over {len(cases)} random cases (seed {args.seed}):")
    print(f"  mean {ratio.mean():.4f}, median {np.median(ratio):.4f}, worst {ratio.max():.4f} "
          f"(alpha = {np.degrees(a):.1f} deg, n = {n}, dc = {dc:.2f}, da = {da:.2f})")
    print(f"  heuristic optimal (ratio < 1 + 1e-9) in {np.mean(ratio < 1 + 1e-9) * 100:.1f} % of cases; "
          f"ratio < 1 - 1e-9 (NLP worse) in {np.sum(ratio < 1 - 1e-9)} cases")
    print(f"  NLP median {np.median(nlp_times) * 1e3:.2f} ms/call over these cases")
    render_speed()


def render_speed() -> None:
    """Frames/s of the top-view renderer, reused across frames and one-shot."""
    x = np.linspace(-40, 40, 801)
    wall = np.column_stack([x, 0.5 * np.sin(x / 3)])
    c = np.zeros(2)
    shs = SHS(c, 20.0, np.pi, np.array([-20.0, 0]), np.array([20.0, 0]), c, c, False)
    plan = plan_formation(shs, 5, 5.0, 3.0)
    frame = TopViewFrame(
        wall=wall, climber=c, uav_positions=plan.positions, uav_yaws=plan.yaws, occluded=np.arange(5) % 2 == 0,
        sector_radius=20.0, sector_a0=shs.a0 - c, sector_alpha=np.pi,
        rock=np.vstack([wall, [[40, -20], [-40, -20]]]), set_points=plan.positions, title="bench",
    )
    renderer = TopViewRenderer(640, 480)
    reused = _median_call_time(lambda: renderer.render(frame), repeats=5, number=20)
    oneshot = _median_call_time(lambda: render_top_view(frame), repeats=3, number=5)
    print(f"top-view render 640x480: reused renderer {1 / reused:.1f} frames/s, one-shot {1 / oneshot:.1f} frames/s")


if __name__ == "__main__":
    main()
