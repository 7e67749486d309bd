"""`climb-eval`: run a policy on a scenario and report the metrics (`evaluation.metrics`).

    climb-eval --policy {baseline,baseline-nlp,baseline-plus,random,<shipped name>,PATH} --config paper \\
        --episodes 10 --seed 0 --out runs/eval [--overwrite] [--envs 8] [--video] [--json FILE] \\
        [--set key=value ...] [--policy-option key=value ...]
    climb-eval --policy baseline --policy baseline:buffer=0.5 --policy baseline-plus ...   # paired
    climb-eval --verify runs/eval

Episode k runs with seed `seed + k`; `--envs` episodes run together on the batched core
(`evaluation.runner`; the results do not depend on it). With several `--policy` flags (options
per policy: `evaluation.policy_specs`) every policy runs the same seeds, one policy after the
other, and the table and metrics.json compare each with the first (`evaluation.paired`); an
interrupted paired run compares the episodes both policies finished. A trained policy runs in
the scenario with the interface settings its file records (action type, command scales,
observation options, sensors: `evaluation.policy_interface`), said in one line on stderr; a
`--set` that contradicts them, or another number of UAVs, is refused. The output folder is
refused if it holds a run (unless `--overwrite`) and locked while running
(`evaluation.run_folder`). After every finished episode, `steps.csv` (one row per UAV-step)
and `metrics.json` (per-episode metrics and end causes, their means under "metrics" and 95%
Student-t intervals under "intervals", per policy in a paired run (`evaluation.output`),
`steps_rows` and `steps_sha256` for the steps.csv written with it, and `sha256`, its own)
are rewritten together, through temporary files renamed with
interrupts held back, so they always hold the same episodes; at the end `episode_0.png`,
`metrics.png` and with `--video` `episode_0.gif`. `--json FILE` writes a copy of metrics.json
with it, to a new file outside every run folder and checkpoint (`evaluation.json_target`;
with `--overwrite` it may replace an earlier copy). A seed is any integer >= 0, as the API's
reset takes, and the seeds are a lazy range, so any number of episodes starts at once
(`evaluation.seeds`). `--verify DIR` checks both digests (a
changed byte, a truncation, or the files of two runs). Ctrl-C (or SIGTERM) stops the run
after the current step (a second one at once: `evaluation.interrupts`), keeps the finished
episodes, says how many, and exits 130. Every expected failure (bad input, a policy
file that does not fit or is damaged, a busy or occupied folder, a full disk) is one
`error:` line and exit status 2; bad input is found before any episode runs.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import shutil
import sys
from pathlib import Path
from typing import Any, Callable

from evaluation.interrupts import interrupts_at_safe_points
from evaluation.json_target import JsonCopy, check_json_target
from evaluation.run_folder import RunFolder, RunFolderError
from evaluation.seeds import SEED_RANGE, episode_seeds

MARKERS = ("metrics.json", "steps.csv")
VIDEO_FILE = "episode_0.gif"
#: Top-view frames are taken every this many control steps for --video (25 Hz / 5 = 5 fps of sim time).
VIDEO_STRIDE = 5
VIDEO_FPS = 10


class UsageError(Exception):
    """An expected failure: reported as one line, exit status 2."""


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="climb-eval", description=__doc__.split("\n\n")[0])
    p.add_argument("--verify", type=Path, metavar="DIR", default=None,
                   help="only check that DIR's metrics.json and steps.csv are whole and belong together")
    p.add_argument("--policy", action="append", default=[],
                   help="baseline, baseline-nlp, baseline-plus, random, a shipped policy's name, or a policy file / "
                        "run folder, optionally NAME:KEY=VALUE[,KEY=VALUE]; repeat it for a paired comparison")
    p.add_argument("--config", default="paper", help="a packaged scenario's name (paper, rugged) or a YAML path")
    p.add_argument("--episodes", type=int, default=10)
    p.add_argument("--seed", type=int, default=0, help=f"episode k runs with seed + k; {SEED_RANGE}")
    p.add_argument("--out", type=Path, help="output folder (refused if it holds a run)")
    p.add_argument("--overwrite", action="store_true", help="replace the run in --out")
    p.add_argument("--envs", type=int, default=None, help="episodes run together (default: up to 8)")
    p.add_argument("--video", action="store_true", help="write the first episode's top view as a GIF")
    p.add_argument("--json", type=Path, default=None,
                   help="also write metrics.json to this new file, outside run folders (with --overwrite it may "
                        "replace an earlier --json copy)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="config override (repeatable)")
    p.add_argument("--policy-option", action="append", default=[], metavar="[NAME.]KEY=VALUE",
                   help="an option of a scripted policy, e.g. buffer=0.5 or assignment=index; with several "
                        "--policy flags NAME.KEY=VALUE, e.g. baseline-plus.buffer=off")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    return p


def _pairs(items: list[str], flag: str) -> dict[str, Any]:
    from climb_env.config.loading import parse_set_option

    out = {}
    for item in items:
        try:
            key, value = parse_set_option(item)
        except ValueError as exc:
            raise UsageError(str(exc).replace("--set", flag)) from None
        out[key] = value
    return out


def prepare(args: argparse.Namespace) -> tuple[dict[str, Any], dict[str, Any]]:
    """Check every input, build each policy's env (B = 1, for the video: the scenario with the
    interface settings the policy needs, `evaluation.policy_interface`) and the policies, both
    by label in the order given; UsageError naming the culprit."""
    import climb_env
    from climb_env.config.packaged import looks_like_name
    from evaluation.policy_interface import fit_scenario
    from evaluation.policy_specs import parse_policy_specs
    from evaluation.registry import known_policy_names, make_policy, policy_interface
    from evaluation.runner import DEFAULT_ENVS, check_record_memory

    try:
        episode_seeds(args.seed, args.episodes)
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    if args.envs is not None and args.envs < 1:
        raise UsageError(f"--envs must be >= 1, got {args.envs}")
    if args.json is not None:
        check_json_target(args.json, args.out, args.overwrite)
    overrides = {k.replace(".", "__"): v for k, v in _pairs(args.set, "--set").items()}
    config = str(args.config)
    if not looks_like_name(config) and not Path(config).is_file():
        raise UsageError(f"--config {config}: no such file")
    try:
        env = climb_env.parallel_env(config, **overrides)
        check_record_memory(env.config, min(args.episodes, args.envs or DEFAULT_ENVS))
    except (ValueError, TypeError, OSError) as exc:
        raise UsageError(f"--config {config}: {exc}") from None
    given = {k.replace("__", ".") for k in overrides}
    envs, policies, notes = {}, {}, []
    try:
        specs = parse_policy_specs(args.policy, args.policy_option, known_policy_names())
        for spec in specs:
            fitted = fit_scenario(policy_interface(spec.name), env.config, given, f"policy {spec.label}")
            if fitted.applied:
                notes.append(f"climb-eval: policy {spec.label} flies at {fitted.describe()}: applied")
            own = climb_env.parallel_env(fitted.config) if fitted.applied else env
            policy = make_policy(spec.name, own.config, spec.options)
            policy.bind(own.core)  # a planner that cannot drive this scenario says so now
            envs[spec.label], policies[spec.label] = own, policy
    except (ValueError, OSError) as exc:
        raise UsageError(str(exc)) from None
    for note in notes:  # once every input is good: a refused run prints its error line only
        print(note, file=sys.stderr)
    if len(policies) == 1:  # a run of one policy is labelled as it was given (its metrics.json "policy")
        envs, policies = {args.policy[0]: own}, {args.policy[0]: policy}
    return envs, policies


class Output:
    """metrics.json and steps.csv in the run folder, rewritten together after each episode.

    `labels`: the policies' labels; with more than one, a paired run (`evaluation.output`)."""

    def __init__(self, folder: RunFolder, args: argparse.Namespace, control_dt: float, labels: list[str]) -> None:
        from evaluation.output import csv_header

        self.folder, self.args, self.control_dt = folder, args, control_dt
        self.labels = labels if len(labels) > 1 else None
        self.episodes: list[dict] = []
        self.rows = 0
        self.printed = False  #: the final table was printed
        self.json = None if args.json is None else JsonCopy(args.json, args.out, args.overwrite)
        self.steps_hash = hashlib.sha256(csv_header(paired=self.labels is not None))  # of the committed steps.csv
        who = {"policy": labels[0]} if self.labels is None else {}  # a paired document lists "policies"
        self.run = {
            **who, "policy_options": list(args.policy_option), "config": str(args.config),
            "overrides": list(args.set), "seed": args.seed, "episodes_requested": args.episodes,
        }

    def _document(self, episodes: list[dict], rows: int, steps_sha256: str) -> dict:
        from evaluation.output import results_document

        return results_document(self.run, episodes, rows, steps_sha256, self.labels)

    def document(self) -> dict:
        return self._document(self.episodes, self.rows, self.steps_hash.hexdigest())

    def add(self, index: int, seed: int, record: Any, metrics: dict, label: str) -> None:
        """Commit one more finished episode of policy `label`: steps.csv, then metrics.json, renamed together."""
        from climb_env.sim.task import END_CAUSES
        from evaluation.output import csv_header, csv_rows

        policy = None if self.labels is None else self.labels.index(label)
        rows = csv_rows(record, index, self.control_dt, policy)
        causes = [END_CAUSES[c] for c in record.end_cause.tolist()]
        entry = {"episode": index, "seed": seed, "steps": len(record.positions), "end_causes": causes, "metrics": metrics}
        if policy is not None:
            entry = {"policy": label, **entry}
        episodes = [*self.episodes, entry]
        total = self.rows + record.positions.shape[0] * record.positions.shape[1]
        steps_hash = self.steps_hash.copy()
        steps_hash.update(rows)
        text = json.dumps(self._document(episodes, total, steps_hash.hexdigest()), indent=2).encode()
        committed = self.folder.path / "steps.csv"

        def fill_steps(f: Any) -> None:
            if self.episodes:
                with open(committed, "rb") as old:
                    shutil.copyfileobj(old, f)
            else:
                f.write(csv_header(paired=self.labels is not None))
            f.write(rows)

        tx = None
        try:
            with self.folder.transaction() as tx:
                tx.write("steps.csv", fill_steps)
                tx.write_bytes("metrics.json", text)  # the commit record: renamed last
        finally:
            # Also when an interrupt held back during the renames is raised as they end.
            if tx is not None and tx.committed:
                self.episodes, self.rows, self.steps_hash = episodes, total, steps_hash
        if self.json is not None:
            self.json.write(text)


def evaluate(args: argparse.Namespace, envs: dict[str, Any], policies: dict[str, Any], folder: RunFolder) -> int:
    """Run the episodes of every policy (by label, each in its env) into `folder`, one policy
    after the other; 0, or 130 when interrupted."""
    from evaluation.output import print_table

    first = next(iter(envs.values()))  # the control rate is no interface setting: every env has it
    out = Output(folder, args, first.config.control_dt, list(policies))
    bars: list = []
    try:
        with interrupts_at_safe_points() as check:
            _run(args, envs, policies, folder, out, bars, check)
    except KeyboardInterrupt:
        for bar in bars:
            bar.close()
        print(f"\nclimb-eval: interrupted; {len(out.episodes)} finished episode(s) are in {folder.path}",
              file=sys.stderr)
        if out.episodes and not out.printed:
            print_table(out.document())
        return 130
    except RunFolderError as exc:
        raise UsageError(f"{exc} ({len(out.episodes)} finished episode(s) kept in {folder.path})") from None
    print(f"results in {folder.path}/ (metrics.json, steps.csv, plots)")
    return 0


def _run(args: argparse.Namespace, envs: dict[str, Any], policies: dict[str, Any], folder: RunFolder,
         out: Output, bars: list, check: Callable[[], None]) -> None:
    """The episodes, the table, the plots and the video (of the first policy, in its env);
    `check()` after every step is where an interrupt may land."""
    from tqdm import tqdm

    from evaluation.output import print_table, write_plots
    from evaluation.runner import metrics_of, run_episodes

    env = next(iter(envs.values()))
    seeds = episode_seeds(args.seed, args.episodes)
    frames: list = []
    first = None
    renderer: list = []

    def after_step(steps: Any, set_points: Any) -> None:
        check()

    def render(steps: Any, set_points: Any) -> None:
        check()
        if (steps[0] - 1) % VIDEO_STRIDE == 0:
            if not renderer:
                from climb_env.render import TopViewRenderer

                renderer.append(TopViewRenderer())
            sp = None if set_points is None else set_points[0, :, :2]
            frames.append(renderer[0].render(env.top_view_frame(set_points=sp)))

    for number, (label, policy) in enumerate(policies.items()):
        cfg = envs[label].config
        bars.append(tqdm(total=args.episodes, desc=label, unit="ep", disable=args.no_progress, file=sys.stderr))
        batches = [(seeds, dict(num_envs=args.envs, on_step=after_step))]
        if args.video and number == 0:  # the first policy's first episode, on the env's own core (B = 1)
            batches = [(seeds[:1], dict(core=env.core, on_step=render)), (seeds[1:], batches[0][1])]
        for batch, how in batches:
            for done in run_episodes(cfg, policy, batch, **how):
                index = done.seed - args.seed
                out.add(index, done.seed, done.record, metrics_of(cfg, done.record), label)
                first = done.record if index == 0 and number == 0 else first
                bars[-1].update(1)
        bars[-1].close()
    doc = out.document()
    print_table(doc)
    out.printed = True
    write_plots(folder, first, doc["episodes"], env.config)
    if frames:
        import imageio.v2 as imageio

        with folder.staged(VIDEO_FILE) as tmp:
            imageio.mimsave(tmp, frames, format="GIF", duration=1.0 / VIDEO_FPS, loop=0)


def verify(path: Path) -> int:
    """`--verify DIR`: 0 and one line if the run is whole, else one error line and 2."""
    from evaluation.output import RunDamaged, verify_run

    try:
        doc = verify_run(path)
    except RunDamaged as exc:
        print(f"climb-eval: error: {exc}", file=sys.stderr)
        return 2
    print(f"{path}: {doc['episodes_done']} episode(s), metrics.json and steps.csv whole and in agreement")
    return 0


def main(argv: list[str] | None = None) -> int:
    """The console entry point; returns the exit status (0 ok, 2 an expected failure, 130 interrupted)."""
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.verify is not None:
        return verify(args.verify)
    if not args.policy or args.out is None:
        parser.error("--policy and --out are required (or --verify DIR)")
    import numba

    from evaluation.output import PLOT_FILES

    # A few environments of a few UAVs: numba's threads only contend (25x slower on a loaded 2-core box).
    numba.set_num_threads(1)
    try:
        with interrupts_at_safe_points():  # numba compiles while a policy binds: no interrupt inside
            envs, policies = prepare(args)
        with RunFolder(args.out, MARKERS, overwrite=args.overwrite, resumable=False,
                       products=(*PLOT_FILES, VIDEO_FILE)) as folder:
            return evaluate(args, envs, policies, folder)
    except (UsageError, RunFolderError) as exc:
        lines = str(exc).strip().splitlines() or [""]
        # One line: a library's multi-line message keeps its first line only.
        print(f"climb-eval: error: {lines[0][:400]}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("\nclimb-eval: interrupted before any episode ran", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
