"""Random rock faces: the wall generator of SPEC §2 (the paper's §II, Fig. 2).

A wall is built in three steps, all drawn from one `numpy.random.Generator`
seeded by the caller, so a seed fixes the wall:

1. Features (ridges/aretes, dihedrals, chimneys, off-widths/cracks, overhangs)
   are drawn as small local polylines, each starting at its own origin, and
   laid out left to right along +x with plain wall between them and a plain
   margin at both ends. Each feature's points stay within the x-band between
   its first and last point and each feature polyline is simple, so the whole
   polyline is simple by construction (the band argument: two pieces in
   disjoint x-bands cannot cross).
2. The polyline is resampled to spacing `e` and displaced along smoothed ccw
   normals by a 1-D midpoint-displacement (fractal) profile of arc length,
   scaled so that the largest displacement is exactly `roughness`.
3. It is resampled again to `e`. Roughness can, rarely, fold a thin blade or a
   narrow slot over itself; the generator then halves the roughness and
   redraws (deterministically, from the same generator), down to none, which
   is simple by step 1. A bad wall is never returned.

Side convention (SPEC §1): air to the LEFT of increasing index, i.e. at +y;
slots (chimneys, cracks) go into -y, ridges stick out into +y.

Speed: a fresh wall is generated at every environment reset, so the per-point
work runs in small numba kernels. Each one does numpy's arithmetic in numpy's
order (np.hypot is libm's hypot in both; cumulative sums are sequential;
`interp`/`linspace` follow np.interp/np.linspace), so a seed still gives the
same wall bit for bit: tests/geometry/test_wallgen_kernels.py holds them to the numpy.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np
from scipy.ndimage import gaussian_filter1d

from climb_env.geometry.wall import Wall, check_vertex_count, resample_polyline_kernel
from climb_env.geometry.generator_kernels import (
    arc_length, corner_ramp, interp, linspace, midpoint_levels, offset_along_normals, unit_tangents,
)

#: The size-range fields and the bounds each end of the range must respect.
_RANGE_BOUNDS: dict[str, tuple[float, float]] = {
    "ridge_height": (0.0, 50.0),
    "ridge_angle_deg": (30.0, 170.0),
    "dihedral_height": (0.0, 50.0),
    "dihedral_angle_deg": (90.0, 170.0),
    "chimney_width": (0.0, 10.0),
    "chimney_depth": (0.0, 50.0),
    "offwidth_width": (0.0, 20.0),
    "offwidth_depth": (0.0, 50.0),
    "overhang_depth": (0.0, 20.0),
    "overhang_height": (0.0, 50.0),
}
_COUNT_FIELDS = ("n_ridges", "n_dihedrals", "n_chimneys", "n_offwidths", "n_overhangs")
#: Arc length (m) over which the normals are smoothed before roughening, so
#: that a sharp corner does not tear (convex) or fold (concave) the offset curve.
_NORMAL_SMOOTHING = 0.25
#: The bottom-to-mouth width ratios of chimneys and of off-widths/cracks.
_CHIMNEY_TAPER = (0.8, 1.0)
_CRACK_TAPER = (0.25, 0.6)
#: Corners turning more than this (degrees) keep their edge: the roughness
#: fades to zero over `_EDGE_RAMP` metres of arc length on both sides of them,
#: since an offset along smoothed normals folds over at a blade's tip.
_SHARP_TURN_DEG = 90.0
_EDGE_RAMP = 0.5
#: How many times the roughness is halved before falling back to none.
_ROUGHNESS_RETRIES = 4


@dataclass(frozen=True)
class WallParams:
    """Parameters of `generate_wall` (SPEC §2). Lengths in m, angles in degrees.

    Ranges are `(low, high)` pairs; each feature draws its sizes uniformly in
    them. Every field is validated on construction (ValueError naming it).
    """

    length: float = 120.0  #: the wall's extent along x, first to last point
    e: float = 0.1  #: resolution: every segment is at most e long (continuity)
    end_margin: float = 5.0  #: plain (roughened, feature-free) wall at each end
    min_gap: float = 1.0  #: least plain wall between two features
    n_ridges: int = 3  #: aretes: convex corners sticking out into the air
    ridge_height: tuple[float, float] = (0.5, 2.5)
    ridge_angle_deg: tuple[float, float] = (60.0, 130.0)  #: the apex's rock angle
    n_dihedrals: int = 3  #: inside corners: steps whose foot is a concave corner
    dihedral_height: tuple[float, float] = (0.5, 3.0)
    dihedral_angle_deg: tuple[float, float] = (90.0, 150.0)  #: the corner's air angle
    n_chimneys: int = 2  #: narrow deep slots into the rock
    chimney_width: tuple[float, float] = (0.8, 1.5)  #: at the mouth
    chimney_depth: tuple[float, float] = (2.0, 5.0)
    n_offwidths: int = 2  #: off-widths and cracks: wider, tapering slots
    offwidth_width: tuple[float, float] = (1.5, 3.0)  #: at the mouth
    offwidth_depth: tuple[float, float] = (1.0, 3.0)
    n_overhangs: int = 2  #: the curve folds back over itself in x
    overhang_depth: tuple[float, float] = (0.5, 2.0)  #: how far back in x the lip reaches
    overhang_height: tuple[float, float] = (1.0, 3.0)  #: rise from the foot to the roof
    roughness: float = 0.05  #: largest normal displacement of the fractal roughness
    roughness_hurst: float = 0.7  #: Hurst exponent of the midpoint displacement, in (0, 1]

    def __post_init__(self) -> None:
        _positive("length", self.length)
        if not (isinstance(self.e, (int, float)) and 1e-3 <= self.e <= 0.1):
            raise ValueError(f"e must be in [0.001, 0.1] m (0.1 or finer), got {self.e!r}")
        _positive("end_margin", self.end_margin)
        _positive("min_gap", self.min_gap)
        if 2 * self.end_margin >= self.length:
            raise ValueError(f"length={self.length} must exceed 2 * end_margin={2 * self.end_margin}")
        # Every segment is at most e long, so a wall spanning `length` has at least length / e + 1 vertices.
        check_vertex_count(self.length / self.e + 1.0, f"length={self.length} m at e={self.e} m")
        for name in _COUNT_FIELDS:
            n = getattr(self, name)
            if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 0:
                raise ValueError(f"{name} must be an integer >= 0, got {n!r}")
        for name, (lo_bound, hi_bound) in _RANGE_BOUNDS.items():
            value = getattr(self, name)
            try:
                lo, hi = (float(v) for v in value)
            except (TypeError, ValueError):
                raise ValueError(f"{name} must be a (low, high) pair of numbers, got {value!r}") from None
            # Sizes must be > 0; angle bounds are inclusive.
            low_ok = lo > lo_bound or (lo == lo_bound and lo_bound > 0)
            if not (low_ok and lo <= hi <= hi_bound):
                raise ValueError(
                    f"{name} must satisfy {lo_bound} {'<=' if lo_bound > 0 else '<'} low <= high <= {hi_bound}, got {value!r}"
                )
            object.__setattr__(self, name, (lo, hi))  # YAML lists become tuples
        if not (isinstance(self.roughness, (int, float)) and np.isfinite(self.roughness) and self.roughness >= 0):
            raise ValueError(f"roughness must be a finite number >= 0, got {self.roughness!r}")
        # Each wall of a slot moves by at most `roughness`: keep the slot open.
        narrowest = min(_CHIMNEY_TAPER[0] * self.chimney_width[0], _CRACK_TAPER[0] * self.offwidth_width[0])
        if self.roughness >= 0.5 * narrowest:
            raise ValueError(
                f"roughness={self.roughness} must be below half the narrowest slot "
                f"({narrowest:.3g} m, from chimney_width and offwidth_width)"
            )
        if not (isinstance(self.roughness_hurst, (int, float)) and 0 < self.roughness_hurst <= 1):
            raise ValueError(f"roughness_hurst must be in (0, 1], got {self.roughness_hurst!r}")


#: The fields `generate_wall` accepts as overrides.
_PARAM_NAMES = frozenset(f.name for f in dataclasses.fields(WallParams))


def _positive(name: str, value: object) -> None:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not (np.isfinite(value) and value > 0):
        raise ValueError(f"{name} must be a finite number > 0, got {value!r}")


# ----------------------------------------------------------------- features
def _uniform(rng: np.random.Generator, low: float, high: float) -> float:
    """The double `rng.uniform(low, high)` returns, and the same draw from the stream."""
    # numpy computes low + (high - low) * next_double; spelled out, it skips the
    # call's argument conversion, which costs three times the draw (tested).
    return low + (high - low) * rng.random()


# Each returns a local polyline from (0, 0) to (width, level change) whose
# points all have 0 <= x <= width, and which is simple.
def _ridge(rng: np.random.Generator, p: WallParams) -> np.ndarray:
    h = _uniform(rng, *p.ridge_height)
    half = h * np.tan(0.5 * np.radians(_uniform(rng, *p.ridge_angle_deg)))
    return np.array([[0.0, 0.0], [half, h], [2.0 * half, 0.0]])


def _dihedral(rng: np.random.Generator, p: WallParams) -> np.ndarray:
    # The step leans forward by theta = pi - opening; the sign (up or down) is
    # chosen at assembly so the level stays near 0. Stored here as "up".
    h = _uniform(rng, *p.dihedral_height)
    theta = np.pi - np.radians(_uniform(rng, *p.dihedral_angle_deg))
    return np.array([[0.0, 0.0], [h * np.cos(theta), h * np.sin(theta)]])


def _slot(rng: np.random.Generator, width: tuple[float, float], depth: tuple[float, float],
          taper: tuple[float, float]) -> np.ndarray:
    w = _uniform(rng, *width)
    d = _uniform(rng, *depth)
    bottom = w * _uniform(rng, *taper)
    return np.array([[0.0, 0.0], [0.5 * (w - bottom), -d], [0.5 * (w + bottom), -d], [w, 0.0]])


def _chimney(rng: np.random.Generator, p: WallParams) -> np.ndarray:
    return _slot(rng, p.chimney_width, p.chimney_depth, _CHIMNEY_TAPER)


def _offwidth(rng: np.random.Generator, p: WallParams) -> np.ndarray:
    # A crack tapers towards its back.
    return _slot(rng, p.offwidth_width, p.offwidth_depth, _CRACK_TAPER)


def _overhang(rng: np.random.Generator, p: WallParams) -> np.ndarray:
    # foot -> roof's back (a, h) -> lip (a - o, h + t), reached going back in x
    # -> forward over the roof. The lip keeps an angle >= 45 degrees so that it
    # is not a blade the roughness could fold.
    o = _uniform(rng, *p.overhang_depth)
    h = _uniform(rng, *p.overhang_height)
    t = max(h * _uniform(rng, 0.3, 0.6), o)
    a = o + _uniform(rng, 0.3, 1.0)
    return np.array([[0.0, 0.0], [a, h], [a - o, h + t], [a + _uniform(rng, 0.3, 1.0), h + t]])


#: Draws of the feature shapes before a wall too short for them is an error.
FEATURE_DRAWS = 64

_FEATURES = {
    "n_ridges": _ridge,
    "n_dihedrals": _dihedral,
    "n_chimneys": _chimney,
    "n_offwidths": _offwidth,
    "n_overhangs": _overhang,
}


def _feature_polyline(rng: np.random.Generator, p: WallParams) -> np.ndarray:
    """The feature skeleton, before roughness: simple by the band argument."""
    kinds = [name for name in _COUNT_FIELDS for _ in range(int(getattr(p, name)))]
    n = len(kinds)
    # The features' widths are random: a draw too wide for the wall is drawn again from the same
    # stream, so every seed gives a wall, and a seed whose first draw fits keeps the wall it had.
    for _ in range(FEATURE_DRAWS):
        order = rng.permutation(n)
        shapes = [(kinds[k], _FEATURES[kinds[k]](rng, p)) for k in order]
        widths = np.array([s[-1, 0] for _, s in shapes])
        slack = p.length - 2.0 * p.end_margin - widths.sum() - max(n - 1, 0) * p.min_gap
        if slack >= 0:
            break
    else:
        raise ValueError(
            f"length={p.length} is too short for the requested features: {FEATURE_DRAWS} draws all needed more "
            f"(the last {p.length - slack:.3g} m: features {widths.sum():.3g} m, gaps, end margins)"
        )
    least = np.full(n + 1, p.min_gap, dtype=np.float64)  # the end margins, min_gap between features
    least[0] = least[n] = p.end_margin
    gaps = rng.dirichlet(np.ones(n + 1)) * slack + least
    # Feature k starts at (x, level): after the plain wall before it, at the level the previous one ends.
    starts = []
    x, level = gaps[0], 0.0
    for k, (kind, shape) in enumerate(shapes):
        if kind == "n_dihedrals" and rng.random() >= 0.5 - 0.4 * np.tanh(level / 3.0):
            shape[:, 1] *= -1.0  # a step down
        starts.append((x, level))
        x += widths[k] + gaps[k + 1]
        level += shape[-1, 1]
    local = [shape for _, shape in shapes]
    # One addition for all the features' points, not one per feature.
    placed = np.concatenate([np.zeros((0, 2)), *local]) + np.repeat(
        np.reshape(starts, (-1, 2)), [len(s) for s in local], axis=0
    )
    pts = np.concatenate([np.zeros((1, 2)), placed, [[p.length, level]]])
    step = np.diff(pts, axis=0)
    keep = np.ones(len(pts), dtype=bool)
    keep[1:] = (step[:, 0] != 0) | (step[:, 1] != 0)  # a zero-width dihedral repeats no point
    return pts[keep]


def _midpoint_displacement(rng: np.random.Generator, n: int, hurst: float) -> np.ndarray:
    """A fractal 1-D profile on n + 1 >= 2 points, by midpoint displacement, max |r| = 1."""
    levels = max(int(np.ceil(np.log2(max(n, 1)))), 1)
    size = 2**levels
    # One draw of every normal, in the order the levels use them (the two ends, then 1, 2, 4, ...
    # midpoints): the same stream as one draw per level, for a fraction of the calls.
    r = midpoint_levels(rng.normal(size=size + 1), 0.5**hurst)
    r = interp(linspace(float(size), n + 1), np.arange(size + 1.0), r)
    r -= r.mean()
    peak = np.abs(r).max()
    return r / peak if peak > 0 else r


def _roughen(rng: np.random.Generator, pts: np.ndarray, amplitude: float, p: WallParams) -> np.ndarray:
    """Steps 2 and 3 of the module docstring: resample, displace along smoothed normals, resample."""
    dense = resample_polyline_kernel(pts, p.e)
    if amplitude == 0:
        return dense
    s = arc_length(dense)
    tangent = gaussian_filter1d(unit_tangents(dense), sigma=_NORMAL_SMOOTHING / p.e, axis=0, mode="nearest")
    grid = int(np.ceil(s[-1] / p.e))
    profile = _midpoint_displacement(rng, grid, p.roughness_hurst)
    r = amplitude * interp(s, linspace(s[-1], grid + 1), profile) * _edge_envelope(pts, s)
    return resample_polyline_kernel(offset_along_normals(dense, tangent, r), p.e)


def _edge_envelope(skeleton: np.ndarray, s: np.ndarray) -> np.ndarray:
    """A factor in [0, 1] on arc length s: 0 at the skeleton's sharp corners, 1 from `_EDGE_RAMP` away."""
    v = np.diff(skeleton, axis=0)
    turn = np.arctan2(v[:-1, 0] * v[1:, 1] - v[:-1, 1] * v[1:, 0], np.einsum("ij,ij->i", v[:-1], v[1:]))
    corner_s = np.cumsum(np.hypot(v[:, 0], v[:, 1]))[:-1][np.abs(turn) > np.radians(_SHARP_TURN_DEG)]
    if corner_s.size == 0:
        return np.ones_like(s)
    return corner_ramp(s, corner_s, _EDGE_RAMP)


def generate_wall(seed: int, params: WallParams | None = None, **overrides: object) -> Wall:
    """A random, continuous, simple wall with the paper's features (SPEC §2; paper §II, §III).

    Args:
        seed: a non-negative integer; the same seed and parameters give the
            same wall, bit for bit.
        params: a `WallParams` (default: the defaults), updated by `overrides`.
        **overrides: any `WallParams` field, e.g. ``n_chimneys=4``.

    Returns:
        A `Wall` running along +x from x = 0 to x = length (air at +y), with
        every segment at most `e` long and no self-intersection.

    Raises:
        ValueError: an unknown parameter or a bad value (naming it), or
            features that do not fit in `length`.
    """
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"seed must be a non-negative integer, got {seed!r}")
    p = params if params is not None else WallParams()
    if not isinstance(p, WallParams):
        raise ValueError(f"params must be a WallParams, got {type(p).__name__}")
    unknown = sorted(set(overrides) - _PARAM_NAMES)
    if unknown:
        raise ValueError(f"unknown wall parameter(s) {unknown}; known: {sorted(_PARAM_NAMES)}")
    p = dataclasses.replace(p, **overrides) if overrides else p
    rng = np.random.default_rng(int(seed))
    skeleton = _feature_polyline(rng, p)
    amplitude = float(p.roughness)
    for _ in range(_ROUGHNESS_RETRIES):
        pts = _roughen(rng, skeleton, amplitude, p)
        wall = Wall(pts, max_spacing=p.e, check_simple=False)
        if wall.is_simple():
            return wall
        amplitude *= 0.5
    return Wall(_roughen(rng, skeleton, 0.0, p), max_spacing=p.e)
