"""The paired comparison of several policies run on the same seeds (`climb-eval --policy A --policy B`).

Episode k of every policy runs with the same seed, so the same wall, climber path and starts;
policy B is compared with the first policy A episode by episode. For each metric:

- difference: the mean over the episodes of (B's value - A's value), the paired difference
  (episodes where either value is None are dropped from that metric's pairs);
- low, high: its 95 % bootstrap interval over episodes: pairs resampled with replacement (the
  same episodes drawn for A and B, so the statistic is the mean of resampled differences), the
  bias-corrected and accelerated (BCa) interval (Efron and Tibshirani, An Introduction to the
  Bootstrap, eqs. 14.9-14.15; the jackknife acceleration of a mean in closed form,
  a = sum (d_i - m)^3 / (6 (sum (d_i - m)^2)^(3/2))), from `BOOTSTRAP_RESAMPLES` resamples of a
  generator seeded with `BOOTSTRAP_SEED`, so a run's metrics.json is reproducible. It is the
  interval `scipy.stats.bootstrap(..., paired=True, method="BCa")` computes (the tests compare
  them), written in numpy so that one draw of resamples serves every metric with the same pairs:
  metrics.json is rewritten after every episode. When every pair differs by the same amount the
  interval is that one value (the bootstrap distribution has no spread); None with fewer than
  2 pairs, or where BCa cannot be formed;
- verdict: "better" or "worse" when the interval excludes 0, following the metric's direction
  (`evaluation.metrics.BETTER`), "no difference" when it holds 0; "higher" or "lower" for a
  metric with no better direction (mean_distance); None without an interval;
- n: the number of pairs.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from scipy.special import ndtr, ndtri

from evaluation.metrics import BETTER, HIGHER, METRIC_KEYS

CONFIDENCE = 0.95
BOOTSTRAP_RESAMPLES = 9999
BOOTSTRAP_SEED = 0
BETTER_VERDICT, WORSE_VERDICT, NO_DIFFERENCE = "better", "worse", "no difference"


def _resample_counts(n: int, resamples: int, seed: int) -> np.ndarray:
    """(resamples, n): how often each of n pairs is drawn in each resample (n draws with replacement)."""
    draws = np.random.default_rng(seed).integers(0, n, size=(resamples, n))
    flat = draws + n * np.arange(resamples)[:, None]
    return np.bincount(flat.ravel(), minlength=resamples * n).reshape(resamples, n)


def bca_intervals(differences: np.ndarray, confidence: float = CONFIDENCE, seed: int = BOOTSTRAP_SEED,
                  resamples: int = BOOTSTRAP_RESAMPLES) -> np.ndarray:
    """(M, 2) the BCa intervals of the mean of each row of `differences` (M, n), n >= 2, from
    one draw of resamples shared by the rows (module docstring); NaN where BCa has none."""
    d = np.asarray(differences, dtype=np.float64)
    if d.ndim != 2 or d.shape[1] < 2:
        raise ValueError(f"differences must be (metrics, pairs) with at least 2 pairs, got shape {d.shape}")
    n = d.shape[1]
    theta = d.mean(axis=1)
    boot = _resample_counts(n, resamples, seed) @ d.T / n  # (resamples, M) the resampled means
    below = ((boot < theta).sum(axis=0) + (boot <= theta).sum(axis=0)) / (2.0 * resamples)  # ties count half
    dev = d - theta[:, None]
    out = np.full((len(d), 2), np.nan)
    with np.errstate(divide="ignore", invalid="ignore"):
        z0 = ndtri(below)
        accel = (dev**3).sum(axis=1) / (6.0 * (dev**2).sum(axis=1) ** 1.5)
        z = ndtri(np.array([(1.0 - confidence) / 2.0, (1.0 + confidence) / 2.0]))
        shifted = z0[:, None] + z
        levels = ndtr(z0[:, None] + shifted / (1.0 - accel[:, None] * shifted))  # (M, 2)
    for m in np.flatnonzero(np.isfinite(levels).all(axis=1)):
        out[m] = np.quantile(boot[:, m], levels[m])
    constant = np.ptp(d, axis=1) == 0.0
    out[constant] = theta[constant, None]
    return out


def paired_interval(reference: np.ndarray, other: np.ndarray, confidence: float = CONFIDENCE,
                    seed: int = BOOTSTRAP_SEED) -> tuple[float, float] | None:
    """The bootstrap interval of mean(other - reference) over paired values, or None (module docstring)."""
    reference, other = np.asarray(reference, dtype=np.float64), np.asarray(other, dtype=np.float64)
    if reference.shape != other.shape or reference.ndim != 1:
        raise ValueError(f"paired values must be two 1-D arrays of one length, got {reference.shape}, {other.shape}")
    if reference.size < 2:
        return None
    low, high = bca_intervals((other - reference)[None, :], confidence, seed)[0]
    return (float(low), float(high)) if np.isfinite(low) and np.isfinite(high) else None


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


def compare_metrics(reference: dict[str, Sequence[float | None]], other: dict[str, Sequence[float | None]],
                    better: dict[str, str | None] = BETTER) -> dict[str, dict]:
    """Each metric's paired comparison (module docstring) from its values per episode (episode k
    at index k), as {"difference", "low", "high", "verdict", "n"}; the metrics that keep the same
    pairs share one draw of resamples (so each gets what `paired_interval` gives it alone)."""
    kept, groups = {}, {}
    for key, values in reference.items():
        if len(values) != len(other[key]):
            raise ValueError(f"{key}: paired values of {len(values)} and {len(other[key])} episodes")
        kept[key] = np.array([a is not None and b is not None for a, b in zip(values, other[key])], dtype=bool)
        groups.setdefault(kept[key].tobytes(), []).append(key)
    out = {}
    for keys in groups.values():
        ok = kept[keys[0]]
        d = np.array([[b - a for a, b, k in zip(reference[key], other[key], ok) if k] for key in keys],
                     dtype=np.float64).reshape(len(keys), int(ok.sum()))
        n = d.shape[1]
        intervals = bca_intervals(d) if n >= 2 else np.full((len(keys), 2), np.nan)
        for key, row, (low, high) in zip(keys, d, intervals):
            if not (np.isfinite(low) and np.isfinite(high)):
                low = high = None
            out[key] = {"difference": float(row.mean()) if n else None,
                        "low": None if low is None else float(low), "high": None if high is None else float(high),
                        "verdict": verdict(low, high, better[key]), "n": n}
    return {key: out[key] for key in reference}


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
        comparisons[label] = compare_metrics({key: [reference[k][key] for k in common] for key in METRIC_KEYS},
                                             {key: [by_policy[label][k][key] for k in common] for key in METRIC_KEYS})
    return {
        "reference": labels[0], "difference": "other - reference, mean over paired episodes",
        "interval": f"{CONFIDENCE:.0%} BCa bootstrap over episodes, pairs resampled together, "
                    f"{BOOTSTRAP_RESAMPLES} resamples, seed {BOOTSTRAP_SEED}",
        "better": dict(BETTER), "pairs": pairs, "comparisons": comparisons,
    }
