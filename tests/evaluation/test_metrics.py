"""Tests of the evaluation metrics on hand-built cases with known answers, and of the
reconstruction bound against a Monte-Carlo DLT triangulation."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import stats

from evaluation.metrics import (
    METRIC_KEYS,
    TERM_KEYS,
    EpisodeRecord,
    angular_coverage,
    angular_span,
    attitude_rate_rms,
    episode_metrics,
    inside_shs,
    reconstruction_quality,
    separation_violation_rate,
    summarize,
    target_violation_rate,
    tracking_rmse,
    triangulation_error,
)


def test_separation_counts_pairs_below_da():
    # Step 0: pair distances 1 (0-1), 4 (1-2), 5 (0-2): one of three below da = 3.
    # Step 1: all pairs 10 m apart or more.
    p = np.array([[[0, 0, 0], [1, 0, 0], [1, 4, 0]], [[0, 0, 0], [10, 0, 0], [0, 10, 0]]], dtype=float)
    assert separation_violation_rate(p, 3.0) == pytest.approx(1 / 6)
    assert separation_violation_rate(p[:, :1], 3.0) == 0.0


def test_target_violation():
    d = np.array([[4.9, 5.0, 6.0], [1.0, 7.0, 8.0]])
    assert target_violation_rate(d, 5.0) == pytest.approx(2 / 6)


def test_inside_shs_sector_is_clockwise_from_a0():
    c = np.array([[1.0, 1.0]])
    a0 = c + [20.0, 0.0]  # a0 along +x; a quarter sector clockwise reaches -y
    alpha = np.array([np.pi / 2])
    pts = c[:, None, :] + np.array([[[7.0, -7.0], [7.0, 7.0], [2.0, -2.0], [0.0, -19.0], [0.0, -21.0]]])
    got = inside_shs(pts, c, a0, alpha, dc=5.0, radius=20.0)
    # inside; the ccw side (outside); too close (2.8 m < dc); on the far edge, inside; beyond l.
    assert got.tolist() == [[True, False, False, True, False]]
    assert not inside_shs(pts, c, a0, np.array([0.0]), 5.0, 20.0).any()  # an empty SHS holds nothing


def test_angular_span_and_coverage():
    c = np.zeros((2, 2))
    deg = np.deg2rad
    b = np.array([[0.0, 90.0, 180.0], [170.0, -170.0, 175.0]])
    pts = 7.0 * np.stack([np.cos(deg(b)), np.sin(deg(b))], axis=-1)
    np.testing.assert_allclose(angular_span(pts, c), deg([180.0, 20.0]))
    alpha = np.array([np.pi, deg(40.0)])
    assert angular_coverage(pts, c, alpha) == pytest.approx(0.75)
    assert angular_coverage(pts, c, np.zeros(2)) is None


def test_tracking_and_attitude_rates():
    p = np.zeros((2, 2, 3))
    sp = np.zeros((2, 2, 3))
    sp[..., 0], sp[..., 1] = 3.0, 4.0
    assert tracking_rmse(p, sp) == pytest.approx(5.0)
    assert tracking_rmse(p, None) is None
    rates = np.zeros((4, 2, 3))
    rates[..., 0], rates[..., 1], rates[..., 2] = 1.0, -1.0, 50.0  # the yaw rate r does not count
    assert attitude_rate_rms(rates) == pytest.approx(1.0)


def test_two_orthogonal_cameras_known_bound():
    # J = k diag(1, 1, 2) with k = (f / (sigma d))^2, so sqrt(trace J^-1) = sqrt(2.5) sigma d / f.
    f, sigma, d = 800.0, 1.5, 10.0
    cams = np.array([[[d, 0, 0], [0, d, 0], [0, -d, 0]]])
    target = np.zeros((1, 3))
    err = triangulation_error(cams, target, np.array([[True, True, False]]), f, sigma)
    assert err[0] == pytest.approx(np.sqrt(2.5) * sigma * d / f)
    # One view, or two views along the same line, leave the point unobserved.
    assert np.isnan(triangulation_error(cams, target, np.array([[True, False, False]]), f, sigma)[0])
    opposite = np.array([[[d, 0, 0], [-2 * d, 0, 0], [0, d, 0]]])
    assert np.isnan(triangulation_error(opposite, target, np.array([[True, True, False]]), f, sigma)[0])
    mean, unobserved = reconstruction_quality(
        np.repeat(cams, 4, axis=0), np.zeros((4, 3)), np.array([[1, 1, 0], [1, 0, 0], [0, 0, 0], [1, 1, 1]], bool), f, sigma
    )
    assert unobserved == pytest.approx(0.5)
    assert mean == pytest.approx(np.mean(triangulation_error(cams[[0, 0]], np.zeros((2, 3)),
                                                             np.array([[1, 1, 0], [1, 1, 1]], bool), f, sigma)))
    with pytest.raises(ValueError, match="pixel_noise"):
        triangulation_error(cams, target, np.ones((1, 3), bool), f, 0.0)


def _look_at(centre: np.ndarray, target: np.ndarray, f: float) -> np.ndarray:
    """3x4 pinhole projection K [R | -R C] with the optical axis (camera z) towards the target."""
    z = target - centre
    z /= np.linalg.norm(z)
    x = np.cross(z, [0.0, 0.0, 1.0])
    if np.linalg.norm(x) < 1e-9:
        x = np.array([1.0, 0.0, 0.0])
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    R = np.stack([x, y, z])
    K = np.array([[f, 0, 320.0], [0, f, 240.0], [0, 0, 1]])
    return K @ np.c_[R, -R @ centre]


def _dlt(Ps: np.ndarray, uv: np.ndarray, weights: np.ndarray | None = None) -> np.ndarray:
    """Batched DLT: rows u P3 - P1 and v P3 - P2 per camera (times its weight); the last right singular vector."""
    A = np.concatenate([uv[..., 0:1] * Ps[None, :, 2] - Ps[None, :, 0],
                        uv[..., 1:2] * Ps[None, :, 2] - Ps[None, :, 1]], axis=1)
    if weights is not None:
        A = A * np.concatenate([weights, weights], axis=1)[..., None]
    _, _, vt = np.linalg.svd(A)
    return vt[:, -1, :3] / vt[:, -1, 3:]


@pytest.mark.parametrize("ranges", [[8.0, 8.0, 8.0, 8.0], [6.0, 9.0, 7.0, 12.0]])
def test_bound_matches_monte_carlo_dlt(ranges):
    """Project, add Gaussian pixel noise, triangulate by DLT (SVD), compare the RMS error to the formula.

    The plain DLT weighs each camera's algebraic residual by its depth, so at
    unequal ranges it is not efficient; one reweighting by 1 / depth from the
    first estimate (Hartley and Sturm's iterative linear method) makes it so.
    """
    rng = np.random.default_rng(3)
    f, sigma = 800.0, 1.0
    target = np.array([2.0, 1.0, 20.0])
    ang = np.deg2rad([20.0, 60.0, 110.0, 160.0])
    r = np.asarray(ranges)
    cams = target + np.c_[r * np.cos(ang), r * np.sin(ang), [0.5, -0.3, 0.0, 1.0]]
    Ps = np.stack([_look_at(c, target, f) for c in cams])  # (k, 3, 4)
    X = np.r_[target, 1.0]
    uv = (Ps @ X)[:, :2] / (Ps @ X)[:, 2:]
    noisy = uv[None] + sigma * rng.standard_normal((20000, len(cams), 2))
    est = _dlt(Ps, noisy)
    depth = np.einsum("kj,sj->sk", Ps[:, 2], np.c_[est, np.ones(len(est))])
    est = _dlt(Ps, noisy, 1.0 / depth)
    rms = np.sqrt(((est - target) ** 2).sum(axis=1).mean())
    bound = triangulation_error(cams[None], target[None], np.ones((1, len(cams)), bool), f, sigma)[0]
    assert rms == pytest.approx(bound, rel=0.03)


def test_summarize_student_t_interval():
    eps = [{k: v for k in METRIC_KEYS} for v in (1.0, 2.0, 3.0)]
    eps[0]["tracking_rmse"] = None
    s = summarize(eps)
    half = stats.t.ppf(0.975, 2) / np.sqrt(3)  # std of (1, 2, 3) is 1
    assert s["mean_distance"]["mean"] == pytest.approx(2.0)
    assert s["mean_distance"]["high"] - 2.0 == pytest.approx(half)
    assert s["tracking_rmse"] == pytest.approx({"mean": 2.5, "low": s["tracking_rmse"]["low"],
                                                "high": s["tracking_rmse"]["high"], "n": 2})
    single = summarize(eps[:1])
    assert single["mean_distance"]["low"] is None and single["tracking_rmse"]["n"] == 0


def test_summarize_clips_intervals_to_the_metric_range():
    eps = [{k: v for k in METRIC_KEYS} for v in (0.0, 0.0, 0.9)]
    s = summarize(eps)
    assert s["occlusion_rate"]["low"] == 0.0 and s["occlusion_rate"]["high"] == 1.0  # t-interval is wider
    assert s["mean_distance"]["low"] == 0.0 and s["mean_distance"]["high"] > 1.0
    assert s["episode_return"]["low"] < 0.0  # a return may be negative


def test_episode_metrics_hand_built():
    T, N = 4, 2
    climber = np.tile([0.0, 0.0, 20.0], (T, 1))
    pos = np.zeros((T, N, 3))
    pos[:, 0] = [0.0, 6.0, 20.0]
    pos[:, 1] = [0.0, 8.0, 20.0]  # 2 m from UAV 0: below da = 3 at every step
    rec = EpisodeRecord(
        positions=pos, yaws=np.zeros((T, N)), body_rates=np.zeros((T, N, 3)), climber=climber,
        occluded=np.array([[0, 1]] * T, bool), in_fov=np.array([[1, 1], [1, 1], [0, 1], [0, 1]], bool),
        contact=np.array([False, True]), rewards=np.ones((T, N)),
        shs_alpha=np.full(T, np.pi), shs_a0=np.tile([-20.0, 0.0], (T, 1)),  # the upper half plane
    )
    m = episode_metrics(rec, dc=5.0, da=3.0, shs_radius=20.0, focal_px=800.0, pixel_noise=1.0)
    assert set(m) == set(METRIC_KEYS)
    assert m["occlusion_rate"] == 0.5 and m["out_of_fov_rate"] == 0.25 and m["collision_rate"] == 0.5
    assert m["separation_violation_rate"] == 1.0 and m["target_violation_rate"] == 0.0
    assert m["shs_containment"] == 1.0 and m["mean_distance"] == pytest.approx(7.0)
    assert m["angular_coverage"] == pytest.approx(0.0)  # both on the same bearing
    assert m["tracking_rmse"] is None and m["episode_return"] == pytest.approx(4.0)
    assert m["unobserved_rate"] == 1.0 and m["reconstruction_error"] is None  # never 2 clear views


@pytest.mark.parametrize(
    "causes, crash, collision",
    [
        (("rock_contact", "mate_ended"), 1.0, 0.5),
        (("uav_contact", "uav_contact"), 1.0, 0.0),
        (("mate_ended", "climber_contact"), 1.0, 0.0),
        (("lost", "mate_ended"), 0.0, 0.0),
        (("flipped", "mate_ended"), 0.0, 0.0),
        (("time_limit", "time_limit"), 0.0, 0.0),
    ],
)
def test_crash_rate_counts_every_contact_cause_and_collision_rate_the_rock_only(causes, crash, collision):
    from climb_env.sim.task import END_CAUSES

    T, N = 3, 2
    clearance = np.array([[4.0, 2.5], [3.0, 0.4], [1.5, -0.1]])
    index = np.array([END_CAUSES.index(c) for c in causes], dtype=np.int8)
    rec = EpisodeRecord(
        positions=np.tile([[0.0, 6.0, 20.0], [3.0, 6.0, 20.0]], (T, 1, 1)), yaws=np.zeros((T, N)),
        body_rates=np.zeros((T, N, 3)), climber=np.tile([0.0, 0.0, 20.0], (T, 1)),
        occluded=np.zeros((T, N), bool), in_fov=np.ones((T, N), bool), contact=index == END_CAUSES.index("rock_contact"),
        rewards=np.zeros((T, N)), shs_alpha=np.full(T, np.pi), shs_a0=np.tile([-20.0, 0.0], (T, 1)),
        wall_clearance=clearance, end_cause=index,
    )
    m = episode_metrics(rec, dc=5.0, da=3.0, shs_radius=20.0, focal_px=800.0, pixel_noise=1.0)
    assert m["crash_rate"] == crash and m["collision_rate"] == collision
    assert m["min_clearance"] == -0.1
    assert METRIC_KEYS[0] == "crash_rate"


def test_filter_and_reward_term_metrics_are_step_means_and_none_when_not_recorded():
    T, N = 4, 2
    base = dict(
        positions=np.tile([[0.0, 6.0, 20.0], [4.0, 6.0, 20.0]], (T, 1, 1)), yaws=np.zeros((T, N)),
        body_rates=np.zeros((T, N, 3)), climber=np.tile([0.0, 0.0, 20.0], (T, 1)), occluded=np.zeros((T, N), bool),
        in_fov=np.ones((T, N), bool), contact=np.zeros(N, bool), rewards=np.zeros((T, N)),
        shs_alpha=np.full(T, np.pi), shs_a0=np.tile([-20.0, 0.0], (T, 1)),
    )
    kw = dict(dc=5.0, da=3.0, shs_radius=20.0, focal_px=800.0, pixel_noise=1.0)
    bare = episode_metrics(EpisodeRecord(**base), **kw)
    assert all(bare[k] is None for k in ("filter_activity", "filter_braking", *TERM_KEYS))
    active = np.zeros((T, N), bool)
    active[1, 0] = active[2, 1] = active[3, 1] = True  # 3 of 8 UAV-steps changed
    braking = np.zeros((T, N), bool)
    braking[2, 1] = True
    terms = {"line_of_sight": np.array([[1.0, 0.0]] * T), "separation": np.full((T, N), -0.25),
             "target_distance": np.array([[0.0, -1.0], [0.0, 0.0], [0.0, 0.0], [0.0, 0.0]])}
    m = episode_metrics(EpisodeRecord(**base, filter_active=active, filter_braking=braking, terms=terms), **kw)
    assert m["filter_activity"] == pytest.approx(3 / 8) and m["filter_braking"] == pytest.approx(1 / 8)
    assert m["term_line_of_sight"] == 0.5 and m["term_separation"] == -0.25
    assert m["term_target_distance"] == pytest.approx(-1 / 8)
