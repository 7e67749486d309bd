"""The batched SHS on a WallBank against `compute_shs`, one query at a time."""

from __future__ import annotations

import numpy as np
import pytest

from climb_env.geometry.shs import compute_shs
from climb_env.geometry.shs_batch import safe_hovering_spaces
from climb_env.geometry.wall_bank import WallBank
from climb_env.geometry.generator import generate_wall

WALLS = [generate_wall(seed, length=80.0, n_chimneys=2, n_overhangs=2) for seed in range(4)]


@pytest.mark.parametrize("cell", [1.0, 3.0])  # 3.0: the bank's grid differs from the walls' own
def test_batch_equals_one_at_a_time(cell: float) -> None:
    bank = WallBank(6, max(len(w) for w in WALLS), cell=cell)
    for s in range(6):
        bank.set_wall(s, WALLS[s % 4])
    rng = np.random.default_rng(0)
    slots = rng.integers(0, 6, 700)  # enough queries for the parallel path
    climbers = np.array([WALLS[s % 4].point_at(rng.uniform(0, WALLS[s % 4].length)) for s in slots])
    got = safe_hovering_spaces(bank, slots, climbers, 12.0)
    assert np.ptp(got.alpha) > 1.0  # narrow corners and open faces both asked
    for q in range(len(slots)):
        want = compute_shs(WALLS[slots[q] % 4], climbers[q], 12.0)
        assert got.empty[q] == want.empty
        np.testing.assert_allclose(got.alpha[q], want.alpha, rtol=0, atol=1e-12)
        for name in ("climber", "a0", "a_end", "v_r", "v_l"):
            np.testing.assert_allclose(getattr(got, name)[q], getattr(want, name), rtol=0, atol=1e-9, err_msg=name)


def test_bad_queries_are_named() -> None:
    bank = WallBank(2, len(WALLS[0]))
    bank.set_wall(0, WALLS[0])
    on_wall = WALLS[0].point_at(np.array([10.0, 20.0]))
    with pytest.raises(ValueError, match=r"slots\[1\] = 1 is an empty slot"):
        safe_hovering_spaces(bank, np.array([0, 1]), on_wall, 10.0)
    with pytest.raises(ValueError, match=r"climbers\[1\].*from the wall of slot 0"):
        safe_hovering_spaces(bank, np.array([0, 0]), on_wall + [[0.0, 0.0], [0.0, 3.0]], 10.0)
    with pytest.raises(ValueError, match="max_range"):
        safe_hovering_spaces(bank, np.array([0, 0]), on_wall, -1.0)
