"""`WallBank`: the walls of B environments in fixed-capacity rows, for the batched queries of
`climb_env.geometry.queries` (ray casts, sight lines, clearance; SPEC §1-3 geometry).

Environments that reset onto the same wall (a training pool of walls, repeated seeds) share
one row: the bank holds each distinct wall once, and a slot (an environment) points to its
row. Besides saving the copy at reset, this keeps the working set of the step's queries small:
at B = 1,024 environments on a pool of 64 walls the rows fit in the CPU's cache, where 1,024
private copies (~64 MB) did not, and the queries spent a third of their time waiting on memory.
"""

from __future__ import annotations

from collections import OrderedDict
from typing import NamedTuple

import numpy as np
from scipy.ndimage import distance_transform_cdt

from climb_env.geometry.records import check_record
from climb_env.geometry.segment_grid import DEFAULT_CELL, SegmentGrid, build_grid, grid_shape_for
from climb_env.geometry.wall import Wall, as_wall

class BankArrays(NamedTuple):
    """A `WallBank`'s arrays as the kernels read them: each row's block of a flat array starts at
    row * its stride, so a query indexes by offsets rather than slicing a row out (a view, which
    numba reference-counts)."""

    points: np.ndarray  #: (rows * point_stride, 2) the walls' vertices
    n_points: np.ndarray  #: (rows,) int64 vertices in each row
    origin: np.ndarray  #: (rows, 2) each row's grid origin
    cells: np.ndarray  #: (rows,) each row's grid cell edge, m
    shape: np.ndarray  #: (rows, 2) int64 each row's grid cells along x, y
    start: np.ndarray  #: (rows * start_stride,) int32 each cell's first entry in `items` (CSR)
    items: np.ndarray  #: (rows * item_stride,) int32 the segment ids listed per cell
    skip: np.ndarray  #: (rows * skip_stride,) int32 chessboard distance to the nearest listed cell
    point_stride: int
    start_stride: int
    item_stride: int
    skip_stride: int
    slot_row: np.ndarray  #: (slots,) int64 the row each slot (environment) reads

    SPEC = {"points": (np.float64, 2), "n_points": (np.int64, 1), "origin": (np.float64, 2),
            "cells": (np.float64, 1), "shape": (np.int64, 2), "start": (np.int32, 1), "items": (np.int32, 1),
            "skip": (np.int32, 1), "point_stride": int, "start_stride": int, "item_stride": int, "skip_stride": int,
            "slot_row": (np.int64, 1)}
    ROWS = {"slot_row": "slots"}

    def check(self, name: str = "bank", slots: int | None = None) -> None:
        """ValueError naming the field of a record of the wrong kind (`records.check_record`)."""
        check_record(self, name, **({} if slots is None else {"slots": slots}))


#: Walls whose grids a WallBank keeps (by identity) for repeated set_wall calls.
GRID_CACHE_SIZE = 256


class WallBank:
    """B walls for B slots, one uniform grid per stored wall; slots holding the same `Wall`
    object share its row.

    Args:
        n_slots: B.
        max_points: capacity of each row, in wall vertices.
        cell: grid cell edge (m); a wall too large for `max_cells` gets coarser cells.
        max_cells: grid cells per row (default: 4 per vertex of capacity).

    `set_wall(slot, wall)` changes one slot only (an environment resets alone). Rows are
    indexed by `slot_row[slot]`; a row no slot points to is free, and keeps its wall until
    reused, so a slot coming back to it costs no copy.
    """

    def __init__(self, n_slots: int, max_points: int, cell: float = DEFAULT_CELL, max_cells: int | None = None) -> None:
        if int(n_slots) < 1:
            raise ValueError(f"n_slots must be >= 1, got {n_slots}")
        if int(max_points) < 2:
            raise ValueError(f"max_points must be >= 2, got {max_points}")
        if not (np.isfinite(cell) and cell > 0):
            raise ValueError(f"cell must be finite and > 0, got {cell}")
        self.n_slots = int(n_slots)
        self.max_points = int(max_points)
        self.cell = float(cell)
        self.max_cells = int(max_cells) if max_cells is not None else 4 * self.max_points
        # A segment's bounding box spans at most 4 cells when cells exceed segments.
        self.max_items = 4 * self.max_points
        rows = self.n_slots  # B slots never point to more than B distinct walls
        self.points = np.zeros((rows, self.max_points, 2))
        self.n_points = np.zeros(rows, np.int64)
        self.origin = np.zeros((rows, 2))
        self.cells = np.ones(rows)
        self.shape = np.ones((rows, 2), np.int64)
        # int32 ids: the grids are read every step, so halve their bytes.
        self.start = np.zeros((rows, self.max_cells + 1), np.int32)
        self.items = np.zeros((rows, self.max_items), np.int32)
        self.skip = np.zeros((rows, self.max_cells), np.int32)
        self.slot_row = np.full(self.n_slots, -1, np.int64)  #: -1: an empty slot
        #: Bumped each time a slot's wall changes: a record made against the slot's old wall
        #: (ClimbCore's nearest-rock record) knows it is stale.
        self.slot_version = np.zeros(self.n_slots, np.int64)
        self._row_wall: list[Wall | None] = [None] * rows
        self._row_of: dict[int, int] = {}  # id(wall) -> its row
        self._row_users = np.zeros(rows, np.int64)
        self._free_rows: OrderedDict[int, None] = OrderedDict.fromkeys(range(rows))  # oldest first
        self._grid_cache: OrderedDict[int, tuple] = OrderedDict()

    def set_wall(self, slot: int, wall: "Wall | np.ndarray") -> None:
        """Put `wall` (a Wall or (m, 2) array) in `slot`, leaving every other slot untouched.

        A `Wall` (immutable) already stored is shared, not copied; one seen recently is not
        re-binned: its grid and skip field come from a small cache.
        """

        if not 0 <= int(slot) < self.n_slots:
            raise ValueError(f"slot must be in [0, {self.n_slots}), got {slot}")
        w = as_wall(wall)
        if len(w.points) > self.max_points:
            raise ValueError(f"wall has {len(w.points)} points, more than the bank's max_points={self.max_points}")
        s, old = int(slot), int(self.slot_row[int(slot)])
        # A stored wall is referenced by its row, so its id cannot be reused while it is there.
        row = self._row_of.get(id(w), -1) if isinstance(wall, Wall) else -1
        if row >= 0 and row == old:
            return
        if old >= 0:  # detach the slot first: its row may be the one to reuse
            self._row_users[old] -= 1
            if self._row_users[old] == 0:
                self._free_rows[old] = None
        if row < 0:
            # The longest-free row: recently freed ones keep their walls for a slot coming back.
            row, _ = self._free_rows.popitem(last=False)
            self._write_row(row, w, self._grid_entry(w, cache=isinstance(wall, Wall)))
        elif self._row_users[row] == 0:
            del self._free_rows[row]
        self._row_users[row] += 1
        self.slot_row[s] = row
        self.slot_version[s] += 1

    def _write_row(self, row: int, wall: "Wall", entry: tuple) -> None:
        _, grid, skip = entry
        pts = wall.points
        self.points[row, : len(pts)] = pts
        self.n_points[row] = len(pts)
        self.origin[row] = grid.origin
        self.cells[row] = grid.cell
        self.shape[row] = grid.shape
        self.start[row, : len(grid.start)] = grid.start
        self.items[row, : len(grid.items)] = grid.items
        self.skip[row, : len(skip)] = skip
        previous = self._row_wall[row]
        if previous is not None and self._row_of.get(id(previous)) == row:
            del self._row_of[id(previous)]
        self._row_wall[row] = wall
        self._row_of[id(wall)] = row

    def _grid_entry(self, wall: "Wall", cache: bool) -> tuple:
        entry = self._grid_cache.get(id(wall))
        if entry is not None and entry[0] is wall:
            self._grid_cache.move_to_end(id(wall))
            return entry
        entry = (wall, *self._slot_grid(wall))
        if cache:  # an array's Wall is new every call: nothing to reuse
            self._grid_cache[id(wall)] = entry
            if len(self._grid_cache) > GRID_CACHE_SIZE:
                self._grid_cache.popitem(last=False)
        return entry

    def _slot_grid(self, wall: "Wall") -> tuple[SegmentGrid, np.ndarray]:
        """The wall's grid at this bank's cell and cell budget (the wall's own when they agree) and
        its chessboard skip field."""
        pts = wall.points
        cell = max(self.cell, 1.001 * wall.max_segment_length)
        origin, cell, nx, ny = grid_shape_for(pts, cell, self.max_cells)
        own = wall.grid
        # Same cell and shape: the binning (a function of the points and the grid) is the same.
        same = own.cell == cell and own.shape == (nx, ny) and np.array_equal(own.origin, origin)
        grid = own if same else build_grid(pts, cell, self.max_cells)
        if len(grid.items) > self.max_items:
            raise ValueError(f"wall needs {len(grid.items)} grid entries, more than {self.max_items}")
        empty = (np.diff(grid.start) == 0).reshape(nx, ny)
        skip = distance_transform_cdt(empty, metric="chessboard").reshape(-1) if (~empty).any() else np.zeros(nx * ny)
        return grid, skip.astype(np.int32)

    def arrays(self) -> BankArrays:
        """The bank as one named record for the kernels (flat views of its arrays, no copy)."""
        return BankArrays(self.points.reshape(-1, 2), self.n_points, self.origin, self.cells, self.shape,
                          self.start.reshape(-1), self.items.reshape(-1), self.skip.reshape(-1),
                          self.max_points, self.max_cells + 1, self.max_items, self.max_cells, self.slot_row)
