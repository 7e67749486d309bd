"""The safe hovering spaces of many environments at once (eqs. 1-4, SPEC §3), on a `WallBank`.

The sweep of `shs.compute_shs`, run for every query in parallel on the bank's rows: what a
batched core needs at every step when the SHS is part of the observation
(`observation.include_shs`), without a Python loop over environments.
"""

from __future__ import annotations

from dataclasses import dataclass

import numba as nb
import numpy as np

from climb_env.geometry.queries import check_queries, check_range
from climb_env.geometry.shs import (
    OUT_A0, OUT_AE, OUT_ALPHA, OUT_C, OUT_LEN, OUT_STATUS, OUT_VL, OUT_VR, STATUS_OFF_WALL, shs_kernel,
)
from climb_env.geometry.wall_bank import WallBank

#: Below this many sweeps one thread does them all (a sweep costs about as much as 16 ray
#: casts, so this matches queries.PARALLEL_MIN_QUERIES).
PARALLEL_MIN_SWEEPS = 32


@dataclass(frozen=True)
class SHSBatch:
    """Q safe hovering spaces, field by field as `shs.SHS` (arrays with a leading query axis)."""

    climber: np.ndarray  #: (Q, 2) the climbers, snapped onto their walls
    radius: float  #: l
    alpha: np.ndarray  #: (Q,) the sectors' angles, 0 where empty
    a0: np.ndarray  #: (Q, 2)
    a_end: np.ndarray  #: (Q, 2)
    v_r: np.ndarray  #: (Q, 2)
    v_l: np.ndarray  #: (Q, 2)
    empty: np.ndarray  #: (Q,) bool


@nb.njit(cache=True, parallel=True)
def _batch_kernel(points, n_points, origin, cells, shape, start, items, skip, np_, nc_, ni_, nk_, slot_row, slots,
                  climbers, radius, n_chunks, out):
    Q = slots.shape[0]
    for chunk in nb.prange(n_chunks):
        # The sweep's scratch, once per chunk of queries (the stamps are left zeroed by each sweep).
        stamp = np.zeros(np_, np.int8)
        near = np.empty(np_, np.int64)
        buf = np.empty((6, 2 * np_ + 4))
        for q in range(chunk * Q // n_chunks, (chunk + 1) * Q // n_chunks):
            r = slot_row[slots[q]]
            shs_kernel(points[r * np_: r * np_ + n_points[r]], origin[r], cells[r], shape[r, 0], shape[r, 1],
                        start[r * nc_: (r + 1) * nc_], items[r * ni_: (r + 1) * ni_], stamp, near, buf,
                        climbers[q, 0], climbers[q, 1], radius, out[q])


def safe_hovering_spaces(bank: WallBank, slots: np.ndarray, climbers: np.ndarray, radius: float) -> SHSBatch:
    """The SHS of radius `radius` around each climber (Q, 2) on the wall of its slot (Q,):
    `compute_shs` for every query, in parallel.

    Raises:
        ValueError: naming the argument and the query (a slot out of range or empty, a climber
            not finite or off its wall, a bad radius).
    """
    s, (c,) = check_queries(bank, slots, climbers=climbers)
    r = check_range(radius)
    out = np.empty((s.size, OUT_LEN))
    n_chunks = min(s.size, 4 * nb.get_num_threads()) if s.size >= PARALLEL_MIN_SWEEPS else 1
    _batch_kernel(*bank.arrays(), s, c, r, n_chunks, out)
    off = np.flatnonzero(out[:, OUT_STATUS] == STATUS_OFF_WALL)
    if off.size:
        q = int(off[0])
        raise ValueError(f"climbers[{q}] = {c[q].tolist()} is {out[q, OUT_ALPHA]:.3g} m from the wall of slot {s[q]}: "
                         f"not on it")
    alpha = out[:, OUT_ALPHA]
    empty = ~(alpha > 0)
    return SHSBatch(climber=out[:, OUT_C], radius=r, alpha=np.where(empty, 0.0, alpha), a0=out[:, OUT_A0],
                    a_end=out[:, OUT_AE], v_r=out[:, OUT_VR], v_l=out[:, OUT_VL], empty=empty)
