"""evaluation.policy_file: the policy file's format, its SHA-256, its loader and what it refuses."""

from __future__ import annotations

import io
import re
import json

import numpy as np
import pytest
import torch

from climb_env.config.loading import to_plain_dict
from climb_env.config.schema import load_config
from climb_env.sim.task import observation_slices
from evaluation import policy_file as pf
from evaluation.policy_file import PolicyFileError, build_payload, load_policy, payload_digest, save_policy
from evaluation.policy_interface import interface_record

CONFIG = load_config("paper")
OBS_DIM = observation_slices(CONFIG)["shs"].stop


def tiny_payload(seed: int = 0, activation: str = "tanh", squash: bool = False) -> dict:
    g = torch.Generator().manual_seed(seed)
    sizes = [OBS_DIM, 8, 4]
    layers = [(torch.randn(o, i, generator=g), torch.randn(o, generator=g)) for i, o in zip(sizes, sizes[1:])]
    rng = np.random.default_rng(seed)
    return build_payload(layers, activation, squash, rng.normal(size=OBS_DIM), rng.uniform(0.5, 2.0, OBS_DIM),
                         5.0, 1e-8, CONFIG)


@pytest.fixture
def saved(tmp_path):
    path = tmp_path / "policy.pt"
    payload = tiny_payload()
    save_policy(path, payload)
    return path, payload


def numpy_forward(payload, obs):
    """The policy by hand: normalise, clip, MLP with tanh between layers, clip the output."""
    x = np.clip((obs - payload["obs_mean"].numpy()) / np.sqrt(payload["obs_var"].numpy() + payload["epsilon"]),
                -payload["clip_obs"], payload["clip_obs"])
    layers = payload["layers"]
    for k, (w, b) in enumerate(layers):
        x = x @ w.numpy().T.astype(np.float64) + b.numpy()
        if k < len(layers) - 1:
            x = np.tanh(x)
    return np.clip(x, -1.0, 1.0)


def test_round_trip_acts_as_the_hand_computed_mlp(saved):
    path, payload = saved
    policy = load_policy(path, CONFIG)
    obs = np.random.default_rng(1).normal(size=(7, OBS_DIM))
    np.testing.assert_allclose(policy.act(obs), numpy_forward(payload, obs), atol=1e-5)
    assert policy.env_config == CONFIG
    assert load_policy(path.parent).obs_dim == OBS_DIM  # a folder holding policy.pt


def test_digest_covers_every_entry():
    payload = tiny_payload()
    base = payload_digest(payload)
    changed = dict(payload, epsilon=2e-8)
    assert payload_digest(changed) != base
    weights = [(w.clone(), b.clone()) for w, b in payload["layers"]]
    weights[1][1][0] += 1e-6
    assert payload_digest(dict(payload, layers=weights)) != base
    assert payload_digest(dict(payload, sha256="anything")) == base


def _flip_inside_tensor(path, tensor):
    data = bytearray(path.read_bytes())
    at = data.find(tensor.numpy().tobytes())
    assert at > 0, "tensor bytes not found verbatim in the file"
    data[at + 5] ^= 0xFF
    path.write_bytes(bytes(data))


@pytest.mark.parametrize("which", ["first_weight", "last_bias", "obs_mean"])
def test_a_flipped_byte_in_the_tensors_is_a_digest_error_naming_the_file(saved, which):
    path, payload = saved
    tensor = {"first_weight": payload["layers"][0][0], "last_bias": payload["layers"][-1][1],
              "obs_mean": payload["obs_mean"]}[which]
    _flip_inside_tensor(path, tensor)
    with pytest.raises(PolicyFileError, match=r"SHA-256 mismatch") as info:
        load_policy(path)
    assert str(path) in str(info.value)


@pytest.mark.parametrize("keep", [0.0, 0.5, 0.99])
def test_a_truncated_file_is_unreadable_naming_it(saved, keep):
    path, _ = saved
    data = path.read_bytes()
    path.write_bytes(data[: int(len(data) * keep)])
    with pytest.raises(PolicyFileError, match="not a readable policy file") as info:
        load_policy(path)
    assert str(path) in str(info.value) and "\n" not in str(info.value)


@pytest.mark.parametrize("entry", ["epsilon", "layers", "n_agents", "sha256"])
def test_a_missing_entry_is_named(tmp_path, entry):
    payload = tiny_payload()
    payload = {**payload, "sha256": payload_digest(payload)}
    del payload[entry]
    path = tmp_path / "p.pt"
    torch.save(payload, path)
    with pytest.raises(PolicyFileError, match=f"missing entry '{entry}'") as info:
        load_policy(path)
    assert str(path) in str(info.value)


@pytest.mark.parametrize(
    "override, named",
    [
        ({"n_agents": 4}, "n_agents (policy 5, scenario 4)"),
        ({"sensors__uav_rays": 8}, "uav_rays (policy 16, scenario 8)"),
        ({"sensors__climber_rays": 12}, "climber_rays (policy 16, scenario 12)"),
        ({"observation__include_shs": True}, "include_shs (policy False, scenario True)"),
        ({"action_type": "velocity"}, "action_type 'waypoint'.*'velocity'"),
    ],
)
def test_another_scenario_is_refused_naming_what_differs(saved, override, named):
    path, _ = saved
    with pytest.raises(PolicyFileError, match=named if "(" not in named else re.escape(named)):
        load_policy(path, load_config("paper", **override))


def test_legacy_files_are_refused_then_upgraded(tmp_path):
    payload = tiny_payload()
    legacy = {k: payload[k] for k in ("obs_dim", "action_dim", "action_type", "env_config", "activation", "squash",
                                      "layers", "obs_mean", "obs_var", "clip_obs", "epsilon")}
    legacy["format"] = pf.LEGACY_FORMAT
    path = tmp_path / "old.pt"
    torch.save(legacy, path)
    with pytest.raises(PolicyFileError, match="upgrade"):
        load_policy(path)
    pf.upgrade_policy_file(path)
    policy = load_policy(path, CONFIG)
    obs = np.random.default_rng(2).normal(size=(3, OBS_DIM))
    np.testing.assert_allclose(policy.act(obs), numpy_forward(payload, obs), atol=1e-5)


def test_the_shipped_policy_verifies_and_fits_its_scenario():
    from evaluation.shipped import shipped_policy

    policy = load_policy(shipped_policy("ppo_waypoint"), "paper")
    assert policy.obs_dim == OBS_DIM and policy.action_type == "waypoint"


def test_other_torch_files_and_missing_files(tmp_path):
    path = tmp_path / "other.pt"
    torch.save({"weights": torch.zeros(3)}, path)
    with pytest.raises(PolicyFileError, match="is not a climb-formation-policy/2"):
        load_policy(path)
    with pytest.raises(PolicyFileError, match="does not exist"):
        load_policy(tmp_path / "missing.pt")
    with pytest.raises(PolicyFileError, match="no policy.pt"):
        load_policy(tmp_path)


def test_layers_that_do_not_fit_the_header_are_refused(tmp_path):
    payload = tiny_payload()
    payload["layers"] = payload["layers"][:1]  # 8 outputs, not 4
    path = tmp_path / "p.pt"
    save_policy(path, payload)
    with pytest.raises(PolicyFileError, match="8 outputs, not action_dim 4"):
        load_policy(path)


def test_saved_env_config_is_the_full_scenario(saved):
    path, payload = saved
    assert json.loads(payload["env_config"]) == to_plain_dict(CONFIG)
    raw = torch.load(io.BytesIO(path.read_bytes()), weights_only=True)
    assert raw["sha256"] == payload_digest(raw) and raw["format"] == pf.POLICY_FORMAT


# ------------------------------------------------------------------ the interface record
#: A scenario whose interface differs from the paper's in every recorded section.
OTHER_INTERFACE = load_config("paper", action_type="velocity", action__max_speed=3.0, sensors__ray_range=18.0)


def _payload_for(config) -> dict:
    obs_dim = observation_slices(config)["shs"].stop
    g = torch.Generator().manual_seed(4)
    layers = [(torch.randn(8, obs_dim, generator=g), torch.randn(8, generator=g)),
              (torch.randn(4, 8, generator=g), torch.randn(4, generator=g))]
    return build_payload(layers, "tanh", False, np.zeros(obs_dim), np.ones(obs_dim), 10.0, 1e-8, config)


def _without_record(path, config) -> dict:
    """A policy file as written before the interface was recorded (sealed by the same writer)."""
    old = {k: v for k, v in _payload_for(config).items() if k != pf.INTERFACE_KEY}
    save_policy(path, old)
    return old


def test_a_new_file_records_the_interface_it_was_trained_with(tmp_path):
    path = tmp_path / "policy.pt"
    save_policy(path, _payload_for(OTHER_INTERFACE))
    raw = torch.load(path, weights_only=True)
    assert raw[pf.INTERFACE_KEY] == interface_record(OTHER_INTERFACE)
    assert raw[pf.INTERFACE_KEY]["action.max_speed"] == 3.0 and raw[pf.INTERFACE_KEY]["action_type"] == "velocity"
    assert pf.read_interface(path) == interface_record(OTHER_INTERFACE)


def test_a_file_without_the_record_reads_its_interface_from_what_it_holds(tmp_path):
    path = tmp_path / "policy.pt"
    _without_record(path, OTHER_INTERFACE)
    assert pf.read_interface(path) == interface_record(OTHER_INTERFACE)
    assert load_policy(path, OTHER_INTERFACE).action_type == "velocity"


def test_upgrade_adds_the_record_and_keeps_every_other_entry_bit_for_bit(tmp_path):
    path = tmp_path / "policy.pt"
    _without_record(path, OTHER_INTERFACE)
    before = torch.load(path, weights_only=True)
    pf.upgrade_policy_file(path)
    after = torch.load(path, weights_only=True)
    assert set(after) == set(before) | {pf.INTERFACE_KEY}
    assert after[pf.INTERFACE_KEY] == interface_record(OTHER_INTERFACE)
    assert after["sha256"] == payload_digest(after) != before["sha256"]
    for (w0, b0), (w1, b1) in zip(before["layers"], after["layers"], strict=True):
        for t0, t1 in ((w0, w1), (b0, b1)):
            assert t0.dtype == t1.dtype and t0.numpy().tobytes() == t1.numpy().tobytes()
    for key in ("obs_mean", "obs_var"):
        assert before[key].numpy().tobytes() == after[key].numpy().tobytes()
    rest = [k for k in before if k not in ("layers", "obs_mean", "obs_var", "sha256")]
    assert {k: after[k] for k in rest} == {k: before[k] for k in rest}
    with pytest.raises(PolicyFileError, match="already records its interface"):
        pf.upgrade_policy_file(path)


def test_an_interface_entry_this_version_does_not_know_is_refused_naming_it(tmp_path):
    path = tmp_path / "policy.pt"
    payload = _payload_for(CONFIG)
    payload[pf.INTERFACE_KEY] = {**payload[pf.INTERFACE_KEY], "sensors.lidar_beams": 64}
    save_policy(path, payload)
    with pytest.raises(PolicyFileError, match=rf"policy file {re.escape(str(path))}: interface entry "
                                              r"'sensors.lidar_beams' is not a setting of this version"):
        pf.read_interface(path)


@pytest.mark.parametrize("name, action_type", [("ppo_waypoint", "waypoint"), ("ppo_velocity_filter", "velocity")])
def test_the_shipped_policies_record_the_interface_they_were_trained_with(name, action_type):
    from evaluation.shipped import shipped_policy

    raw = torch.load(shipped_policy(name), weights_only=True)
    trained_on = load_config(json.loads(raw["env_config"]))
    assert raw[pf.INTERFACE_KEY] == interface_record(trained_on)
    assert raw[pf.INTERFACE_KEY]["action_type"] == action_type == raw["action_type"]
