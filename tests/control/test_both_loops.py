"""Both ISM loops running (``switching.estimators = "both"``, the paper's Fig. 1): the compiled
driver, the batched engine and the strategy objects in the Python loop equal the numpy oracle on
every series, both estimates included, through switches both ways, with and without a saturating
actuator and with Mode 1's gravity feed-forward; the incoming loop is not restarted at a switch;
the default ("active") runs one loop and logs no extra series; a bad value is refused by name."""

import numpy as np
import pinocchio as pin
import pytest

from ism_robot import Result, Scenario, build, simulate
from ism_robot.engine.batched import run_batch
from ism_robot.errors import InputError
from ism_robot.plant import friction_torque
from tests import oracle
from tests.engine.test_fast import assert_equals_oracle

# Low T_max and a high A_min: the rule switches every dwell, both ways, within a short horizon.
TOGGLING = {"switching.estimators": "both", "switching.t_max": 50.0, "switching.a_min": 1e3,
            "switching.dwell_s": 0.02}
ESTIMATES = ("h_hat_dec", "h_hat_cen")


def assert_estimates_equal(series, expected, what):
    for key in ESTIMATES:
        scale = max(1.0, float(np.max(np.abs(expected[key]))))
        np.testing.assert_allclose(series[key], expected[key], rtol=0, atol=1e-9 * scale, err_msg=f"{what}: {key}")


@pytest.mark.parametrize("changes", [
    {},
    {"actuator": {"name": "saturation", "rate_limit_nm_per_s": 2e6}},
    {"mode1.gravity_feedforward": True, "switching.mode1_index": "rms"},
], ids=["ideal", "saturated", "gravity_feedforward"])
def test_both_loops_equal_the_oracle_on_every_engine(changes):
    setup = build(Scenario().replace(horizon_s=0.1, **TOGGLING, **changes))
    expected = oracle.run(setup, "sw")
    assert set(ESTIMATES) <= set(expected)
    flag = expected["mode_flag"]
    assert np.count_nonzero(np.diff(flag)) >= 3  # switches both ways: each loop both active and inactive
    fast = simulate(setup, "sw", engine="fast")
    assert fast.facts["engine"] == "fast" and "engine_note" not in fast.facts
    python = simulate(setup, "sw", engine="reference")
    batch = run_batch([setup, setup], "sw", full=True)["series"][1]
    for series, what in ((fast.series, "compiled"), (python.series, "Python loop"), (batch, "batched")):
        assert_equals_oracle(series, expected, what)
        assert_estimates_equal(series, expected, what)
    # The active loop's estimate is the logged h_hat: the one the switching block reads (eq. (14)).
    np.testing.assert_array_equal(np.where(flag[:, None] == 1, fast["h_hat_dec"], fast["h_hat_cen"]), fast["h_hat"])


def test_the_incoming_loop_is_not_restarted_at_a_switch():
    setup = build(Scenario().replace(horizon_s=0.05, **TOGGLING))
    both = simulate(setup, "sw")
    active = simulate(build(setup.scenario.replace(**{"switching.estimators": "active"})), "sw")
    k = int(np.flatnonzero(np.diff(both["mode_flag"]))[0]) + 1  # the first sample in Mode 2
    assert int(np.flatnonzero(np.diff(active["mode_flag"]))[0]) + 1 == k  # the same first switch
    # Restarted, the incoming loop's Sigma is 0 and its fresh filter reads 0 at the switch;
    # running since t0, its estimate at the switch goes on from where it was.
    np.testing.assert_array_equal(active["Sigma"][k], 0.0)
    np.testing.assert_array_equal(active["h_hat"][k], 0.0)
    assert np.all(both["h_hat"][k] != 0.0)
    assert np.max(np.abs(both["h_hat"][k] - both["h_hat_cen"][k - 1])) < 0.05 * np.max(np.abs(both["h_hat_cen"][k - 1]))
    assert "h_hat_dec" not in active.series and "h_hat_cen" not in active.series


def test_a_both_loops_result_saves_and_loads_with_its_estimates(tmp_path):
    result = simulate(build(Scenario().replace(horizon_s=0.01, **{"switching.estimators": "both"})), "sw")
    loaded = Result.load(result.save(tmp_path / "both.npz"))
    for key in ESTIMATES:
        np.testing.assert_array_equal(loaded[key], result[key])


def test_single_mode_strategies_run_their_one_loop_under_both():
    setup = build(Scenario().replace(horizon_s=0.01, **{"switching.estimators": "both"}))
    dec = simulate(setup, "dec")
    assert "h_hat_dec" not in dec.series  # the option is the switching block's
    np.testing.assert_array_equal(dec["tau"], simulate(build(Scenario().replace(horizon_s=0.01)), "dec")["tau"])


def test_a_bad_estimators_value_is_refused_naming_the_key():
    with pytest.raises(InputError, match="scenario key 'switching.estimators' must be one of active, both, got 'all'"):
        Scenario().replace(**{"switching.estimators": "all"})


def test_the_inactive_decentralized_loop_estimates_its_own_perturbation():
    """While Mode 2 is active, Mode 1's loop runs on the applied torque: its estimate follows its
    own h = Kr (ddq_ref - ddq) - v, v = tau / (-B-bar / Kr) the control the applied torque
    realises, through the estimator's filter (numpy here), to 10 % (the sign law's ripple through
    the filter, K T / mu = 2.3 rad/s^2 on joint 1, is most of joint 1's 7 % here)."""
    setup = build(Scenario().replace(horizon_s=1.0, **{"switching.estimators": "both"}))
    run = simulate(setup, "sw")
    idle = (run["mode_flag"] == -1) & (run["t"] > 0.5)  # Mode 2 active, the inactive loop settled
    assert idle.sum() > 5000
    gear, inertia = setup.robot.gear_ratio, setup.nominal_inertia
    h = gear * (run["ddq_ref"] - run["ddq"]) - run["tau"] / (-inertia / gear)
    alpha = -np.expm1(-setup.dt / setup.scenario.mode1.mu_s)
    filtered, y = np.empty_like(h), np.zeros(h.shape[1])
    for k in range(h.shape[0]):  # the filter's output at a sample, then its step (eq. (21), held input)
        filtered[k] = y
        y = y + alpha * (h[k] - y)
    error = np.sqrt(np.mean((run["h_hat_dec"][idle] - filtered[idle]) ** 2, axis=0))
    assert np.all(error < 0.10 * np.sqrt(np.mean(filtered[idle] ** 2, axis=0))), error


def test_the_inactive_centralized_loop_estimates_its_own_perturbation():
    """While Mode 1 is active, Mode 2's loop runs on the applied torque: its estimate follows its
    own h = ddq_ref - ddq - v, v = -B-hat^-1 (tau - n-hat - f-hat) the control the applied torque
    realises (Pinocchio's articulated-body algorithm on the controller's model here), through its
    filter (numpy), within the sign law's ripple through the filter, K T / mu RMS per joint (the
    error is about half of it). Noise off, so that the logged true state is the measured one the
    loop evaluates its model at; without the friction model in v the error is 1.4 to 2.4 times
    the bound."""
    setup = build(Scenario().replace(**{"switching.estimators": "both", "noise.q_std": 0.0, "noise.dq_std": 0.0}))
    run = simulate(setup, "sw")
    flag = run["mode_flag"]
    back = int(np.flatnonzero(np.diff(flag))[-1]) + 1
    assert flag[back] == 1 and flag[-1] == 1  # the paper's scenario: back in Mode 1 before its rest
    idle = (flag == 1) & (run["t"] > run["t"][back] + 0.5)  # Mode 1 active, the inactive loop settled
    assert idle.sum() > 5000
    model, cfg = setup.controller_model, setup.scenario.mode2
    data = model.createData()
    v = np.empty_like(run["tau"])
    for k, (q, dq, tau) in enumerate(zip(run["q"], run["dq"], run["tau"])):
        fric = friction_torque(dq, setup.controller_viscous_friction, setup.controller_coulomb_friction,
                               setup.scenario.plant.coulomb_velocity)
        v[k] = -pin.aba(model, data, q, dq, tau - fric)
    h = run["ddq_ref"] - run["ddq"] - v
    alpha = -np.expm1(-setup.dt / cfg.mu_s)
    filtered, y = np.empty_like(h), np.zeros(h.shape[1])
    for k in range(h.shape[0]):  # the filter's output at a sample, then its step (eq. (21), held input)
        filtered[k] = y
        y = y + alpha * (h[k] - y)
    error = np.sqrt(np.mean((run["h_hat_cen"][idle] - filtered[idle]) ** 2, axis=0))
    assert np.all(error < np.asarray(cfg.K) * setup.dt / cfg.mu_s), error
