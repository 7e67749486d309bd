"""Issue 25's hostile climb-eval commands: each is one `climb-eval: error:` line naming the
culprit, exit 2, before any folder is touched, and nothing saved changes (or, where the
command is sound, it runs). Cases 1-3 (--json over saved work), 5-6 (the seed range), 10
(a billion episodes), 11 (a full disk under the plots), and the weak --policy-option message."""

from __future__ import annotations

import errno
import hashlib
import json
import os
import resource
from pathlib import Path

import pytest

import climb_env
from evaluation import cli
from evaluation.json_target import RUN_FOLDER_MARKS, JsonCopy, JsonTargetError, is_results_document
from evaluation.output import verify_run
from evaluation.run_folder import LOCK_NAME, RunFolder, TEMP_SUFFIX
from evaluation.seeds import MAX_EPISODES, SEED_RANGE

SHORT = ["--config", "paper", "--no-progress", "--set", "episode_seconds=2"]


def run(out: Path, *extra: str, episodes: int = 2) -> int:
    return cli.main(["--policy", "baseline", "--episodes", str(episodes), "--out", str(out), *SHORT, *extra])


def snapshot(root: Path) -> dict[str, str]:
    """SHA-256 of every file under `root` (hidden ones too) by relative path; symlinks by target."""
    out = {}
    for path in sorted(root.rglob("*")):
        rel = str(path.relative_to(root))
        if path.is_symlink():
            out[rel] = "-> " + os.readlink(path)
        elif path.is_file():
            out[rel] = hashlib.sha256(path.read_bytes()).hexdigest()
    return out


def one_error_line(capsys) -> str:
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    assert err[0].startswith("climb-eval: error: ")
    return err[0]


@pytest.fixture(scope="module")
def saved(tmp_path_factory) -> Path:
    """A workspace of saved work: an eval run, a training run with a checkpoint, a scenario YAML."""
    from train.run_store import RUN_MARKERS, RUN_PRODUCTS, CURVE_FILE, CURVE_HEADER, MANIFEST_FILE, write_checkpoint
    from train.checkpoint import CHECKPOINT_DIR

    root = tmp_path_factory.mktemp("saved")
    assert run(root / "eval_run") == 0
    with RunFolder(root / "train_run", RUN_MARKERS, products=RUN_PRODUCTS) as train:
        train.write_text("config.yaml", "total_timesteps: 100\n")
        train.write_text(CURVE_FILE, f"{CURVE_HEADER}\n50,1.0,10\n")
        with RunFolder(root / "train_run" / CHECKPOINT_DIR, (MANIFEST_FILE,)) as checkpoint:
            write_checkpoint(train, checkpoint, {"policy.pt": b"weights", "model.zip": b"model"}, 50)
    (root / "scenario.yaml").write_text("n_agents: 5\n")
    return root


def assert_refused(capsys, root: Path, out: Path, argv: list[str], *culprits: str) -> str:
    """The command is one error line naming every culprit, exit 2; nothing under `root` changed, no `out`."""
    before = snapshot(root)
    assert cli.main(argv) == 2
    line = one_error_line(capsys)
    for culprit in culprits:
        assert culprit in line, line
    assert snapshot(root) == before
    assert not out.exists()
    return line


def argv(out: Path, *extra: str) -> list[str]:
    return ["--policy", "baseline", "--episodes", "2", "--out", str(out), *SHORT, *extra]


# ---------------------------------------------------------------------------- 1-3: --json over saved work
@pytest.mark.parametrize("overwrite", [[], ["--overwrite"]])
def test_json_onto_another_runs_metrics_is_refused(saved, tmp_path, capsys, overwrite):
    target = saved / "eval_run" / "metrics.json"
    line = assert_refused(capsys, saved, tmp_path / "new", argv(tmp_path / "new", "--json", str(target), *overwrite),
                          f"--json {target}", "inside a run folder", str(saved / "eval_run"))
    assert LOCK_NAME in line
    verify_run(saved / "eval_run")


def test_json_onto_the_runs_own_steps_is_refused_and_the_run_there_kept(saved, tmp_path, capsys):
    out = tmp_path / "old_run"
    assert run(out) == 0
    before = snapshot(out)
    # --overwrite would delete the run's markers when the folder opens: the --json refusal comes first.
    assert cli.main(argv(out, "--json", str(out / "steps.csv"), "--overwrite")) == 2
    line = one_error_line(capsys)
    assert f"--json {out / 'steps.csv'}: inside the output folder --out {out}" in line
    assert snapshot(out) == before
    verify_run(out)


def test_json_into_a_new_output_folder_is_refused(saved, tmp_path, capsys):
    out = tmp_path / "new"
    assert_refused(capsys, saved, out, argv(out, "--json", str(out / "steps.csv")), "inside the output folder")


@pytest.mark.parametrize("name", ["checkpoint/policy.pt", "checkpoint/manifest.json", "checkpoint/other.json",
                                  "curve.csv", "results.json"])
def test_json_into_a_training_run_or_checkpoint_is_refused(saved, tmp_path, capsys, name):
    from train.run_store import verify_checkpoint

    target = saved / "train_run" / name
    assert_refused(capsys, saved, tmp_path / "new", argv(tmp_path / "new", "--json", str(target), "--overwrite"),
                   f"--json {target}", "inside a run folder or checkpoint")
    manifest, files = verify_checkpoint(saved / "train_run", ("policy.pt",))
    assert manifest.timesteps == 50 and files["policy.pt"] == b"weights"


def test_json_onto_a_directory_is_refused_before_any_episode(saved, tmp_path, capsys):
    folder = tmp_path / "a_folder"
    folder.mkdir()
    assert_refused(capsys, saved, tmp_path / "new", argv(tmp_path / "new", "--json", str(folder)),
                   f"--json {folder}: is a directory")


@pytest.mark.parametrize("overwrite", [[], ["--overwrite"]])
def test_json_onto_a_file_that_is_no_earlier_copy_is_refused(saved, tmp_path, capsys, overwrite):
    target = saved / "scenario.yaml"
    line = assert_refused(capsys, saved, tmp_path / "new", argv(tmp_path / "new", "--json", str(target), *overwrite),
                          f"--json {target}: the file exists")
    assert ("not a climb-eval results document" in line) == bool(overwrite)


def test_a_link_outside_to_a_runs_metrics_is_refused(saved, tmp_path, capsys):
    link = tmp_path / "link.json"
    link.symlink_to(saved / "eval_run" / "metrics.json")
    line = assert_refused(capsys, saved, tmp_path / "new", argv(tmp_path / "new", "--json", str(link), "--overwrite"),
                          f"--json {link}", "inside a run folder")
    assert str(saved / "eval_run") in line and link.is_symlink()


def test_an_earlier_copy_is_replaced_only_with_overwrite(saved, tmp_path, capsys):
    copy = tmp_path / "copy.json"
    assert run(tmp_path / "first", "--json", str(copy)) == 0
    assert copy.read_bytes() == (tmp_path / "first" / "metrics.json").read_bytes() and is_results_document(copy)
    capsys.readouterr()
    assert_refused(capsys, saved, tmp_path / "second", argv(tmp_path / "second", "--json", str(copy), "--seed", "7"),
                   f"--json {copy}: the file exists", "--overwrite")
    assert run(tmp_path / "second", "--json", str(copy), "--seed", "7", "--overwrite") == 0
    assert copy.read_bytes() == (tmp_path / "second" / "metrics.json").read_bytes()
    assert [e["seed"] for e in json.loads(copy.read_text())["episodes"]] == [7, 8]
    assert list(tmp_path.glob(f".*{TEMP_SUFFIX}")) == []


def test_a_file_created_after_the_check_is_not_clobbered(tmp_path):
    target = tmp_path / "copy.json"
    copy = JsonCopy(target, tmp_path / "out", overwrite=False)
    target.write_text("someone else's")
    with pytest.raises(JsonTargetError, match="the file exists"):
        copy.write(b"{}")
    assert target.read_text() == "someone else's"
    target.unlink()
    copy.write(b"{}")
    copy.write(b"{ }")  # its own copy, from now on replaced
    assert target.read_bytes() == b"{ }"


def test_a_run_folder_bars_every_folder_below_it_and_a_stray_steps_csv_only_its_own(saved, tmp_path, capsys):
    deep = saved / "eval_run"
    with RunFolder(tmp_path / "run", ("metrics.json",)):
        pass
    (tmp_path / "run" / "a" / "b").mkdir(parents=True)
    target = tmp_path / "run" / "a" / "b" / "x.json"
    assert_refused(capsys, deep, tmp_path / "new", argv(tmp_path / "new", "--json", str(target)),
                   f"({tmp_path / 'run'} holds {LOCK_NAME})")
    home = tmp_path / "home"
    (home / "data").mkdir(parents=True)
    (home / "steps.csv").write_text("someone's,own,table\n")
    assert_refused(capsys, deep, tmp_path / "new", argv(tmp_path / "new", "--json", str(home / "x.json")),
                   f"({home} holds steps.csv)")
    assert run(tmp_path / "out", "--json", str(home / "data" / "copy.json"), episodes=1) == 0
    assert (home / "data" / "copy.json").read_bytes() == (tmp_path / "out" / "metrics.json").read_bytes()


def test_the_marks_cover_what_marks_a_run_of_either_cli(tmp_path):
    from train.checkpoint import MODEL_FILE, POLICY_FILE, VECNORM_FILE
    from train.run_store import CONFIG_FILE, MANIFEST_FILE, RUN_MARKERS

    assert {*RUN_MARKERS} - {CONFIG_FILE} <= {*RUN_FOLDER_MARKS}
    assert {MANIFEST_FILE, POLICY_FILE, MODEL_FILE, VECNORM_FILE, "steps.csv"} <= {*RUN_FOLDER_MARKS}
    # What a RunFolder leaves behind marks the folder even when it holds nothing else.
    with RunFolder(tmp_path / "bare", ("metrics.json",)):
        pass
    with pytest.raises(JsonTargetError, match="holds .run.lock"):
        JsonCopy(tmp_path / "bare" / "x.json", tmp_path / "out", overwrite=True).write(b"{}")


# ---------------------------------------------------------------------------- 5-6: the seed range
@pytest.mark.parametrize("seed", ["-1", "-9223372036854775809"])
def test_a_negative_seed_is_one_line_naming_the_range(saved, tmp_path, capsys, seed):
    line = assert_refused(capsys, saved, tmp_path / "new", argv(tmp_path / "new", "--seed", seed),
                          f"--seed must be {SEED_RANGE}, got {seed}")


def test_the_help_says_the_seed_range():
    assert SEED_RANGE in " ".join(cli.build_parser().format_help().split())


def test_the_cli_takes_every_seed_the_api_takes(tmp_path):
    big = 2**64  # beyond int64 and uint64: numpy's SeedSequence takes it, so does reset()
    env = climb_env.parallel_env("paper", episode_seconds=2)
    env.reset(seed=big)
    with pytest.raises(ValueError):
        env.reset(seed=-1)
    assert run(tmp_path / "a", "--seed", str(2**63 - 1)) == 0  # seed + 1 is past int64
    assert [e["seed"] for e in json.loads((tmp_path / "a" / "metrics.json").read_text())["episodes"]] == [
        2**63 - 1, 2**63]
    assert run(tmp_path / "b", "--seed", str(big - 1)) == 0
    assert run(tmp_path / "c", "--seed", str(big), episodes=1) == 0
    assert run(tmp_path / "d", "--seed", "0", episodes=1) == 0
    b, c, d = (json.loads((tmp_path / x / "metrics.json").read_text())["episodes"] for x in "bcd")
    assert b[1]["seed"] == c[0]["seed"] == big
    assert b[1]["metrics"] == c[0]["metrics"]  # seed 2**64 is that seed wherever it falls in the list
    assert c[0]["metrics"] != d[0]["metrics"]  # and not wrapped to 0
    verify_run(tmp_path / "b")


# ---------------------------------------------------------------------------- 10: a billion episodes
def _address_space() -> int:
    """This process's virtual memory size in bytes (Linux)."""
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmSize:"):
            return int(line.split()[1]) * 1024
    raise AssertionError("no VmSize in /proc/self/status")


@pytest.mark.skipif(not Path("/proc/self/status").exists(), reason="needs Linux's /proc")
def test_a_huge_episode_count_starts_at_once_in_little_memory(tmp_path, monkeypatch, capsys):
    add = cli.Output.add

    def add_then_interrupt(self, *a, **k):
        add(self, *a, **k)
        raise KeyboardInterrupt

    monkeypatch.setattr(cli.Output, "add", add_then_interrupt)
    out = tmp_path / "out"
    soft, hard = resource.getrlimit(resource.RLIMIT_AS)
    # At most 2 GiB more address space: a list of the seeds (36 EB) is a MemoryError, not the OOM killer.
    resource.setrlimit(resource.RLIMIT_AS, (_address_space() + (2 << 30), hard))
    try:
        status = run(out, "--envs", "1", episodes=10**18)
    finally:
        resource.setrlimit(resource.RLIMIT_AS, (soft, hard))
    assert status == 130
    assert "interrupted; 1 finished episode(s)" in capsys.readouterr().err
    doc = verify_run(out)
    assert doc["episodes_requested"] == 10**18 and doc["episodes_done"] == 1


def test_more_episodes_than_a_range_holds_is_one_line(saved, tmp_path, capsys):
    n = str(MAX_EPISODES + 1)
    assert_refused(capsys, saved, tmp_path / "new", ["--policy", "baseline", "--episodes", n, "--out",
                                                     str(tmp_path / "new"), *SHORT],
                   f"--episodes must be between 1 and {MAX_EPISODES}, got {n}")


# ---------------------------------------------------------------------------- 11: a full disk under the plots
@pytest.mark.skipif(not Path("/dev/full").exists(), reason="needs /dev/full")
def test_a_full_disk_while_writing_the_plots_keeps_the_metrics(tmp_path, monkeypatch, capsys):
    import PIL.Image

    save = PIL.Image.Image.save

    def onto_a_full_disk(self, fp, *a, **k):  # PIL's own writer, onto a device that is always full
        with open("/dev/full", "wb", buffering=0) as full:
            save(self, full, *a, **k)

    monkeypatch.setattr(PIL.Image.Image, "save", onto_a_full_disk)
    out = tmp_path / "out"
    assert run(out) == 2
    line = one_error_line(capsys)
    assert line == (f"climb-eval: error: cannot write {out / 'episode_0.png'}: No space left on device "
                    f"(2 finished episode(s) kept in {out})")
    doc = verify_run(out)
    assert doc["episodes_done"] == 2
    assert not (out / "episode_0.png").exists() and list(out.glob(f".*{TEMP_SUFFIX}")) == []


def test_a_full_disk_under_a_staged_file_is_a_run_folder_error(tmp_path):
    from evaluation.run_folder import RunFolderError

    with RunFolder(tmp_path, ("metrics.json",)) as folder:
        with pytest.raises(RunFolderError, match=r"cannot write .*model\.zip: No space left on device") as info:
            with folder.staged("model.zip"):
                raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
    assert info.value.errno == errno.ENOSPC and not (tmp_path / "model.zip").exists()


# ---------------------------------------------------------------------------- weak messages
@pytest.mark.parametrize("value", ["abc", "[1]", "true", "-1"])
def test_a_bad_policy_option_names_the_option_and_value(saved, tmp_path, capsys, value):
    line = assert_refused(capsys, saved, tmp_path / "new", argv(tmp_path / "new", "--policy-option", f"buffer={value}"),
                          "--policy baseline", "buffer must be a finite number >= 0")
    assert "ufunc" not in line and line.endswith(repr({"abc": "abc", "[1]": [1], "true": True, "-1": -1}[value]))

