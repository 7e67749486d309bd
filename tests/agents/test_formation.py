"""Tests of the formation planner (SPEC §4, eqs. 5-17)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from agents.formation import (
    Formation,
    constraint_values,
    formation_cost,
    formation_positions,
    heuristic_distances,
    lower_bounds,
    optimal_distances,
    plan_formation,
    priority_order,
)
from climb_env.geometry.shs import SHS

TOL = 1e-7


def make_shs(alpha: float, radius: float = 1e3, climber=(1.0, -2.0), phi0: float = 0.7) -> SHS:
    """A sector of angle alpha, clockwise from the ray at heading phi0."""
    c = np.asarray(climber, dtype=float)
    a0 = c + radius * np.array([np.cos(phi0), np.sin(phi0)])
    a_end = c + radius * np.array([np.cos(phi0 - alpha), np.sin(phi0 - alpha)])
    return SHS(climber=c, radius=radius, alpha=alpha, a0=a0, a_end=a_end, v_r=a0, v_l=a_end, empty=alpha <= 0)


def cw_angle(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Clockwise angle from u to each row of v, in [0, 2 pi)."""
    cross = u[0] * v[:, 1] - u[1] * v[:, 0]
    dot = v @ u
    return np.mod(np.arctan2(-cross, dot), 2 * np.pi)


def dist_to_segment(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Euclidean distance from each row of p to the segment [a, b]."""
    ab = b - a
    t = np.clip((p - a) @ ab / (ab @ ab), 0.0, 1.0)
    return np.linalg.norm(p - (a + t[:, None] * ab), axis=1)


def check_geometry(shs: SHS, d: np.ndarray, dc: float, da: float, margin: float) -> None:
    """Every constraint, checked on the actual positions (not via the law of cosines)."""
    pos, yaw = formation_positions(shs, d)
    c = shs.climber
    n = d.size
    rel = pos - c
    np.testing.assert_allclose(np.linalg.norm(rel, axis=1), d, rtol=1e-12)
    assert (d >= dc - TOL).all()
    ang = cw_angle(shs.a0 - c, rel)
    assert (ang > 0).all() and (ang < shs.alpha).all()
    np.testing.assert_allclose(ang, np.arange(1, n + 1) * shs.alpha / (n + 1), atol=1e-9)
    if n > 1:
        diff = pos[:, None, :] - pos[None, :, :]
        pair = np.linalg.norm(diff, axis=-1)[np.triu_indices(n, 1)]
        assert pair.min() >= da - 1e-6
    assert dist_to_segment(pos, c, shs.a0).min() >= margin - 1e-6
    assert dist_to_segment(pos, c, shs.a_end).min() >= margin - 1e-6
    to_c = -rel / np.linalg.norm(rel, axis=1)[:, None]
    np.testing.assert_allclose(np.column_stack([np.cos(yaw), np.sin(yaw)]), to_c, atol=1e-12)


# ------------------------------------------------------------------ priority list
def bit_reversal_priority(n: int) -> list[int]:
    """An independent characterisation: successive parity splits, evens first,
    order positions by the bits of (p - 1) read from the least significant, 1 first."""
    bits = max(1, int(n - 1).bit_length())
    key = [int(format(p - 1, f"0{bits}b")[::-1], 2) for p in range(1, n + 1)]
    return [p for _, p in sorted(zip(key, range(1, n + 1)), reverse=True)]


def test_priority_known_answers():
    assert priority_order(1) == [1]
    assert priority_order(2) == [2, 1]
    assert priority_order(3) == [2, 3, 1]
    assert priority_order(4) == [4, 2, 3, 1]
    assert priority_order(5) == [4, 2, 3, 5, 1]  # the paper's Fig. 5


@pytest.mark.parametrize("n", range(1, 70))
def test_priority_is_permutation_and_matches_bit_reversal(n):
    pr = priority_order(n)
    assert sorted(pr) == list(range(1, n + 1))
    assert pr == bit_reversal_priority(n)


# ------------------------------------------------------------------ worked example
def test_worked_example():
    h = heuristic_distances(np.pi, 5, 5.0, 3.0)
    o = optimal_distances(np.pi, 5, 5.0, 3.0)
    np.testing.assert_allclose(h, [5.988, 5, 5.988, 5, 5.988], atol=5e-4)
    np.testing.assert_allclose(o, [5, 5.988, 5, 5.988, 5], atol=5e-4)
    assert formation_cost(h) == pytest.approx(27.97, abs=5e-3)
    assert formation_cost(o) == pytest.approx(26.98, abs=5e-3)
    # 5.988 is the larger root of eq. 15 at a 30-degree gap from an agent at 5 m.
    root = 5 * np.cos(np.pi / 6) + np.sqrt(9 - 25 * np.sin(np.pi / 6) ** 2)
    assert h[0] == pytest.approx(root, rel=1e-12)


def test_heuristic_batched_matches_scalar():
    alphas = np.array([[0.5, 1.0, np.pi], [4.0, 5.5, 6.0]])
    batch = heuristic_distances(alphas, 6, 4.0, 2.5, margin=1.0)
    assert batch.shape == (2, 3, 6)
    for idx in np.ndindex(alphas.shape):
        np.testing.assert_array_equal(batch[idx], heuristic_distances(float(alphas[idx]), 6, 4.0, 2.5, margin=1.0))


# ------------------------------------------------------------------ properties
cases = st.tuples(
    st.floats(0.05, 2 * np.pi - 0.05),
    st.integers(1, 9),
    st.floats(0.5, 10.0),
    st.floats(0.5, 10.0),
    st.one_of(st.none(), st.floats(0.0, 5.0)),
)


@settings(max_examples=150, deadline=None)
@given(cases)
def test_heuristic_satisfies_constraints_and_is_tight(case):
    alpha, n, dc, da, margin = case
    m = 0.5 * da if margin is None else margin
    d = heuristic_distances(alpha, n, dc, da, margin)
    check_geometry(make_shs(alpha), d, dc, da, m)
    # Greedy minimality: each d_i is its lower bound, or it touches an agent placed before it.
    lb = lower_bounds(alpha, n, dc, m)
    order = [i - 1 for i in priority_order(n)]
    for k, i in enumerate(order):
        placed = np.array(order[:k], dtype=int)
        gap = np.abs(i - placed) * alpha / (n + 1)
        slack = d[i] ** 2 + d[placed] ** 2 - 2 * d[i] * d[placed] * np.cos(gap) - da**2
        assert np.isclose(d[i], lb[i], rtol=1e-12) or np.isclose(slack, 0, atol=1e-8 * da**2).any()


@settings(max_examples=40, deadline=None)
@given(cases)
def test_nlp_feasible_and_no_worse_than_heuristic(case):
    alpha, n, dc, da, margin = case
    m = 0.5 * da if margin is None else margin
    o = optimal_distances(alpha, n, dc, da, margin)
    check_geometry(make_shs(alpha), o, dc, da, m)
    assert constraint_values(alpha, o, dc, da, margin).min() >= -1e-8 * da**2  # eqs. 11-14 as written
    assert formation_cost(o) <= formation_cost(heuristic_distances(alpha, n, dc, da, margin)) + 1e-9


# ------------------------------------------------------------------ NLP vs brute force
def brute_force(alpha: float, n: int, dc: float, da: float, steps: int) -> tuple[float, float]:
    """The best J over a grid of the box [lb_i, U_i] (U_i from J <= J(heuristic)), and the cell size."""
    lb = lower_bounds(alpha, n, dc, 0.5 * da)
    upper = formation_cost(heuristic_distances(alpha, n, dc, da)) - lb.sum() + lb
    axes = [np.linspace(lo, hi, steps) for lo, hi in zip(lb, upper)]
    grid = np.meshgrid(*axes, indexing="ij")
    feasible = np.ones(grid[0].shape, dtype=bool)
    for i in range(n):
        for j in range(i + 1, n):
            cos_ij = np.cos((j - i) * alpha / (n + 1))
            # A round-off slack: the heuristic's corner of the box is feasible with equality.
            feasible &= grid[i] ** 2 + grid[j] ** 2 - 2 * grid[i] * grid[j] * cos_ij >= da**2 * (1 - 1e-12)
    cost = sum(grid)
    return float(cost[feasible].min()), float(max((hi - lo) / (steps - 1) for lo, hi in zip(lb, upper)))


@pytest.mark.parametrize(
    "alpha,n,dc,da",
    [(np.pi, 2, 5, 3), (0.6, 2, 2, 3), (4.5, 2, 1, 6), (1.2, 3, 5, 3), (np.pi, 3, 2, 4), (0.4, 3, 3, 2), (5.8, 3, 1, 5)],
)
def test_nlp_matches_brute_force(alpha, n, dc, da):
    steps = 1501 if n == 2 else 151
    j_grid, h = brute_force(alpha, n, dc, da, steps)
    j_nlp = formation_cost(optimal_distances(alpha, n, dc, da))
    assert j_nlp <= j_grid + 1e-9  # grid points are feasible, so the optimum is no worse
    assert j_grid <= j_nlp + n * h  # and the grid gets within a cell of it


# ------------------------------------------------------------------ plan_formation
def test_plan_formation_feasible_and_infeasible():
    shs = make_shs(np.pi, radius=20.0)
    f = plan_formation(shs, 5, 5.0, 3.0)
    assert isinstance(f, Formation) and f.feasible and f.reason == ""
    assert f.positions.shape == (5, 2) and f.yaws.shape == (5,)
    g = plan_formation(shs, 5, 5.0, 3.0, method="nlp")
    assert g.feasible and g.distances.sum() < f.distances.sum()
    small = plan_formation(make_shs(np.pi, radius=5.5), 5, 5.0, 3.0)
    assert not small.feasible and "smaller" in small.reason and small.positions.shape == (5, 2)


def test_plan_formation_empty_shs():
    c = np.zeros(2)
    empty = SHS(climber=c, radius=20.0, alpha=0.0, a0=c + [20, 0], a_end=c + [20, 0], v_r=c, v_l=c, empty=True)
    f = plan_formation(empty, 5, 5.0, 3.0)
    assert not f.feasible and "empty" in f.reason and f.positions.shape == (0, 2)


@pytest.mark.parametrize(
    "kwargs,name",
    [
        (dict(n=0), "n"),
        (dict(n=2.5), "n"),
        (dict(dc=0.0), "dc"),
        (dict(da=-1.0), "da"),
        (dict(da=np.nan), "da"),
        (dict(alpha=0.0), "alpha"),
        (dict(alpha=2 * np.pi), "alpha"),
        (dict(alpha=np.inf), "alpha"),
        (dict(margin=-0.1), "margin"),
    ],
)
@pytest.mark.parametrize("fn", [heuristic_distances, optimal_distances])
def test_bad_input_names_argument(fn, kwargs, name):
    args = dict(alpha=2.0, n=3, dc=5.0, da=3.0, margin=None) | kwargs
    with pytest.raises(ValueError, match=rf"^{name} "):
        fn(**args)


def test_bad_method_and_distances():
    shs = make_shs(2.0)
    with pytest.raises(ValueError, match="method"):
        plan_formation(shs, 3, 5.0, 3.0, method="qp")
    with pytest.raises(ValueError, match="distances"):
        formation_positions(shs, np.array([5.0, np.nan]))


@pytest.mark.parametrize("seed", range(6))
def test_nlp_no_worse_than_any_sampled_greedy_order_for_large_n(seed):
    # The NLP's branch and bound claims the cheapest greedy placement over all
    # n! orders; a plain random sample of orders (no pruning) must not beat it.
    from agents.formation import _greedy_kernel

    rng = np.random.default_rng(100 + seed)
    n = int(rng.integers(8, 10))
    alpha, dc, da = rng.uniform(0.2, 1.0), rng.uniform(1, 10), rng.uniform(0.5, 6)
    orders = np.argsort(rng.random((30_000, n)), axis=1)
    greedy = _greedy_kernel(np.full(len(orders), alpha), n, dc, da, 0.5 * da, orders).sum(axis=1)
    assert formation_cost(optimal_distances(alpha, n, dc, da)) <= greedy.min() * (1 + 1e-9)
