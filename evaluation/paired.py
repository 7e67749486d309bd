"""The paired comparison of several policies run on the same seeds (`climb-eval --policy A --policy B`).

Episode k of every policy runs with the same seed, so the same wall, climber path and starts;
policy B is compared with the first policy A episode by episode. For each metric:

- difference: the mean over the episodes of (B's value - A's value), the paired difference
  (episodes where either value is None are dropped from that metric's pairs);
- low, high: its 95 % bootstrap interval over episodes: `scipy.stats.bootstrap` with paired
  resampling (the same episodes drawn for A and B), the bias-corrected and accelerated (BCa)
  interval, `BOOTSTRAP_RESAMPLES` resamples from a generator seeded with `BOOTSTRAP_SEED`, so a
  run's metrics.json is reproducible. When every pair differs by the same amount the interval
  is that one value (the bootstrap distribution has no spread); None with fewer than 2 pairs,
  or where BCa cannot be formed (scipy's DegenerateDataWarning);
- verdict: "better" or "worse" when the interval excludes 0, following the metric's direction
  (`evaluation.metrics.BETTER`), "no difference" when it holds 0; "higher" or "lower" for a
  metric with no better direction (mean_distance); None without an interval;
- n: the number of pairs.
"""

from __future__ import annotations

import warnings
from collections.abc import Sequence

import numpy as np
from scipy import stats

from evaluation.metrics import BETTER, HIGHER, METRIC_KEYS

CONFIDENCE = 0.95
BOOTSTRAP_RESAMPLES = 9999
BOOTSTRAP_SEED = 0
BOOTSTRAP_METHOD = "BCa"
BETTER_VERDICT, WORSE_VERDICT, NO_DIFFERENCE = "better", "worse", "no difference"


def _mean_difference(reference: np.ndarray, other: np.ndarray, axis: int = -1) -> np.ndarray:
    return np.mean(other - reference, axis=axis)


def paired_interval(reference: np.ndarray, other: np.ndarray, confidence: float = CONFIDENCE,
                    seed: int = BOOTSTRAP_SEED) -> tuple[float, float] | None:
    """The bootstrap interval of mean(other - reference) over paired values, or None (module docstring)."""
    reference, other = np.asarray(reference, dtype=np.float64), np.asarray(other, dtype=np.float64)
    if reference.shape != other.shape or reference.ndim != 1:
        raise ValueError(f"paired values must be two 1-D arrays of one length, got {reference.shape}, {other.shape}")
    if reference.size < 2:
        return None
    d = other - reference
    if np.ptp(d) == 0.0:
        return float(d[0]), float(d[0])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", stats.DegenerateDataWarning)  # a NaN bound: None below
        res = stats.bootstrap((reference, other), _mean_difference, paired=True, vectorized=True,
                              confidence_level=confidence, n_resamples=BOOTSTRAP_RESAMPLES,
                              method=BOOTSTRAP_METHOD, rng=np.random.default_rng(seed))
    low, high = float(res.confidence_interval.low), float(res.confidence_interval.high)
    return (low, high) if np.isfinite(low) and np.isfinite(high) else None


def verdict(low: float | None, high: float | None, better: str | None) -> str | None:
    """better / worse / no difference for the interval [low, high] of (other - reference) (module docstring)."""
    if low is None or high is None:
        return None
    if low <= 0.0 <= high:
        return NO_DIFFERENCE
    went_up = low > 0.0
    if better is None:
        return "higher" if went_up else "lower"
    return BETTER_VERDICT if went_up == (better == HIGHER) else WORSE_VERDICT


def compare_metric(reference: Sequence[float | None], other: Sequence[float | None], better: str | None) -> dict:
    """One metric's paired comparison over episodes (the values of episode k at index k)."""
    if len(reference) != len(other):
        raise ValueError(f"paired values of {len(reference)} and {len(other)} episodes")
    pairs = [(a, b) for a, b in zip(reference, other) if a is not None and b is not None]
    if not pairs:
        return {"difference": None, "low": None, "high": None, "verdict": None, "n": 0}
    a, b = np.array(pairs, dtype=np.float64).T
    interval = paired_interval(a, b)
    low, high = interval if interval is not None else (None, None)
    return {"difference": float(np.mean(b - a)), "low": low, "high": high, "verdict": verdict(low, high, better),
            "n": len(pairs)}


def paired_section(labels: Sequence[str], episodes: Sequence[dict]) -> dict:
    """metrics.json's `paired`: every policy after the first against the first, on the episodes
    (entries with "policy", "episode" and "metrics") that both finished ("pairs", per policy)."""
    by_policy: dict[str, dict[int, dict]] = {label: {} for label in labels}
    for e in episodes:
        by_policy[e["policy"]][e["episode"]] = e["metrics"]
    reference = by_policy[labels[0]]
    comparisons, pairs = {}, {}
    for label in labels[1:]:
        common = sorted(set(reference) & set(by_policy[label]))
        pairs[label] = len(common)
        comparisons[label] = {
            key: compare_metric([reference[k][key] for k in common], [by_policy[label][k][key] for k in common],
                                BETTER[key])
            for key in METRIC_KEYS
        }
    return {
        "reference": labels[0], "difference": "other - reference, mean over paired episodes",
        "interval": f"{CONFIDENCE:.0%} bootstrap over episodes, paired resampling, {BOOTSTRAP_METHOD}, "
                    f"{BOOTSTRAP_RESAMPLES} resamples, seed {BOOTSTRAP_SEED} (scipy.stats.bootstrap)",
        "better": dict(BETTER), "pairs": pairs, "comparisons": comparisons,
    }
