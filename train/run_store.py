"""A training run's folder on disk: checkpoints that are verified before a resume, and logs
that a resume continues without duplicated timesteps.

Layout (all writes go through `evaluation.run_folder`: temporary name, fsync, rename):

    config.yaml          the full TrainConfig; its env_config is `env.yaml` beside it
    env.yaml             the scenario itself (resolved EnvConfig), so the folder resumes anywhere
    wall.csv             a copy of the scenario's wall_file, if it has one
    curve.csv            episode returns per rollout (rewritten whole at each rollout end)
    eval.csv             held-out evaluations (train.callbacks.EvalCallback)
    checkpoint/config.yaml, env.yaml, [wall.csv]   the same, as of the checkpoint (a resume reads these)
    checkpoint/model.zip, vecnormalize.pkl, policy.pt
    checkpoint/manifest.json   written last, in the same transaction as the files above

The manifest is the checkpoint's commit record: the agent-steps done, the SHA-256 of each
checkpoint file, and for each log (curve.csv, eval.csv) the length and SHA-256 of the bytes it
held at that moment. A resume refuses a missing or altered piece, naming it, and cuts each log
back to its recorded bytes: rows logged after the checkpoint are dropped, so the resumed run
logs those timesteps once. The logs only ever grow between checkpoints, so the recorded bytes
stay a prefix of the file.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
from dataclasses import dataclass
from pathlib import Path

from evaluation.run_folder import RunFolder, RunFolderBusy
from train.checkpoint import CHECKPOINT_DIR, MODEL_FILE, POLICY_FILE, VECNORM_FILE
from train.errors import CheckpointError

MANIFEST_FILE = "manifest.json"
MANIFEST_FORMAT = "climb-train-checkpoint/1"
CONFIG_FILE = "config.yaml"
ENV_FILE = "env.yaml"
WALL_FILE = "wall.csv"  #: a copy of the scenario's wall_file, if it has one
CURVE_FILE = "curve.csv"
EVAL_FILE = "eval.csv"
LOG_FILES = (CURVE_FILE, EVAL_FILE)
CURVE_HEADER = "timesteps,ep_return_mean,ep_len_mean"

#: Files that show a folder holds a run (the manifest first: it is the commit record).
RUN_MARKERS = (f"{CHECKPOINT_DIR}/{MANIFEST_FILE}", CONFIG_FILE, CURVE_FILE, EVAL_FILE)
#: Further files of a run, removed with it by --overwrite.
RUN_PRODUCTS = (
    f"{CHECKPOINT_DIR}/{CONFIG_FILE}", f"{CHECKPOINT_DIR}/{ENV_FILE}", f"{CHECKPOINT_DIR}/{WALL_FILE}",
    f"{CHECKPOINT_DIR}/{MODEL_FILE}", f"{CHECKPOINT_DIR}/{VECNORM_FILE}", f"{CHECKPOINT_DIR}/{POLICY_FILE}",
    ENV_FILE, WALL_FILE, "state.json",
)


def sha256_hex(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


@dataclass(frozen=True)
class LogPrefix:
    """The bytes a log held when a checkpoint was taken."""

    size: int
    sha256: str


@dataclass(frozen=True)
class Manifest:
    """What one checkpoint holds (see the module docstring)."""

    timesteps: int
    files: dict[str, str]  #: checkpoint file name -> SHA-256 of its bytes
    logs: dict[str, LogPrefix]  #: log file name -> its recorded prefix

    def to_json(self) -> str:
        return json.dumps({
            "format": MANIFEST_FORMAT,
            "timesteps": self.timesteps,
            "files": self.files,
            "logs": {name: {"size": p.size, "sha256": p.sha256} for name, p in self.logs.items()},
        }, indent=1)


def _log_prefix(path: Path) -> LogPrefix | None:
    if not path.is_file():
        return None
    data = path.read_bytes()
    return LogPrefix(len(data), sha256_hex(data))


def write_checkpoint(run: RunFolder, checkpoint: RunFolder, files: dict[str, bytes], timesteps: int) -> Manifest:
    """Write `files` into the checkpoint folder and the manifest after them, as one transaction."""
    logs = {name: prefix for name in LOG_FILES if (prefix := _log_prefix(run.path / name)) is not None}
    manifest = Manifest(int(timesteps), {name: sha256_hex(data) for name, data in files.items()}, logs)
    with checkpoint.transaction() as tx:
        for name, data in files.items():
            tx.write_bytes(name, data)
        tx.write_text(MANIFEST_FILE, manifest.to_json())
    return manifest


def read_manifest(run_dir: Path) -> Manifest:
    """The last checkpoint's manifest; CheckpointError naming the file if missing or damaged."""
    path = run_dir / CHECKPOINT_DIR / MANIFEST_FILE
    if not path.is_file():
        raise CheckpointError(f"{path} is missing: {run_dir} has no complete checkpoint to resume")
    try:
        data = json.loads(path.read_bytes())
        if data["format"] != MANIFEST_FORMAT:
            raise ValueError(f"format {data['format']!r}")
        timesteps = data["timesteps"]
        if isinstance(timesteps, bool) or not isinstance(timesteps, int) or timesteps < 0:
            raise ValueError(f"timesteps {timesteps!r}")
        files = {str(k): str(v) for k, v in data["files"].items()}
        logs = {str(k): LogPrefix(int(v["size"]), str(v["sha256"])) for k, v in data["logs"].items()}
    except (OSError, ValueError, KeyError, TypeError, AttributeError) as exc:
        raise CheckpointError(f"{path} is damaged ({type(exc).__name__}: {exc}): not a {MANIFEST_FORMAT} manifest") from None
    return Manifest(timesteps, files, logs)


def resume_config_file(run_dir: Path) -> Path:
    """The config a resume reads: the checkpoint's own copy (verified with the rest, see
    `verify_checkpoint`); the run folder's config.yaml is the same text, for reading."""
    return run_dir / CHECKPOINT_DIR / CONFIG_FILE


def verify_checkpoint(run_dir: Path, required: tuple[str, ...]) -> tuple[Manifest, dict[str, bytes]]:
    """The manifest and the verified bytes of every file it lists (each `required` one among them),
    after rolling back a checkpoint a kill cut between its renames (`RunFolder.recover`: the
    previous checkpoint is the one verified).

    Raises CheckpointError naming the first missing or mismatching file, or a log whose
    checkpointed rows were changed or cut.
    """
    with contextlib.suppress(RunFolderBusy):  # a live run holds it: opening the run folder says so
        RunFolder(run_dir / CHECKPOINT_DIR, (MANIFEST_FILE,)).recover()
    manifest = read_manifest(run_dir)
    ckpt = run_dir / CHECKPOINT_DIR
    contents: dict[str, bytes] = {}
    for name in required:
        if name not in manifest.files:
            raise CheckpointError(f"{ckpt / MANIFEST_FILE} lists no {name}, which this run needs to resume")
    for name, digest in manifest.files.items():
        path = ckpt / name
        try:
            data = path.read_bytes()
        except FileNotFoundError:
            raise CheckpointError(f"{path} is missing (the checkpoint of {manifest.timesteps} agent-steps lists it)") from None
        except OSError as exc:
            raise CheckpointError(f"cannot read {path}: {exc.strerror}") from None
        if sha256_hex(data) != digest:
            raise CheckpointError(
                f"{path} does not match the checkpoint's manifest (SHA-256 differs): the file is damaged "
                f"or from another checkpoint"
            )
        contents[name] = data
    for name, prefix in manifest.logs.items():
        path = run_dir / name
        data = path.read_bytes() if path.is_file() else b""
        if len(data) < prefix.size or sha256_hex(data[: prefix.size]) != prefix.sha256:
            raise CheckpointError(
                f"{path} no longer holds the rows logged up to the checkpoint of {manifest.timesteps} agent-steps "
                f"(missing, cut or altered)"
            )
    return manifest, contents


def restore_logs(run: RunFolder, manifest: Manifest) -> int:
    """Cut each log back to its checkpointed bytes; returns the number of rows dropped.

    A log the manifest does not know (written after the checkpoint) is removed.
    """
    dropped = 0
    for name in LOG_FILES:
        path = run.path / name
        if not path.is_file():
            continue
        data = path.read_bytes()
        prefix = manifest.logs.get(name)
        keep = prefix.size if prefix is not None else 0
        if len(data) == keep:
            continue
        # Rows, torn ones included; a log unknown to the manifest also loses its header.
        dropped += max(len(data[keep:].splitlines()) - (1 if prefix is None else 0), 0)
        if prefix is None:
            path.unlink()
        else:
            run.write_bytes(name, data[:keep])
    return dropped


class CurveLog:
    """curve.csv: rows appended in memory, the whole file rewritten atomically each time."""

    def __init__(self, run: RunFolder, name: str = CURVE_FILE) -> None:
        self.run = run
        self.name = name
        path = run.path / name
        self._text = path.read_text() if path.is_file() else f"{CURVE_HEADER}\n"

    def append(self, timesteps: int, ep_return_mean: float, ep_len_mean: float) -> None:
        self._text += f"{int(timesteps)},{float(ep_return_mean)!r},{float(ep_len_mean)!r}\n"
        self.run.write_text(self.name, self._text)

