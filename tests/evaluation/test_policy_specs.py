"""evaluation.policy_specs: several --policy flags, options per policy, and the errors naming the culprit."""

from __future__ import annotations

import pytest

from evaluation.policy_specs import parse_policy_specs

KNOWN = ("baseline", "baseline-nlp", "baseline-plus", "random", "ppo_waypoint")


def parse(policies, options=()):
    return parse_policy_specs(list(policies), list(options), KNOWN)


def test_one_policy_takes_unprefixed_options_as_before():
    (spec,) = parse(["baseline"], ["buffer=0.5", "assignment=index"])
    assert spec.name == "baseline" and spec.options == {"buffer": 0.5, "assignment": "index"}
    assert spec.label == "baseline:buffer=0.5,assignment=index"
    (plain,) = parse(["baseline"])
    assert plain.options == {} and plain.label == "baseline"


def test_inline_and_prefixed_options_per_policy():
    specs = parse(["baseline", "baseline:buffer=0.5", "baseline-plus:smooth=false,limits=[1, 2]", "random"],
                  ["baseline-plus.buffer=off", "baseline-plus.lookahead=2"])
    assert [s.name for s in specs] == ["baseline", "baseline", "baseline-plus", "random"]
    assert specs[0].options == {} and specs[1].options == {"buffer": 0.5}
    # YAML values: false and off are False; the comma inside [1, 2] does not split the options.
    assert specs[2].options == {"smooth": False, "limits": [1, 2], "buffer": False, "lookahead": 2}
    assert specs[3].options == {}
    assert [s.label for s in specs] == ["baseline", "baseline:buffer=0.5",
                                        "baseline-plus:smooth=false,limits=[1, 2],buffer=off,lookahead=2", "random"]


def test_a_prefixed_option_applies_to_every_policy_of_that_name():
    specs = parse(["baseline", "baseline:buffer=0.5"], ["baseline.assignment=index"])
    assert [s.options for s in specs] == [{"assignment": "index"}, {"buffer": 0.5, "assignment": "index"}]


def test_a_path_with_a_colon_is_a_path(tmp_path):
    policy = tmp_path / "run:3.pt"
    policy.write_bytes(b"")
    (spec,) = parse([str(policy)])
    assert spec.name == str(policy) and spec.options == {}
    (unknown,) = parse(["runs/a:b"])  # not a known name before the ':': the whole text is the name
    assert unknown.name == "runs/a:b"


@pytest.mark.parametrize(
    "policies, options, culprits",
    [
        (["baseline", "random"], ["buffer=0.5"], ["buffer=0.5", "2 policies", "baseline.buffer=0.5"]),
        (["baseline", "random"], ["baseline-plus.buffer=off"], ["baseline-plus.buffer=off", "baseline-plus is not a listed"]),
        (["baseline", "baseline"], [], ["baseline", "listed twice"]),
        (["baseline:buffer=0.5", "baseline"], ["baseline.buffer=1"], ["baseline.buffer=1", "buffer", "given twice"]),
        (["baseline:buffer=0.5,buffer=1"], [], ["baseline:buffer=0.5,buffer=1", "given twice"]),
        (["baseline:"], [], ["baseline:", "no option"]),
        (["baseline:buffer"], [], ["--policy baseline:", "key=value"]),
        (["baseline"], ["speed"], ["--policy-option", "key=value"]),
        ([], [], ["--policy"]),
    ],
)
def test_bad_input_names_the_culprit(policies, options, culprits):
    with pytest.raises(ValueError) as info:
        parse(policies, options)
    for culprit in culprits:
        assert culprit in str(info.value)
