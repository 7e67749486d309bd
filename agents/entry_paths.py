"""Entry paths: shortest paths through the known map's free space, inflated by a clearance (§VII "a protocol to enter the SHS").

The UAVs start anywhere in the air around the climber, some behind a ridge
or across a chimney from their slot: the straight chord to the slot may run
through rock. The free space is the plane minus the rock polygon
(`Wall.rock_polygon`) grown by `clearance` (shapely's buffer) and, per query,
minus a disc round the climber. A shortest path in that region bends only at
the obstacle's vertices (the classic visibility-graph result for polygonal
obstacles), so it is found as a shortest path (`scipy.sparse.csgraph.dijkstra`)
on the graph of the start, the goal and the obstacle's vertices, an edge
joining two nodes when the segment between them stays out of the obstacle's
interior. The obstacle is simplified (Douglas-Peucker) after a buffer larger
by the tolerance, so it still contains the rock grown by `clearance`.

Why a second index of the wall (shapely's, of the inflated obstacle) beside the wall's own segment
grid (`Wall.grid`, which the core's WallBank and the braking envelope's rock search use): the graph's
nodes are the inflated obstacle's vertices, which only the buffer makes, and testing the edges on the
buffered polygon is faster than asking the raw wall's grid the same question. Measured
(`benchmarks/free_space_index.py --walls 4`, rugged walls, 2026-12-24, a loaded 2-core host): the
obstacle keeps 113 of the wall's 3,157 vertices; a graph round a point of the wall has ~320 edges;
shapely's prepared test takes 0.75 us per edge, a numba clearance test on `Wall.grid` (segments within
the clearance, exact segment-segment distances) 1.27 us (1.7x), and it agrees on 95 % of the edges
only (the simplification's 0.1 m), so paths would change too.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import shapely
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import dijkstra
from shapely.geometry import LineString, Point, Polygon

from climb_env.geometry.wall import Wall

#: How far below the wall's lowest point the rock polygon is closed, m (it only has to hold the rock).
ROCK_DEPTH = 50.0
#: The segment test runs against the obstacle shrunk by this much, m, so that an edge along the
#: obstacle's boundary (between two of its vertices) counts as free.
EDGE_SLACK = 1e-3


@dataclass(frozen=True)
class EntryParams:
    """How the free space is built and how far round a query the graph reaches."""

    clearance: float = 1.0  #: m the free space keeps from the rock (the contact distance is 0.5 m)
    tolerance: float = 0.1  #: m, Douglas-Peucker tolerance of the inflated obstacle
    reach: float = 15.0  #: m beyond the start-goal disc within which obstacle vertices join the graph

    def __post_init__(self) -> None:
        for name in ("clearance", "tolerance", "reach"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and np.isfinite(v) and v > 0):
                raise ValueError(f"EntryParams.{name} must be finite and > 0, got {v!r}")


class FreeSpace:
    """The known map's free space for one wall: the inflated rock, segment tests, shortest paths."""

    def __init__(self, wall: Wall, params: EntryParams | None = None) -> None:
        self.params = params if params is not None else EntryParams()
        p = self.params
        rock = Polygon(wall.rock_polygon(ROCK_DEPTH))
        self.obstacle = rock.buffer(p.clearance + p.tolerance).simplify(p.tolerance, preserve_topology=True)
        self._test = self.obstacle.buffer(-EDGE_SLACK)
        shapely.prepare(self._test)
        self.vertices = _vertices(self.obstacle)

    def contains_free(self, points: np.ndarray) -> np.ndarray:
        """(K,) bool: the points lie outside the inflated obstacle."""
        pts = np.atleast_2d(np.asarray(points, dtype=np.float64))
        return ~shapely.contains_xy(self._test, pts[:, 0], pts[:, 1])

    def segments_free(self, p: np.ndarray, q: np.ndarray, test: object | None = None) -> np.ndarray:
        """(K,) bool: the segments p_k q_k (K, 2) stay out of the obstacle's interior."""
        p, q = np.atleast_2d(p), np.atleast_2d(q)
        lines = shapely.linestrings(np.stack([p, q], axis=1))
        return ~shapely.intersects(self._test if test is None else test, lines)

    def shortest_path(self, start: np.ndarray, goal: np.ndarray, avoid: tuple[np.ndarray, float] | None = None
                      ) -> np.ndarray:
        """(P, 2) waypoints from `start` to `goal` through the free space (module docstring).

        `avoid` = (centre, radius) adds a disc (the climber's dc) to the obstacle
        for this query. A start inside the obstacle (closer to the rock than the
        clearance) first steps straight out to the obstacle's boundary, away from
        the rock. If the goal cannot be reached, the path ends at the free
        vertex nearest to it.
        """
        start = np.asarray(start, dtype=np.float64)
        goal = np.asarray(goal, dtype=np.float64)
        obstacle, test, verts = self.obstacle, self._test, self.vertices
        if avoid is not None:
            disc = Point(avoid[0]).buffer(float(avoid[1]), quad_segs=4)
            obstacle = obstacle.union(disc)
            test = obstacle.buffer(-EDGE_SLACK)
            shapely.prepare(test)
            verts = np.concatenate([verts, _vertices(disc)])
        head = [start]
        if shapely.contains_xy(test, start[0], start[1]):
            exit_point = _exit_point(obstacle, start)
            head.append(exit_point)
            start = exit_point
        centre, radius = 0.5 * (start + goal), 0.5 * float(np.hypot(*(goal - start))) + self.params.reach
        near = verts[np.hypot(verts[:, 0] - centre[0], verts[:, 1] - centre[1]) <= radius]
        nodes = np.concatenate([[start, goal], near])
        k = len(nodes)
        i, j = np.triu_indices(k, k=1)
        free = self.segments_free(nodes[i], nodes[j], test)
        i, j = i[free], j[free]
        length = np.hypot(*(nodes[i] - nodes[j]).T)
        graph = csr_matrix((length, (i, j)), shape=(k, k))
        dist, pred = dijkstra(graph, directed=False, indices=0, return_predecessors=True)
        target = 1
        if not np.isfinite(dist[1]):
            # Unreachable goal (inside the obstacle): go to the reachable node nearest it.
            reach = np.isfinite(dist)
            gap = np.where(reach, np.hypot(*(nodes - goal).T), np.inf)
            target = int(np.argmin(gap))
        chain = [target]
        while chain[-1] != 0:
            chain.append(int(pred[chain[-1]]))
        return np.concatenate([np.array(head[:-1]).reshape(-1, 2), nodes[chain[::-1]]])


def _vertices(geom: object) -> np.ndarray:
    """The (K, 2) vertices of every ring of a polygon or multipolygon (closing points dropped)."""
    rings = shapely.get_rings(shapely.get_parts(geom))
    coords = [shapely.get_coordinates(r)[:-1] for r in rings]
    return np.concatenate(coords) if coords else np.zeros((0, 2))


def _exit_point(obstacle: object, point: np.ndarray) -> np.ndarray:
    """The obstacle's boundary point nearest `point`, nudged outwards by the edge slack."""
    boundary = obstacle.boundary
    on = np.asarray(boundary.interpolate(boundary.project(Point(point))).coords[0])
    out = on - point
    norm = float(np.hypot(*out))
    return on + (out / norm if norm > 0 else np.zeros(2)) * 2 * EDGE_SLACK


def carrot(path: np.ndarray, position: np.ndarray, lookahead: float) -> tuple[np.ndarray, float]:
    """The point `lookahead` m along `path` beyond the projection of `position`, and the length left after it."""
    if len(path) < 2:
        return np.asarray(path[-1], dtype=np.float64), 0.0
    line = LineString(path)
    s = line.project(Point(position)) + lookahead
    point = np.asarray(line.interpolate(min(s, line.length)).coords[0])
    return point, max(line.length - s, 0.0)


def next_vertex(path: np.ndarray, position: np.ndarray) -> np.ndarray:
    """The first vertex of `path` strictly beyond the projection of `position` (the path's end at its end).

    A reference on one of the path's edges reaches that vertex along the edge, which is free,
    wherever the chords past it are not (a bend round the inflated rock).
    """
    if len(path) < 2:
        return np.asarray(path[-1], dtype=np.float64)
    line = LineString(path)
    s = line.project(Point(position))
    along = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(path, axis=0).T))])
    beyond = np.flatnonzero(along > s + 1e-9)
    return np.asarray(path[beyond[0]] if beyond.size else path[-1], dtype=np.float64)
