"""One scripted episode recorded for the figure scripts (scripts/paper_figures.py, fig11_baseline_plus.py)."""

from __future__ import annotations

from typing import Any, Callable

import numpy as np

from climb_env.env import ClimbParallelEnv
from climb_env.flight import dynamics


def record_episode(env: ClimbParallelEnv, policy: Any, obs: dict,
                   after_step: Callable[[int, ClimbParallelEnv, dict], None] | None = None) -> dict[str, np.ndarray]:
    """Run `policy` (its `act(obs)`, then its `offsets`: set points relative to the climber) on the
    reset `env` to the episode's end. Per step, after it: the time `t`, UAV positions `pos`, yaws
    `yaw`, world set points `set`, body rates `rates`, the climber `climber`, and `psi_star` when
    the policy has `yaw_set_points`. `after_step(step, env, last_row)` may record more."""
    dt = env.config.control_dt
    out: dict[str, list] = {"t": [], "pos": [], "yaw": [], "set": [], "rates": [], "climber": []}
    has_yaw = hasattr(policy, "yaw_set_points")
    if has_yaw:
        out["psi_star"] = []
    step = 0
    while env.agents:
        act = policy.act(obs)
        offsets = policy.offsets.copy()
        if has_yaw:
            out["psi_star"].append(policy.yaw_set_points.copy())
        obs, *_ = env.step(act)
        step += 1
        km, state = env.known_map(), env.core.state
        row = {"t": step * dt, "pos": state[:, dynamics.POS].copy(), "yaw": state[:, dynamics.EULER][:, 2].copy(),
               "set": np.c_[km.climber + offsets[:, :2], km.climber_height + offsets[:, 2]],
               "rates": state[:, dynamics.RATES].copy(), "climber": km.climber.copy()}
        for key, value in row.items():
            out[key].append(value)
        if after_step is not None:
            after_step(step, env, row)
    return {k: np.array(v) for k, v in out.items()}
