"""The rock face's horizontal cross-section: a simple, continuous polyline (SPEC §1-2).

Side convention: the air lies to the LEFT of the direction of increasing index
(each segment's ccw normal points into the air), the rock to the right.

`Wall` validates a polyline and holds a spatial index of its segments, so that
the queries the SHS and the environment make every control step cost
O(segments near the query), not O(wall).

Also here: `Wall.from_csv` (a surveyed profile, errors naming file and line),
`Wall.rock_polygon` (for rendering) and `resample_polyline`. The random
generator (`WallParams`, `generate_wall`) lives in `climb_env.geometry.generator` and is
re-exported from this module.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numba as nb
import numpy as np
from scipy.spatial import cKDTree

from climb_env.geometry.segment_grid import DEFAULT_CELL, build_grid, grid_has_crossing, nearest_segment, segments_within
from climb_env.memory import over_budget

#: Distance below which a point counts as lying on the wall (SPEC: 1e-6 m).
ON_WALL_TOLERANCE = 1e-6
#: Rows of the SHS sweep's scratch (x, y, order key of each side's points): (SWEEP_ROWS, 2 m + 4) floats.
SWEEP_ROWS = 6
#: Bytes per vertex of a Wall's largest array, the sweep's scratch: what the memory budget bounds.
BYTES_PER_VERTEX = SWEEP_ROWS * 2 * 8
#: Resampled pieces are kept this much below e against round-off (`resample_polyline_kernel`).
_PIECE_SHRINK = 1.0 - 1e-9


@dataclass(frozen=True)
class WallLocation:
    """Where a point projects onto the wall."""

    segment: int  #: index i of the segment (w_i, w_{i+1})
    t: float  #: position along that segment, in [0, 1]
    s: float  #: arc length from w_0
    distance: float  #: distance from the point to the wall


class Wall:
    """A validated wall polyline `W = (w_0, ..., w_m)` with a segment index.

    Args:
        points: an (m, 2) array of wall vertices, m >= 2, finite.
        max_spacing: if given, every segment must be at most this long (the
            continuity condition of the paper's §III); a longer one is an error.
        check_simple: verify that no two non-adjacent segments intersect.

    Raises:
        ValueError: naming the culprit (``points``, the first offending vertex
            or segment pair).
    """

    def __init__(
        self,
        points: np.ndarray,
        max_spacing: float | None = None,
        check_simple: bool = True,
    ) -> None:
        pts = np.array(points, dtype=np.float64, copy=True)
        if pts.ndim != 2 or pts.shape[1] != 2:
            raise ValueError(f"points must be an (m, 2) array, got shape {pts.shape}")
        if pts.shape[0] < 2:
            raise ValueError(f"points must hold at least 2 vertices, got {pts.shape[0]}")
        check_vertex_count(pts.shape[0], "points")
        finite = np.isfinite(pts)
        if not finite.all():
            bad = ~finite.all(axis=1)
            raise ValueError(f"points has a NaN or inf coordinate at vertex {int(np.argmax(bad))}")
        seg, seg_len, cumulative = _segment_table(pts)
        longest = float(seg_len.max())
        if seg_len.min() <= 0:
            i = int(np.argmax(seg_len <= 0))
            raise ValueError(f"points has repeated vertices {i} and {i + 1} (a zero-length segment)")
        if max_spacing is not None:
            if not max_spacing > 0:
                raise ValueError(f"max_spacing must be > 0, got {max_spacing}")
            if longest > max_spacing:
                i = int(np.argmax(seg_len > max_spacing))
                raise ValueError(
                    f"points is discontinuous: segment {i} ({i}->{i + 1}) is "
                    f"{seg_len[i]:.4g} m long, more than max_spacing={max_spacing}"
                )
        pts.setflags(write=False)
        self._points = pts
        self.segment_vectors = seg
        self.segment_lengths = seg_len
        self.cumulative_length = cumulative
        for a in (self.segment_vectors, self.segment_lengths, self.cumulative_length):
            a.setflags(write=False)
        self._half_max_segment = 0.5 * longest
        # Uniform grid of segment ids (CSR) for the per-step queries: cells of
        # ~1 m (at least one segment long) keep a query at O(segments near it).
        self.grid = build_grid(pts, max(DEFAULT_CELL, 1.001 * longest), max_cells=4 * len(pts) + 16)
        self._stamp = np.zeros(len(pts) - 1, np.int8)
        self._near_buf = np.empty(len(pts) - 1, np.int64)
        # Scratch for the SHS sweep (x, y, order key of each side's points).
        self._sweep_buf = np.empty((SWEEP_ROWS, 2 * len(pts) + 4))
        if check_simple:
            crossing = self.find_self_intersection()
            if crossing is not None:
                i, j = crossing
                raise ValueError(
                    f"points is self-intersecting: segment {i} ({i}->{i + 1}) "
                    f"crosses segment {j} ({j}->{j + 1})"
                )

    @property
    def points(self) -> np.ndarray:
        """The (m, 2) float64 vertices, read-only."""
        return self._points

    @property
    def length(self) -> float:
        """Total arc length in metres."""
        return float(self.cumulative_length[-1])

    @property
    def max_segment_length(self) -> float:
        return 2.0 * self._half_max_segment

    def __len__(self) -> int:
        return self._points.shape[0]

    def __repr__(self) -> str:
        return f"Wall({len(self)} vertices, {self.length:.2f} m)"

    # ---------------------------------------------------------------- queries
    def segments_near(self, center: np.ndarray, radius: float) -> np.ndarray:
        """Sorted indices of the segments whose closest point is within `radius` of `center`.

        A uniform-grid query (numba): O(cells in the query box + their segments).
        """
        c = np.asarray(center, dtype=np.float64)
        if c.shape != (2,) or not np.isfinite(c).all():
            raise ValueError(f"center must be a finite (2,) array, got {center!r}")
        if not (np.isfinite(radius) and radius >= 0):
            raise ValueError(f"radius must be finite and >= 0, got {radius}")
        g = self.grid
        n = segments_within(self._points, g.origin, g.cell, g.shape[0], g.shape[1], g.start, g.items,
                            c[0], c[1], float(radius), self._stamp, self._near_buf)
        out = self._near_buf[:n].astype(np.intp)
        out.sort()
        return out

    def locate(self, point: np.ndarray) -> WallLocation:
        """Project `point` on the wall: its segment, the parameter t, arc length, distance."""
        p = np.asarray(point, dtype=np.float64)
        if p.shape != (2,) or not np.isfinite(p).all():
            raise ValueError(f"point must be a finite (2,) array, got {point!r}")
        g = self.grid
        i, t, d2 = nearest_segment(self._points, g.origin, g.cell, g.shape[0], g.shape[1], g.start, g.items,
                                   p[0], p[1])
        return WallLocation(
            segment=int(i),
            t=float(t),
            s=float(self.cumulative_length[i] + t * self.segment_lengths[i]),
            distance=float(np.sqrt(d2)),
        )

    def arc_length_of(self, point: np.ndarray, tol: float = ON_WALL_TOLERANCE) -> float:
        """Arc length s of a point on the wall; ValueError if it is farther than `tol`."""
        loc = self.locate(point)
        if loc.distance > tol:
            raise ValueError(
                f"point {np.asarray(point).tolist()} is {loc.distance:.3g} m from the wall "
                f"(more than {tol:g} m): not on the wall"
            )
        return loc.s

    def point_at(self, s: float | np.ndarray) -> np.ndarray:
        """The wall point at arc length `s` (clamped to [0, length]); batched over s."""
        s_arr = np.clip(np.asarray(s, dtype=np.float64), 0.0, self.length)
        i = np.clip(np.searchsorted(self.cumulative_length, s_arr, side="right") - 1, 0, len(self) - 2)
        t = (s_arr - self.cumulative_length[i]) / self.segment_lengths[i]
        return self._points[i] + t[..., None] * self.segment_vectors[i]

    def tangent_at(self, s: float | np.ndarray) -> np.ndarray:
        """Unit tangent (direction of increasing index) at arc length `s`."""
        s_arr = np.clip(np.asarray(s, dtype=np.float64), 0.0, self.length)
        i = np.clip(np.searchsorted(self.cumulative_length, s_arr, side="right") - 1, 0, len(self) - 2)
        return self.segment_vectors[i] / self.segment_lengths[i][..., None]

    def is_simple(self) -> bool:
        """No two non-adjacent segments meet (touching counts), by a scan of the segment grid."""
        g = self.grid
        return not grid_has_crossing(self._points, g.origin, g.cell, g.shape[0], g.shape[1], g.start, g.items)

    def find_self_intersection(self) -> tuple[int, int] | None:
        """The first pair (i, j), i < j - 1, of segments that intersect, or None."""
        if self.is_simple():
            return None
        # Name the first pair (for the error message): a k-d tree of midpoints, built only here.
        midpoints = self._points[:-1] + 0.5 * self.segment_vectors
        pairs = cKDTree(midpoints).query_pairs(2.0 * self._half_max_segment, output_type="ndarray")
        if len(pairs) == 0:
            return None
        pairs = np.sort(pairs, axis=1)
        pairs = pairs[pairs[:, 1] - pairs[:, 0] > 1]
        if len(pairs) == 0:
            return None
        hit = segments_intersect(
            self._points[pairs[:, 0]],
            self._points[pairs[:, 0] + 1],
            self._points[pairs[:, 1]],
            self._points[pairs[:, 1] + 1],
        )
        if not hit.any():
            return None
        first = pairs[hit][np.lexsort((pairs[hit][:, 1], pairs[hit][:, 0]))][0]
        return int(first[0]), int(first[1])

    # ---------------------------------------------------------- files, render
    @classmethod
    def from_csv(cls, path: str | Path, max_spacing: float = 0.1, resample: bool = False) -> "Wall":
        """A wall from a surveyed profile, `x,y` per line (SPEC §2; continuity of the paper's §III).

        Args:
            path: the file; one optional header line, `#` starts a comment.
            max_spacing: the continuity bound e on every segment.
            resample: insert points on segments longer than `max_spacing`
                (the file's vertices are kept) instead of rejecting them.

        Raises:
            ValueError: naming the file and the line: a line that does not
                parse or is not UTF-8, a NaN/inf, fewer than 2 points, a repeated
                point, a gap above `max_spacing` (the line of the point after it),
                a self-intersection (the lines of both segments), or, with
                `resample`, more vertices than the memory budget holds (the line
                of the longest segment).
        """
        if not (isinstance(max_spacing, (int, float)) and np.isfinite(max_spacing) and max_spacing > 0):
            raise ValueError(f"max_spacing must be a finite number > 0, got {max_spacing!r}")
        pts, lines = _read_csv_rows(path)
        seg_len = np.hypot(*np.diff(pts, axis=0).T)
        if (seg_len == 0).any():
            i = int(np.argmax(seg_len == 0))
            raise ValueError(f"{path}:{lines[i + 1]}: repeats the point of line {lines[i]}")
        if not resample and (seg_len > max_spacing).any():
            i = int(np.argmax(seg_len > max_spacing))
            raise ValueError(
                f"{path}:{lines[i + 1]}: a gap of {seg_len[i]:.4g} m from line {lines[i]}, "
                f"more than max_spacing={max_spacing} (pass resample=True to fill it)"
            )
        crossing = cls(pts, check_simple=False).find_self_intersection()
        if crossing is not None:
            i, j = crossing
            raise ValueError(
                f"{path}: self-intersection: the segment of lines {lines[i]}-{lines[i + 1]} "
                f"crosses the segment of lines {lines[j]}-{lines[j + 1]}"
            )
        if resample:
            pieces = _resampled_pieces(seg_len, max_spacing)
            longest = int(np.argmax(seg_len))
            check_vertex_count(
                pieces.sum() + 1.0,
                f"{path}:{lines[longest + 1]}: resampled to max_spacing={max_spacing} m (the segment from "
                f"line {lines[longest]} is {seg_len[longest]:.4g} m long)",
            )
            pts = resample_polyline(pts, max_spacing)
        return cls(pts, max_spacing=max_spacing)

    def rock_polygon(self, depth: float = 5.0) -> np.ndarray:
        """The rock as a simple polygon: the wall closed on its rock side (SPEC §1), for rendering.

        The wall is followed from w_0 to w_m, then the polygon drops straight
        down (-y) from w_m to `depth` below the wall's lowest point, runs back
        to below w_0 and rises to it. With the air at +y this polygon is
        clockwise (negative signed area): the rock lies to the right of every
        edge, as it lies to the right of the wall. The first vertex is not
        repeated at the end.

        Raises:
            ValueError: `depth` not > 0, or a wall that cannot be closed this
                way (its ends do not run along +x, or a drop would cross it).
        """
        if not (isinstance(depth, (int, float)) and np.isfinite(depth) and depth > 0):
            raise ValueError(f"depth must be a finite number > 0, got {depth!r}")
        pts = self._points
        first, last = pts[0], pts[-1]
        if not last[0] > first[0]:
            raise ValueError("rock_polygon needs a wall running along +x (its last point right of its first)")
        floor = float(pts[:, 1].min()) - depth
        drop_last = (last, np.array([last[0], floor]))
        rise_first = (np.array([first[0], floor]), first)
        # The bottom edge lies below every wall point; each vertical edge may
        # touch the wall only at the end point it shares with it.
        if (
            segments_intersect(*drop_last, pts[:-2], pts[1:-1]).any()
            or segments_intersect(*rise_first, pts[1:-1], pts[2:]).any()
        ):
            raise ValueError(
                "rock_polygon: the wall cannot be closed straight down from its ends "
                "(a drop below an end point crosses the wall)"
            )
        return np.concatenate([pts, [drop_last[1], rise_first[0]]])


@nb.njit(cache=True)
def _segment_table(pts: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The segment vectors w_{i+1} - w_i, their lengths (`np.hypot`) and the arc length at each vertex.

    The arc length is the sequential running sum of the lengths from 0, as `np.cumsum` adds.
    """
    m = pts.shape[0]
    seg = np.empty((m - 1, 2))
    seg_len = np.empty(m - 1)
    cumulative = np.empty(m)
    cumulative[0] = 0.0
    for i in range(m - 1):
        seg[i, 0] = pts[i + 1, 0] - pts[i, 0]
        seg[i, 1] = pts[i + 1, 1] - pts[i, 1]
        seg_len[i] = np.hypot(seg[i, 0], seg[i, 1])
        cumulative[i + 1] = cumulative[i] + seg_len[i]
    return seg, seg_len, cumulative


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]


def segments_intersect(p0: np.ndarray, p1: np.ndarray, q0: np.ndarray, q1: np.ndarray) -> np.ndarray:
    """Whether closed segments [p0, p1] and [q0, q1] meet (touching counts), batched."""
    r = p1 - p0
    s = q1 - q0
    d1 = _cross(r, q0 - p0)
    d2 = _cross(r, q1 - p0)
    d3 = _cross(s, p0 - q0)
    d4 = _cross(s, p1 - q0)
    proper = (d1 * d2 <= 0) & (d3 * d4 <= 0)
    collinear = (d1 == 0) & (d2 == 0)
    if collinear.any():
        # Collinear segments meet only if their projections overlap.
        denom = np.maximum(np.einsum("...i,...i->...", r, r), 1e-300)
        ta = np.einsum("...i,...i->...", q0 - p0, r) / denom
        tb = np.einsum("...i,...i->...", q1 - p0, r) / denom
        overlap = (np.maximum(ta, tb) >= 0) & (np.minimum(ta, tb) <= 1)
        proper = np.where(collinear, overlap, proper)
    return proper


def check_vertex_count(vertices: float, what: str) -> None:
    """Raise ValueError (prefixed by `what`) if a wall of `vertices` vertices does not fit the
    per-array memory budget (`climb_env.memory`) at `BYTES_PER_VERTEX`."""
    clause = over_budget(float(vertices) * BYTES_PER_VERTEX)
    if clause is not None:
        raise ValueError(f"{what}: a wall of {float(vertices):.3g} vertices {clause}")


def _resampled_pieces(seg_len: np.ndarray, e: float) -> np.ndarray:
    """The pieces `resample_polyline_kernel` cuts each segment into, as floats (no overflow)."""
    return np.ceil(seg_len / (e * _PIECE_SHRINK))


def as_wall(wall: "Wall | np.ndarray") -> Wall:
    """A `Wall` as it is, or an (m, 2) array validated into one."""
    return wall if isinstance(wall, Wall) else Wall(wall)


def load_csv_points(path: str | Path) -> np.ndarray:
    """Read `x,y` lines (one optional header line, `#` comments); errors name file and line."""
    return _read_csv_rows(path)[0]


def _read_csv_rows(path: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """The (m, 2) points of a wall file and the 1-based line number of each."""
    path = Path(path)
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise ValueError(f"cannot read wall file {path}: {exc.strerror}") from exc
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = data.count(b"\n", 0, exc.start) + 1
        raise ValueError(f"{path}:{line}: not UTF-8 text (byte {exc.start}): not a wall CSV") from None
    rows: list[tuple[float, float]] = []
    lines: list[int] = []
    header_seen = False
    for lineno, raw in enumerate(text.splitlines(), start=1):
        line = raw.split("#", 1)[0].strip()
        if not line:
            continue
        fields = [f.strip() for f in line.split(",")]
        numbers = [_as_float(f) for f in fields]
        if not rows and not header_seen and all(v is None for v in numbers):
            header_seen = True  # a header (no field is a number) only before the data
            continue
        if len(fields) != 2 or None in numbers:
            raise ValueError(f"{path}:{lineno}: expected 'x,y' (two numbers), got {raw.strip()!r}")
        x, y = numbers
        if not (np.isfinite(x) and np.isfinite(y)):
            raise ValueError(f"{path}:{lineno}: NaN or inf coordinate in {raw.strip()!r}")
        rows.append((x, y))
        lines.append(lineno)
    if len(rows) < 2:
        raise ValueError(f"{path}: a wall needs at least 2 points, found {len(rows)}")
    return np.array(rows, dtype=np.float64), np.array(lines, dtype=np.intp)


def _as_float(field: str) -> float | None:
    try:
        return float(field)
    except ValueError:
        return None


def resample_polyline(points: np.ndarray, e: float) -> np.ndarray:
    """Insert points so that every segment is at most `e` long (the continuity of the paper's §III).

    Every original vertex is kept (so corners stay sharp); each segment is
    split into the fewest equal pieces no longer than `e`. Consecutive
    repeated vertices are dropped.
    """
    pts = np.asarray(points, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] != 2 or pts.shape[0] < 1:
        raise ValueError(f"points must be an (m, 2) array, got shape {pts.shape}")
    if not np.isfinite(pts).all():
        raise ValueError("points must be finite")
    if isinstance(e, bool) or not (isinstance(e, (int, float)) and np.isfinite(e) and e > 0):
        raise ValueError(f"e must be a finite number > 0, got {e!r}")
    seg_len = np.hypot(*np.diff(pts, axis=0).T)
    check_vertex_count(_resampled_pieces(seg_len, float(e)).sum() + 1.0, f"points resampled to e={e}")
    return resample_polyline_kernel(pts, float(e))


@nb.njit(cache=True, error_model="numpy")  # x / 0 is inf or nan, as in numpy
def resample_polyline_kernel(pts: np.ndarray, e: float) -> np.ndarray:
    """`resample_polyline`'s kernel, unchecked: `pts` (m, 2) finite float64, m >= 1, and e > 0.

    Segment i -> i+1 of length L is cut into k = ceil(L / (e (1 - 1e-9)))
    pieces and contributes the points pts[i] + (j / k) * (pts[i+1] - pts[i]),
    j < k (none if L = 0: a repeated vertex); the last vertex ends the output.
    """
    # The 1e-9 shrink keeps every piece strictly below e despite round-off.
    limit = e * _PIECE_SHRINK
    m = pts.shape[0]
    pieces = np.empty(m - 1, np.int64)
    for i in range(m - 1):
        pieces[i] = int(np.ceil(np.hypot(pts[i + 1, 0] - pts[i, 0], pts[i + 1, 1] - pts[i, 1]) / limit))
    out = np.empty((pieces.sum() + 1, 2))
    row = 0
    for i in range(m - 1):
        k = pieces[i]
        dx = pts[i + 1, 0] - pts[i, 0]
        dy = pts[i + 1, 1] - pts[i, 1]
        for j in range(k):
            t = j / k
            out[row, 0] = pts[i, 0] + t * dx
            out[row, 1] = pts[i, 1] + t * dy
            row += 1
    out[row] = pts[m - 1]
    return out

