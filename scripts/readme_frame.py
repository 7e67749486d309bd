"""The README's picture: one frame of the env's own `render_mode="rgb_array"` top view.

The paper's scenario, the scripted baseline flying it for a few seconds (so the formation has
formed inside the safe hovering space), then `env.render()` saved as a PNG.

    python scripts/readme_frame.py --out docs/figures/frame.png [--config paper] [--seed 3] [--seconds 12]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import imageio.v3 as iio

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import climb_env  # noqa: E402
from agents.baseline import FormationBaseline  # noqa: E402


def frame_after(config: str, seed: int, seconds: float):  # noqa: ANN201 (an H x W x 3 uint8 array)
    """The rgb_array frame after `seconds` of the baseline on the episode of `seed`."""
    env = climb_env.parallel_env(config, render_mode="rgb_array")
    obs, _ = env.reset(seed=seed)
    policy = FormationBaseline(env)
    for _ in range(int(round(seconds / env.config.control_dt))):
        if not env.agents:
            raise RuntimeError(f"the episode of seed {seed} ended before {seconds} s: pick another --seed")
        obs, *_ = env.step(policy.act(obs))
    return env.render()


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("docs/figures/frame.png"))
    parser.add_argument("--config", default="paper", help="a packaged scenario's name or a YAML path")
    parser.add_argument("--seed", type=int, default=3)
    parser.add_argument("--seconds", type=float, default=12.0, help="flight time before the frame")
    args = parser.parse_args(argv)
    frame = frame_after(args.config, args.seed, args.seconds)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    iio.imwrite(args.out, frame)
    print(f"wrote {args.out} ({frame.shape[1]} x {frame.shape[0]} px)")


if __name__ == "__main__":
    main()
