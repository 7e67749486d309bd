"""Count contacts of the `random` policy in the batched core (issue 11, target: none in 10^5 env-steps).

    PYTHONPATH=$PWD python scripts/random_contact_check.py --config configs/rugged.yaml \\
        --level velocity --env-steps 100000 [--envs 64] [--seed 0] [--set safety.filter=false]

Runs B environments with uniform random actions in [-1, 1] (the `random` policy), resets each
environment when its episode ends, and prints: env-steps, episodes (finished, and those still
running at the end), UAV-steps with a rock contact (clearance below radius + margin, or the wall
crossed during the step), UAV-steps with a UAV-UAV contact (centres closer than two radii),
UAV-steps with a climber contact (closer to the climber's body centre than `uav_radius +
climber_radius`), the episodes with any contact, the filter's activity and braking shares.
"""

from __future__ import annotations

import argparse
import itertools
import json

import numpy as np

from climb_env.config.loading import parse_set_option
from climb_env.config.schema import load_config
from climb_env.sim.autoreset import reset_ended
from climb_env.sim.core import ClimbCore


def run(config_path: str, level: str, env_steps: int, envs: int, seed: int, overrides: dict) -> dict:
    """The counts of one run (see the module docstring)."""
    cfg = load_config(config_path, action_type=level, **overrides)
    core = ClimbCore(cfg, envs)
    rng = np.random.default_rng(seed)
    # Episode k of the run (the first `envs`, then in the order they start) is seeded seed * 1_000_003 + k.
    stream = itertools.count(seed * 1_000_003)

    def next_seeds(ended: np.ndarray) -> list[int]:
        return [next(stream) for _ in ended]

    core.reset(np.arange(envs), next_seeds(np.arange(envs)))
    episode_contact = np.zeros(envs, dtype=bool)
    counts = dict(env_steps=0, episodes_finished=0, episodes_with_contact=0, rock_contact_uav_steps=0,
                  uav_contact_uav_steps=0, climber_contact_uav_steps=0, filter_active_uav_steps=0, filter_braking_uav_steps=0,
                  terminated_episodes=0, min_clearance=float("inf"), min_uav_distance=float("inf"),
                  min_climber_distance=float("inf"))
    pair = 2.0 * cfg.safety.uav_radius
    steps = -(-env_steps // envs)
    for _ in range(steps):
        res = core.step(rng.uniform(-1.0, 1.0, (envs, cfg.n_agents, 4)))
        q = res.quantities
        rock = q.contact
        uav = q.nearest_uav < pair
        counts["env_steps"] += envs
        counts["min_clearance"] = min(counts["min_clearance"], float(q.wall_clearance.min()))
        counts["min_uav_distance"] = min(counts["min_uav_distance"], float(q.nearest_uav.min()))
        counts["rock_contact_uav_steps"] += int(rock.sum())
        counts["uav_contact_uav_steps"] += int(uav.sum())
        counts["climber_contact_uav_steps"] += int(q.climber_contact.sum())
        counts["min_climber_distance"] = min(counts["min_climber_distance"], float(q.distance_to_climber.min()))
        counts["filter_active_uav_steps"] += int(res.filter_active.sum())
        counts["filter_braking_uav_steps"] += int(res.filter_braking.sum())
        episode_contact |= (rock | uav | q.climber_contact).any(axis=1)
        ended = reset_ended(core, seeds=next_seeds).env_ids
        counts["episodes_finished"] += len(ended)
        counts["terminated_episodes"] += int(res.terminated[ended].any(axis=1).sum())
        counts["episodes_with_contact"] += int(episode_contact[ended].sum())
        episode_contact[ended] = False
    counts["episodes_running"] = envs
    counts["episodes_with_contact"] += int(episode_contact.sum())
    counts["crashes_per_episode"] = counts["episodes_with_contact"] / (counts["episodes_finished"] + envs)
    return counts


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--config", default="configs/rugged.yaml")
    parser.add_argument("--level", choices=("waypoint", "velocity", "attitude", "rotor"), default="velocity")
    parser.add_argument("--env-steps", type=int, default=100_000)
    parser.add_argument("--envs", type=int, default=64)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    args = parser.parse_args()
    counts = run(args.config, args.level, args.env_steps, args.envs, args.seed, dict(parse_set_option(item) for item in args.set))
    print(json.dumps({"config": args.config, "level": args.level, "set": args.set, **counts}, indent=1))


if __name__ == "__main__":
    main()
