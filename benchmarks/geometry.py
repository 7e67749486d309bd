"""Geometry speed: SHS per call against the brute-force scan, and batched spatial queries.

Run: .venv/bin/python benchmarks/geometry.py
Prints medians; no pass/fail (SPEC targets: SHS <= 50 us per call and >= 50x the
brute force on a 100 m wall at e = 0.05 m, radius 15 m; one ray_cast call for
1024 walls x 5 UAVs x 16 rays at 20 m in a few ms).
"""

from __future__ import annotations

import importlib.util
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from climb_env.geometry.shs import compute_shs  # noqa: E402
from climb_env.geometry.shs_batch import safe_hovering_spaces  # noqa: E402
from climb_env.geometry import reference  # noqa: E402
from climb_env.geometry.queries import ray_cast, segment_blocked, signed_distance  # noqa: E402
from climb_env.geometry.wall_bank import WallBank  # noqa: E402
from climb_env.geometry.generator import generate_wall  # noqa: E402


def median_us(fn, args_list) -> float:
    times = np.empty(len(args_list))
    for k, args in enumerate(args_list):
        t = time.perf_counter()
        fn(*args)
        times[k] = time.perf_counter() - t
    return float(np.median(times) * 1e6)


def bench_shs(n_positions: int = 1000, n_brute: int = 100) -> None:
    wall = generate_wall(0, length=100.0, e=0.05)
    rng = np.random.default_rng(1)
    cs = wall.point_at(rng.uniform(0, wall.length, n_positions))
    compute_shs(wall, cs[0], 15.0)  # compile
    near = [len(wall.segments_near(c, 15.0)) for c in cs[:200]]
    fast = median_us(lambda c: compute_shs(wall, c, 15.0), [(c,) for c in cs])
    brute = median_us(lambda c: reference.compute_shs(wall, c, 15.0), [(c,) for c in cs[:n_brute]])
    fast_same = median_us(lambda c: compute_shs(wall, c, 15.0), [(c,) for c in cs[:n_brute]])
    empty = np.mean([compute_shs(wall, c, 15.0).empty for c in cs])
    print(f"SHS on {wall} (e = 0.05 m), radius 15 m, {n_positions} climber positions")
    print(f"  segments within the radius: median {np.median(near):.0f}, max {max(near)}")
    print(f"  compute_shs      median {fast:9.1f} us/call   (empty SHS at {100 * empty:.1f}% of positions)")
    print(f"  brute force      median {brute:9.1f} us/call   (reference.compute_shs, {n_brute} positions)")
    print(f"  ratio            {brute / fast_same:9.1f} x     (same {n_brute} positions)")


def bench_spatial(n_walls: int = 1024, n_uav: int = 5, n_rays: int = 16, max_range: float = 20.0) -> None:
    walls = [generate_wall(seed, length=60.0, e=0.1) for seed in range(8)]
    bank = WallBank(n_walls, max(len(w) for w in walls))
    t = time.perf_counter()
    for b in range(n_walls):
        bank.set_wall(b, walls[b % len(walls)])
    t_fill = (time.perf_counter() - t) / n_walls * 1e6
    rng = np.random.default_rng(2)
    q = n_walls * n_uav * n_rays
    slots = np.repeat(np.arange(n_walls), n_uav * n_rays)
    # UAVs 3-15 m out from a random wall point, in the air.
    cs = np.concatenate([walls[b % len(walls)].point_at(rng.uniform(10, 50, n_uav)) for b in range(n_walls)])
    uav = cs + np.c_[rng.uniform(-3, 3, len(cs)), rng.uniform(3, 15, len(cs))]
    origins = np.repeat(uav, n_rays, axis=0)
    ang = np.tile(np.linspace(0, 2 * np.pi, n_rays, endpoint=False), n_walls * n_uav)
    dirs = np.c_[np.cos(ang), np.sin(ang)]
    ray_cast(bank, slots[:10], origins[:10], dirs[:10], max_range)
    segment_blocked(bank, slots[:10], origins[:10], origins[:10] + 1)
    signed_distance(bank, slots[:10], origins[:10], max_range)
    reps = 20
    t_ray = median_us(lambda: ray_cast(bank, slots, origins, dirs, max_range), [()] * reps)
    targets = np.repeat(cs, n_rays, axis=0)
    t_blk = median_us(lambda: segment_blocked(bank, slots, origins, targets), [()] * reps)
    ps = slots[:: n_rays]
    t_sdf = median_us(lambda: signed_distance(bank, ps, uav, max_range), [()] * reps)
    climbers = cs[::n_uav]  # a wall point per slot
    env_slots = np.arange(n_walls)
    safe_hovering_spaces(bank, env_slots, climbers, 15.0)
    t_shs = median_us(lambda: safe_hovering_spaces(bank, env_slots, climbers, 15.0), [()] * reps)
    t_loop = median_us(lambda: [compute_shs(walls[b % len(walls)], climbers[b], 15.0) for b in env_slots], [()] * 3)
    print(f"Spatial queries, WallBank of {n_walls} slots on {len(walls)} walls ({bank.max_points} points max), "
          f"{n_uav} UAVs each")
    print(f"  set_wall           {t_fill:9.1f} us per slot")
    print(f"  ray_cast           {t_ray / 1e3:9.2f} ms for {q} rays at {max_range:g} m   ({t_ray * 1e3 / q:.0f} ns/ray)")
    print(f"  segment_blocked    {t_blk / 1e3:9.2f} ms for {q} sight lines UAV->wall  ({t_blk * 1e3 / q:.0f} ns each)")
    print(f"  signed_distance    {t_sdf / 1e3:9.2f} ms for {len(ps)} UAV positions    ({t_sdf * 1e3 / len(ps):.0f} ns each)")
    print(f"  safe_hovering_spaces {t_shs / 1e3:7.2f} ms for {n_walls} climbers, radius 15 m ({t_shs / n_walls:.1f} us "
          f"each; a loop of compute_shs {t_loop / t_shs:.1f}x slower)")


def main() -> None:
    bench_shs()
    bench_spatial()
    if (Path(__file__).parent / "formation.py").exists():
        spec = importlib.util.spec_from_file_location("bench_formation", Path(__file__).parent / "formation.py")
        formation = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(formation)
        formation.main()


if __name__ == "__main__":
    main()
