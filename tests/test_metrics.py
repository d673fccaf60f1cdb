"""Metrics: segments, the filtered true h, and Table II columns on a hand-made result."""

import numpy as np
import pytest

from ism_robot import Result, Scenario, config
from ism_robot.metrics import filtered_true_h, segments, summarize
from ism_robot.results import BOTH_LOOPS_SERIES, SERIES


def make_result(mode_flag, h_true, h_hat=None, tau=None, dt=1e-3, mu=0.01, reaching_s=0.0):
    n = len(mode_flag)
    scenario = config.to_dict(
        Scenario().replace(sample_time_s=dt, horizon_s=n * dt)
    )
    scenario["checks"]["reaching_s"] = reaching_s
    scenario["mode1"]["mu_s"] = scenario["mode2"]["mu_s"] = mu
    series = {name: np.zeros((n, 3)) for name in SERIES if name not in BOTH_LOOPS_SERIES}
    series.update(
        t=np.arange(n) * dt,
        p_sw=np.zeros(n),
        threshold=np.zeros(n),
        mode_flag=np.asarray(mode_flag, dtype=np.int8),
        tool_xz=np.zeros((n, 2)),
        controller_ns=np.full(n, 1000, dtype=np.int64),
        h_true=h_true,
        h_hat=h_true.copy() if h_hat is None else h_hat,
    )
    if tau is not None:
        series["tau"] = tau
    return Result(strategy="sw", series=series, scenario=scenario, seed=0, facts={"switch_times_s": []})


def test_segments_split_at_mode_changes():
    assert segments(np.array([1, 1, -1, -1, -1, 1])) == [(0, 2, 1), (2, 5, -1), (5, 6, 1)]


def test_filtered_true_h_restarts_at_each_switch_and_matches_the_recursion():
    flag = np.array([1] * 50 + [-1] * 50)
    h = np.ones((100, 3))
    r = make_result(flag, h)
    f = filtered_true_h(r)
    alpha = 1 - np.exp(-1e-3 / 0.01)
    expected = np.zeros(100)
    for k in range(1, 100):
        expected[k] = 0.0 if k == 50 else expected[k - 1] + alpha * (1.0 - expected[k - 1])
    np.testing.assert_allclose(f[:, 0], expected, atol=1e-12)


def test_table_ii_columns_per_mode_and_null_for_unused_modes():
    flag = np.ones(200, dtype=int)
    tau = np.tile([3.0, -4.0, 0.5], (200, 1))
    r = make_result(flag, np.full((200, 3), 2.0), tau=tau)
    m = summarize(r)
    assert m.joints[1].tau_rms == pytest.approx(4.0)
    assert m.joints[0].h_cen_rms is None
    assert m.estimator_rel_error["mode2"] is None and m.controller_us_per_step["mode2"] is None
    assert m.controller_us_per_step["mode1"] == pytest.approx(1.0)
    assert m.mode1_share == 1.0 and m.peak_abs_tau == [3.0, 4.0, 0.5]


def test_estimator_error_is_zero_for_a_perfect_estimator():
    flag = np.ones(300, dtype=int)
    h = np.tile(np.sin(np.linspace(0, 3, 300))[:, None], (1, 3)) + 2.0
    r = make_result(flag, h)
    filtered = filtered_true_h(r)
    r.series["h_hat"] = filtered
    m = summarize(r)
    assert m.estimator_rel_error["mode1"] == pytest.approx(0.0, abs=1e-12)
    assert m.estimator_rel_error_raw["mode1"] > 0


def test_the_estimator_is_judged_after_the_reaching_phase_and_the_reaching_phase_apart():
    flag = np.ones(400, dtype=int)
    h = np.full((400, 3), 2.0)
    r = make_result(flag, h, reaching_s=0.2)
    hat = filtered_true_h(r)
    hat[:200] += 1.0  # wrong only during the reaching phase (the first 0.2 s)
    r.series["h_hat"] = hat
    m = summarize(r)
    assert m.estimator_rel_error["mode1"] == pytest.approx(0.0, abs=1e-12)
    assert m.estimator_rel_error_reaching > 0.4


def test_sigma_is_judged_against_the_band_after_the_reaching_phase():
    flag = np.ones(400, dtype=int)
    r = make_result(flag, np.zeros((400, 3)), reaching_s=0.2)
    r.facts["sliding_band"] = [[0.1, 0.1, 0.1], [1e-3, 1e-3, 1e-3]]
    r.series["Sigma"][:200] = 50.0  # the reaching phase: not judged
    r.series["Sigma"][300, 1] = 0.25
    m = summarize(r)
    assert m.sigma_band_ratio["mode1"] == pytest.approx([0.0, 2.5, 0.0])
    assert m.sigma_band_ratio["mode2"] is None


@pytest.mark.parametrize("strategy", ["sw", "dec"])
def test_the_streamed_reaching_phase_equals_the_numpy_oracle_and_the_batched_run_has_it(strategy):
    # Sw switches at 0.06 s, in the reaching phase (0.3 s): both modes' bands within it.
    from ism_robot import build, simulate
    from ism_robot.engine.batched import run_batch

    from .oracle.metrics import reaching_phase

    setup = build(Scenario(horizon_s=0.5))
    result = simulate(setup, strategy)
    m = summarize(result)
    phase, from_t0 = reaching_phase(result, setup.scenario.checks.reaching_s)
    assert m.reaching_phase.duration_s == phase["duration_s"]
    assert m.reaching_phase.peak_band_ratio == phase["peak_band_ratio"]
    assert m.sigma_band_ratio_from_t0 == from_t0
    assert max(phase["peak_band_ratio"]) > 1 and max(phase["duration_s"]) > 0  # a phase to find
    batched = run_batch([setup], strategy, threads=1)["metrics"][0]
    assert batched.reaching_phase == m.reaching_phase and batched.sigma_band_ratio_from_t0 == from_t0


def test_an_excursion_begun_in_the_reaching_phase_is_followed_to_its_end():
    flag = np.ones(400, dtype=int)
    r = make_result(flag, np.zeros((400, 3)), reaching_s=0.2)
    r.facts["sliding_band"] = [[1.0] * 3, [1.0] * 3]
    r.series["Sigma"][150:260, 0] = 3.0  # begins in the phase (0.2 s), ends at 0.26 s
    r.series["Sigma"][300:310, 1] = 3.0  # after the phase only: sliding lost, not reaching
    m = summarize(r)
    assert m.reaching_phase.duration_s == [pytest.approx(0.26), 0.0, 0.0]
    assert m.reaching_phase.peak_band_ratio == [3.0, 0.0, 0.0]
    assert m.sigma_band_ratio["mode1"] == [3.0, 3.0, 0.0]
