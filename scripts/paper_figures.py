"""The paper's scenario (§VI) with the scripted baseline: figures like its Fig. 10, 11 and 12.

    python scripts/paper_figures.py --out figures/ [--config configs/paper.yaml] [--seed 0]

- fig10_formation.png: the formation at several instants along the wall, each with its SHS
  (eqs. 1-4), the set points a_i (eq. 6) and the camera headings (eq. 17);
- fig11_tracking.png: x, y, z of UAV 1 against its set point (the cascade, eqs. 25-34);
- fig12_yaw.png: psi against psi* (eq. 17) for every UAV.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numba
import numpy as np
from matplotlib.patches import Polygon, Wedge

import climb_env
from agents.baseline import FormationBaseline
from climb_env.geometry.wall import Wall
from episode_record import record_episode

INSTANTS = (2.0, 14.0, 26.0, 38.0, 50.0)  #: s, the snapshots of Fig. 10
COLOURS = plt.rcParams["axes.prop_cycle"].by_key()["color"]


def record(config: str, seed: int) -> dict:
    """One baseline episode: times, states, set points, psi*, and snapshots of the SHS."""
    env = climb_env.parallel_env(config)
    pol = FormationBaseline(env)
    obs, _ = env.reset(seed=seed)
    snap_steps = {int(round(t / env.config.control_dt)) for t in INSTANTS}
    snaps: list[dict] = []

    def snapshot(step: int, env, row: dict) -> None:
        if step in snap_steps:
            snaps.append({"t": row["t"], "shs": env.core.shs(0), "pos": row["pos"][:, :2], "yaw": row["yaw"],
                          "set": row["set"][:, :2]})

    out: dict = record_episode(env, pol, obs, snapshot)
    out["snaps"] = snaps
    out["wall"] = env.known_map().wall
    out["config"] = env.config
    return out


def _draw_rock(ax, points: np.ndarray) -> None:
    try:
        rock = Wall(points, check_simple=False).rock_polygon(depth=40.0)
        ax.add_patch(Polygon(rock, closed=True, fc="0.82", ec="none", zorder=0))
    except ValueError:  # a strip that folds too much for a simple rock polygon: the wall line alone
        pass
    ax.plot(points[:, 0], points[:, 1], color="0.25", lw=1.5, zorder=2)


def fig10(rec: dict, path: Path) -> None:
    """Top: the wall and the climber's path with the snapshot instants; bottom: one panel per instant."""
    pts = rec["wall"].points
    c = rec["climber"]
    half = rec["config"].geometry.shs_radius + 2.0
    snaps = rec["snaps"]
    fig = plt.figure(figsize=(3.2 * len(snaps), 8.0))
    grid = fig.add_gridspec(2, len(snaps), height_ratios=(1.3, 1.6))
    top = fig.add_subplot(grid[0, :])
    lo, hi = c.min(axis=0) - half, c.max(axis=0) + half
    strip = pts[np.all((pts >= lo - 10) & (pts <= hi + 10), axis=1)]
    _draw_rock(top, strip)
    top.plot(c[:, 0], c[:, 1], color="C3", lw=3, alpha=0.6, zorder=3, label="climber path")
    for k, snap in enumerate(snaps):
        top.plot(*snap["shs"].climber, marker="*", ms=13, color="C3", mec="k", zorder=6)
        top.annotate(f"{snap['t']:.0f} s", snap["shs"].climber + [0, 2.0], ha="center", fontsize=8, zorder=7)
        top.plot(snap["pos"][:, 0], snap["pos"][:, 1], "o", ms=3, color=COLOURS[k % len(COLOURS)], zorder=5)
    top.set_aspect("equal")
    top.set_xlim(c[:, 0].min() - half, c[:, 0].max() + half)
    top.set_ylim(c[:, 1].min() - 6.0, c[:, 1].max() + 12.0)
    top.set_xlabel("x [m]")
    top.set_ylabel("y [m]")
    top.legend(loc="upper left", fontsize=8)
    for k, snap in enumerate(snaps):
        ax = fig.add_subplot(grid[1, k])
        shs = snap["shs"]
        cc = shs.climber
        near = pts[np.all(np.abs(pts - cc) <= half + 15, axis=1)]
        _draw_rock(ax, near)
        col = COLOURS[k % len(COLOURS)]
        if not shs.empty:
            u = shs.a0 - cc
            start = np.degrees(np.arctan2(u[1], u[0]))
            # The sector runs clockwise from a0; matplotlib's wedge runs ccw from theta1 to theta2.
            ax.add_patch(Wedge(cc, shs.radius, start - np.degrees(shs.alpha), start,
                               fc=col, ec=col, alpha=0.18, lw=1, zorder=1))
        ax.plot(*cc, marker="*", ms=13, color="C3", mec="k", zorder=6)
        p, yaw = snap["pos"], snap["yaw"]
        ax.plot(snap["set"][:, 0], snap["set"][:, 1], "x", color="k", ms=7, mew=1.5, zorder=5)
        ax.plot(p[:, 0], p[:, 1], "o", color=col, ms=7, mec="k", zorder=6)
        ax.quiver(p[:, 0], p[:, 1], np.cos(yaw), np.sin(yaw), color="k", scale=12, width=0.008, zorder=7)
        for i, q in enumerate(p):
            ax.annotate(str(i + 1), q + [0.8, 0.8], fontsize=7, zorder=8)
        ax.set_aspect("equal")
        ax.set_xlim(cc[0] - half, cc[0] + half)
        ax.set_ylim(cc[1] - 0.45 * half, cc[1] + half)
        ax.set_title(f"t = {snap['t']:.0f} s, alpha = {np.degrees(shs.alpha):.0f} deg", fontsize=9)
        ax.tick_params(labelsize=7)
        ax.set_xlabel("x [m]", fontsize=8)
    fig.suptitle("Formation in the safe hovering space along the wall (cf. the paper's Fig. 10): "
                 "o UAVs (arrow: camera yaw), x set points $a_i$, shaded: SHS", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=130)
    plt.close(fig)


def fig11(rec: dict, path: Path) -> None:
    t = rec["t"]
    fig, axes = plt.subplots(3, 1, figsize=(8, 7), sharex=True)
    for k, (ax, label) in enumerate(zip(axes, ("x", "y", "z"))):
        ax.plot(t, rec["set"][:, 0, k], "k--", lw=1.2, label=f"{label}* (set point)")
        ax.plot(t, rec["pos"][:, 0, k], color="C0", lw=1.2, label=label)
        ax.set_ylabel(f"{label} [m]")
        ax.legend(loc="best", fontsize=8)
        ax.grid(alpha=0.3)
    z_c = rec["config"].geometry.climber_height
    axes[2].set_ylim(z_c - 0.5, z_c + 0.5)
    axes[-1].set_xlabel("t [s]")
    fig.suptitle("UAV 1: position against its set point (cf. the paper's Fig. 11)")
    fig.tight_layout()
    fig.savefig(path, dpi=130)
    plt.close(fig)


def fig12(rec: dict, path: Path) -> None:
    t = rec["t"]
    n = rec["yaw"].shape[1]
    fig, axes = plt.subplots(n, 1, figsize=(8, 1.7 * n + 0.8), sharex=True)
    for i, ax in enumerate(np.atleast_1d(axes)):
        star = np.unwrap(rec["psi_star"][:, i])
        # The measured yaw on the same branch as psi*: psi* plus the wrapped tracking error.
        err = np.angle(np.exp(1j * (rec["yaw"][:, i] - rec["psi_star"][:, i])))
        ax.plot(t, np.degrees(star), "k--", lw=1.2, label=r"$\psi^*$")
        ax.plot(t, np.degrees(star + err), color=COLOURS[i % len(COLOURS)], lw=1.2, label=r"$\psi$")
        ax.set_ylabel(f"UAV {i + 1}\n[deg]", fontsize=9)
        ax.grid(alpha=0.3)
        ax.legend(loc="best", fontsize=7)
    np.atleast_1d(axes)[-1].set_xlabel("t [s]")
    fig.suptitle(r"Camera yaw $\psi$ against $\psi^*$ of eq. 17 (cf. the paper's Fig. 12)")
    fig.tight_layout()
    fig.savefig(path, dpi=130)
    plt.close(fig)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--out", type=Path, required=True)
    p.add_argument("--config", default="configs/paper.yaml")
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args()
    numba.set_num_threads(1)
    args.out.mkdir(parents=True, exist_ok=True)
    rec = record(args.config, args.seed)
    fig10(rec, args.out / "fig10_formation.png")
    fig11(rec, args.out / "fig11_tracking.png")
    fig12(rec, args.out / "fig12_yaw.png")
    err = np.linalg.norm(rec["pos"] - rec["set"], axis=-1)
    after = rec["t"] > 5.0
    print(f"tracking error after 5 s: RMS {np.sqrt((err[after] ** 2).mean()):.3f} m, max {err[after].max():.3f} m")
    print(f"figures in {args.out}/")


if __name__ == "__main__":
    main()
