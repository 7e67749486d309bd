"""The one episode runner: the episodes of a seed list, several environments at once.

Used by `climb-eval` and by training's held-out evaluation (`train.callbacks.EvalCallback`).
The episodes run on one batched `ClimbCore` of B slots: each slot takes the next seed of the
list when its episode ends (a slot with no seed left keeps stepping, unrecorded, until all
are done), so an episode's result does not depend on B or on the other episodes: episode k
is seeded with `seeds[k]` exactly as `ClimbParallelEnv.reset(seed=seeds[k])` would seed it.

A policy is a `BatchPolicy` (`evaluation.registry` builds them by name): it sees every slot's
observations (B, N, obs_dim) at once and returns (B, N, 4) actions; a scripted policy runs
one planner per slot. Every step the runner records the state after the step, for the
metrics (`evaluation.metrics.EpisodeRecord`): positions, yaws, body rates, the climber,
sight lines, field of view, rewards, distances, the nearest UAV, the rock clearance, the SHS
(alpha, a0), the policy's set points, the reward terms of `evaluation.metrics.REPORTED_TERMS`,
where the safety filter changed a command or braked (`StepResult.filter_active`,
`filter_braking`: all False with the filter off), and, from the core, each UAV's end cause
(`climb_env.sim.task.END_CAUSES`); it yields each episode as it finishes.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from climb_env.config.schema import EnvConfig
from climb_env.flight import dynamics
from climb_env.geometry.shs_batch import safe_hovering_spaces
from climb_env.memory import over_budget
from climb_env.sim.autoreset import reset_ended
from climb_env.sim.core import ClimbCore
from climb_env.sim.task import E_ROCK_CONTACT
from evaluation.metrics import METRIC_KEYS, REPORTED_TERMS, EpisodeRecord, episode_metrics

#: Environments stepped together by default (more only helps a policy that is cheap per slot).
DEFAULT_ENVS = 8


class BatchPolicy(Protocol):
    """A policy over all slots of a core (see `evaluation.registry` for the implementations)."""

    name: str

    def bind(self, core: ClimbCore) -> None:
        """Prepare for `core`'s slots (called before its first reset; again for another core)."""

    def reset(self, slots: np.ndarray, seeds: Sequence[int]) -> None:
        """New episodes started in `slots` with `seeds`."""

    def act(self, obs: np.ndarray, active: np.ndarray) -> np.ndarray:
        """(B, N, 4) actions from (B, N, obs_dim) observations; slots not `active` are not recorded."""

    def offsets(self) -> np.ndarray | None:
        """(B, N, 3) the set points of the last `act` relative to the climber, or None (no set points)."""


@dataclass
class FinishedEpisode:
    """One episode of the seed list, as `run_episodes` yields it."""

    index: int  #: its position in the seed list
    seed: int
    record: EpisodeRecord


class _Recorder:
    """(B, T, ...) buffers, one row per step of each slot's current episode."""

    def __init__(self, B: int, T: int, N: int) -> None:
        self.arrays = {
            "positions": np.zeros((B, T, N, 3)), "yaws": np.zeros((B, T, N)), "body_rates": np.zeros((B, T, N, 3)),
            "climber": np.zeros((B, T, 3)), "occluded": np.zeros((B, T, N), bool), "in_fov": np.zeros((B, T, N), bool),
            "rewards": np.zeros((B, T, N)), "shs_alpha": np.zeros((B, T)), "shs_a0": np.zeros((B, T, 2)),
            "set_points": np.full((B, T, N, 3), np.nan), "distance": np.zeros((B, T, N)),
            "nearest_uav": np.zeros((B, T, N)), "wall_clearance": np.zeros((B, T, N)),
            "filter_active": np.zeros((B, T, N), bool), "filter_braking": np.zeros((B, T, N), bool),
            **{_term_array(name): np.zeros((B, T, N)) for name in REPORTED_TERMS},
        }
        self.steps = np.zeros(B, dtype=np.int64)
        self.end_cause = np.zeros((B, N), dtype=np.int8)  # the core's StepResult.end_cause at the last step
        self.has_set_points = np.ones(B, dtype=bool)

    def restart(self, slots: np.ndarray) -> None:
        self.steps[slots] = 0
        self.end_cause[slots] = 0
        self.has_set_points[slots] = True
        self.arrays["set_points"][slots] = np.nan

    def add(self, slots: np.ndarray, values: dict[str, np.ndarray]) -> None:
        t = self.steps[slots]
        for name, value in values.items():
            self.arrays[name][slots, t] = value
        self.steps[slots] += 1

    def episode(self, b: int) -> EpisodeRecord:
        n = int(self.steps[b])
        a = {name: arr[b, :n].copy() for name, arr in self.arrays.items()}
        set_points = a.pop("set_points")
        terms = {name: a.pop(_term_array(name)) for name in REPORTED_TERMS}
        cause = self.end_cause[b].copy()
        return EpisodeRecord(contact=cause == E_ROCK_CONTACT, end_cause=cause,
                             set_points=set_points if self.has_set_points[b] else None, terms=terms, **a)


def check_record_memory(config: EnvConfig, num_envs: int) -> None:
    """Raise ValueError naming the keys if the record of `num_envs` episodes run together does not
    fit the per-array memory budget (`climb_env.memory`): its largest arrays (positions, body
    rates, set points) are (B, T, N, 3) float64."""
    clause = over_budget(num_envs * config.max_steps * config.n_agents * 3 * 8)
    if clause is not None:
        raise ValueError(
            f"episode_seconds={config.episode_seconds} at control_rate={config.control_rate} Hz with "
            f"n_agents={config.n_agents}: recording {num_envs} episode(s) at once ((B, T, N, 3) float64) {clause}"
        )


def _term_array(name: str) -> str:
    return f"term_{name}"


def _measure(core: ClimbCore, result, slots: np.ndarray, set_points: np.ndarray | None) -> dict[str, np.ndarray]:
    """What the recorder keeps of the step just made, for `slots`."""
    cfg = core.config
    B, N = core.num_envs, core.n_agents
    z_c = cfg.geometry.climber_height
    state = core.state.reshape(B, N, dynamics.STATE_DIM)[slots]
    q = result.quantities
    c_now, _ = core.climber_now()
    shs = safe_hovering_spaces(core.bank, slots, c_now[slots], cfg.geometry.shs_radius)
    values = {
        "positions": state[..., dynamics.POS], "yaws": state[..., dynamics.EULER][..., 2],
        "body_rates": state[..., dynamics.RATES],
        "climber": np.c_[core.climber_eye()[slots], np.full(len(slots), z_c)],
        "occluded": q.occluded[slots], "in_fov": q.in_fov[slots], "rewards": result.rewards[slots],
        "shs_alpha": shs.alpha, "shs_a0": shs.a0, "distance": q.distance_to_climber[slots],
        "nearest_uav": q.nearest_uav[slots], "wall_clearance": q.wall_clearance[slots],
        "filter_active": result.filter_active[slots], "filter_braking": result.filter_braking[slots],
        **{_term_array(name): result.terms[name][slots] for name in REPORTED_TERMS},
    }
    if set_points is not None:
        values["set_points"] = set_points[slots]
    return values


def run_episodes(
    config: EnvConfig,
    policy: BatchPolicy,
    seeds: Sequence[int],
    *,
    num_envs: int | None = None,
    core: ClimbCore | None = None,
    on_step: Callable[[np.ndarray, np.ndarray | None], None] | None = None,
) -> Iterator[FinishedEpisode]:
    """Run one episode per seed and yield each as it finishes (not necessarily in seed order).

    `num_envs` slots are stepped together (default min(len(seeds), DEFAULT_ENVS)); or pass a
    `core` to run on (e.g. a ParallelEnv's, to render it). `on_step(steps, set_points)` is
    called after every step with the slots' step counts (B,) and the world set points
    (B, N, 3) or None, before finished slots restart.
    """
    if not seeds:
        return
    if core is None:
        B = min(len(seeds), num_envs or DEFAULT_ENVS)
        if B < 1:
            raise ValueError(f"num_envs must be >= 1, got {num_envs}")
        core = ClimbCore(config, B)
    B = core.num_envs
    check_record_memory(core.config, B)  # before the recorder's (B, T, N, 3) arrays
    policy.bind(core)
    recorder = _Recorder(B, core.max_steps, core.n_agents)
    queue = iter(enumerate(seeds))  # lazily: a range of a billion seeds is never a list
    episode_of = np.full(B, -1, dtype=np.int64)  # the seed-list index each slot runs, -1: none left
    seed_of = [0] * B  # Python ints: a seed of any size (numpy's SeedSequence takes it) never overflows

    def next_seeds(slots: np.ndarray) -> list[int]:
        """The seeds the slots start next: the list's next ones (a slot with none left idles on its last)."""
        for b in slots:
            # None left: idle (-1), it steps on from its last seed (the core steps every slot), unrecorded.
            index, seed = next(queue, (-1, seed_of[b]))
            episode_of[b], seed_of[b] = index, int(seed)
        return [int(seed_of[b]) for b in slots]

    def started(slots: np.ndarray) -> None:
        policy.reset(slots, [int(seed_of[b]) for b in slots])
        recorder.restart(slots)

    every_slot = np.arange(B)
    core.reset(every_slot, next_seeds(every_slot))
    started(every_slot)
    obs = core.observe()
    while (episode_of >= 0).any():
        active = episode_of >= 0
        actions = policy.act(obs, active)
        offsets = policy.offsets()
        result = core.step(actions)
        live = np.flatnonzero(active)
        set_points = None if offsets is None else _world_set_points(core, offsets)
        recorder.add(live, _measure(core, result, live, set_points))
        recorder.end_cause[live] = result.end_cause[live]
        if offsets is None:
            recorder.has_set_points[live] = False
        if on_step is not None:
            on_step(recorder.steps.copy(), set_points)
        # Yielded before the slots restart: a failure to start the next episodes loses none that finished.
        for b in np.flatnonzero(core.needs_reset):
            if episode_of[b] >= 0:
                yield FinishedEpisode(int(episode_of[b]), int(seed_of[b]), recorder.episode(int(b)))
        restarted = reset_ended(core, result.observations, next_seeds)
        if restarted.env_ids.size:
            started(restarted.env_ids)
        obs = restarted.observations


def _world_set_points(core: ClimbCore, offsets: np.ndarray) -> np.ndarray:
    """(B, N, 3) set points in the world: the climber now (after the step) plus the offsets."""
    c_now, _ = core.climber_now()
    z_c = core.config.geometry.climber_height
    return np.concatenate([c_now[:, None, :] + offsets[..., :2], z_c + offsets[..., 2:]], axis=-1)


def metrics_of(config: EnvConfig, record: EpisodeRecord) -> dict[str, float | None]:
    """`episode_metrics` with the scenario's dc, da, l and camera."""
    g, cam = config.geometry, config.camera
    return episode_metrics(record, g.dc, g.da, g.shs_radius, cam.focal_px, cam.pixel_noise)


def mean_metrics(config: EnvConfig, policy: BatchPolicy, seeds: Sequence[int],
                 num_envs: int | None = None) -> dict[str, float]:
    """The mean over the episodes of `seeds` of every metric (NaN where undefined in all), and
    `episode_seconds`, their mean length: what training logs as its held-out evaluation."""
    done = sorted(run_episodes(config, policy, seeds, num_envs=num_envs or len(seeds)), key=lambda e: e.index)
    per_episode = [metrics_of(config, e.record) for e in done]
    out = {}
    for key in METRIC_KEYS:
        values = [m[key] for m in per_episode if m[key] is not None]
        out[key] = float(np.mean(values)) if values else float("nan")
    out["episode_seconds"] = float(np.mean([len(e.record.positions) for e in done]) * config.control_dt)
    return out
