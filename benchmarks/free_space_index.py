"""Whether baseline-plus's free space (`agents.entry_paths.FreeSpace`, shapely) could test its segments on
the wall's own segment grid (`Wall.grid`, the index the core's WallBank rows are binned from) instead.

Run: PYTHONPATH=$PWD .venv/bin/python benchmarks/free_space_index.py [--walls 8]

For each rugged wall, the edges of one visibility graph (every pair of the inflated obstacle's vertices
within 20 m of a point on the wall, as `FreeSpace.shortest_path` builds them) are tested two ways:

- shapely: `FreeSpace.segments_free`, one prepared `intersects` of the inflated, simplified obstacle;
- grid: a numba test on `Wall.grid`: the segment is clear when no wall segment lies within the clearance
  of it (centres every cell along it, `segment_grid.segments_within` round each, exact segment-segment
  distances), which is the same question asked of the raw wall.

Prints the obstacle's and the wall's vertex counts and the microseconds per tested edge of each.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

import numba as nb
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from agents.entry_paths import FreeSpace  # noqa: E402
from climb_env.config.schema import load_config  # noqa: E402
from climb_env.geometry.generator import generate_wall  # noqa: E402
from climb_env.geometry.segment_grid import point_segment, segments_within  # noqa: E402
from climb_env.geometry.wall import Wall  # noqa: E402

#: m round a point of the wall whose obstacle vertices make the graph (the planner's reach is 15 m beyond).
GRAPH_RADIUS = 20.0


@nb.njit(cache=True, inline="always")
def _crosses(px, py, qx, qy, ax, ay, bx, by):
    d1 = (qx - px) * (ay - py) - (qy - py) * (ax - px)
    d2 = (qx - px) * (by - py) - (qy - py) * (bx - px)
    d3 = (bx - ax) * (py - ay) - (by - ay) * (px - ax)
    d4 = (bx - ax) * (qy - ay) - (by - ay) * (qx - ax)
    return d1 * d2 < 0.0 and d3 * d4 < 0.0


@nb.njit(cache=True)
def _segments_clear(pts, origin, cell, nx, ny, start, items, p, q, clearance, stamp, buf):  # noqa: ANN001, ANN202
    out = np.ones(len(p), dtype=np.bool_)
    c2 = clearance * clearance
    for k in range(len(p)):
        length = math.hypot(q[k, 0] - p[k, 0], q[k, 1] - p[k, 1])
        steps = int(length / cell) + 1
        reach = clearance + 0.5 * length / steps
        for s in range(steps + 1):
            cx = p[k, 0] + (q[k, 0] - p[k, 0]) * s / steps
            cy = p[k, 1] + (q[k, 1] - p[k, 1]) * s / steps
            m = segments_within(pts, origin, cell, nx, ny, start, items, cx, cy, reach, stamp, buf)
            for i in range(m):
                j = buf[i]
                ax, ay, bx, by = pts[j, 0], pts[j, 1], pts[j + 1, 0], pts[j + 1, 1]
                if _crosses(p[k, 0], p[k, 1], q[k, 0], q[k, 1], ax, ay, bx, by):
                    out[k] = False
                    break
                d = min(point_segment(ax, ay, p[k, 0], p[k, 1], q[k, 0], q[k, 1])[0],
                        point_segment(bx, by, p[k, 0], p[k, 1], q[k, 0], q[k, 1])[0],
                        point_segment(p[k, 0], p[k, 1], ax, ay, bx, by)[0],
                        point_segment(q[k, 0], q[k, 1], ax, ay, bx, by)[0])
                if d < c2:
                    out[k] = False
                    break
            if not out[k]:
                break
    return out


def grid_segments_clear(wall: Wall, p: np.ndarray, q: np.ndarray, clearance: float) -> np.ndarray:
    g = wall.grid
    stamp = np.zeros(len(wall.points) - 1, np.int8)
    buf = np.empty(len(wall.points) - 1, np.int64)
    return _segments_clear(wall.points, g.origin, g.cell, g.shape[0], g.shape[1], g.start, g.items,
                           np.ascontiguousarray(p), np.ascontiguousarray(q), clearance, stamp, buf)


def best_seconds(fn, repeats: int = 5) -> float:
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return min(times)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--walls", type=int, default=8)
    args = parser.parse_args()
    cfg = load_config("rugged")
    rows = []
    for seed in range(args.walls):
        wall = generate_wall(seed, cfg.wall)
        free = FreeSpace(wall)
        centre = wall.points[len(wall.points) // 2]
        verts = free.vertices[np.hypot(*(free.vertices - centre).T) <= GRAPH_RADIUS]
        i, j = np.triu_indices(len(verts), k=1)
        p, q = verts[i], verts[j]
        clearance = free.params.clearance
        grid_segments_clear(wall, p[:2], q[:2], clearance)  # compile
        shapely_s = best_seconds(lambda: free.segments_free(p, q))
        grid_s = best_seconds(lambda: grid_segments_clear(wall, p, q, clearance))
        agree = float(np.mean(free.segments_free(p, q) == grid_segments_clear(wall, p, q, clearance)))
        rows.append((len(wall.points), len(free.vertices), len(p), shapely_s / len(p) * 1e6, grid_s / len(p) * 1e6,
                     agree))
    wall_n, obstacle_n, edges, shapely_us, grid_us, agree = np.mean(rows, axis=0)
    print(f"{args.walls} rugged walls: {wall_n:.0f} wall vertices, {obstacle_n:.0f} inflated-obstacle vertices, "
          f"{edges:.0f} graph edges per query (means)")
    print(f"shapely FreeSpace.segments_free: {shapely_us:.2f} us per edge")
    print(f"Wall.grid clearance test:        {grid_us:.2f} us per edge ({grid_us / shapely_us:.1f}x)")
    print(f"the two agree on {agree:.1%} of the edges (the obstacle is simplified by 0.1 m and grown by it)")


if __name__ == "__main__":
    main()
