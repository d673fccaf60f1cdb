"""A compiled component that fails stops the run by name, on every engine; an incomplete
composition is refused before any run; nothing reaches a segfault."""

import re
from pathlib import Path

import numpy as np
import pytest

from ism_robot import Scenario, build, simulate
from ism_robot.control import base
from ism_robot.control import make
from ism_robot.engine.batched import run_batch
from ism_robot.errors import ComponentError, InputError
from tests.test_cli import cli, said

PLUGIN = Path(__file__).resolve().parent / "data" / "failing_law.py"
MESSAGE = ("Mode 1's reaching law 'failing_law' failed at t = 0.005 s (sample 100, joint 1): "
           "ZeroDivisionError: division by zero")


@pytest.fixture(scope="module")
def plugin():
    import sys

    from tests.examples import REGISTRIES

    saved, module = [dict(registry) for registry in REGISTRIES], sys.modules.get("failing_law")
    base.import_strategy_modules([str(PLUGIN)])
    yield
    for registry, before in zip(REGISTRIES, saved):  # what the plug-in registered reaches no other test
        registry.clear()
        registry.update(before)
    if module is None:
        sys.modules.pop("failing_law", None)


@pytest.fixture(scope="module")
def setup():
    return build(Scenario().replace(horizon_s=0.02))


@pytest.mark.parametrize("strategy", ["sw_failing", "dec_failing"])
@pytest.mark.parametrize("engine", ["fast", "reference"])
def test_a_failing_law_stops_the_run_at_its_sample_with_its_error(plugin, setup, strategy, engine):
    with pytest.raises(ComponentError) as caught:
        simulate(setup, strategy, engine=engine)
    assert str(caught.value) == f"strategy '{strategy}': {MESSAGE}"


@pytest.mark.parametrize("engine", ["fast", "reference"])
def test_a_failing_rule_stops_the_run_at_its_evaluation_with_its_error(plugin, setup, engine):
    with pytest.raises(ComponentError) as caught:
        simulate(setup, "sw_failing_rule", engine=engine)
    assert str(caught.value) == ("strategy 'sw_failing_rule': the switching rule 'failing_rule' failed at t = 0.01 s "
                                 "(sample 200): ZeroDivisionError: division by zero")


def test_a_state_that_leaves_the_finite_numbers_is_reported_where_it_does_on_both_engines(plugin, setup):
    from ism_robot.errors import SimulationError

    huge = build(Scenario().replace(horizon_s=0.02, **{"actuator.name": "huge"}))
    messages = []
    for engine in ("fast", "reference"):
        with pytest.raises(SimulationError) as caught:
            simulate(huge, "dec", engine=engine)
        messages.append(str(caught.value))
    # The actuator applies 1.7e308 N m at sample 100: the state after that sample's hold interval, t = 101 T.
    assert messages[0] == messages[1]
    assert messages[0] == ("strategy 'dec': the state is not finite at t = 0.00505 s (joint 1, after the hold "
                           "interval of sample 100); the torque held was [1.7e+308, 1.7e+308, 1.7e+308] N m"), messages[0]


@pytest.mark.parametrize("engine", ["fast", "reference"])
def test_a_law_that_returns_nan_stops_the_run_at_that_sample(plugin, setup, engine):
    with pytest.raises(ComponentError) as caught:
        simulate(setup, "dec_nan", engine=engine)
    assert re.fullmatch(r"strategy 'dec_nan': Mode 1's reaching law 'nan_law' failed at t = 0\.005 s \(sample 100, "
                        r"joint 1\): it returned nan, not a finite number \(called with [-0-9.e]+, [0-9.e]+, 0, 0, 100, "
                        r"5e-05\)", str(caught.value)), str(caught.value)


def test_a_filter_that_returns_nan_stops_the_run_and_the_batch(plugin):
    # No exception: a NaN estimate, which never crosses a threshold, would run on silently.
    short = build(Scenario().replace(horizon_s=0.02, **{"mode1.filter": "nan"}))
    message = ("Mode 1's equivalent-control filter 'nan_filter' failed at t = 0.00245 s (sample 49, joint 1): "
               "it returned nan, not a finite number (called with ")
    with pytest.raises(ComponentError) as caught:
        simulate(short, "sw")
    assert str(caught.value).startswith(f"strategy 'sw': {message}"), str(caught.value)
    with pytest.raises(ComponentError, match=re.escape(message)):
        run_batch([short, short], "sw")


def test_the_f_of_h_of_a_result_stops_at_a_filter_that_returns_nan(plugin, setup):
    """F[h] of a full result (figures, design) calls the filter as the streaming metrics do: a NaN
    is a failure there too, not a series that goes on as NaN."""
    from ism_robot.metrics import filtered_true_h

    result = simulate(setup, "dec")
    result.scenario["mode1"]["filter"] = "nan"  # the run's F[h] through the NaN filter
    with pytest.raises(ComponentError, match=re.escape("Mode 1's equivalent-control filter 'nan_filter' failed at "
                                                       "t = 0.00245 s (sample 49, joint 1): it returned nan")):
        filtered_true_h(result)


@pytest.mark.parametrize("engine", ["fast", "reference"])
def test_a_rule_that_decides_neither_switch_nor_stay_stops_the_run(plugin, setup, engine):
    """A rule returns 1.0 to switch, 0.0 to stay; 7.0 was taken as a switch at every decision."""
    with pytest.raises(ComponentError, match=re.escape(
            "strategy 'sw_seven_rule': the switching rule 'seven_rule' failed at t = 0.01 s (sample 200): it returned 7 "
            "as its decision, not 1.0 (switch) or 0.0 (stay) (called with 1, ")):
        simulate(setup, "sw_seven_rule", engine=engine)


@pytest.mark.parametrize("engine", ["fast", "reference"])
def test_a_failing_index_stops_the_run_at_its_evaluation_with_its_error(plugin, setup, engine):
    with pytest.raises(ComponentError) as caught:
        simulate(setup, "sw_failing_index", engine=engine)
    assert str(caught.value) == ("strategy 'sw_failing_index': Mode 1's switching index 'failing_index' failed at "
                                 "t = 0 s (sample 0): ZeroDivisionError: division by zero")


@pytest.mark.parametrize("strategy", ["dec", "cen", "sw"])
@pytest.mark.parametrize("engine", ["fast", "reference"])
def test_a_failing_actuator_stops_the_run_at_its_sample_with_its_error(plugin, strategy, engine):
    setup = build(Scenario().replace(horizon_s=0.02, actuator={"name": "failing"}))
    with pytest.raises(ComponentError) as caught:
        simulate(setup, strategy, engine=engine)
    assert str(caught.value) == (f"strategy '{strategy}': the actuator 'dividing_actuator' failed at t = 0 s (sample 0, "
                                 "joint 1): ZeroDivisionError: division by zero")


@pytest.mark.parametrize("engine", ["fast", "reference"])
def test_a_plugin_writing_past_its_state_stops_the_run_instead_of_corrupting_memory(plugin, setup, engine):
    with pytest.raises(ComponentError, match=r"strategy 'dec_oob_filter': the ISM loop's equivalent-control filter|"
                                             r"strategy 'dec_oob_filter': Mode 1's equivalent-control filter") as caught:
        simulate(setup, "dec_oob_filter", engine=engine)
    assert "'out_of_bounds_filter' failed at t = 0 s (sample 0, joint 1): IndexError" in str(caught.value)


def test_a_failing_law_stops_a_batch_naming_the_scenario(plugin, setup):
    with pytest.raises(ComponentError, match=r"scenario 0 of the batch, Mode 1's reaching law 'failing_law' "
                                             r"failed at t = 0.005 s \(sample 100, joint 1\): ZeroDivisionError"):
        run_batch([setup, setup], "sw_failing")


def test_the_strategy_stepped_from_python_raises_at_the_failing_sample(plugin, setup):
    strategy = make("dec_failing", setup)
    state = strategy.new_state()
    q, dq = np.asarray(setup.scenario.initial.q, float), np.zeros(3)
    strategy.start(state, 0.0, q, dq, q, dq)
    for _ in range(100):  # samples 0..99 pass
        strategy.compute(state, 0.0, q, dq, q, dq)
    with pytest.raises(ComponentError, match=r"sample 100, joint 1"):
        strategy.compute(state, 0.0, q, dq, q, dq)


@pytest.mark.parametrize("engine", ["fast", "reference"])
def test_a_torque_that_diverged_before_the_actuator_is_not_blamed_on_it(plugin, setup, engine):
    """Mode 2's inverse dynamics of a 1e300 control is NaN: the ideal actuator, given it, was
    named as the component that failed (second review)."""
    from ism_robot.errors import SimulationError

    with pytest.raises(SimulationError, match=r"strategy 'sw_huge_mode2': the controller's torque is not finite at "
                                              r"t = 5e-05 s \(sample 1, joint 1\): it was nan before the actuator"):
        simulate(setup, "sw_huge_mode2", engine=engine)


def test_a_switched_program_without_a_controller_model_is_refused_before_the_run(plugin, setup):
    with pytest.raises(InputError, match=r"strategy 'sw_no_model' runs Mode 2 .* but gives no controller model"):
        simulate(setup, "sw_no_model", engine="fast")
    with pytest.raises(InputError, match="no controller model"):
        make("sw_no_model", setup).compute(make("sw_no_model", setup).new_state(), 0.0, *([np.zeros(3)] * 4))


RULE_MESSAGE = ("strategy 'sw_failing_rule': the switching rule 'failing_rule' failed at t = 0.01 s (sample 200): "
                "ZeroDivisionError: division by zero")


@pytest.mark.parametrize("command, message", [
    (["run", "--strategy", "sw_failing", "--out", "out.npz"], f"strategy 'sw_failing': {MESSAGE}"),
    (["compare", "--strategies", "sw,sw_failing", "--json", "out.json"], f"strategy 'sw_failing': {MESSAGE}"),
    (["run", "--strategy", "sw_failing_rule", "--out", "out.npz"], RULE_MESSAGE)])
def test_through_the_console_script_one_line_exit_1_and_no_result_file(tmp_path, command, message):
    proc = cli(*command, "--import", str(PLUGIN), "--horizon", "0.02", cwd=tmp_path)
    assert proc.returncode == 1, proc.stderr
    lines = said(proc)
    assert lines == [f"ism-robot: run stopped: {message}"], proc.stderr
    assert "Traceback" not in proc.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == []


@pytest.mark.parametrize("engine", ["fast", "reference"])
@pytest.mark.parametrize("strategy, message", [
    ("sw_no_model", "strategy 'sw_no_model' runs Mode 2 (the centralized loop's inverse dynamics) but gives no "
                    "controller model: its compile_into must call Program.set_controller(model)"),
    ("sw_six_joint_model", "strategy 'sw_six_joint_model': the controller model has 6 joints; the robot has 3"),
    ("cen_short_friction", "strategy 'cen_short_friction': its viscous friction has 2 entries; the robot has 3 joints"),
    ("sw_shortk", "strategy 'sw_shortk': Mode 1's reaching law 'failing_law': K has 2 entries; the robot has 3 joints"),
    ("dec_negative_mu", "strategy 'dec_negative_mu': Mode 1's equivalent-control filter 'out_of_bounds_filter': its "
                        "time constant must be a number of seconds from 0 to 1e+06, got -1.0"),  # it was taken
    ("sw_nank", "strategy 'sw_nank': Mode 1's reaching law 'failing_law': K must be finite on every joint, got "
                "[1, nan, 2]"),  # it ran to its first sample, where the law returned NaN
    ("cen_nan_friction", "strategy 'cen_nan_friction': its viscous friction must be non-negative and finite on "
                         "every joint, got [101, nan, 2.468]"),
    ("dec_no_inertia", "strategy 'dec_no_inertia': its torque per v, -B-bar / Kr (from its nominal inertia) must be "
                       "nonzero and finite on every joint, got [-0, -0, -0]"),
])
def test_a_composition_that_cannot_run_exits_2_before_the_run_on_either_engine(tmp_path, strategy, message, engine):
    """Refused before the first sample, one line, nothing written: on the compiled engines and
    when the reference engine steps the strategy (a 6-joint model for the 3-joint arm reached a
    segfault)."""
    proc = cli("run", "--import", str(PLUGIN), "--strategy", strategy, "--engine", engine, "--horizon", "0.02",
                "--out", "o.npz", cwd=tmp_path)
    assert proc.returncode == 2, proc.stderr
    lines = said(proc)
    assert lines == [f"ism-robot: error: {message}"], proc.stderr
    assert not (tmp_path / "o.npz").exists()


def test_compare_names_the_one_of_its_strategies_that_cannot_run(tmp_path):
    proc = cli("compare", "--import", str(PLUGIN), "--strategies", "sw,sw_six_joint_model,dec", "--horizon", "0.02",
                "--no-progress", "--json", "c.json", cwd=tmp_path)
    assert proc.returncode == 2, proc.stderr
    lines = said(proc)
    assert lines == ["ism-robot: error: strategy 'sw_six_joint_model': the controller model has 6 joints; the robot "
                     "has 3"], proc.stderr
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("strategy, message", [
    ("sw_fourarg", "Mode 1's reaching law 'four_argument_law' does not compile for its signature"),
    ("sw_pylaw", "Mode 1's reaching law 'python_law' is not a compiled function: decorate it with @numba.njit"),
    ("sw_shortk", "Mode 1's reaching law 'failing_law': K has 2 entries; the robot has 3 joints"),
])
def test_a_component_that_cannot_run_is_refused_before_the_run_naming_it(plugin, setup, strategy, message):
    with pytest.raises(InputError, match=re.escape(message)):
        simulate(setup, strategy, engine="fast")


@pytest.mark.parametrize("engine", ["fast", "reference"])
def test_a_law_band_hook_is_checked_before_the_run_and_cannot_change_another_runs_band(plugin, engine):
    """The hook gets copies (one that scales its argument in place changed every later run's
    band, the setup's being shared); one that exits is one line, exit 1, before any sample."""
    setup = build(Scenario().replace(horizon_s=0.02))
    before = setup.sliding_band.copy()
    simulate(setup, "sw_mutating_band", engine=engine)
    np.testing.assert_array_equal(setup.sliding_band, before)
    np.testing.assert_array_equal(simulate(setup, "sw", engine=engine).facts["sliding_band"], before)


@pytest.mark.parametrize("engine", ["fast", "reference"])
def test_a_band_hook_that_exits_is_one_line_before_the_run(tmp_path, engine):
    proc = cli("run", "--import", str(PLUGIN), "--strategy", "sw_exiting_band", "--engine", engine, "--horizon", "60",
                "--out", "o.npz", cwd=tmp_path)
    assert proc.returncode == 1, proc.stderr
    lines = said(proc)
    assert lines == ["ism-robot: run stopped: Mode 1's reaching law 'sign_law': its sliding_band raised SystemExit: "
                     "leaving / now"], proc.stderr
    assert not (tmp_path / "o.npz").exists()


def test_a_bad_component_exits_2_with_one_line_through_the_console_script(tmp_path):
    proc = cli("run", "--import", str(PLUGIN), "--strategy", "sw_fourarg", "--horizon", "0.02", "--out", "o.npz",
                cwd=tmp_path)
    assert proc.returncode == 2, proc.stderr
    lines = said(proc)
    assert len(lines) == 1 and "does not compile for its signature" in lines[0], proc.stderr
    assert not (tmp_path / "o.npz").exists()


def test_an_unregistered_rule_is_refused_for_every_strategy(setup):
    bad = build(Scenario().replace(horizon_s=0.02, **{"switching.rule": "nope"}))
    with pytest.raises(InputError, match="'switching.rule': unknown rule 'nope'"):
        simulate(bad, "dec")


@pytest.mark.parametrize("kind, options, message", [
    ("index", ["--strategy", "sw_failing_index"],
     "strategy 'sw_failing_index': Mode 1's switching index 'failing_index' failed at t = 0 s (sample 0): "
     "ZeroDivisionError: division by zero"),
    ("filter", ["--strategy", "cen", "--config", "FILTER_CONFIG"],
     "strategy 'cen': Mode 2's equivalent-control filter 'dividing_filter' failed at t = 0 s (sample 0, joint 1): "
     "ZeroDivisionError: division by zero"),
    ("actuator", ["--strategy", "dec", "--config", "FILTER_CONFIG"],
     "strategy 'dec': the actuator 'dividing_actuator' failed at t = 0 s (sample 0, joint 1): "
     "ZeroDivisionError: division by zero"),
    ("nan_filter", ["--strategy", "sw", "--config", "FILTER_CONFIG"],
     "strategy 'sw': Mode 1's equivalent-control filter 'nan_filter' failed at t = 0.00245 s (sample 49, joint 1): "
     "it returned nan, not a finite number (called with "),
    ("nominal", ["--strategy", "sw", "--config", "FILTER_CONFIG"],
     "strategy 'sw': Mode 1's nominal law 'dividing_nominal' failed at t = 0 s (sample 0, joint 1): "
     "ZeroDivisionError: division by zero"),
])
def test_a_failing_index_filter_actuator_or_nominal_law_through_the_console_script(tmp_path_factory, kind, options, message):
    config = tmp_path_factory.mktemp("config") / "failing_component.toml"
    config.write_text({"actuator": '[actuator]\nname = "failing"\n', "nominal": '[mode1]\nnominal = "failing"\n',
                       "nan_filter": '[mode1]\nfilter = "nan"\n'}.get(kind, '[mode2]\nfilter = "failing"\n'))
    out = tmp_path_factory.mktemp("out")
    args = [str(config) if a == "FILTER_CONFIG" else a for a in options]
    proc = cli("run", "--import", str(PLUGIN), *args, "--horizon", "0.02", "--out", "out.npz", cwd=out)
    assert proc.returncode == 1, proc.stderr
    lines = said(proc)
    assert len(lines) == 1 and lines[0].startswith(f"ism-robot: run stopped: {message}"), proc.stderr
    assert lines[0] == f"ism-robot: run stopped: {message}" or message.endswith("(called with "), proc.stderr
    assert list(out.iterdir()) == []


BROKEN = Path(__file__).resolve().parent / "data" / "broken_plugins.py"


@pytest.mark.parametrize("options, code, line", [
    (["--strategy", "sw", "--config", "LAW=exploding"], 2,
     "ism-robot: error: scenario key 'mode1.law': the law 'exploding' could not be made: its factory "
     "exploding_factory raised RuntimeError: factory exploded"),
    (["--strategy", "sw", "--config", "LAW=number"], 2,
     "ism-robot: error: scenario key 'mode1.law': the factory of the law 'number' returned 42 (int), not a component "
     "(an object with its compiled 'function')"),
    (["--strategy", "broken_from_setup"], 2,
     "ism-robot: error: strategy 'broken_from_setup' (broken_plugins.BrokenFromSetup) could not be built: its "
     "from_setup raised ValueError: my strategy is broken"),
    (["--strategy", "exiting_from_setup"], 2,
     "ism-robot: error: strategy 'exiting_from_setup' (broken_plugins.ExitingFromSetup) could not be built: its "
     "from_setup raised SystemExit: 0"),
    (["--strategy", "none_from_setup"], 2,
     "ism-robot: error: strategy 'none_from_setup' (broken_plugins.NoneFromSetup) could not be built: its "
     "from_setup returned None (NoneType), not a strategy"),
    (["--strategy", "exiting_compute"], 1,
     "ism-robot: run stopped: strategy 'exiting_compute': its compute failed at t = 0.00505 s (sample 101): "
     "SystemExit: 0"),
    (["--strategy", "two_torques"], 1,
     "ism-robot: run stopped: strategy 'two_torques': its compute returned a torque of shape (2,) at t = 0 s "
     "(sample 0); the robot has 3 joints"),
    (["--strategy", "raising_compute"], 1,
     "ism-robot: run stopped: strategy 'raising_compute': its compute failed at t = 0.00505 s (sample 101): "
     "ZeroDivisionError: mine"),
])
def test_a_plugins_own_python_error_is_one_line_naming_it(tmp_path, options, code, line):
    args = []
    for a in options:
        if a.startswith("LAW="):
            config = tmp_path / "law.toml"
            config.write_text(f'[mode1]\nlaw = "{a[4:]}"\n')
            a = str(config)
        args.append(a)
    out = tmp_path / "out"
    out.mkdir()
    proc = cli("run", "--import", str(BROKEN), *args, "--horizon", "0.01", "--out", "r.npz", "--no-progress", cwd=out)
    assert proc.returncode == code, proc.stderr
    lines = [x for x in said(proc) if not x.startswith("ism-robot: warning")]
    assert lines == [line], proc.stderr
    assert list(out.iterdir()) == []


def test_a_controller_model_that_is_not_one_coordinate_per_joint_is_refused_in_one_line():
    import pinocchio as pin

    from ism_robot.errors import shown
    from ism_robot.kernels.program import Program

    model = pin.Model()
    model.addJoint(0, pin.JointModelFreeFlyer(), pin.SE3.Identity(), "base")
    with pytest.raises(InputError) as caught:
        Program(6).set_controller(model)
    assert str(caught.value) == ("the controller model must be a Pinocchio model with one coordinate per joint "
                                 "(nq = nv), got a Model with nq = 7, nv = 6")
    assert shown("first\nsecond\n") == "first / second"  # every message of a value is one line
