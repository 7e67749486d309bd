"""evaluation.paired: the paired difference, its bootstrap interval against independent methods,
the verdicts per metric direction, and the pairing of episodes; the direction table itself."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import stats

from climb_env.sim.task import REWARD_TERMS
from evaluation.metrics import BETTER, HIGHER, LOWER, METRIC_KEYS, REPORTED_TERMS, TERM_KEYS
from evaluation.paired import bca_intervals, compare_metrics, paired_interval, paired_section, verdict


def compare_metric(reference, other, better):
    return compare_metrics({"m": reference}, {"m": other}, {"m": better})["m"]


def test_difference_is_the_mean_of_per_episode_differences_with_nones_dropped_pairwise():
    reference = [0.1, 0.2, None, 0.4, 0.3]
    other = [0.2, None, 0.5, 0.6, 0.3]
    got = compare_metric(reference, other, LOWER)
    # Pairs: episodes 0, 3 and 4: differences 0.1, 0.2, 0.0.
    assert got["n"] == 3
    assert got["difference"] == pytest.approx(0.1)
    assert got["low"] <= got["difference"] <= got["high"]
    assert compare_metric([None, 1.0], [2.0, None], LOWER) == {
        "difference": None, "low": None, "high": None, "verdict": None, "n": 0}


def test_one_pair_has_no_interval_and_no_verdict():
    got = compare_metric([1.0], [3.0], LOWER)
    assert got["difference"] == 2.0 and got["low"] is None and got["verdict"] is None and got["n"] == 1


def test_constant_differences_give_a_point_interval():
    assert paired_interval(np.array([0.0, 1.0, 5.0]), np.array([0.5, 1.5, 5.5])) == (0.5, 0.5)
    same = compare_metric([0.0, 0.0, 0.0], [0.0, 0.0, 0.0], LOWER)
    assert (same["low"], same["high"], same["verdict"]) == (0.0, 0.0, "no difference")


def test_interval_matches_the_student_t_interval_of_the_differences_and_is_paired():
    """For many normal differences the bootstrap interval of their mean is the t interval (an
    independent method); the references vary 100x more than the differences, so an interval that
    resampled the two policies independently would be about 100x wider."""
    rng = np.random.default_rng(1)
    n = 400
    reference = rng.normal(0.0, 10.0, n)
    d = rng.normal(0.3, 0.1, n)
    low, high = paired_interval(reference, reference + d)
    t_low, t_high = stats.t.interval(0.95, n - 1, loc=d.mean(), scale=stats.sem(d))
    half = (t_high - t_low) / 2
    assert low == pytest.approx(t_low, abs=0.05 * half)
    assert high == pytest.approx(t_high, abs=0.05 * half)


def test_interval_covers_the_true_mean_difference_95_percent_of_the_time():
    """Skewed (exponential) differences of 30 episodes, known mean 1: coverage near 0.95."""
    rng = np.random.default_rng(2)
    trials = 200
    covered = 0
    for _ in range(trials):
        reference = rng.uniform(0.0, 1.0, 30)
        low, high = paired_interval(reference, reference + rng.exponential(1.0, 30))
        covered += low <= 1.0 <= high
    assert 0.88 <= covered / trials <= 0.99


@pytest.mark.parametrize("sample", ["normal", "skewed", "crashes", "small"])
def test_bca_interval_agrees_with_scipy_bootstrap(sample):
    """scipy.stats.bootstrap (paired resampling, BCa) is the independent implementation; both are
    Monte Carlo with their own draws, so they agree to a few percent of the interval's width."""
    rng = np.random.default_rng(5)
    n = 12 if sample == "small" else 80
    reference = rng.uniform(0.0, 1.0, n)
    d = {"normal": rng.normal(0.1, 0.3, n), "skewed": rng.lognormal(0.0, 1.0, n),
         "crashes": (rng.uniform(size=n) < 0.15).astype(float), "small": rng.normal(0.0, 1.0, n)}[sample]
    other = reference + d
    low, high = paired_interval(reference, other)
    res = stats.bootstrap((reference, other), lambda a, b, axis=-1: np.mean(b - a, axis=axis), paired=True,
                          vectorized=True, method="BCa", n_resamples=20000, rng=np.random.default_rng(6))
    width = high - low
    assert low == pytest.approx(res.confidence_interval.low, abs=0.05 * width)
    assert high == pytest.approx(res.confidence_interval.high, abs=0.05 * width)


def test_bca_interval_is_scipy_bootstraps_with_the_same_draws():
    """With the same seed scipy draws the same resamples (rng.integers(0, n, (resamples, n))), so
    the two BCa intervals agree to rounding: the acceleration, the bias correction and the
    quantiles are the same formulas."""
    rng = np.random.default_rng(8)
    reference, other = rng.uniform(size=40), rng.lognormal(size=40)
    res = stats.bootstrap((reference, other), lambda a, b, axis=-1: np.mean(b - a, axis=axis), paired=True,
                          vectorized=True, method="BCa", n_resamples=9999, rng=np.random.default_rng(0))
    assert paired_interval(reference, other, seed=0) == pytest.approx(
        (res.confidence_interval.low, res.confidence_interval.high), rel=1e-9)


def test_metrics_sharing_their_pairs_get_what_each_gets_alone():
    rng = np.random.default_rng(7)
    ref = {k: list(rng.uniform(size=15)) for k in ("a", "b", "c")}
    oth = {k: list(np.array(v) + rng.normal(0.1, 0.2, 15)) for k, v in ref.items()}
    ref["c"][3] = None  # c keeps 14 pairs: its own draw
    together = compare_metrics(ref, oth, {"a": LOWER, "b": HIGHER, "c": None})
    for key in ref:
        keep = [k for k in range(15) if ref[key][k] is not None]
        alone = paired_interval(np.array([ref[key][k] for k in keep]), np.array([oth[key][k] for k in keep]))
        assert (together[key]["low"], together[key]["high"]) == alone
    assert together["c"]["n"] == 14 and together["a"]["n"] == 15


def test_bca_intervals_reject_too_few_pairs():
    with pytest.raises(ValueError, match="at least 2 pairs"):
        bca_intervals(np.zeros((3, 1)))


def test_interval_is_reproducible():
    rng = np.random.default_rng(3)
    a, b = rng.normal(size=20), rng.normal(size=20)
    assert paired_interval(a, b) == paired_interval(a, b)


@pytest.mark.parametrize("key", METRIC_KEYS)
def test_verdict_follows_each_metric_direction(key):
    rng = np.random.default_rng(4)
    reference = rng.uniform(0.2, 0.4, 20)
    up = compare_metric(list(reference), list(reference + 0.1 + rng.uniform(0, 0.01, 20)), BETTER[key])
    down = compare_metric(list(reference), list(reference - 0.1 - rng.uniform(0, 0.01, 20)), BETTER[key])
    noise = rng.normal(0, 0.05, 20)
    flat = compare_metric(list(reference), list(reference + noise - noise.mean()), BETTER[key])  # mean 0
    expected_up = {HIGHER: "better", LOWER: "worse", None: "higher"}[BETTER[key]]
    expected_down = {HIGHER: "worse", LOWER: "better", None: "lower"}[BETTER[key]]
    assert up["low"] > 0 and up["verdict"] == expected_up
    assert down["high"] < 0 and down["verdict"] == expected_down
    assert flat["low"] < 0 < flat["high"] and flat["verdict"] == "no difference"


def test_verdict_on_the_interval_edges():
    assert verdict(0.0, 0.2, LOWER) == "no difference"  # 0 inside (on the edge): no difference
    assert verdict(-0.2, -0.01, LOWER) == "better" and verdict(-0.2, -0.01, HIGHER) == "worse"
    assert verdict(None, None, LOWER) is None


def test_the_direction_table():
    assert set(BETTER) == set(METRIC_KEYS)
    for key in ("crash_rate", "occlusion_rate", "separation_violation_rate", "target_violation_rate",
                "collision_rate", "attitude_rate_rms", "reconstruction_error", "tracking_rmse", "filter_activity"):
        assert BETTER[key] == LOWER, key
    for key in ("shs_containment", "angular_coverage", "episode_return", "min_clearance", *TERM_KEYS):
        assert BETTER[key] == HIGHER, key
    assert set(REPORTED_TERMS) <= set(REWARD_TERMS)
    assert TERM_KEYS == ("term_line_of_sight", "term_separation", "term_target_distance")


def _entry(policy: str, episode: int, value: float | None) -> dict:
    return {"policy": policy, "episode": episode, "metrics": {k: value for k in METRIC_KEYS}}


def test_section_pairs_by_episode_and_compares_every_later_policy_with_the_first():
    episodes = [_entry("a", k, float(k)) for k in range(4)]
    episodes += [_entry("b", k, k + 1.0) for k in (0, 1, 3)]  # b's episode 2 did not finish
    episodes += [_entry("c", k, float(k) - 0.5 * (k % 2)) for k in range(4)]
    section = paired_section(["a", "b", "c"], episodes)
    assert section["reference"] == "a" and set(section["comparisons"]) == {"b", "c"}
    assert section["pairs"] == {"b": 3, "c": 4}
    b = section["comparisons"]["b"]["occlusion_rate"]
    assert b["n"] == 3 and b["difference"] == 1.0 and b["verdict"] == "worse"
    c = section["comparisons"]["c"]["episode_return"]
    assert c["n"] == 4 and c["difference"] == pytest.approx(-0.25)
    assert set(section["comparisons"]["b"]) == set(METRIC_KEYS)
