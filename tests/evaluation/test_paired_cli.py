"""`climb-eval` with several --policy flags: the same seeds for every policy, the paired table and
metrics.json, per-policy options, and bad input naming the culprit."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest

from evaluation import cli, registry
from evaluation.metrics import METRIC_KEYS
from evaluation.output import verify_run

SHORT = ["--config", "paper", "--seed", "40", "--no-progress", "--set", "episode_seconds=1"]


class Spy:
    """A BatchPolicy that notes, at every reset, each slot's seed, wall and starting state."""

    def __init__(self, inner, starts: dict) -> None:
        self.inner, self.starts, self.name = inner, starts, inner.name

    def bind(self, core) -> None:
        self.core = core
        self.inner.bind(core)

    def reset(self, slots, seeds) -> None:
        state = self.core.state.reshape(self.core.num_envs, self.core.n_agents, -1)
        climber, _ = self.core.climber_now()
        for b, seed in zip(slots, seeds):
            self.starts[seed] = (self.core.walls[b].points.copy(), state[b].copy(), climber[b].copy())
        self.inner.reset(slots, seeds)

    def act(self, obs, active):
        return self.inner.act(obs, active)

    def offsets(self):
        return self.inner.offsets()


def test_every_policy_runs_the_same_seeds_and_the_run_is_paired(tmp_path, monkeypatch, capsys):
    starts: list[dict] = []
    real = registry.make_policy

    def spied(name, config, options=None):
        starts.append({})
        return Spy(real(name, config, options), starts[-1])

    monkeypatch.setattr(registry, "make_policy", spied)
    out = tmp_path / "out"
    assert cli.main(["--policy", "baseline", "--policy", "random", "--episodes", "3", "--envs", "2",
                     "--out", str(out), *SHORT]) == 0
    # prepare() binds each policy once on the env's core (B = 1) before the runs: its reset notes nothing.
    first, second = starts
    assert sorted(first) == sorted(second) == [40, 41, 42]
    for seed in first:
        for a, b in zip(first[seed], second[seed]):
            np.testing.assert_array_equal(a, b)
    assert not np.array_equal(first[40][0], first[41][0])  # and the seeds do differ

    doc = verify_run(out)
    assert doc["policies"] == ["baseline", "random"] and "policy" not in doc and "metrics" not in doc
    assert doc["episodes_done"] == 6
    assert {label: s["episodes_done"] for label, s in doc["per_policy"].items()} == {"baseline": 3, "random": 3}
    comparison = doc["paired"]["comparisons"]["random"]
    assert doc["paired"]["reference"] == "baseline" and set(comparison) == set(METRIC_KEYS)
    by = {(e["policy"], e["episode"]): e["metrics"] for e in doc["episodes"]}
    occlusion = [by[("random", k)]["occlusion_rate"] - by[("baseline", k)]["occlusion_rate"] for k in range(3)]
    assert comparison["occlusion_rate"]["difference"] == pytest.approx(np.mean(occlusion))
    assert comparison["occlusion_rate"]["n"] == 3 and comparison["tracking_rmse"]["n"] == 0  # random: no set points
    assert [e["seed"] for e in doc["episodes"]] == [40, 41, 42, 40, 41, 42]
    with open(out / "steps.csv") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == doc["steps_rows"] == sum(e["steps"] for e in doc["episodes"]) * 5
    assert {r["policy"] for r in rows} == {"0", "1"}
    table = capsys.readouterr().out
    for text in ("random - baseline", "verdict", "term_line_of_sight", "filter_activity", "baseline (3 ep.)"):
        assert text in table


def test_options_apply_per_policy(tmp_path):
    out = tmp_path / "out"
    assert cli.main(["--policy", "baseline", "--policy", "baseline:assignment=index", "--policy", "baseline-plus",
                     "--policy-option", "baseline-plus.smooth=off", "--episodes", "1", "--video", "--out", str(out),
                     *SHORT]) == 0
    doc = verify_run(out)
    assert (out / "episode_0.gif").stat().st_size > 0 and (out / "metrics.png").stat().st_size > 0
    assert doc["policies"] == ["baseline", "baseline:assignment=index", "baseline-plus:smooth=off"]
    assert set(doc["paired"]["comparisons"]) == {"baseline:assignment=index", "baseline-plus:smooth=off"}
    assert json.loads((out / "metrics.json").read_text()) == doc


def test_an_interrupted_paired_run_keeps_its_episodes_and_pairs_what_both_finished(tmp_path, monkeypatch, capsys):
    from evaluation import runner

    real = runner.run_episodes
    calls = []

    def interrupted_in_the_second_policy(*a, **k):
        calls.append(a[1])
        for n, done in enumerate(real(*a, **k)):
            if len(calls) == 2 and n == 1:
                raise KeyboardInterrupt
            yield done

    monkeypatch.setattr(runner, "run_episodes", interrupted_in_the_second_policy)
    out = tmp_path / "out"
    assert cli.main(["--policy", "random", "--policy", "baseline", "--episodes", "2", "--envs", "1",
                     "--out", str(out), *SHORT]) == 130
    assert "interrupted; 3 finished episode(s)" in capsys.readouterr().err
    doc = verify_run(out)
    assert {label: s["episodes_done"] for label, s in doc["per_policy"].items()} == {"random": 2, "baseline": 1}
    assert doc["paired"]["pairs"] == {"baseline": 1}
    assert doc["paired"]["comparisons"]["baseline"]["occlusion_rate"]["n"] == 1
    with open(out / "steps.csv") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == doc["steps_rows"] == sum(e["steps"] for e in doc["episodes"]) * 5


def test_one_policy_keeps_the_single_policy_document(tmp_path):
    out = tmp_path / "out"
    assert cli.main(["--policy", "random", "--episodes", "1", "--out", str(out), *SHORT]) == 0
    doc = verify_run(out)
    assert doc["policy"] == "random" and "paired" not in doc and set(doc["metrics"]) == set(METRIC_KEYS)
    with open(out / "steps.csv") as f:
        assert "policy" not in next(csv.reader(f))


@pytest.mark.parametrize(
    "args, culprit",
    [
        (["--policy", "baseline", "--policy", "greedy"], "greedy"),
        (["--policy", "baseline", "--policy", "random", "--policy-option", "baseline-plus.buffer=off"], "baseline-plus"),
        (["--policy", "baseline", "--policy", "random", "--policy-option", "buffer=0.5"], "buffer=0.5"),
        (["--policy", "baseline", "--policy", "baseline-plus:speed=2"], "speed"),
        (["--policy", "random", "--policy", "random"], "listed twice"),
    ],
)
def test_bad_policy_lists_are_one_line_before_any_episode(tmp_path, capsys, args, culprit):
    out = tmp_path / "out"
    assert cli.main([*args, "--out", str(out), *SHORT]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and culprit in err and err.startswith("climb-eval: error:")
    assert not (out / "metrics.json").exists()


# ------------------------------------------------------------------ a policy brings its interface
APPLIED = "climb-eval: policy ppo_velocity_filter flies at action_type=velocity: applied"


def _rows(path) -> list[dict]:
    with open(path) as f:
        return list(csv.DictReader(f))


def test_a_velocity_policy_flies_at_its_level_on_the_paper_scenario_and_says_so(tmp_path, capsys):
    applied, explicit = tmp_path / "applied", tmp_path / "explicit"
    assert cli.main(["--policy", "ppo_velocity_filter", "--episodes", "1", "--out", str(applied), *SHORT]) == 0
    err = capsys.readouterr().err.splitlines()
    assert [line for line in err if line.startswith("climb-eval:")] == [APPLIED]
    assert cli.main(["--policy", "ppo_velocity_filter", "--episodes", "1", "--out", str(explicit), *SHORT,
                     "--set", "action_type=velocity"]) == 0
    assert APPLIED not in capsys.readouterr().err  # nothing to apply: the scenario already fits
    # The applied run is the run the user would have asked for by hand, step for step.
    assert (applied / "steps.csv").read_bytes() == (explicit / "steps.csv").read_bytes()
    assert verify_run(applied)["policy"] == "ppo_velocity_filter"


@pytest.mark.parametrize("setting, message", [
    ("action_type=waypoint", "--set action_type=waypoint contradicts policy ppo_velocity_filter, which was trained "
                             "with action_type=velocity (without the --set, the policy's is applied)"),
    ("n_agents=4", "--set n_agents=4 contradicts policy ppo_velocity_filter, which was trained with n_agents=5: "
                   "a policy cannot adapt to it"),
])
def test_a_setting_that_contradicts_the_policy_is_refused_naming_both_values(tmp_path, capsys, setting, message):
    out = tmp_path / "out"
    assert cli.main(["--policy", "ppo_velocity_filter", "--episodes", "1", "--out", str(out), *SHORT,
                     "--set", setting]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f"climb-eval: error: {message}")
    assert not (out / "metrics.json").exists()


def test_a_refused_run_prints_its_error_line_only(tmp_path, capsys):
    assert cli.main(["--policy", "ppo_velocity_filter", "--policy-option", "buffer=0.5", "--episodes", "1",
                     "--out", str(tmp_path / "out"), *SHORT]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["climb-eval: error: --policy-option buffer: a trained policy (ppo_velocity_filter) takes no options"]


def test_a_scenario_file_with_another_number_of_uavs_is_refused(tmp_path, capsys):
    scenario = tmp_path / "three.yaml"
    scenario.write_text("n_agents: 3\n")
    assert cli.main(["--policy", "ppo_waypoint", "--episodes", "1", "--out", str(tmp_path / "out"),
                     "--no-progress", "--config", str(scenario)]) == 2
    err = capsys.readouterr().err.strip()
    assert err == ("climb-eval: error: policy ppo_waypoint was trained for n_agents=5, the scenario has n_agents=3: "
                   "a policy cannot adapt to it")


def test_policies_of_different_interfaces_pair_on_the_same_seeds(tmp_path, monkeypatch, capsys):
    from evaluation import runner

    starts: list[dict] = []
    real_make, real_run = registry.make_policy, runner.run_episodes
    action_types = []

    def spied(name, config, options=None):
        starts.append({})
        return Spy(real_make(name, config, options), starts[-1])

    def noting(config, *a, **k):
        action_types.append(config.action_type)
        return real_run(config, *a, **k)

    monkeypatch.setattr(registry, "make_policy", spied)
    monkeypatch.setattr(runner, "run_episodes", noting)
    out = tmp_path / "out"
    assert cli.main(["--policy", "ppo_waypoint", "--policy", "ppo_velocity_filter", "--episodes", "2",
                     "--out", str(out), *SHORT]) == 0
    assert APPLIED in capsys.readouterr().err
    assert action_types == ["waypoint", "velocity"]  # each policy in its own env config
    first, second = starts
    assert sorted(first) == sorted(second) == [40, 41]
    for seed in first:  # the same walls, climbers and starting states
        for a, b in zip(first[seed], second[seed], strict=True):
            np.testing.assert_array_equal(a, b)
    doc = verify_run(out)
    assert doc["paired"]["pairs"] == {"ppo_velocity_filter": 2}
    assert [(e["policy"], e["seed"]) for e in doc["episodes"]] == [
        ("ppo_waypoint", 40), ("ppo_waypoint", 41), ("ppo_velocity_filter", 40), ("ppo_velocity_filter", 41)]

    monkeypatch.setattr(runner, "run_episodes", real_run)
    solo = tmp_path / "solo"
    assert cli.main(["--policy", "ppo_velocity_filter", "--episodes", "2", "--out", str(solo), *SHORT,
                     "--set", "action_type=velocity"]) == 0
    paired_rows = [{k: v for k, v in r.items() if k != "policy"} for r in _rows(out / "steps.csv") if r["policy"] == "1"]
    assert paired_rows == _rows(solo / "steps.csv")  # its episodes are the ones it flies alone
