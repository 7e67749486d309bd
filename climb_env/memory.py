"""The per-array memory budget: how large one array a setting asks for may be on this machine.

Sizes that a setting or a file decides (an episode's per-step arrays from `episode_seconds`, a
wall's vertices from `wall.length` or from a wall CSV's extent) are checked against it before
anything is allocated, so that a typo (`episode_seconds: 1e9`, a wall point at 1e12) is one
error naming the key (or the file and line) and the memory it would need, not numpy's
MemoryError later, after a run folder was opened.

The budget is `ARRAY_BUDGET_SHARE` of the machine's physical memory (`os.sysconf`;
`FALLBACK_MEMORY_BYTES` where the platform does not say). It bounds ONE array: a run holds a
few arrays of the largest size at once (an evaluation's episode record keeps about twenty
per-step arrays of which the largest is checked), so the share is well below one. On the
project's 24 GiB machine it is 1.5 GiB: 8 evaluation environments recording 12-hour episodes of
5 UAVs (1 GiB each array), or 1,600 km of generated wall at e = 0.1 m, still fit.

Standard library only: every layer of `climb_env` may import it.
"""

from __future__ import annotations

import os

#: The share of physical memory one array may take.
ARRAY_BUDGET_SHARE = 1 / 16
#: The physical memory assumed where `os.sysconf` cannot tell it.
FALLBACK_MEMORY_BYTES = 8 * 2**30


def physical_memory_bytes() -> int:
    """This machine's physical memory (`FALLBACK_MEMORY_BYTES` if the platform does not say)."""
    try:
        pages, page_size = os.sysconf("SC_PHYS_PAGES"), os.sysconf("SC_PAGE_SIZE")
    except (AttributeError, ValueError, OSError):
        return FALLBACK_MEMORY_BYTES
    return pages * page_size if pages > 0 and page_size > 0 else FALLBACK_MEMORY_BYTES


def array_budget_bytes() -> int:
    """The most bytes one array may take: `ARRAY_BUDGET_SHARE` of the physical memory."""
    return int(physical_memory_bytes() * ARRAY_BUDGET_SHARE)


def format_bytes(n: float) -> str:
    """`n` bytes in the largest binary unit that keeps it >= 1 (`1.5 GiB`, `373 GiB`, `8.9 TiB`)."""
    for unit in ("B", "KiB", "MiB", "GiB", "TiB", "PiB"):
        if abs(n) < 1024 or unit == "PiB":
            return f"{n:.3g} {unit}"
        n /= 1024
    raise AssertionError("unreachable")


def over_budget(nbytes: float) -> str | None:
    """None if an array of `nbytes` fits the budget, else the clause saying how much it needs
    ("would need 373 GiB, more than the per-array budget of 1.5 GiB (1/16 of this machine's
    24 GiB)"), for the caller's message naming the key."""
    budget = array_budget_bytes()
    if nbytes <= budget:
        return None
    return (f"would need {format_bytes(nbytes)}, more than the per-array memory budget of "
            f"{format_bytes(budget)} (1/{round(1 / ARRAY_BUDGET_SHARE)} of this machine's "
            f"{format_bytes(physical_memory_bytes())}, climb_env.memory)")
