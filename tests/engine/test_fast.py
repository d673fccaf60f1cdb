"""The compiled engines, single and batched, equal the oracle on every series; what does not\ncompile runs in the Python loop and says so."""

from dataclasses import asdict

import numpy as np
import pytest

from ism_robot import Scenario, build, config, simulate, summarize
from ism_robot.control import DecentralizedISM, available, register
from ism_robot.engine.batched import run_batch
from ism_robot.engine.plan import FastPathUnavailable
from tests import oracle


@pytest.fixture(scope="module")
def setup():
    return build(Scenario().replace(horizon_s=0.3))


SERIES = ("q", "dq", "ddq", "tau", "sigma", "Sigma", "h_hat", "h_true")


def assert_equals_oracle(series, expected, what):
    """Every series to 1e-9 of its scale, the mode sequence exactly."""
    np.testing.assert_array_equal(series["mode_flag"], expected["mode_flag"], err_msg=what)
    for key in SERIES:
        scale = max(1.0, float(np.max(np.abs(expected[key]))))
        np.testing.assert_allclose(series[key], expected[key], rtol=0, atol=1e-9 * scale, err_msg=f"{what}: {key}")
    np.testing.assert_allclose(series["p_sw"], expected["p_sw"], rtol=1e-9, atol=1e-9, equal_nan=True, err_msg=what)


BUILT_IN = ["sw", "dec", "cen", "sw_bl", "dec_bl", "cen_bl", "sw_st", "dec_st", "cen_st"]


def test_the_nine_built_in_strategies_are_all_registered():
    assert set(BUILT_IN) <= set(available())


@pytest.mark.parametrize("name", BUILT_IN)
def test_every_built_in_strategy_runs_compiled_and_equals_the_oracle(setup, name):
    expected = oracle.run(setup, name)
    fast = simulate(setup, name, engine="fast")
    python = simulate(setup, name, engine="reference")
    assert fast.facts["engine"] == "fast" and "engine_note" not in fast.facts
    assert_equals_oracle(fast.series, expected, f"{name}, compiled")
    assert_equals_oracle(python.series, expected, f"{name}, strategy objects in the Python loop")
    batch = run_batch([setup, build(setup.scenario.replace(seed=5))], name, full=True, chunk=250)
    assert_equals_oracle(batch["series"][0], expected, f"{name}, batched")
    # The batch's streaming metrics judge sliding against the band of the laws the strategy runs,
    # as the single run's summary does.
    summary = summarize(fast)
    for mode, ratios in summary.sigma_band_ratio.items():
        got = batch["metrics"][0].sigma_band_ratio[mode]
        assert (ratios is None and got is None) or got == pytest.approx(ratios, rel=1e-9), (name, mode)
    assert_equals_oracle(batch["series"][1], oracle.run(build(setup.scenario.replace(seed=5)), name),
                         f"{name}, batched, second scenario")


def test_compiled_with_saturation_substeps_payload_and_mass_mismatch():
    scenario = config.from_dict({"horizon_s": 0.2, "actuator": {"name": "saturation"}, "plant": {"substeps": 3},
                                 "mismatch": {"payload_kg": 2.0, "mass_scale": 1.05}})
    setup = build(scenario)
    expected = oracle.run(setup, "sw")
    assert_equals_oracle(simulate(setup, "sw", engine="fast").series, expected, "single")
    assert_equals_oracle(run_batch([setup], "sw", full=True)["series"][0], expected, "batched")


def test_compiled_with_a_payload_picked_up_mid_run():
    scenario = config.from_dict({"horizon_s": 0.3, "mismatch": {"payload_kg": 5.0, "payload_from_s": 0.12}})
    setup = build(scenario)
    expected = oracle.run(setup, "sw")
    fast = simulate(setup, "sw")
    assert fast.facts["engine"] == "fast"
    assert_equals_oracle(fast.series, expected, "payload step, single")
    assert_equals_oracle(run_batch([setup], "sw", full=True)["series"][0], expected, "payload step, batched")


def test_a_subclass_runs_compiled_and_a_python_compute_falls_back_and_says_so(monkeypatch):
    from ism_robot.control import base

    monkeypatch.setattr(base, "_REGISTRY", dict(base._REGISTRY))  # the classes below stay here
    @register
    class Renamed(DecentralizedISM):
        """A subclass composed of the same pieces."""

        name = "test_renamed_dec"

    @register
    class Doubled(DecentralizedISM):
        """A subclass with its own Python compute."""

        name = "test_python_dec"

        def compute(self, state, t, q, dq, q_ref, dq_ref):
            return 0.5 * super().compute(state, t, q, dq, q_ref, dq_ref)

    short = build(Scenario().replace(horizon_s=0.05))
    assert simulate(short, "test_renamed_dec").facts["engine"] == "fast"
    with pytest.warns(UserWarning, match="overrides compute"):
        result = simulate(short, "test_python_dec", engine="fast")
    assert result.facts["engine"] == "reference" and "overrides compute" in result.facts["engine_note"]
    with pytest.raises(FastPathUnavailable, match="overrides compute"):
        run_batch([short], "test_python_dec")


def test_metrics_only_run_equals_the_summary_of_a_full_run(setup):
    from ism_robot.engine.fast import run_metrics

    full = summarize(simulate(setup, "sw", engine="fast"))
    lean = run_metrics(setup, "sw", chunk=777)  # chunk boundaries anywhere
    assert lean.switch_times_s == pytest.approx(full.switch_times_s)
    for a, b in zip(lean.joints, full.joints):
        for key, value in asdict(b).items():
            assert getattr(a, key) == pytest.approx(value, rel=1e-12), key
    for mode, value in full.estimator_rel_error.items():
        assert (value is None and lean.estimator_rel_error[mode] is None) or \
            lean.estimator_rel_error[mode] == pytest.approx(value, rel=1e-12)
    assert lean.max_abs_sigma_int == pytest.approx(full.max_abs_sigma_int)
