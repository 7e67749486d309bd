"""Set points of `baseline-plus`: a buffered formation, layers for an SHS too small, arcs round the climber.

Three of the paper's open problems (§VII, SPEC §8):

- **Margins.** The paper's formation sits on its own constraints (eqs. 11-12
  active), so any tracking error violates dc or da. `plan_layers` plans with
  dc + b, da + b, the edge margin + b and the radius l - b, b the buffer.
- **An SHS too small for the formation** (some d_i > l - b): instead of
  clipping to l (which gives up da), the agents are split into L = 2 or 3
  layers at altitudes +-h/2 (two) or 0, +h, -h (three), h = da + b, each layer a formation of
  ceil(n/L) agents of its own (eqs. 6-16 with fewer agents, so smaller d_i).
  Two agents of different layers are >= h >= da apart in 3-D whatever their
  planar positions; two of one layer keep da + b by the heuristic. When even
  L = 3 does not fit (`feasible` False), the agents wait on the sector's
  bisector, da + b apart along it within each layer (`_column`); when the
  bisector between dc + b and l - b is too short for that, they spread evenly
  over it and `SlotPlan.spacing` says the smaller gap they keep.
- **Layers for the views.** `plan_views` plans every layer count and keeps
  the one whose slots triangulate the climber best (`view_error`), even when
  one layer fits: views at different elevations pin the depth a planar fan
  leaves loose, and smaller layers sit closer.
- **Paths round the climber.** `arc_goal` moves a set point towards its slot
  along the polar arc about the climber (angle and radius interpolated), so a
  transition stays inside the sector and outside the dc disc instead of
  cutting across the climber.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from agents.formation import heuristic_distances
from climb_env.geometry.shs import SHS

#: rad: two sectors sharing a narrower arc only touch (`sector_intersection` keeps the SHS now).
MIN_SHARED_ARC = 1e-6
#: The layers' altitudes (multiples of h) per layer count, the fuller layers first: centred on the
#: climber's height, so that no camera is farther above or below it than the layers' spacing needs.
LAYER_LEVELS = {1: (0.0,), 2: (0.5, -0.5), 3: (0.0, 1.0, -1.0)}


@dataclass(frozen=True)
class SlotPlan:
    """The planned slots of n agents: planar positions, altitude offsets, polar coordinates."""

    positions: np.ndarray  #: (n, 2) world xy
    altitudes: np.ndarray  #: (n,) m above the climber's height
    angles: np.ndarray  #: (n,) rad, clockwise from a0 - c (SPEC §1)
    distances: np.ndarray  #: (n,) planar distance from the climber
    layers: int  #: how many altitude layers are used
    feasible: bool  #: every d_i <= l - b
    spacing: float  #: the 3-D gap every pair keeps: da + b, less only in a column too short for it


def layer_sizes(n: int, layers: int) -> list[int]:
    """n agents over `layers` layers, the lower layers first: 5 over 2 -> [3, 2]."""
    base, extra = divmod(n, layers)
    return [base + (1 if k < extra else 0) for k in range(layers)]


def sector_directions(shs: SHS, angles: np.ndarray) -> np.ndarray:
    """(K, 2) unit vectors at `angles` clockwise from a0 - c (eq. 7's F)."""
    u = np.asarray(shs.a0, dtype=np.float64) - shs.climber
    u = u / np.hypot(*u)
    ca, sa = np.cos(angles), np.sin(angles)
    return np.stack([u[0] * ca + u[1] * sa, -u[0] * sa + u[1] * ca], axis=-1)


def sector_polar(shs: SHS, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(angle clockwise from a0 - c in (-pi, pi], distance) of (K, 2) points about the climber.

    An angle in [0, alpha] lies in the sector; the others are folded to (-pi, pi]
    around the sector's middle, so a point just past either edge reads just
    below 0 or just above alpha.
    """
    rel = np.asarray(points, dtype=np.float64) - shs.climber
    u = np.asarray(shs.a0, dtype=np.float64) - shs.climber
    ccw = np.arctan2(rel[:, 1], rel[:, 0]) - np.arctan2(u[1], u[0])
    mid = 0.5 * shs.alpha
    cw = -ccw
    # Folded here, not by geometry.angles.wrap_angle: the two round an ulp apart, and
    # baseline-plus's published held-out figures rest on this order of additions.
    cw = mid + (cw - mid + np.pi) % (2 * np.pi) - np.pi
    return cw, np.hypot(rel[:, 0], rel[:, 1])


def plan_layers(
    shs: SHS, n: int, dc: float, da: float, margin: float, buffer: float, max_layers: int = 3
) -> SlotPlan:
    """The buffered, layered formation in a non-empty SHS: the fewest layers that fit (module docstring)."""
    _check_plan_args(shs, max_layers, dc + buffer, shs.radius - buffer)
    chosen = max_layers
    for layers in range(1, max_layers + 1):
        k = layer_sizes(n, layers)[0]
        if heuristic_distances(shs.alpha, k, dc + buffer, da + buffer, margin + buffer).max() <= shs.radius - buffer:
            chosen = layers
            break
    return plan_with_layers(shs, n, dc, da, margin, buffer, chosen)


def plan_views(
    shs: SHS, n: int, dc: float, da: float, margin: float, buffer: float, max_layers: int = 3,
    keep: int | None = None, keep_within: float = 0.0,
) -> SlotPlan:
    """The layered formation (1..max_layers layers) whose views triangulate the climber best.

    Every layer count that fits (all of them when none does) is planned and
    scored by `view_error`, the predicted triangulation error of cameras at
    its slots; the lowest wins. Cameras at different heights see the climber
    along rays that differ in elevation, which constrains the depth the
    planar fan of a narrow sector leaves loose, and smaller layers sit closer
    (fewer agents need less room between neighbours). `keep` (the layer
    count in use) is kept while its score is within `keep_within` (relative)
    of the best, so that the formation does not switch back and forth.
    """
    _check_plan_args(shs, max_layers, dc + buffer, shs.radius - buffer)
    plans = [plan_with_layers(shs, n, dc, da, margin, buffer, k) for k in range(1, max_layers + 1)]
    usable = [p for p in plans if p.feasible] or plans
    scores = {p.layers: view_error(np.c_[p.positions, p.altitudes], np.r_[shs.climber, 0.0]) for p in usable}
    best = min(usable, key=lambda p: scores[p.layers])
    if keep in scores and scores[keep] <= (1.0 + keep_within) * scores[best.layers]:
        return next(p for p in usable if p.layers == keep)
    return best


def view_error(cameras: np.ndarray, target: np.ndarray) -> float:
    """sqrt(trace(J^-1)) for J = sum_i (I - r_i r_i^T) / d_i^2: cameras (K, 3), target (3,).

    The Fisher information of a point seen by pinhole cameras with isotropic
    pixel noise, up to the factor (f / sigma)^2 (`evaluation.metrics.triangulation_error`
    is the same with the factor): each camera pins the two directions across
    its ray r_i to within d_i. Inf when the views leave a direction unobserved.
    """
    ray = np.asarray(target, dtype=np.float64) - np.asarray(cameras, dtype=np.float64)
    d2 = np.maximum((ray * ray).sum(axis=1), 1e-12)
    r = ray / np.sqrt(d2)[:, None]
    info = ((np.eye(3)[None] - r[:, :, None] * r[:, None, :]) / d2[:, None, None]).sum(axis=0)
    eig = np.linalg.eigvalsh(info)
    if eig[0] <= 1e-12 * eig[-1]:
        return float("inf")
    return float(np.sqrt((1.0 / eig).sum()))


def plan_with_layers(
    shs: SHS, n: int, dc: float, da: float, margin: float, buffer: float, layers: int
) -> SlotPlan:
    """The buffered formation on exactly `layers` altitude layers (`LAYER_LEVELS`, h = da + b), eqs. 6-16 per layer."""
    dc_b, da_b, margin_b = dc + buffer, da + buffer, margin + buffer
    room = shs.radius - buffer
    _check_plan_args(shs, layers, dc_b, room)
    angles, dist, alt = [], [], []
    for level, k in zip(LAYER_LEVELS[layers], layer_sizes(n, layers)):
        if k == 0:
            continue
        angles.append(np.arange(1, k + 1) * shs.alpha / (k + 1))  # eq. 8 within the layer
        dist.append(heuristic_distances(shs.alpha, k, dc_b, da_b, margin_b))
        alt.append(np.full(k, level * da_b))
    angles, dist, alt = np.concatenate(angles), np.concatenate(dist), np.concatenate(alt)
    feasible = bool(dist.max() <= room)
    spacing = da_b
    if not feasible:
        angles, dist, spacing = _column(shs.alpha, alt, room, dc_b, da_b)
    positions = shs.climber + dist[:, None] * sector_directions(shs, angles)
    return SlotPlan(positions, alt, angles, dist, layers, feasible, spacing)


def _check_plan_args(shs: SHS, layers: int, dc_b: float, room: float) -> None:
    if shs.empty or not shs.alpha > 0:
        raise ValueError("plan_layers needs a non-empty SHS")
    if layers not in (1, 2, 3):
        raise ValueError(f"the number of layers must be 1, 2 or 3, got {layers!r}")
    if not room > dc_b:
        raise ValueError(f"the SHS radius {shs.radius} leaves no room beyond dc + buffer = {dc_b}")


def _column(alpha: float, altitudes: np.ndarray, room: float, dc_b: float, da_b: float
            ) -> tuple[np.ndarray, np.ndarray, float]:
    """Waiting positions for a sector too narrow even for three layers: every agent on the bisector.

    The bisector is the ray farthest from both edges (the rock); within a layer
    the agents stand `step` apart along it from l - b inwards, so the gap holds
    in 3-D (radially within a layer, >= h vertically between layers) while
    dc + b is kept; only the edge margin is given up, the sector being narrower
    than it. `step` is da + b when the layer's column fits in [dc + b, l - b],
    else that span shared evenly. Returns (angles, distances, step).
    """
    rank = np.zeros(altitudes.size)
    for level in np.unique(altitudes):
        members = np.flatnonzero(altitudes == level)
        rank[members] = np.arange(members.size)
    deepest = rank.max()
    step = da_b if deepest == 0 else min(da_b, (room - dc_b) / deepest)
    return np.full(altitudes.size, 0.5 * alpha), room - rank * step, float(step)


def sector_intersection(now: SHS, ahead: SHS) -> SHS:
    """The part of `now`'s sector that `ahead`'s also covers, as a sector about now's climber.

    `ahead` is the SHS a short time ahead along the climber's path: a corner
    about to enter the sector cuts it there first, so formation slots planned
    in the intersection are already clear of the cut when it happens. Both
    sectors are read as angle intervals about now's climber (the apexes differ
    by the climber's short advance, small against the radius); of the arcs the
    two intervals share, the widest is kept. `now` itself when they share no
    arc wider than `MIN_SHARED_ARC` (sectors that only touch) or `ahead` is empty.
    """
    if ahead.empty or not ahead.alpha > 0:
        return now
    ahead_dir = np.asarray(ahead.a0, dtype=np.float64) - ahead.climber
    start = float(sector_polar(now, now.climber[None] + ahead_dir[None])[0][0])
    best_lo, best_hi = 0.0, 0.0
    for turn in (-2.0 * np.pi, 0.0, 2.0 * np.pi):
        lo, hi = max(0.0, start + turn), min(now.alpha, start + turn + ahead.alpha)
        if hi - lo > best_hi - best_lo:
            best_lo, best_hi = lo, hi
    if not best_hi - best_lo > MIN_SHARED_ARC:
        return now
    radius = min(now.radius, ahead.radius)
    edges = now.climber + radius * sector_directions(now, np.array([best_lo, best_hi]))
    return SHS(climber=now.climber, radius=radius, alpha=best_hi - best_lo, a0=edges[0], a_end=edges[1],
               v_r=now.v_r, v_l=now.v_l, empty=False)


def arc_goal(
    shs: SHS, position: np.ndarray, slot_angle: np.ndarray, slot_distance: np.ndarray,
    lookahead: float, min_distance: float,
) -> np.ndarray:
    """(K, 2) intermediate goals `lookahead` m along the polar arc from `position` to the slots.

    The angle moves by at most lookahead / radius and the radius by at most
    lookahead, the radius never below `min_distance`: the goal circles the
    climber through the sector instead of crossing the dc disc.
    """
    ang, rad = sector_polar(shs, position)
    rad_safe = np.maximum(rad, min_distance)
    dang = np.clip(slot_angle - ang, -lookahead / rad_safe, lookahead / rad_safe)
    new_rad = np.maximum(rad + np.clip(slot_distance - rad, -lookahead, lookahead), min_distance)
    return shs.climber + new_rad[:, None] * sector_directions(shs, ang + dang)


def sector_core(shs: SHS, points: np.ndarray, margin: float, min_distance: float, max_distance: float) -> np.ndarray:
    """(K, 2) points moved into the sector's core: radius in [min, max], >= `margin` from both edges.

    The angle is clipped to [asin(m/d), alpha - asin(m/d)] at the point's
    radius d (the bisector when the sector is narrower than that).
    """
    if len(points) == 0:
        return np.zeros((0, 2))
    ang, rad = sector_polar(shs, points)
    rad = np.clip(rad, min_distance, max_distance)
    edge = np.arcsin(np.minimum(1.0, margin / rad))
    lo, hi = edge, shs.alpha - edge
    ang = np.where(lo <= hi, np.clip(ang, lo, np.maximum(lo, hi)), 0.5 * shs.alpha)
    return shs.climber + rad[:, None] * sector_directions(shs, ang)
