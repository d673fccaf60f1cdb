"""The batched engine: B scenarios in lockstep give each scenario's single-run numbers."""

import numpy as np
import pytest

from ism_robot import InputError, Scenario, build, config, simulate, summarize
from ism_robot.engine.batched import run_batch


@pytest.fixture(scope="module")
def scenarios():
    base = Scenario().replace(horizon_s=0.3)
    changes = [
        {"seed": 0},
        {"seed": 1, "noise": {"dq_std": 3e-5}},
        {"seed": 2, "mode1": {"K": [1200.0, 700.0, 1100.0]}, "switching": {"dwell_s": 0.02}},
        {"seed": 3, "mismatch": {"friction_scale": 0.8}, "mode2": {"mu_s": 0.005}},
        {"seed": 4, "reference": {"cruise_speed": [0.07, 0.07, 0.2]}, "saturation": {"enabled": False}},
    ]
    return [build(config.from_dict(c, base=base)) for c in changes]


@pytest.mark.parametrize("strategy", ["sw", "dec", "cen"])
def test_batch_equals_single_runs(scenarios, strategy):
    batch = run_batch(scenarios, strategy, full=True, chunk=1000)
    for b, setup in enumerate(scenarios):
        single = simulate(setup, strategy)
        series = batch["series"][b]
        np.testing.assert_array_equal(series["mode_flag"], single["mode_flag"])
        for key in ("q", "dq", "ddq", "tau", "Sigma", "h_hat", "h_true"):
            np.testing.assert_allclose(series[key], single[key], rtol=0, atol=1e-9, err_msg=f"{key}, scenario {b}")
        np.testing.assert_allclose(series["p_sw"], single["p_sw"], rtol=0, atol=1e-9, equal_nan=True)
        # The streaming metrics of the batch are the single run's summary.
        expected, got = summarize(single), batch["metrics"][b]
        assert got["switch_times_s"] == pytest.approx(expected["switch_times_s"])
        for je, jg in zip(expected["joints"], got["joints"]):
            for key, value in je.items():
                if value is None:
                    assert jg[key] is None
                else:
                    assert jg[key] == pytest.approx(value, rel=1e-9, abs=1e-12), key
        for mode in ("mode1", "mode2"):
            e, g = expected["estimator_rel_error"][mode], got["estimator_rel_error"][mode]
            assert (e is None and g is None) or g == pytest.approx(e, rel=1e-6)


def test_metrics_only_batch_needs_no_full_log(scenarios):
    out = run_batch(scenarios[:2], "sw")
    assert "series" not in out and len(out["metrics"]) == 2


def test_mixed_models_are_refused(scenarios):
    other = build(config.from_dict({"horizon_s": 0.3, "mismatch": {"payload_kg": 1.0}}))
    with pytest.raises(InputError, match="payload"):
        run_batch([scenarios[0], other], "sw")
