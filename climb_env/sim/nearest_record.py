"""The nearest-rock record: each UAV's nearest rock and range readings as the last step measured them.

`kernels.post_step` refreshes it (the clearance's nearest-segment search and the observation's
range rays, noted as they are computed); the next step's safety filter reuses a row for a UAV still
at the very point it was made for (compared bit for bit), and searches again otherwise. A row says
nothing of the wall, so `NearestRecord.for_bank` forgets the rows of every environment whose wall
changed since (a new bank, or `WallBank.set_wall` on its slot): this class is the record's one
owner (it creates, invalidates and hands it to the kernels that refresh and read it).
"""

from __future__ import annotations

import numba as nb
import numpy as np

from climb_env.geometry.wall_bank import WallBank

#: Columns: the UAV's x, y, the answer there of `bank_queries.bank_nearest` (segment, t, squared
#: distance, the side of the wall it is on, the nearest point), then from NR_RAYS on the first hit of
#: each of its range sensors' rays (capped at sensors.ray_range).
(NR_X, NR_Y, NR_SEGMENT, NR_T, NR_D2, NR_SIDE, NR_QX, NR_QY, NR_RAYS) = range(9)


def noted_width(n_rays: int) -> int:
    """Columns of the record for UAVs with `n_rays` range sensors."""
    return NR_RAYS + n_rays


def empty_record(rows: int, n_rays: int) -> np.ndarray:
    """A record (rows, noted_width(n_rays)) with nothing noted: NaN positions match no UAV."""
    return np.full((rows, noted_width(n_rays)), np.nan)


@nb.njit(cache=True, inline="always")
def note_nearest(noted, k, x, y, j, t, d2, side, qx, qy):
    """Row k of the record: UAV k at (x, y) has its nearest rock at segment j, parameter t."""
    noted[k, NR_X] = x
    noted[k, NR_Y] = y
    noted[k, NR_SEGMENT] = j
    noted[k, NR_T] = t
    noted[k, NR_D2] = d2
    noted[k, NR_SIDE] = side
    noted[k, NR_QX] = qx
    noted[k, NR_QY] = qy


@nb.njit(cache=True, inline="always")
def noted_here(noted, k, x, y):
    """Row k was made for a UAV at exactly (x, y)."""
    return noted[k, NR_X] == x and noted[k, NR_Y] == y


class NearestRecord:
    """The record of B*N UAVs with `n_rays` range sensors, and the bank and slot versions it was
    made against."""

    def __init__(self, rows: int, n_rays: int) -> None:
        self.array = empty_record(rows, n_rays)  #: (rows, noted_width(n_rays)) float64, columns NR_*
        self._bank: WallBank | None = None
        self._versions: np.ndarray | None = None

    def for_bank(self, bank: WallBank, n_agents: int) -> np.ndarray:
        """The record, with the rows of every environment whose wall changed since the last call
        (a new bank, or `set_wall` on its slot) forgotten: the array the step refreshes."""
        if self._bank is not bank:
            self.array[:] = np.nan
            self._bank = bank
        else:
            for b in np.flatnonzero(bank.slot_version != self._versions):
                self.array[b * n_agents:(b + 1) * n_agents] = np.nan
        if self._versions is None or self._versions.shape != bank.slot_version.shape:
            self._versions = bank.slot_version.copy()
        else:
            self._versions[:] = bank.slot_version
        return self.array

    def forget(self) -> None:
        """Forget every row (the next filter searches afresh)."""
        self.array[:] = np.nan
