"""WallBank.set_wall's per-wall grid cache gives the slot arrays of a fresh binning."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.ndimage import distance_transform_cdt

from climb_env.spatial import WallBank, build_grid
from climb_env.wallgen import generate_wall

WALLS = [generate_wall(seed, length=60.0) for seed in (1, 2)]


def _expected_slot(bank: WallBank, wall) -> dict[str, np.ndarray]:
    """The slot contents from first principles: bin the segments, then the chessboard skip field."""
    cell = max(bank.cell, 1.001 * float(np.hypot(*np.diff(wall.points, axis=0).T).max()))
    grid = build_grid(wall.points, cell, bank.max_cells)
    nx, ny = grid.shape
    empty = (np.diff(grid.start) == 0).reshape(nx, ny)
    return {"origin": grid.origin, "cell": grid.cell, "shape": np.array(grid.shape), "start": grid.start,
            "items": grid.items, "skip": distance_transform_cdt(empty, metric="chessboard").reshape(-1)}


def _slot(bank: WallBank, s: int, like: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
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
        np.testing.assert_array_equal(bank.points[s, : len(wall)], wall.points)
    if cell > 1.0:
        assert bank.cells[0] > WALLS[0].grid.cell  # the wall's own grid could not be reused


def test_arrays_are_not_cached() -> None:
    bank = WallBank(1, len(WALLS[0]))
    for _ in range(3):
        bank.set_wall(0, np.array(WALLS[0].points))
    assert len(bank._grid_cache) == 0
