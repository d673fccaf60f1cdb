"""The switching block: hysteresis by mode, dwell time, phi reset at a switch."""

import numpy as np
import pytest

from ism_robot.control import (
    MODE_CEN,
    MODE_DEC,
    CentralizedISM,
    DecentralizedISM,
    CompiledIndex,
    SwitchedISM,
    SwitchingBlock,
)
from ism_robot.kernels.pieces import rms_index


RMS = CompiledIndex(rms_index)  # the paper's index


def make_block(*, t_max=150.0, a_min=0.08, dwell=0.01, dt=5e-5, every=1, window=0.0, index1=None):
    return SwitchingBlock(t_max=t_max, a_min=a_min, dwell=dwell, window=window, dt=dt,
                          mode1_index=index1 or RMS, mode2_index=RMS, every=every)


ALWAYS = dict(t_max=-1.0, a_min=np.inf)  # an index >= 0 always crosses: only the dwell holds the rule
NEVER = dict(t_max=np.inf, a_min=-1.0)  # never crosses


def test_hysteresis_each_mode_has_its_own_threshold():
    from ism_robot.kernels.pieces import hysteresis_rule

    parameters = np.array([150.0, 0.08, 0.01])  # t_max, a_min, dwell
    assert hysteresis_rule(1.0, 151.0, 1.0, parameters) == (1.0, 150.0)
    assert hysteresis_rule(1.0, 100.0, 1.0, parameters) == (0.0, 150.0)  # inside the band: stay in Mode 1
    assert hysteresis_rule(2.0, 0.05, 1.0, parameters) == (1.0, 0.08)
    assert hysteresis_rule(2.0, 100.0, 1.0, parameters) == (0.0, 0.08)  # inside the band: stay in Mode 2
    assert hysteresis_rule(1.0, 151.0, 0.005, parameters) == (0.0, 150.0)  # not dwelt yet
    assert make_block().threshold(MODE_DEC) == 150.0 and make_block().threshold(MODE_CEN) == 0.08


def test_the_rule_is_chosen_by_name_and_an_unknown_name_is_refused_naming_the_key():
    from ism_robot import Scenario, build
    from ism_robot.control import RULES, rule_from_config
    from ism_robot.errors import InputError
    from ism_robot.kernels.pieces import hysteresis_rule

    cfg = Scenario().switching
    rule = rule_from_config(cfg)
    assert "hysteresis" in RULES and rule.function is hysteresis_rule
    assert rule.parameters == (cfg.t_max, cfg.a_min, cfg.dwell_s)
    with pytest.raises(InputError, match=r"'switching.rule': unknown rule 'nope'; available: .*hysteresis"):
        SwitchedISM.from_setup(build(Scenario().replace(**{"switching.rule": "nope"})))


def run_static(strategy, setup, n_steps, q_offset=0.01):
    """Drive the strategy with a fixed measurement slightly off the reference."""
    state = strategy.new_state()
    q_ref, dq_ref, _ = setup.reference.sample(0.0)
    q, dq = q_ref + q_offset, dq_ref.copy()
    strategy.start(state, 0.0, q, dq, q_ref, dq_ref)
    log = []
    for k in range(n_steps):
        t = k * setup.dt
        strategy.compute(state, t, q, dq, q_ref, dq_ref)
        info = state.info
        log.append((t, info.mode, info.Sigma.copy(), info.h_hat.copy(), info.p_sw))
    return state, log


def switch_times(log):
    return [log[k][0] for k in range(1, len(log)) if log[k][1] != log[k - 1][1]]


@pytest.fixture
def loops(short_setup):
    return DecentralizedISM.from_setup(short_setup), CentralizedISM.from_setup(short_setup)


def test_dwell_time_limits_the_switching_rate(short_setup, loops):
    dwell = 0.01
    block = make_block(**ALWAYS, dwell=dwell, dt=short_setup.dt)
    sw = SwitchedISM(*loops, block, initial_mode=MODE_DEC)
    _, log = run_static(sw, short_setup, 2000)
    times = np.array(switch_times(log))
    assert len(times) >= 8
    gaps = np.diff(np.concatenate(([0.0], times)))
    assert np.all(gaps >= dwell - 1e-12)
    assert np.all(gaps <= dwell + 2 * short_setup.dt)  # and it fires as soon as it may


def test_no_switch_inside_the_hysteresis_band(short_setup, loops):
    block = make_block(**NEVER, dt=short_setup.dt)
    for mode in (MODE_DEC, MODE_CEN):
        sw = SwitchedISM(*loops, block, initial_mode=mode)
        _, log = run_static(sw, short_setup, 1000)
        assert switch_times(log) == []
        assert {entry[1] for entry in log} == {mode}


def test_phi_is_reset_so_that_Sigma_is_zero_at_the_switch(short_setup, loops):
    block = make_block(**ALWAYS, dwell=0.01, dt=short_setup.dt)
    sw = SwitchedISM(*loops, block, initial_mode=MODE_DEC)
    state, log = run_static(sw, short_setup, 1000)
    switch_samples = [k for k in range(1, len(log)) if log[k][1] != log[k - 1][1]]
    assert switch_samples
    for k in switch_samples:
        np.testing.assert_array_equal(log[k][2], 0.0)  # Sigma = 0 at the switch instant
        np.testing.assert_array_equal(log[k][3], 0.0)  # the incoming filter restarts
        assert np.any(log[k - 1][2] != 0.0)  # while the outgoing loop had moved off zero


def test_index_is_evaluated_at_its_own_period(short_setup, loops):
    block = make_block(**NEVER, dt=short_setup.dt, every=20)
    sw = SwitchedISM(*loops, block, initial_mode=MODE_DEC)
    _, log = run_static(sw, short_setup, 200)
    p_sw = np.array([entry[4] for entry in log])
    changes = np.flatnonzero(np.diff(p_sw) != 0) + 1
    assert set(changes) <= set(range(0, 200, 20)) and len(changes) >= 5  # updated every 20 samples only


def test_gravity_index_discounts_exactly_the_static_gravity_load(short_setup, loops):
    import pinocchio as pin

    from ism_robot.control import index_from_config
    from ism_robot.kernels.dynamics import for_model
    from ism_robot.kernels.pieces import controller_gravity

    dec, _ = loops
    index = index_from_config(short_setup, MODE_DEC)  # the scenario's: rms_minus_gravity
    assert index.gravity and index.model is short_setup.controller_model
    q = np.array([0.3, 0.2, 1.0])
    g = pin.computeGeneralizedGravity(short_setup.controller_model, short_setup.controller_model.createData(), q)
    gravity = controller_gravity(for_model(short_setup.controller_model).arguments(), q, np.zeros(3), np.zeros(3))
    np.testing.assert_allclose(gravity, g, rtol=0, atol=1e-9)
    static = dec.gear_ratio / dec.nominal_inertia * g
    assert index.evaluate(static, gravity) == pytest.approx(0.0, abs=1e-9)
    assert index.evaluate(static + 3.0, gravity) == pytest.approx(3.0)
    assert index_from_config(short_setup, MODE_CEN).evaluate(static + 3.0, gravity) == pytest.approx(
        np.sqrt(np.mean((static + 3.0) ** 2)))  # Mode 2's: the plain RMS


def test_an_unknown_index_is_refused_naming_its_key():
    from ism_robot import Scenario, build
    from ism_robot.errors import InputError

    with pytest.raises(InputError, match=r"'switching.mode2_index': unknown index 'nope'; available: .*rms"):
        SwitchedISM.from_setup(build(Scenario().replace(**{"switching.mode2_index": "nope"})))
    with pytest.raises(InputError, match="'rms_minus_gravity' is Mode 1's index"):
        SwitchedISM.from_setup(build(Scenario().replace(**{"switching.mode2_index": "rms_minus_gravity"})))


def test_exponential_window_smooths_the_index():
    block = make_block(window=0.01, dt=5e-5, every=20)
    assert block.smoothing == pytest.approx(1 - np.exp(-20 * 5e-5 / 0.01))
    assert make_block().smoothing == 1.0
