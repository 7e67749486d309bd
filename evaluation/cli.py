"""`climb-eval`: run a policy on a scenario and report the metrics (`evaluation.metrics`).

    climb-eval --policy {baseline,baseline-nlp,random,PATH} --config configs/paper.yaml \\
        --episodes 10 --seed 0 --out runs/eval [--video] [--json FILE] [--set key=value ...]

Episode k runs with seed `seed + k`. Writes to the output folder, after every
episode and atomically (a temporary file then a rename, so Ctrl-C leaves the
finished episodes' results whole): `metrics.json` (per-episode metrics, their
means under "metrics" and 95% Student-t intervals under "intervals") and
`steps.csv` (one row per UAV-step); at the end `episode_0.png` (the first
episode over time) and `metrics.png` (each metric per episode), and with
`--video` `episode_0.gif` (the first episode's top view). Bad input (an unknown
policy, a missing or mismatched checkpoint, a bad config or --set, an
unwritable folder) exits with status 2 and one line naming the culprit, before
any episode runs.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

import numpy as np

from evaluation.metrics import METRIC_KEYS, EpisodeRecord, episode_metrics, summarize

BUILTIN_POLICIES = ("baseline", "baseline-nlp", "baseline-plus", "random")
CSV_COLUMNS = (
    "episode", "step", "time", "uav", "x", "y", "z", "yaw", "set_x", "set_y", "set_z",
    "distance", "nearest_uav", "wall_clearance", "occluded", "in_fov", "reward",
)
#: Top-view frames are taken every this many control steps for --video (25 Hz / 5 = 5 fps of sim time).
VIDEO_STRIDE = 5
VIDEO_FPS = 10


class UsageError(Exception):
    """Bad command-line input: reported as one line, exit status 2."""


@dataclass
class PolicyRunner:
    """A policy behind one interface: reset(), act(obs dict) -> action dict, offsets (N, 3) or None."""

    name: str
    act: Callable[[dict[str, np.ndarray]], dict[str, np.ndarray]]
    reset: Callable[[int], None]
    offsets: Callable[[], np.ndarray | None]


def make_policy(name: str, env: Any, options: dict[str, Any] | None = None) -> PolicyRunner:
    """The named policy (or a checkpoint at the path `name`) for `env`; UsageError on bad input.

    `options` are `agents.baseline.BaselineParams` fields, for the baselines only.
    """
    names = env.possible_agents
    options = options or {}
    if name == "baseline-plus":
        from agents.baseline_plus import BaselinePlus, make_params

        try:
            plus = BaselinePlus(env, make_params(options))
        except (ValueError, TypeError) as exc:
            raise UsageError(f"--policy {name}: {exc}") from None
        return PolicyRunner(name, plus.act, lambda seed: plus.reset(), lambda: plus.offsets)
    if options and name not in ("baseline", "baseline-nlp"):
        raise UsageError(f"--policy-option applies to the baselines only, not to {name!r}")
    if name in ("baseline", "baseline-nlp"):
        from dataclasses import fields

        from agents.baseline import BaselineParams, FormationBaseline

        known = {f.name for f in fields(BaselineParams)} - {"method"}
        unknown = sorted(set(options) - known)
        if unknown:
            raise UsageError(f"--policy-option {unknown[0]}: unknown (allowed: {', '.join(sorted(known))})")
        try:
            params = BaselineParams(method="nlp" if name == "baseline-nlp" else "heuristic", **options)
            base = FormationBaseline(env, params)
        except (ValueError, TypeError) as exc:
            raise UsageError(f"--policy {name}: {exc}") from None
        return PolicyRunner(name, base.act, lambda seed: base.reset(), lambda: base.offsets)
    if name == "random":
        rng = [np.random.default_rng(0)]

        def reset(seed: int) -> None:
            rng[0] = np.random.default_rng(seed)

        def act(obs: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
            return {a: rng[0].uniform(-1.0, 1.0, 4).astype(np.float32) for a in names if a in obs}

        return PolicyRunner(name, act, reset, lambda: None)
    path = Path(name)
    if not path.exists():
        raise UsageError(
            f"--policy {name!r}: not one of {', '.join(BUILTIN_POLICIES)} and no such checkpoint file"
        )
    try:
        from train.checkpoint import load_policy
    except ImportError as exc:
        raise UsageError(f"--policy {name}: checkpoints need train.checkpoint.load_policy ({exc})") from None
    try:
        learned = load_policy(path, env.config)
    except (ValueError, OSError) as exc:
        raise UsageError(f"--policy {name}: {exc}") from None

    def act_learned(obs: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        stacked = np.stack([np.asarray(obs[a]) for a in names])
        out = np.asarray(learned.act(stacked))
        return {a: out[i] for i, a in enumerate(names) if a in obs}

    return PolicyRunner(str(path), act_learned, lambda seed: None, lambda: None)


# ------------------------------------------------------------------ episodes
def run_episode(env: Any, policy: PolicyRunner, seed: int, frames: list | None = None) -> tuple[EpisodeRecord, np.ndarray]:
    """One episode; returns its record and the per-UAV-step CSV rows (without the episode column)."""
    from climb_env.flight import dynamics
    from climb_env.sim.core import MAX_TILT

    cfg, core = env.config, env.core
    obs, _ = env.reset(seed=seed)
    policy.reset(seed)
    N = cfg.n_agents
    z_c = cfg.geometry.climber_height
    touch = cfg.safety.uav_radius + cfg.safety.contact_margin
    cols: dict[str, list] = {k: [] for k in ("pos", "yaw", "rates", "climber", "occ", "fov", "rew", "alpha",
                                            "a0", "set", "dist", "near", "clear")}
    contact = np.zeros(N, dtype=bool)
    renderer = None
    if frames is not None:
        from climb_env.render import TopViewRenderer

        renderer = TopViewRenderer()
    step = 0
    while env.agents:
        actions = policy.act(obs)
        offsets = policy.offsets()
        obs, rew, term, _, info = env.step(actions)
        state = core.state
        c, _ = core.climber_now()
        shs = core.shs(0)
        eye = np.r_[core.climber_eye()[0], z_c]
        infos = [info[a] for a in env.possible_agents]
        clear = np.array([i["wall_clearance"] for i in infos])
        terminated = np.array([term[a] for a in env.possible_agents])
        euler = state[:, dynamics.EULER]
        rel = state[:, dynamics.POS] - eye
        lost = (np.hypot(rel[:, 0], rel[:, 1]) > cfg.safety.lost_distance) | (np.abs(rel[:, 2]) > cfg.safety.altitude_band)
        flipped = (np.abs(euler[:, :2]) > MAX_TILT).any(axis=1)
        # A termination that is neither lost nor flipped is a wall contact (touching, or crossing the wall).
        contact |= (clear < touch) | (terminated & ~lost & ~flipped)
        cols["pos"].append(state[:, dynamics.POS].copy())
        cols["yaw"].append(euler[:, 2].copy())
        cols["rates"].append(state[:, dynamics.RATES].copy())
        cols["climber"].append(eye)
        cols["occ"].append([i["occluded"] for i in infos])
        cols["fov"].append([i["in_fov"] for i in infos])
        cols["rew"].append([rew[a] for a in env.possible_agents])
        cols["alpha"].append(shs.alpha)
        cols["a0"].append(shs.a0)
        cols["set"].append(None if offsets is None else np.c_[c[0] + offsets[:, :2], z_c + offsets[:, 2]])
        cols["dist"].append([i["distance_to_climber"] for i in infos])
        cols["near"].append([i["nearest_uav"] for i in infos])
        cols["clear"].append(clear)
        if renderer is not None and step % VIDEO_STRIDE == 0:
            sp = None if offsets is None else cols["set"][-1][:, :2]
            frames.append(renderer.render(env.top_view_frame(set_points=sp)))
        step += 1
    has_set = all(s is not None for s in cols["set"])
    rec = EpisodeRecord(
        positions=np.array(cols["pos"]), yaws=np.array(cols["yaw"]), body_rates=np.array(cols["rates"]),
        climber=np.array(cols["climber"]), occluded=np.array(cols["occ"], dtype=bool),
        in_fov=np.array(cols["fov"], dtype=bool), contact=contact, rewards=np.array(cols["rew"]),
        shs_alpha=np.array(cols["alpha"]), shs_a0=np.array(cols["a0"]),
        set_points=np.array(cols["set"]) if has_set else None,
    )
    T = len(rec.positions)
    sets = rec.set_points if has_set else np.full((T, N, 3), np.nan)
    rows = np.column_stack([
        np.repeat(np.arange(1, T + 1), N), np.repeat(np.arange(1, T + 1) * cfg.control_dt, N), np.tile(np.arange(N), T),
        rec.positions.reshape(-1, 3), rec.yaws.reshape(-1), sets.reshape(-1, 3), np.array(cols["dist"]).reshape(-1),
        np.array(cols["near"]).reshape(-1), np.array(cols["clear"]).reshape(-1), rec.occluded.reshape(-1),
        rec.in_fov.reshape(-1), rec.rewards.reshape(-1),
    ])
    return rec, rows


# ------------------------------------------------------------------ output
def atomic_write_text(path: Path, text: str) -> None:
    """Write through a temporary file in the same folder, then rename (atomic on POSIX)."""
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(text)
    os.replace(tmp, path)


def append_csv_atomic(path: Path, rows: np.ndarray, episode: int) -> None:
    """Append the rows of one episode to `path`: copy, append, rename, so the file is never half-written."""
    tmp = path.with_name(f".{path.name}.tmp")
    if path.exists():
        shutil.copyfile(path, tmp)
        mode = "a"
    else:
        mode = "w"
    with open(tmp, mode) as f:
        if mode == "w":
            f.write(",".join(CSV_COLUMNS) + "\n")
        np.savetxt(f, np.column_stack([np.full(len(rows), episode), rows]), delimiter=",", fmt="%.6g")
    os.replace(tmp, path)


def results_document(args: argparse.Namespace, episodes: list[dict]) -> dict:
    summary = summarize([e["metrics"] for e in episodes])
    return {
        "policy": args.policy, "policy_options": list(args.policy_option), "config": str(args.config),
        "overrides": list(args.set), "seed": args.seed,
        "episodes_requested": args.episodes, "episodes_done": len(episodes),
        "metrics": {k: summary[k]["mean"] for k in METRIC_KEYS},
        "intervals": summary,
        "episodes": episodes,
    }


def print_table(doc: dict) -> None:
    from rich.console import Console
    from rich.table import Table

    table = Table(title=f"{doc['policy']} on {doc['config']}: {doc['episodes_done']} episode(s), mean and 95% interval")
    table.add_column("metric")
    table.add_column("mean", justify="right")
    table.add_column("95% interval", justify="right")
    for key in METRIC_KEYS:
        s = doc["intervals"][key]
        mean = "-" if s["mean"] is None else f"{s['mean']:.4g}"
        ci = "-" if s["low"] is None else f"[{s['low']:.4g}, {s['high']:.4g}]"
        table.add_row(key, mean, ci)
    Console().print(table)


def write_plots(out: Path, rec: EpisodeRecord, episodes: list[dict], cfg: Any) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t = np.arange(1, len(rec.positions) + 1) * cfg.control_dt
    dist = np.linalg.norm(rec.positions - rec.climber[:, None, :], axis=-1)
    n = rec.positions.shape[1]
    diff = rec.positions[:, :, None, :] - rec.positions[:, None, :, :]
    pair = np.linalg.norm(diff, axis=-1) + np.where(np.eye(n, dtype=bool), np.inf, 0.0)
    fig, ax = plt.subplots(3, 1, figsize=(8, 8), sharex=True)
    ax[0].plot(t, dist, lw=1)
    ax[0].axhline(cfg.geometry.dc, color="k", ls="--", lw=1, label="dc")
    ax[0].axhline(cfg.geometry.shs_radius, color="k", ls=":", lw=1, label="l")
    ax[0].set_ylabel("distance to climber [m]")
    ax[0].legend(loc="upper right", fontsize=8)
    ax[1].plot(t, pair.min(axis=(1, 2)), color="C3", lw=1)
    ax[1].axhline(cfg.geometry.da, color="k", ls="--", lw=1, label="da")
    ax[1].set_ylabel("closest UAV pair [m]")
    ax[1].legend(loc="upper right", fontsize=8)
    ax[2].plot(t, (~rec.occluded & rec.in_fov).sum(axis=1), color="C2", lw=1)
    ax[2].set_ylabel("cameras seeing the climber")
    ax[2].set_xlabel("t [s]")
    fig.suptitle("episode 0")
    fig.tight_layout()
    fig.savefig(out / "episode_0.png", dpi=110)
    plt.close(fig)

    keys = [k for k in METRIC_KEYS if any(e["metrics"][k] is not None for e in episodes)]
    cols = 4
    rows = -(-len(keys) // cols)
    fig, axes = plt.subplots(rows, cols, figsize=(3 * cols, 2.2 * rows))
    for a, key in zip(axes.flat, keys):
        vals = [e["metrics"][key] for e in episodes]
        a.plot(range(len(vals)), [np.nan if v is None else v for v in vals], "o-", ms=3)
        a.set_title(key, fontsize=8)
        a.tick_params(labelsize=7)
    for a in list(axes.flat)[len(keys):]:
        a.axis("off")
    fig.supxlabel("episode", fontsize=8)
    fig.tight_layout()
    fig.savefig(out / "metrics.png", dpi=110)
    plt.close(fig)


# ------------------------------------------------------------------ CLI
def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="climb-eval", description=__doc__.split("\n\n")[0])
    p.add_argument("--policy", required=True, help=f"{', '.join(BUILTIN_POLICIES)} or a checkpoint path")
    p.add_argument("--config", default="configs/paper.yaml", help="scenario YAML")
    p.add_argument("--episodes", type=int, default=10)
    p.add_argument("--seed", type=int, default=0, help="episode k runs with seed + k")
    p.add_argument("--out", type=Path, required=True, help="output folder")
    p.add_argument("--video", action="store_true", help="write the first episode's top view as a GIF")
    p.add_argument("--json", type=Path, default=None, help="also write metrics.json here")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="config override (repeatable)")
    p.add_argument("--policy-option", action="append", default=[], metavar="KEY=VALUE",
                   help="a BaselineParams field for the baselines, e.g. buffer=0.5 or assignment=index")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    return p


def prepare(args: argparse.Namespace) -> tuple[Any, PolicyRunner]:
    """Check every input and build the env and policy; UsageError naming the culprit."""
    import climb_env
    from climb_env.config.loading import parse_set_option

    if args.episodes < 1:
        raise UsageError(f"--episodes must be >= 1, got {args.episodes}")
    overrides = {}
    for item in args.set:
        try:
            key, value = parse_set_option(item)
        except ValueError as exc:
            raise UsageError(str(exc)) from None
        overrides[key.replace(".", "__")] = value
    if not Path(args.config).is_file():
        raise UsageError(f"--config {args.config}: no such file")
    try:
        env = climb_env.parallel_env(str(args.config), **overrides)
    except (ValueError, TypeError, OSError) as exc:
        raise UsageError(f"--config {args.config}: {exc}") from None
    options = {}
    for item in args.policy_option:
        try:
            key, value = parse_set_option(item)
        except ValueError as exc:
            raise UsageError(str(exc).replace("--set", "--policy-option")) from None
        options[key] = value
    policy = make_policy(args.policy, env, options)
    for target in [args.out] + ([args.json.parent] if args.json is not None else []):
        try:
            target.mkdir(parents=True, exist_ok=True)
            probe = target / ".climb-eval-write-test"
            probe.write_text("")
            probe.unlink()
        except OSError as exc:
            raise UsageError(f"output folder {target}: not writable ({exc.strerror or exc})") from None
    return env, policy


def main(argv: list[str] | None = None) -> int:
    """The console entry point; returns the exit status (0 ok, 2 bad input, 130 interrupted)."""
    args = build_parser().parse_args(argv)
    import numba

    # One environment of a few UAVs: numba's threads only contend (25x slower on a loaded 2-core box).
    numba.set_num_threads(1)
    try:
        env, policy = prepare(args)
    except UsageError as exc:
        lines = str(exc).strip().splitlines() or [""]
        # One line: a library's multi-line message keeps its first line only.
        print(f"climb-eval: error: {lines[0][:400]}", file=sys.stderr)
        return 2
    out: Path = args.out
    csv_path = out / "steps.csv"
    if csv_path.exists():
        csv_path.unlink()  # a fresh run; the CSV is appended per episode
    from tqdm import tqdm

    episodes: list[dict] = []
    first: EpisodeRecord | None = None
    frames: list | None = [] if args.video else None
    cfg = env.config
    status = 0
    bar = tqdm(total=args.episodes, desc=f"{args.policy}", unit="ep", disable=args.no_progress, file=sys.stderr)
    try:
        for k in range(args.episodes):
            seed = args.seed + k
            rec, rows = run_episode(env, policy, seed, frames if k == 0 else None)
            m = episode_metrics(rec, cfg.geometry.dc, cfg.geometry.da, cfg.geometry.shs_radius,
                                cfg.camera.focal_px, cfg.camera.pixel_noise)
            episodes.append({"episode": k, "seed": seed, "steps": len(rec.positions), "metrics": m})
            append_csv_atomic(csv_path, rows, k)
            doc = results_document(args, episodes)
            text = json.dumps(doc, indent=2)
            atomic_write_text(out / "metrics.json", text)
            if args.json is not None:
                atomic_write_text(args.json, text)
            first = first if first is not None else rec
            bar.update(1)
    except KeyboardInterrupt:
        status = 130
        print(f"\nclimb-eval: interrupted; {len(episodes)} finished episode(s) are in {out}", file=sys.stderr)
    finally:
        bar.close()
    if not episodes:
        return status
    print_table(results_document(args, episodes))
    if status == 0:
        write_plots(out, first, episodes, cfg)
        if frames:
            import imageio.v2 as imageio

            imageio.mimsave(out / "episode_0.gif", frames, duration=1.0 / VIDEO_FPS, loop=0)
    print(f"results in {out}/ (metrics.json, steps.csv{', plots' if status == 0 else ''})")
    return status


if __name__ == "__main__":
    sys.exit(main())
