"""WallBank: its per-wall grid cache gives the arrays of a fresh binning; slots share the rows of
the same Wall and never see another slot's wall."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.ndimage import distance_transform_cdt

from climb_env.geometry.segment_grid import build_grid
from climb_env.geometry.queries import ray_cast, signed_distance
from climb_env.geometry.wall_bank import WallBank
from climb_env.geometry.generator import generate_wall

WALLS = [generate_wall(seed, length=60.0) for seed in (1, 2)]


def _expected_slot(bank: WallBank, wall) -> dict[str, np.ndarray]:
    """The slot contents from first principles: bin the segments, then the chessboard skip field."""
    cell = max(bank.cell, 1.001 * float(np.hypot(*np.diff(wall.points, axis=0).T).max()))
    grid = build_grid(wall.points, cell, bank.max_cells)
    nx, ny = grid.shape
    empty = (np.diff(grid.start) == 0).reshape(nx, ny)
    return {"origin": grid.origin, "cell": grid.cell, "shape": np.array(grid.shape), "start": grid.start,
            "items": grid.items, "skip": distance_transform_cdt(empty, metric="chessboard").reshape(-1)}


def _slot(bank: WallBank, slot: int, like: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    s = bank.slot_row[slot]
    return {"origin": bank.origin[s], "cell": bank.cells[s], "shape": bank.shape[s],
            "start": bank.start[s, : len(like["start"])], "items": bank.items[s, : len(like["items"])],
            "skip": bank.skip[s, : len(like["skip"])]}


@pytest.mark.parametrize("cell", [1.0, 2.5])  # 2.5: coarser cells than the wall's own grid
def test_cached_set_wall_equals_a_fresh_binning(cell: float) -> None:
    capacity = max(len(w) for w in WALLS)
    bank = WallBank(3, capacity, cell=cell)
    # Slot 0 gets wall 0, then wall 1 over it, then wall 0 again (a cache hit over stale data).
    for wall in (WALLS[0], WALLS[1], WALLS[0]):
        bank.set_wall(0, wall)
    bank.set_wall(2, WALLS[1])
    for s, wall in ((0, WALLS[0]), (2, WALLS[1])):
        expected = _expected_slot(bank, wall)
        got = _slot(bank, s, expected)
        for name in expected:
            np.testing.assert_array_equal(got[name], expected[name], err_msg=name)
        np.testing.assert_array_equal(bank.points[bank.slot_row[s], : len(wall)], wall.points)
    if cell > 1.0:
        assert bank.cells[bank.slot_row[0]] > WALLS[0].grid.cell  # the wall's own grid could not be reused


def test_arrays_are_not_cached() -> None:
    bank = WallBank(1, len(WALLS[0]))
    for _ in range(3):
        bank.set_wall(0, np.array(WALLS[0].points))
    assert len(bank._grid_cache) == 0


POOL = [generate_wall(seed, length=60.0) for seed in range(5)]


@settings(max_examples=60, deadline=None)
@given(st.lists(st.tuples(st.integers(0, 3), st.integers(0, len(POOL))), min_size=1, max_size=40))
def test_slots_share_rows_and_never_see_another_slots_wall(ops: list[tuple[int, int]]) -> None:
    # Index len(POOL) stands for a plain array (a new Wall each call: never shared).
    bank = WallBank(4, max(len(w) for w in POOL))
    held: dict[int, object] = {}
    for slot, k in ops:
        wall = POOL[k] if k < len(POOL) else np.array(POOL[0].points)
        bank.set_wall(slot, wall)
        held[slot] = wall
        for s, w in held.items():
            pts = w.points if hasattr(w, "points") else w
            row = bank.slot_row[s]
            assert bank.n_points[row] == len(pts)
            np.testing.assert_array_equal(bank.points[row, : len(pts)], pts)
        shared = [s for s, w in held.items() if not isinstance(w, np.ndarray)]
        rows = {bank.slot_row[s] for s in shared}
        assert len(rows) == len({id(held[s]) for s in shared})  # one row per distinct Wall
        arrays = [bank.slot_row[s] for s, w in held.items() if isinstance(w, np.ndarray)]
        assert not set(arrays) & rows and len(set(arrays)) == len(arrays)


def test_queries_through_shared_rows_equal_private_copies() -> None:
    shared, private = WallBank(6, max(len(w) for w in POOL)), WallBank(6, max(len(w) for w in POOL))
    for s in range(6):
        shared.set_wall(s, POOL[s % 2])
        private.set_wall(s, np.array(POOL[s % 2].points))
    assert len(set(shared.slot_row)) == 2 and len(set(private.slot_row)) == 6
    rng = np.random.default_rng(0)
    slots = rng.integers(0, 6, 500)
    origins = rng.uniform([0, -10], [60, 10], (500, 2))
    dirs = rng.normal(size=(500, 2))
    np.testing.assert_array_equal(ray_cast(shared, slots, origins, dirs, 20.0), ray_cast(private, slots, origins, dirs, 20.0))
    np.testing.assert_array_equal(signed_distance(shared, slots, origins, 20.0),
                                  signed_distance(private, slots, origins, 20.0))
