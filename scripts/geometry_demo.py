"""The geometry demo (`make figures`): wall -> SHS -> formation -> top-view PNG.

Generates a wall from a seed, puts the climber mid-wall, computes the safe
hovering space (eqs. 1-4), plans the five-agent formation with the paper's
heuristic and with the NLP (eqs. 10-16), draws both, and prints the sector
angle and the distances.

    python scripts/geometry_demo.py --out demo_out [--seed 0]
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import dataclass
from pathlib import Path

import imageio.v3 as iio
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from agents.formation import Formation, plan_formation  # noqa: E402
from climb_env.render import TopViewFrame, TopViewRenderer  # noqa: E402
from climb_env.geometry.shs import compute_shs  # noqa: E402
from climb_env.geometry.generator import generate_wall
from climb_env.geometry.wall import Wall, segments_intersect  # noqa: E402


@dataclass(frozen=True)
class DemoParams:
    """The paper's scenario (SPEC §8): five agents, dc = 5, da = 3, l = 20 m."""

    n_agents: int = 5
    dc: float = 5.0
    da: float = 3.0
    radius: float = 20.0
    camera_half_fov_deg: float = 30.0
    rock_depth: float = 5.0
    #: Sight lines start this far from the climber, who stands on the wall itself.
    sight_clearance: float = 1e-3


def occluded(wall: Wall, climber: np.ndarray, uavs: np.ndarray, clearance: float) -> np.ndarray:
    """Whether the segment UAV -> climber crosses the wall (batched over UAVs and segments)."""
    if uavs.shape[0] == 0:
        return np.zeros(0, dtype=bool)
    to_c = climber - uavs
    length = np.linalg.norm(to_c, axis=1, keepdims=True)
    end = climber - clearance * to_c / length  # stop just short of the climber's own wall point
    pts = wall.points
    hit = segments_intersect(uavs[:, None, :], end[:, None, :], pts[None, :-1, :], pts[None, 1:, :])
    return hit.any(axis=1)


def frame_for(wall: Wall, shs, plan: Formation, p: DemoParams, title: str) -> TopViewFrame:
    c = shs.climber
    return TopViewFrame(
        wall=wall.points,
        climber=c,
        uav_positions=plan.positions,
        uav_yaws=plan.yaws,
        occluded=occluded(wall, c, plan.positions, p.sight_clearance),
        camera_half_fov=np.radians(p.camera_half_fov_deg),
        sector_radius=0.0 if shs.empty else shs.radius,
        sector_a0=shs.a0 - c if not shs.empty else np.array([1.0, 0.0]),
        sector_alpha=0.0 if shs.empty else shs.alpha,
        rock=wall.rock_polygon(p.rock_depth),
        title=title,
    )


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, required=True, help="output directory")
    parser.add_argument("--seed", type=int, default=0, help="wall seed (>= 0)")
    args = parser.parse_args(argv)
    p = DemoParams()

    wall = generate_wall(args.seed)
    climber = wall.point_at(0.5 * wall.length)
    shs = compute_shs(wall, climber, p.radius)

    print(f"wall seed {args.seed}: {wall}; climber at ({climber[0]:.2f}, {climber[1]:.2f})")
    print(f"SHS: alpha = {np.degrees(shs.alpha):.2f} deg, radius {shs.radius:g} m" + (" (EMPTY)" if shs.empty else ""))
    renderer = TopViewRenderer(640, 480)
    images = []
    for method in ("heuristic", "nlp"):
        plan = plan_formation(shs, p.n_agents, p.dc, p.da, method=method)
        dist = ", ".join(f"{d:.3f}" for d in plan.distances)
        status = "feasible" if plan.feasible else f"INFEASIBLE: {plan.reason}"
        print(f"{method:9s}: d = ({dist}), J = {plan.distances.sum():.3f} m, {status}")
        title = (
            f"seed {args.seed}, {method}: alpha = {np.degrees(shs.alpha):.1f} deg, "
            f"J = {plan.distances.sum():.2f} m" + ("" if plan.feasible else " (infeasible)")
        )
        images.append(renderer.render(frame_for(wall, shs, plan, p, title)))

    args.out.mkdir(parents=True, exist_ok=True)
    path = args.out / "geometry_demo.png"
    iio.imwrite(path, np.concatenate(images, axis=1))
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
