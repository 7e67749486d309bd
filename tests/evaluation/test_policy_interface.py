"""evaluation.policy_interface: a policy's env interface, applied to a scenario or refused."""

from __future__ import annotations

from dataclasses import fields

import pytest

from climb_env.config.limits import MAX_RAYS
from climb_env.config.loading import to_plain_dict
from climb_env.config.schema import ActionConfig, EnvConfig, ObservationConfig, SensorConfig, load_config
from evaluation.policy_interface import FittedScenario, fit_scenario, interface_record

PAPER = load_config("paper")
#: A policy trained away from the paper's interface in every section (and in nothing else).
TRAINED = load_config("paper", action_type="velocity", action__max_speed=3.0, observation__include_shs=True,
                      sensors__uav_rays=12, sensors__ray_range=18.0)


def _as_overrides(record: dict) -> dict:
    return {key.replace(".", "__"): value for key, value in record.items()}


def test_the_record_names_every_interface_setting_by_its_set_key() -> None:
    record = interface_record(PAPER)
    sections = {"action": ActionConfig, "observation": ObservationConfig, "sensors": SensorConfig}
    expected = {"n_agents", "action_type"} | {f"{name}.{f.name}" for name, cls in sections.items() for f in fields(cls)}
    assert set(record) == expected
    assert record["sensors.uav_rays"] == PAPER.sensors.uav_rays and record["action_type"] == "waypoint"
    assert load_config("paper", **_as_overrides(record)) == PAPER  # each key is a --set key of that value


def test_a_policy_from_another_interface_gets_its_settings_and_nothing_else() -> None:
    fitted = fit_scenario(interface_record(TRAINED), PAPER, explicit=set(), who="policy p")
    assert fitted.applied == {"action_type": "velocity", "action.max_speed": 3.0, "observation.include_shs": True,
                              "sensors.uav_rays": 12, "sensors.ray_range": 18.0}
    assert fitted.config == TRAINED  # the paper's world (wall, climber, rewards, safety) with the policy's interface
    assert fitted.describe() == ("action_type=velocity, action.max_speed=3.0, observation.include_shs=true, "
                                 "sensors.uav_rays=12, sensors.ray_range=18.0")


def test_a_fitting_scenario_and_a_scripted_policy_change_nothing() -> None:
    rugged = load_config("rugged")
    assert fit_scenario(interface_record(PAPER), PAPER, {"action_type"}, "policy p") == FittedScenario(PAPER)
    assert fit_scenario(None, rugged, {"n_agents"}, "policy baseline") == FittedScenario(rugged)


@pytest.mark.parametrize("given, key, have, wanted", [
    ({"action_type"}, "action_type", "attitude", "velocity"),
    ({"action"}, "action.max_speed", "4.0", "3.0"),  # a whole section set on the command line
])
def test_a_set_that_contradicts_the_policy_is_refused_naming_both_values(given, key, have, wanted) -> None:
    scenario = load_config("paper", action_type="attitude")
    with pytest.raises(ValueError, match=rf"^--set {key}={have} contradicts policy p, which was trained with "
                                         rf"{key}={wanted} \(without the --set"):
        fit_scenario(interface_record(TRAINED), scenario, given, "policy p")


@pytest.mark.parametrize("given", [set(), {"n_agents"}])
def test_another_number_of_uavs_is_refused_wherever_it_comes_from(given: set) -> None:
    scenario = load_config("paper", n_agents=3)
    message = (r"^policy p was trained for n_agents=5, the scenario has n_agents=3: a policy cannot adapt to it" if not given
               else r"^--set n_agents=3 contradicts policy p, which was trained with n_agents=5: a policy cannot adapt")
    with pytest.raises(ValueError, match=message):
        fit_scenario(interface_record(PAPER), scenario, given, "policy p")


def test_an_applied_setting_the_scenario_cannot_take_is_a_config_error() -> None:
    record = {**interface_record(PAPER), "sensors.uav_rays": MAX_RAYS + 1}
    with pytest.raises(ValueError, match=f"sensors.uav_rays must be <= {MAX_RAYS}"):
        fit_scenario(record, PAPER, set(), "policy p")


def test_every_other_setting_of_the_scenario_is_kept() -> None:
    rugged = load_config("rugged")
    fitted = fit_scenario(interface_record(TRAINED), rugged, set(), "policy p").config
    kept, got = to_plain_dict(rugged), to_plain_dict(fitted)
    for section in ("action", "observation", "sensors"):
        kept.pop(section), got.pop(section)
    kept.pop("action_type"), got.pop("action_type")
    assert got == kept
    assert interface_record(fitted) == {**interface_record(TRAINED), "n_agents": rugged.n_agents}
    assert isinstance(fitted, EnvConfig)
