"""Evaluation metrics of one episode, from recorded arrays, and their summary over episodes.

Every function is batched over the steps (leading T axis) and the UAVs (N).
Definitions (the keys of `climb-eval`'s metrics.json):

- occlusion_rate: fraction of UAV-steps whose sight line to the climber meets the wall.
- out_of_fov_rate: fraction of UAV-steps with the climber outside the camera's horizontal FOV.
- crash_rate: fraction of episodes with any contact, rock, UAV-UAV or UAV-climber (the end
  causes in `climb_env.sim.task.CRASH_CAUSES`; the headline).
- min_clearance: the smallest UAV-rock distance of the episode (signed, m; None if not recorded).
- filter_activity: fraction of UAV-steps whose command the safety filter changed
  (`StepResult.filter_active`); 0 with `safety.filter: false` (no filter changes anything, and
  the number stays comparable across runs; metrics.json's `overrides` say the filter was off),
  None for a record made without it.
- filter_braking: fraction of UAV-steps where no command met every constraint and the filter
  braked to a hover (`StepResult.filter_braking`); 0 and None as filter_activity.
- collision_rate: fraction of UAV-episodes with a rock contact.
- separation_violation_rate: fraction of UAV-pair-steps closer than da (eq. 12).
- target_violation_rate: fraction of UAV-steps closer than dc to the climber (eq. 11).
- shs_containment: fraction of UAV-steps inside the SHS (eq. 1), steps with an empty SHS count as outside.
- mean_distance: mean UAV-climber distance, m.
- angular_coverage: the formation's angular span around the climber (the smallest arc holding
  every UAV's bearing from it) over the SHS's alpha, averaged over the steps with a non-empty SHS.
  The paper's even split (eq. 8) gives (n - 1)/(n + 1).
- tracking_rmse: RMS distance to the set point, m (None for a policy without set points).
- attitude_rate_rms: RMS of the body roll and pitch rates p, q over UAV-steps and both axes, rad/s.
- reconstruction_error / unobserved_rate: `reconstruction_error`.
- episode_return: the per-UAV return (sum of rewards), averaged over the UAVs.
- term_line_of_sight, term_separation, term_target_distance: the mean over UAV-steps of the
  unweighted reward terms of those names (`climb_env.sim.task.reward_terms`: 1 for a clear
  sight line; minus the relative depth of a da, dc violation), the task's occlusion and
  spacing rewards; None for a record made without them.

`BETTER` says for each metric which way is better, for the paired comparison's verdicts
(`evaluation.paired`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import stats

from climb_env.sim.task import CRASH_CAUSES

#: A Fisher information matrix this ill-conditioned (views along one line) leaves the point unobserved.
MAX_CONDITION = 1e12

#: The reward terms (of `climb_env.sim.task.REWARD_TERMS`) reported as metrics `term_<name>`: the
#: mission's occlusion and spacing rewards.
REPORTED_TERMS = ("line_of_sight", "separation", "target_distance")
TERM_KEYS = tuple(f"term_{name}" for name in REPORTED_TERMS)

METRIC_KEYS = (
    "crash_rate", "min_clearance", "filter_activity", "filter_braking", "occlusion_rate", "out_of_fov_rate",
    "collision_rate", "separation_violation_rate", "target_violation_rate", "shs_containment", "mean_distance",
    "angular_coverage", "tracking_rmse", "attitude_rate_rms", "reconstruction_error", "unobserved_rate",
    "episode_return", *TERM_KEYS,
)
#: The range each metric can take; a confidence interval is clipped to it (a rate is never < 0).
METRIC_BOUNDS = {
    key: (0.0, 1.0) if key.endswith("_rate") or key.startswith("filter_") or key == "shs_containment"
    else (0.0, np.inf)
    for key in METRIC_KEYS
}
METRIC_BOUNDS["episode_return"] = (-np.inf, np.inf)
METRIC_BOUNDS["min_clearance"] = (-np.inf, np.inf)  # signed: negative inside the rock
METRIC_BOUNDS["term_line_of_sight"] = (0.0, 1.0)
METRIC_BOUNDS["term_separation"] = METRIC_BOUNDS["term_target_distance"] = (-1.0, 0.0)

LOWER, HIGHER = "lower", "higher"
#: Which way each metric is better (None: neither, e.g. mean_distance): rates, errors and the
#: filter's activity are better lower; containment, coverage, return, clearance and the reward
#: terms higher. The one table the paired comparison's verdicts follow.
BETTER: dict[str, str | None] = {
    **{key: LOWER for key in METRIC_KEYS if key.endswith("_rate") or key.startswith("filter_")},
    "tracking_rmse": LOWER, "attitude_rate_rms": LOWER, "reconstruction_error": LOWER,
    "min_clearance": HIGHER, "shs_containment": HIGHER, "angular_coverage": HIGHER, "episode_return": HIGHER,
    **{key: HIGHER for key in TERM_KEYS},
    "mean_distance": None,
}


@dataclass
class EpisodeRecord:
    """What an episode recorded, T steps of N UAVs (the state after each step)."""

    positions: np.ndarray  #: (T, N, 3) m
    yaws: np.ndarray  #: (T, N) rad
    body_rates: np.ndarray  #: (T, N, 3) (p, q, r) rad/s
    climber: np.ndarray  #: (T, 3) the climber's position (body centre), m
    occluded: np.ndarray  #: (T, N) bool
    in_fov: np.ndarray  #: (T, N) bool
    contact: np.ndarray  #: (N,) bool: the UAV touched (or crossed) the rock during the episode
    rewards: np.ndarray  #: (T, N)
    shs_alpha: np.ndarray  #: (T,) rad, 0 for an empty SHS
    shs_a0: np.ndarray  #: (T, 2) the sector's a0 edge point
    set_points: np.ndarray | None = None  #: (T, N, 3) m, for policies that have them
    distance: np.ndarray | None = None  #: (T, N) m, UAV-climber distance (for steps.csv)
    nearest_uav: np.ndarray | None = None  #: (T, N) m, distance to the closest other UAV
    wall_clearance: np.ndarray | None = None  #: (T, N) m, signed distance to the rock (positive in the air)
    #: (N,) int8 index into `climb_env.sim.task.END_CAUSES`, as the core reported it; None: a record
    #: without causes, whose crashes are its rock contacts (`contact`).
    end_cause: np.ndarray | None = None
    filter_active: np.ndarray | None = None  #: (T, N) bool: the safety filter changed the command
    filter_braking: np.ndarray | None = None  #: (T, N) bool: the filter braked to a hover
    #: `REPORTED_TERMS` name -> (T, N) the unweighted reward term at each step
    terms: dict[str, np.ndarray] | None = None


def _check(name: str, a: np.ndarray, ndim: int) -> np.ndarray:
    arr = np.asarray(a)
    if arr.ndim != ndim:
        raise ValueError(f"{name} must have {ndim} dimensions, got shape {arr.shape}")
    return arr


def separation_violation_rate(positions: np.ndarray, da: float) -> float:
    """Fraction of UAV-pair-steps (i < j) closer than da (eq. 12); 0 for a single UAV."""
    p = _check("positions", positions, 3)
    n = p.shape[1]
    if n < 2:
        return 0.0
    iu, ju = np.triu_indices(n, k=1)
    d = np.linalg.norm(p[:, iu] - p[:, ju], axis=-1)
    return float((d < da).mean())


def target_violation_rate(distances: np.ndarray, dc: float) -> float:
    """Fraction of UAV-steps closer than dc to the climber (eq. 11); distances (T, N)."""
    return float((_check("distances", distances, 2) < dc).mean())


def sector_angles(points: np.ndarray, climber: np.ndarray, a0: np.ndarray) -> np.ndarray:
    """Clockwise angle in [0, 2 pi) of (points - c) from (a0 - c) (SPEC §1): points (T, N, 2), c and a0 (T, 2)."""
    rel = points - climber[:, None, :]
    ref = a0 - climber
    ccw = np.arctan2(rel[..., 1], rel[..., 0]) - np.arctan2(ref[:, 1], ref[:, 0])[:, None]
    return np.mod(-ccw, 2.0 * np.pi)


def inside_shs(
    points: np.ndarray, climber: np.ndarray, a0: np.ndarray, alpha: np.ndarray, dc: float, radius: float
) -> np.ndarray:
    """(T, N) bool: in the sector [0, alpha] clockwise from a0 and dc < |p - c| <= radius (eq. 1)."""
    r = np.linalg.norm(points - climber[:, None, :], axis=-1)
    ang = sector_angles(points, climber, a0)
    return (ang <= alpha[:, None]) & (r > dc) & (r <= radius) & (alpha[:, None] > 0)


def angular_span(points: np.ndarray, climber: np.ndarray) -> np.ndarray:
    """(T,) the smallest arc around c holding every bearing: 2 pi minus the largest gap between bearings."""
    rel = points - climber[:, None, :]
    b = np.sort(np.arctan2(rel[..., 1], rel[..., 0]), axis=1)
    gaps = np.diff(np.concatenate([b, b[:, :1] + 2.0 * np.pi], axis=1), axis=1)
    return 2.0 * np.pi - gaps.max(axis=1)


def angular_coverage(points: np.ndarray, climber: np.ndarray, alpha: np.ndarray) -> float | None:
    """Mean of angular_span / alpha over the steps with a non-empty SHS (None if there are none)."""
    ok = alpha > 0
    if not ok.any():
        return None
    return float((angular_span(points[ok], climber[ok]) / alpha[ok]).mean())


def tracking_rmse(positions: np.ndarray, set_points: np.ndarray | None) -> float | None:
    """RMS over UAV-steps of |p - p*| (m); None without set points."""
    if set_points is None:
        return None
    err = np.linalg.norm(_check("positions", positions, 3) - _check("set_points", set_points, 3), axis=-1)
    return float(np.sqrt((err**2).mean()))


def attitude_rate_rms(body_rates: np.ndarray) -> float:
    """RMS of the roll and pitch body rates (p, q), pooled over UAV-steps and both axes, rad/s."""
    pq = _check("body_rates", body_rates, 3)[..., :2]
    return float(np.sqrt((pq**2).mean()))


def camera_sees(occluded: np.ndarray, in_fov: np.ndarray) -> np.ndarray:
    """A camera sees the climber when its sight line is clear and the climber is in its field of view."""
    return ~np.asarray(occluded, dtype=bool) & np.asarray(in_fov, dtype=bool)


def triangulation_error(
    cameras: np.ndarray, target: np.ndarray, sees: np.ndarray, focal_px: float, pixel_noise: float
) -> np.ndarray:
    """(T,) predicted 3-D triangulation RMS error, m; NaN where fewer than 2 cameras see the target.

    The Fisher information of the target's position from pinhole cameras with
    isotropic pixel noise sigma: each camera constrains the two directions
    across its ray r_i with standard deviation sigma d_i / f, so
    J = sum_i (f / (sigma d_i))^2 (I - r_i r_i^T), and the error of an efficient
    estimator (DLT triangulation at small noise) is sqrt(trace(J^-1)). It
    assumes the target near the optical axis (the cameras look along eq. 17's
    yaw, at the climber); off-axis the image-plane obliquity is ignored.

    Args:
        cameras: (T, N, 3) camera centres. target: (T, 3). sees: (T, N) bool.
    """
    if not (np.isfinite(focal_px) and focal_px > 0):
        raise ValueError(f"focal_px must be finite and > 0, got {focal_px!r}")
    if not (np.isfinite(pixel_noise) and pixel_noise > 0):
        raise ValueError(f"pixel_noise must be finite and > 0, got {pixel_noise!r}")
    ray = target[:, None, :] - cameras
    d = np.linalg.norm(ray, axis=-1)
    r = ray / np.maximum(d, 1e-12)[..., None]
    w = np.where(sees, (focal_px / (pixel_noise * np.maximum(d, 1e-12))) ** 2, 0.0)
    proj = np.eye(3) - r[..., :, None] * r[..., None, :]
    info = np.einsum("tn,tnij->tij", w, proj)
    out = np.full(len(info), np.nan)
    ok = sees.sum(axis=1) >= 2
    if ok.any():
        good = np.linalg.cond(info[ok]) < MAX_CONDITION
        idx = np.flatnonzero(ok)[good]
        cov = np.linalg.inv(info[idx])
        out[idx] = np.sqrt(np.trace(cov, axis1=1, axis2=2))
    return out


def reconstruction_quality(
    cameras: np.ndarray, target: np.ndarray, sees: np.ndarray, focal_px: float, pixel_noise: float
) -> tuple[float | None, float]:
    """(reconstruction_error, unobserved_rate): the mean of `triangulation_error` over the
    observed steps (None if none), and the fraction of steps with fewer than 2 usable views."""
    err = triangulation_error(cameras, target, sees, focal_px, pixel_noise)
    observed = np.isfinite(err)
    mean = float(err[observed].mean()) if observed.any() else None
    return mean, float(1.0 - observed.mean())


def crashed(rec: EpisodeRecord) -> bool:
    """Any contact in the episode: rock, UAV-UAV or UAV-climber (`CRASH_CAUSES`)."""
    if rec.end_cause is None:
        return bool(np.any(rec.contact))
    return bool(np.isin(rec.end_cause, CRASH_CAUSES).any())


def _step_mean(values: np.ndarray | None) -> float | None:
    return None if values is None else float(np.mean(values))


def episode_metrics(
    rec: EpisodeRecord, dc: float, da: float, shs_radius: float, focal_px: float, pixel_noise: float
) -> dict[str, float | None]:
    """Every metric of `METRIC_KEYS` for one episode."""
    if len(rec.positions) == 0:
        raise ValueError("the episode recorded no steps")
    xy, c_xy = rec.positions[..., :2], rec.climber[:, :2]
    distance = np.linalg.norm(rec.positions - rec.climber[:, None, :], axis=-1)
    sees = camera_sees(rec.occluded, rec.in_fov)
    recon, unobserved = reconstruction_quality(rec.positions, rec.climber, sees, focal_px, pixel_noise)
    return {
        "crash_rate": float(crashed(rec)),
        "min_clearance": None if rec.wall_clearance is None else float(np.min(rec.wall_clearance)),
        "filter_activity": _step_mean(rec.filter_active),
        "filter_braking": _step_mean(rec.filter_braking),
        "occlusion_rate": float(np.mean(rec.occluded)),
        "out_of_fov_rate": float(1.0 - np.mean(rec.in_fov)),
        "collision_rate": float(np.mean(rec.contact)),
        "separation_violation_rate": separation_violation_rate(rec.positions, da),
        "target_violation_rate": target_violation_rate(distance, dc),
        "shs_containment": float(inside_shs(xy, c_xy, rec.shs_a0, rec.shs_alpha, dc, shs_radius).mean()),
        "mean_distance": float(distance.mean()),
        "angular_coverage": angular_coverage(xy, c_xy, rec.shs_alpha),
        "tracking_rmse": tracking_rmse(rec.positions, rec.set_points),
        "attitude_rate_rms": attitude_rate_rms(rec.body_rates),
        "reconstruction_error": recon,
        "unobserved_rate": unobserved,
        "episode_return": float(rec.rewards.sum(axis=0).mean()),
        **{f"term_{name}": _step_mean(None if rec.terms is None else rec.terms[name]) for name in REPORTED_TERMS},
    }


def summarize(episodes: list[dict[str, float | None]], confidence: float = 0.95) -> dict[str, dict]:
    """Per metric: mean, the Student-t confidence interval of the mean over episodes, and n.

    None values (a metric undefined in an episode) are left out; with fewer than
    2 values the interval is None. The interval is clipped to the metric's
    range (`METRIC_BOUNDS`), so that a rate near 0 does not get a negative bound.
    """
    out: dict[str, dict] = {}
    for key in METRIC_KEYS:
        vals = np.array([e[key] for e in episodes if e.get(key) is not None], dtype=np.float64)
        if vals.size == 0:
            out[key] = {"mean": None, "low": None, "high": None, "n": 0}
            continue
        mean = float(vals.mean())
        if vals.size < 2:
            out[key] = {"mean": mean, "low": None, "high": None, "n": 1}
            continue
        half = float(stats.t.ppf(0.5 + confidence / 2, vals.size - 1) * vals.std(ddof=1) / np.sqrt(vals.size))
        lo, hi = METRIC_BOUNDS[key]
        out[key] = {"mean": mean, "low": max(mean - half, lo), "high": min(mean + half, hi), "n": int(vals.size)}
    return out
