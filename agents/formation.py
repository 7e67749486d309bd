"""The formation inside the safe hovering space, eqs. 5-17 (SPEC §4).

Agents 1..n sit on rays that split the SHS sector evenly (eq. 8), at distances
`d_i` from the climber chosen either by the paper's two-step heuristic (§IV,
Fig. 5-6; cheap, runs every control step) or by the nonlinear programme
(eqs. 10-14; branch and bound over the heuristic's placement orders, then
SLSQP).

Conventions (SPEC §1): angles in the sector are measured CLOCKWISE from
`a0 - c`, through the air; agent i's ray is at `alpha_i = i/(n+1) alpha`.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from numba import njit
from scipy.optimize import minimize

from climb_env.geometry.shs import SHS

#: Constraint slack accepted from the NLP solver, relative to da^2 (eq. 12) or d (eq. 11).
FEASIBILITY_TOL = 1e-9


# ------------------------------------------------------------------ checks
def _check_n(n: int) -> int:
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
        raise ValueError(f"n must be an integer >= 1, got {n!r}")
    return int(n)


def _check_positive(name: str, value: float) -> float:
    v = float(value)
    if not np.isfinite(v) or v <= 0:
        raise ValueError(f"{name} must be finite and > 0, got {value!r}")
    return v


def _check_alpha(alpha: float | np.ndarray) -> np.ndarray:
    a = np.asarray(alpha, dtype=np.float64)
    if not (np.isfinite(a) & (a > 0) & (a < 2 * np.pi)).all():
        raise ValueError(f"alpha must be finite and in (0, 2 pi), got {alpha!r}")
    return a


def _check_margin(margin: float | None, da: float) -> float:
    if margin is None:
        return 0.5 * da  # eq. 16: a margin of da/2 from each edge
    m = float(margin)
    if not np.isfinite(m) or m < 0:
        raise ValueError(f"margin must be finite and >= 0, got {margin!r}")
    return m


# ------------------------------------------------------------ priority list
def priority_order(n: int) -> list[int]:
    """The heuristic's priority list Pr (§IV step 1, Fig. 5), 1-based.

    Successive parity splits of the agents' positions, the even positions
    first: `priority_order(5) == [4, 2, 3, 5, 1]`.
    """
    n = _check_n(n)
    return [int(i) for i in _split(tuple(range(1, n + 1)))]


def _split(group: tuple[int, ...]) -> tuple[int, ...]:
    if len(group) <= 1:
        return group
    # group[1::2] holds the even (1-based) positions of this group.
    return _split(group[1::2]) + _split(group[0::2])


@lru_cache(maxsize=64)
def _tables(n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per-n constants: 0-based priority order, ray indices 1..n, |i - j| gaps."""
    order = np.array(priority_order(n), dtype=np.intp) - 1
    idx = np.arange(1, n + 1, dtype=np.float64)
    gap = np.abs(idx[:, None] - idx[None, :])
    for a in (order, idx, gap):
        a.setflags(write=False)
    return order, idx, gap


# ------------------------------------------------------------ distances
def lower_bounds(alpha: float | np.ndarray, n: int, dc: float, margin: float) -> np.ndarray:
    """Per-agent lower bound `max(dc, d^r_i, d^l_i)`: eqs. 11, 13-14 (as stated in SPEC §4).

    The distance from a_i to an edge half-line at angle theta is `d sin(theta)`
    below pi/2 and `d` at or above, so the edge margin needs
    `d >= margin / sin(min(theta, pi/2))`. Batched over alpha: shape (..., n).
    """
    a = np.asarray(alpha, dtype=np.float64)[..., None]
    _, idx, _ = _tables(n)
    theta_r = idx * a / (n + 1)  # angle from the a0 edge (eq. 8)
    theta_l = a - theta_r  # angle from the a_{n+1} edge
    half_pi = 0.5 * np.pi
    edge_r = margin / np.sin(np.minimum(theta_r, half_pi))
    edge_l = margin / np.sin(np.minimum(theta_l, half_pi))
    return np.maximum(np.maximum(edge_r, edge_l), dc)


@njit(cache=True)
def _greedy_kernel(alpha: np.ndarray, n: int, dc: float, da: float, margin: float, orders: np.ndarray) -> np.ndarray:
    """§IV step 2 for each row b: sector alpha[b], placement order orders[b] (0-based).

    Compiled: the placement is sequential by nature (each agent depends on those
    placed before it) and numpy's per-call overhead on n-element arrays missed
    the 50 us/call target (53 us at n = 5, 115 us at n = 9).
    """
    out = np.empty((alpha.size, n))
    da2 = da * da
    half_pi = 0.5 * np.pi
    for b in range(alpha.size):
        step = alpha[b] / (n + 1)  # eq. 8
        for i in range(n):
            theta_r = (i + 1) * step
            theta_l = alpha[b] - theta_r
            edge_r = margin / np.sin(min(theta_r, half_pi))
            edge_l = margin / np.sin(min(theta_l, half_pi))
            out[b, i] = max(dc, edge_r, edge_l)
        for k in range(1, n):
            i = orders[b, k]
            d = out[b, i]
            for q in range(k):
                j = orders[b, q]
                delta = abs(i - j) * step  # da_ij of eq. 15
                dj = out[b, j]
                s = np.sin(delta)
                disc = da2 - dj * dj * s * s
                # The larger root of eq. 15; a negative discriminant adds no constraint.
                if disc >= 0:
                    d = max(d, dj * np.cos(delta) + np.sqrt(disc))
            out[b, i] = d
    return out


def _greedy(alpha: np.ndarray, n: int, dc: float, da: float, margin: float, order: np.ndarray) -> np.ndarray:
    """The greedy placement in one order, batched over alpha: shape alpha.shape + (n,)."""
    flat = np.ascontiguousarray(alpha, dtype=np.float64).reshape(-1)
    orders = np.ascontiguousarray(np.broadcast_to(order, (flat.size, n)))
    return _greedy_kernel(flat, n, dc, da, margin, orders).reshape(alpha.shape + (n,))


def heuristic_distances(
    alpha: float | np.ndarray, n: int, dc: float, da: float, margin: float | None = None
) -> np.ndarray:
    """The paper's heuristic distances d_1..d_n (§IV, Fig. 5-6; eqs. 15-16).

    In the priority order of `priority_order(n)`, agent i takes
    `max(dc, d^r_i, d^l_i, max_j d^j_i)` over the agents j already placed,
    `d^j_i` the larger root of eq. 15. Satisfies eqs. 11-14 but not `d <= l`.

    Args:
        alpha: the sector angle alpha_{n+1} in (0, 2 pi); scalar or any shape.
        n: number of agents, >= 1.
        dc, da: agent-target and agent-agent safety distances, > 0.
        margin: distance kept from each sector edge, >= 0 (default da/2).

    Returns:
        d, shape `alpha.shape + (n,)`.
    """
    n = _check_n(n)
    dc = _check_positive("dc", dc)
    da = _check_positive("da", da)
    a = _check_alpha(alpha)
    m = _check_margin(margin, da)
    order, _, _ = _tables(n)
    return _greedy(a, n, dc, da, m, order)


def formation_cost(distances: np.ndarray) -> np.ndarray:
    """J = sum_i d_i (eq. 10), over the last axis."""
    return np.asarray(distances, dtype=np.float64).sum(axis=-1)


def constraint_values(alpha: float, distances: np.ndarray, dc: float, da: float, margin: float | None = None) -> np.ndarray:
    """All NLP constraints g >= 0 (eqs. 11-14), flattened: bounds first, then pairs i < j."""
    d = np.asarray(distances, dtype=np.float64)
    n = d.shape[-1]
    m = 0.5 * da if margin is None else float(margin)
    lb = lower_bounds(alpha, n, dc, m)
    iu, ju = np.triu_indices(n, k=1)
    _, _, gap = _tables(n)
    cos_ij = np.cos(gap[iu, ju] * alpha / (n + 1))
    pair = d[iu] ** 2 + d[ju] ** 2 - 2 * d[iu] * d[ju] * cos_ij - da * da
    return np.concatenate([d - lb, pair])


@njit(cache=True)
def _best_greedy_kernel(alpha: float, n: int, dc: float, da: float, margin: float) -> np.ndarray:
    """The cheapest greedy placement (§IV step 2) over ALL n! orders, by branch and bound.

    Placing an agent only raises the others' candidate distances, so the placed
    sum plus the unplaced agents' current candidates bounds every completion
    from below; branches that cannot beat the best so far are cut.
    """
    step = alpha / (n + 1)
    da2 = da * da
    half_pi = 0.5 * np.pi
    cos_g = np.empty(n)  # by gap |i - j|
    sin2_g = np.empty(n)
    for g in range(n):
        cos_g[g] = np.cos(g * step)
        sin2_g[g] = np.sin(g * step) ** 2
    cand = np.empty((n + 1, n))  # candidate distances at each depth
    for i in range(n):
        theta_r = (i + 1) * step
        cand[0, i] = max(dc, margin / np.sin(min(theta_r, half_pi)), margin / np.sin(min(alpha - theta_r, half_pi)))
    placed = np.zeros(n, dtype=np.bool_)
    order = np.empty(n, dtype=np.intp)
    nxt = np.zeros(n + 1, dtype=np.intp)
    partial = np.zeros(n + 1)
    best = np.inf
    best_d = cand[0].copy()
    depth = 0
    while depth >= 0:
        bound = partial[depth]
        for k in range(n):
            if not placed[k]:
                bound += cand[depth, k]
        i = nxt[depth]
        while i < n and placed[i]:
            i += 1
        if depth == n or i == n or bound >= best * (1 - 1e-13):
            if depth == n and bound < best:
                best = bound
                best_d[:] = cand[n]
            depth -= 1  # backtrack
            if depth >= 0:
                placed[order[depth]] = False
            continue
        nxt[depth] = i + 1
        di = cand[depth, i]
        for k in range(n):
            ck = cand[depth, k]
            if not placed[k] and k != i:
                g = abs(k - i)
                disc = da2 - di * di * sin2_g[g]
                if disc >= 0:  # the larger root of eq. 15
                    ck = max(ck, di * cos_g[g] + np.sqrt(disc))
            cand[depth + 1, k] = ck
        partial[depth + 1] = partial[depth] + di
        placed[i] = True
        order[depth] = i
        depth += 1
        nxt[depth] = 0
    return best_d


def _nlp_starts(alpha: float, n: int, dc: float, da: float, m: float) -> np.ndarray:
    """Feasible starts: the best greedy placement over all orders, and the heuristic's."""
    order, _, _ = _tables(n)
    a = np.array([alpha])
    return np.vstack([_best_greedy_kernel(alpha, n, dc, da, m), _greedy(a, n, dc, da, m, order)])


def optimal_distances(
    alpha: float, n: int, dc: float, da: float, margin: float | None = None
) -> np.ndarray:
    """The NLP of eqs. 10-14: minimise `J = sum d_i` under eqs. 11-14.

    Non-convex (eq. 12 is reverse-convex, and local optima abound: each
    placement order of the heuristic's greedy step ends at one). So the
    cheapest greedy placement over all n! orders is found by branch and bound,
    and SLSQP polishes it and the heuristic's; the best feasible point is
    returned. The greedy points are feasible, so the result always is.
    Arguments as `heuristic_distances`, with a scalar alpha. Returns d, shape (n,).
    """
    n = _check_n(n)
    dc = _check_positive("dc", dc)
    da = _check_positive("da", da)
    a = float(_check_alpha(alpha).reshape(()))  # the NLP is per sector, not batched
    m = _check_margin(margin, da)
    lb = lower_bounds(a, n, dc, m)
    iu, ju = np.triu_indices(n, k=1)
    _, _, gap = _tables(n)
    cos_ij = np.cos(gap[iu, ju] * a / (n + 1))
    da2 = da * da
    rows = np.arange(iu.size)

    def pair(d: np.ndarray) -> np.ndarray:
        return d[iu] ** 2 + d[ju] ** 2 - 2 * d[iu] * d[ju] * cos_ij - da2

    def pair_jac(d: np.ndarray) -> np.ndarray:
        jac = np.zeros((iu.size, n))
        jac[rows, iu] = 2 * (d[iu] - d[ju] * cos_ij)
        jac[rows, ju] = 2 * (d[ju] - d[iu] * cos_ij)
        return jac

    ones = np.ones(n)
    constraints = [{"type": "ineq", "fun": pair, "jac": pair_jac}] if n > 1 else []
    bounds = [(float(b), None) for b in lb]
    best = None
    for start in _nlp_starts(a, n, dc, da, m):
        candidates = [start]
        if n > 1:
            res = minimize(
                lambda d: float(d.sum()), start, jac=lambda d: ones, method="SLSQP",
                bounds=bounds, constraints=constraints, options={"ftol": 1e-12, "maxiter": 200},
            )
            candidates.append(np.maximum(res.x, lb))  # bounds exactly, not to solver slack
        for d in candidates:
            ok = n == 1 or pair(d).min() >= -FEASIBILITY_TOL * da2
            if ok and (best is None or d.sum() < best.sum()):
                best = d
    assert best is not None  # the greedy starts are feasible by construction
    return best


# ------------------------------------------------------------ positions
def formation_positions(shs: SHS, distances: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Agent positions (eqs. 6-8) and camera yaws (eq. 17).

    `a_i = c + d_i F_i (a0 - c)/|a0 - c|`, F_i the clockwise rotation by
    `alpha_i = i/(n+1) alpha`; `psi_i` = the heading of `c - a_i`.

    Returns:
        positions (n, 2) and yaws (n,) in (-pi, pi].
    """
    d = np.asarray(distances, dtype=np.float64)
    if d.ndim != 1 or d.size < 1 or not (np.isfinite(d) & (d > 0)).all():
        raise ValueError(f"distances must be a 1-D array of finite values > 0, got {distances!r}")
    a = float(_check_alpha(shs.alpha).reshape(()))
    c = np.asarray(shs.climber, dtype=np.float64)
    u = np.asarray(shs.a0, dtype=np.float64) - c
    norm = float(np.hypot(u[0], u[1]))
    if not norm > 0:
        raise ValueError("shs.a0 must differ from shs.climber")
    u = u / norm
    n = d.size
    ang = np.arange(1, n + 1) * a / (n + 1)
    cos_a, sin_a = np.cos(ang), np.sin(ang)
    # Eq. 7: F = [[cos, sin], [-sin, cos]] rotates clockwise.
    dirs = np.stack([u[0] * cos_a + u[1] * sin_a, -u[0] * sin_a + u[1] * cos_a], axis=-1)
    positions = c + d[:, None] * dirs
    yaws = np.arctan2(-dirs[:, 1], -dirs[:, 0])  # c - a_i points along -dir_i
    return positions, yaws


@dataclass(frozen=True)
class Formation:
    """A planned formation and whether it fits the SHS."""

    positions: np.ndarray  #: (n, 2) set points a_i; (0, 2) when the SHS is empty
    yaws: np.ndarray  #: (n,) camera yaws psi*_i (eq. 17)
    distances: np.ndarray  #: (n,) d_i
    feasible: bool  #: every d_i <= radius and the SHS is not empty
    reason: str  #: "" when feasible, else why not


def plan_formation(
    shs: SHS,
    n: int,
    dc: float,
    da: float,
    method: str = "heuristic",
    margin: float | None = None,
) -> Formation:
    """Plan the formation in an SHS (eqs. 6-17) with the heuristic or the NLP.

    An empty SHS, or one whose radius is below some d_i ("the SHS is smaller
    than the formation needs"), gives `feasible=False` with a reason, not an
    exception; the positions are still returned in the second case.
    """
    n = _check_n(n)
    if method not in ("heuristic", "nlp"):
        raise ValueError(f"method must be 'heuristic' or 'nlp', got {method!r}")
    if shs.empty or not shs.alpha > 0:
        empty = np.zeros((0,))
        return Formation(np.zeros((0, 2)), empty, empty, False, "empty SHS: no free sector around the climber")
    solve = heuristic_distances if method == "heuristic" else optimal_distances
    d = solve(shs.alpha, n, dc, da, margin)
    positions, yaws = formation_positions(shs, d)
    worst = int(np.argmax(d))
    if d[worst] > shs.radius:
        reason = (
            f"the SHS is smaller than the formation needs: d_{worst + 1} = {d[worst]:.3f} m "
            f"> radius {shs.radius:.3f} m"
        )
        return Formation(positions, yaws, d, False, reason)
    return Formation(positions, yaws, d, True, "")
