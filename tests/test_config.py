"""Typed scenario configuration mirrored in TOML: round trip and loud validation."""

import tomllib

import pytest

from ism_robot import InputError, Scenario, build, config


def test_toml_round_trip_of_the_default_scenario():
    text = config.dumps(Scenario())
    assert config.from_dict(tomllib.loads(text)) == Scenario()


def test_partial_file_keeps_the_other_defaults(tmp_path):
    path = tmp_path / "s.toml"
    path.write_text("horizon_s = 2.0\n[switching]\nt_max = 200.0\n")
    s = config.load(path)
    assert s.horizon_s == 2.0 and s.switching.t_max == 200.0 and s.switching.a_min == Scenario().switching.a_min


@pytest.mark.parametrize(
    "text, culprit",
    [
        ("horizon_s = 0.0\n", "horizon_s"),
        ("sample_time_s = -1e-5\n", "sample_time_s"),
        ("horizon_s = 'ten'\n", "horizon_s"),
        ("[mode1]\nK = [1.0, 'a', 2.0]\n", r"mode1.K\[1\]"),
        ("[mode1]\nkp = true\n", "mode1.kp"),
        ("[switching]\nthreshold = 3.0\n", "switching.threshold"),
        ("colour = 'red'\n", "colour"),
        ("[noise]\nq_std = -1.0\n", "noise.q_std"),
        ("[switching]\ninitial_mode = 3\n", "initial_mode"),
        ("[switching]\nindex_period_s = 0.0\n", "index_period_s"),
        ("mode1 = 3\n", "mode1"),
    ],
)
def test_bad_keys_and_values_name_the_culprit(tmp_path, text, culprit):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(InputError, match=culprit):
        config.load(path)


def test_malformed_toml_names_the_file(tmp_path):
    path = tmp_path / "broken.toml"
    path.write_text("horizon_s = = 3\n")
    with pytest.raises(InputError, match="broken.toml"):
        config.load(path)


def test_missing_file_is_named(tmp_path):
    with pytest.raises(InputError, match="nowhere.toml"):
        config.load(tmp_path / "nowhere.toml")


@pytest.mark.parametrize(
    "change, culprit",
    [
        ({"initial": {"q": [0.0, 0.0]}}, "initial.q"),
        ({"mode2": {"K": [1.0, 1.0, 1.0, 1.0]}}, "mode2.K"),
        ({"reference": {"t_end": [1.0]}}, "reference.t_end"),
    ],
)
def test_arrays_of_the_wrong_size_are_named_when_built(change, culprit):
    with pytest.raises(InputError, match=culprit):
        build(config.from_dict(change))


def test_robot_paths_in_a_file_are_relative_to_it(tmp_path):
    path = tmp_path / "s.toml"
    path.write_text("[robot]\nurdf = 'robots/arm.urdf'\n")
    s = config.load(path)
    assert s.robot.urdf == str((tmp_path / "robots" / "arm.urdf").resolve())
    with pytest.raises(InputError, match="arm.urdf"):
        build(s)


def test_replace_of_top_level_keys_is_what_it_was():
    s = Scenario().replace(horizon_s=1.0, seed=3, name="short")
    assert (s.horizon_s, s.seed, s.name) == (1.0, 3, "short")
    assert s == config.from_dict({"horizon_s": 1.0, "seed": 3, "name": "short"})
    assert type(s.horizon_s) is float and type(s.seed) is int


def test_replace_of_a_section_table_changes_only_its_keys():
    base = Scenario().replace(robot={"urdf": "ur5", "data": "ur5_data"})
    s = base.replace(robot={"urdf": "panda"})
    assert s.robot == config.RobotConfig(urdf="panda", data="ur5_data")
    assert Scenario().replace(noise=config.NoiseConfig(q_std=0.0)).noise == config.NoiseConfig(q_std=0.0)


def test_dotted_keys_change_one_key_of_a_section():
    import numpy as np

    s = Scenario().with_changes({"mode1.K": np.array([900.0, 500.0, 400.0]), "noise.q_std": 0, "seed": np.int64(4)})
    assert s.mode1.K == (900.0, 500.0, 400.0) and s.mode1.kp == Scenario().mode1.kp
    assert s.noise.q_std == 0.0 and s.noise.dq_std == Scenario().noise.dq_std and s.seed == 4
    assert Scenario().replace(**{"mode1.K": [900.0, 500.0, 400.0]}).mode1.K == (900.0, 500.0, 400.0)
    both = Scenario().with_changes({"mode2.kp": 150.0, "mode2": {"kd": 90.0}})
    assert (both.mode2.kp, both.mode2.kd) == (150.0, 90.0)


@pytest.mark.parametrize(
    "changes, message",
    [
        ({"horizon_s": "2"}, "'horizon_s' must be a number"),
        ({"seed": 1.5}, "'seed' must be an integer"),
        ({"seed": True}, "'seed' must be an integer"),
        ({"robot": {"urdf": 5}}, "'robot.urdf' must be a string"),
        ({"robot": "ur5"}, "'robot' must be a table"),
        ({"robot.colour": "red"}, r"unknown scenario key\(s\) \['robot.colour'\]"),
        ({"colour": 1}, r"unknown scenario key\(s\) \['colour'\]"),
        ({"mode1.K": [1.0, "a", 2.0]}, r"'mode1.K\[1\]' must be a number"),
        ({"mode1.K": [1.0, -1.0, 2.0]}, "'mode1.K' must be positive"),
        ({"noise": config.NoiseConfig(q_std=-1.0)}, "'noise.q_std' must be non-negative"),
        ({"horizon_s": 0.0}, "'horizon_s' must be positive"),
        ({"mode1.K": [1.0, 1.0, 1.0], "mode1": {"K": [2.0, 2.0, 2.0]}}, "'mode1.K' is given twice"),
        ({"mode1..K": [1.0]}, "'mode1..K' has an empty part"),
    ],
)
def test_replace_checks_every_change_as_a_file_would(changes, message):
    with pytest.raises(InputError, match=message):
        Scenario().with_changes(changes)
    if all(key.isidentifier() for key in changes):
        with pytest.raises(InputError, match=message):
            Scenario().replace(**changes)


def test_every_invalid_key_of_a_file_is_reported_at_once(tmp_path):
    path = tmp_path / "bad.toml"
    path.write_text('horizon_s = "long"\nbogus = 1\n[mode1]\nKp = 3\nK = [1.0, "a", 1.0]\n[noise]\nq_std = -1.0\n')
    with pytest.raises(InputError) as info:
        config.load(path)
    message = str(info.value)
    assert "\n" not in message and message.startswith(f"{path}: 5 problems: ")
    assert "'noise.q_std' must be non-negative" in message  # a range check, beside the type errors
    for culprit in ("'horizon_s' must be a number", "['bogus']", "['mode1.Kp']", "'mode1.K[1]' must be a number"):
        assert culprit in message, culprit
    # The range checks of single keys, once the types are right, are collected the same way.
    with pytest.raises(InputError, match=r"2 problems: \(1\) scenario key 'horizon_s' must be positive.*"
                                         r"\(2\) scenario key 'noise.q_std' must be non-negative"):
        config.from_dict({"horizon_s": -1.0, "noise": {"q_std": -1.0}})


def test_the_dump_says_what_every_key_is_and_reads_back_the_same():
    text = config.dumps(Scenario())
    assert config.from_dict(tomllib.loads(text)) == Scenario()
    keys = [line.split(" = ")[0] for line in text.splitlines() if " = " in line]
    commented = [line for line in text.splitlines() if " = " in line and "  # " in line]
    assert len(commented) == len(keys) == len(config.KEY_HELP)  # every key, and no note without a key
    assert "horizon_s = 10.0  # simulated time [s]" in text
    assert "K = [1000.0, 500.0, 500.0]  # Mode 1 sliding gain per joint, motor side [rad/s^2]" in text
    assert " # " not in config.dumps(Scenario(), comments=False)
