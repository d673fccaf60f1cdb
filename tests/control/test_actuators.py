"""The actuator component: the built-in saturation (with its rate limit and anti-windup) and a
plug-in actuator run compiled, single and batched, and equal an independent numpy oracle on
every series; a saturated run keeps |tau| within the limits and, with anti-windup, the sliding
band after the reaching phase on every joint; Mode 1's gravity feed-forward likewise."""

import numpy as np
import pytest

from ism_robot import Scenario, build, config, simulate, summarize
from ism_robot.engine.batched import run_batch
from ism_robot.errors import InputError
from tests import examples, oracle
from tests.engine.test_fast import assert_equals_oracle

SATURATION = {"name": "saturation", "rate_limit_nm_per_s": 2e6}


@pytest.mark.parametrize("anti_windup", [True, False])
@pytest.mark.parametrize("name", ["dec", "cen", "sw"])
def test_saturation_with_a_rate_limit_equals_the_oracle_on_every_engine(name, anti_windup):
    setup = build(Scenario().replace(horizon_s=0.15, actuator={**SATURATION, "anti_windup": anti_windup}))
    expected = oracle.run(setup, name)
    assert np.all(np.abs(expected["tau"]) <= setup.robot.torque_limit)
    rate_step = SATURATION["rate_limit_nm_per_s"] * setup.dt
    assert np.all(np.abs(expected["tau"][0]) <= rate_step)  # the kick is rate-limited from rest
    assert np.all(np.abs(np.diff(expected["tau"], axis=0)) <= rate_step * (1 + 1e-12))
    assert np.any(np.abs(expected["tau"]) == setup.robot.torque_limit)  # and then clipped
    fast = simulate(setup, name, engine="fast")
    assert fast.facts["engine"] == "fast" and "engine_note" not in fast.facts
    assert_equals_oracle(fast.series, expected, f"{name}, compiled")
    assert_equals_oracle(simulate(setup, name, engine="reference").series, expected, f"{name}, Python loop")
    assert_equals_oracle(run_batch([setup, setup], name, full=True)["series"][1], expected, f"{name}, batched")


@pytest.fixture(scope="module")
def saturated_runs():
    """2-s runs of Dec and Cen, saturated, with and without anti-windup."""
    runs = {}
    for anti_windup in (True, False):
        setup = build(Scenario().replace(horizon_s=2.0, actuator={"name": "saturation", "anti_windup": anti_windup}))
        for name in ("dec", "cen"):
            runs[name, anti_windup] = setup, simulate(setup, name)
    return runs


@pytest.mark.parametrize("name, mode", [("dec", "mode1"), ("cen", "mode2")])
def test_anti_windup_keeps_the_band_after_the_reaching_phase_and_without_it_the_integral_winds_up(
        saturated_runs, name, mode):
    setup, kept = saturated_runs[name, True]
    _, wound = saturated_runs[name, False]
    for result in (kept, wound):
        assert np.all(np.abs(result["tau"]) <= setup.robot.torque_limit)
        assert np.any(np.abs(result["tau"]) == setup.robot.torque_limit)  # it did saturate
    ratios = summarize(kept).sigma_band_ratio[mode]
    assert max(ratios) < 1.0, ratios  # every joint in the band after the reaching phase
    # Without it the torque the actuator takes away accumulates in Sigma (Dec's joint 1, Cen's
    # joint 2 on this scenario): out of the band by orders of magnitude.
    assert max(summarize(wound).sigma_band_ratio[mode]) > 10.0


def test_the_ideal_actuator_is_the_default_and_leaves_the_torque_as_it_is():
    setup = build(Scenario().replace(horizon_s=0.01))
    result = simulate(setup, "dec")
    assert np.max(np.abs(result["tau"][0])) > 100 * setup.robot.torque_limit[0]  # the paper's unsaturated kick
    assert summarize(result).share_over_torque_limit[0] > 0  # reported against the robot's limits


def test_mode1_gravity_feedforward_equals_the_oracle():
    setup = build(Scenario().replace(horizon_s=0.15, **{"mode1.gravity_feedforward": True,
                                                        "switching.mode1_index": "rms"}))
    for name in ("dec", "sw"):
        expected = oracle.run(setup, name)
        assert_equals_oracle(simulate(setup, name, engine="fast").series, expected, f"{name}, compiled")
        assert_equals_oracle(run_batch([setup], name, full=True)["series"][0], expected, f"{name}, batched")
    plain = simulate(build(setup.scenario.replace(**{"mode1.gravity_feedforward": False})), "dec")
    assert not np.allclose(plain["tau"], simulate(setup, "dec")["tau"])


@pytest.mark.parametrize("changes, message", [
    ({"saturation": {"enabled": True}}, 'replaced by [actuator] (name = "saturation")'),
    ({"actuator": {"rate_limit_nm_per_s": -1.0}}, "'actuator.rate_limit_nm_per_s' must be non-negative"),
    ({"mode2": {"gravity_feedforward": True}}, "'mode2.gravity_feedforward' must be false"),
])
def test_bad_actuator_keys_are_refused_naming_the_key(changes, message):
    with pytest.raises(InputError, match=message.replace("[", r"\[").replace("(", r"\(").replace(")", r"\)")):
        config.from_dict(changes)


def test_an_unregistered_actuator_is_refused_for_every_strategy():
    setup = build(Scenario().replace(horizon_s=0.01, actuator={"name": "nope"}))
    with pytest.raises(InputError, match="'actuator.name': unknown actuator 'nope'; available: none, saturation"):
        simulate(setup, "dec")


@pytest.fixture(scope="module")
def motor_lag():
    with examples.imported("plugin_actuator") as module:
        yield module


def lag_oracle(limit, alpha):
    """The motor's torque: the lag's output, then the lag moves towards the clipped command (numpy)."""
    def step(memory, commanded):
        applied = memory.get("y", np.zeros_like(commanded))
        memory["y"] = applied + alpha * (np.clip(commanded, -limit, limit) - applied)
        return applied
    return step


@pytest.mark.parametrize("name", ["dec", "sw"])
def test_the_plugin_actuator_runs_compiled_and_equals_its_oracle(motor_lag, name):
    setup = build(Scenario().replace(horizon_s=0.15, actuator={"name": "motor_lag", "parameters": [200.0]}))
    alpha = motor_lag.lag_gain(200.0, setup.dt)
    expected = oracle.run(setup, name, strategy=oracle.Actuated(
        oracle.make(name, build(setup.scenario.replace(actuator={"name": "none"}))),
        lag_oracle(setup.robot.torque_limit, alpha), dt=setup.dt))
    fast = simulate(setup, name, engine="fast")
    assert fast.facts["engine"] == "fast" and "engine_note" not in fast.facts
    assert_equals_oracle(fast.series, expected, f"{name} with motor_lag, compiled")
    assert_equals_oracle(run_batch([setup, setup], name, full=True)["series"][1], expected, "motor_lag, batched")
    np.testing.assert_array_equal(fast["tau"][0], 0.0)  # the motor starts at rest


def test_the_plugin_actuator_refuses_a_bad_bandwidth_naming_the_key(motor_lag):
    setup = build(Scenario().replace(horizon_s=0.01, actuator={"name": "motor_lag"}))
    with pytest.raises(InputError, match="'actuator.parameters': the motor_lag actuator takes one positive number"):
        simulate(setup, "dec")


@pytest.mark.parametrize("name", ["none", "saturation"])
def test_a_builtin_actuator_given_a_plugins_parameters_is_refused(name):
    """They were ignored silently (review)."""
    setup = build(Scenario().replace(horizon_s=0.01, actuator={"name": name, "parameters": [200.0]}))
    with pytest.raises(InputError, match=f"'actuator.parameters': the '{name}' actuator takes none"):
        simulate(setup, "sw")


def test_the_ideal_actuator_given_a_rate_limit_is_refused():
    setup = build(Scenario().replace(horizon_s=0.01, actuator={"name": "none", "rate_limit_nm_per_s": 1000.0}))
    with pytest.raises(InputError, match="'actuator.rate_limit_nm_per_s': the 'none' actuator limits nothing"):
        simulate(setup, "sw")
