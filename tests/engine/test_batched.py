"""The batched engine: B scenarios in lockstep give each scenario's single-run numbers."""

from dataclasses import replace

import numpy as np
import pytest

from ism_robot import InputError, Scenario, build, config, simulate, summarize
from ism_robot.engine.batched import CHUNK_BYTES, chunk_for, run_batch
from ism_robot.metrics import JOINT_METRICS


@pytest.fixture(scope="module")
def scenarios():
    base = Scenario().replace(horizon_s=0.3)
    changes = [
        {"seed": 0},
        {"seed": 1, "noise": {"dq_std": 3e-5}},
        {"seed": 2, "mode1": {"K": [1200.0, 700.0, 1100.0]}, "switching": {"dwell_s": 0.02}},
        {"seed": 3, "mismatch": {"friction_scale": 0.8}, "mode2": {"mu_s": 0.005}},
        {"seed": 4, "reference": {"cruise_speed": [0.07, 0.07, 0.2]}, "actuator": {"name": "none"}},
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
        assert got.switch_times_s == pytest.approx(expected.switch_times_s)
        for je, jg in zip(expected.joints, got.joints):
            for key in JOINT_METRICS:
                value = getattr(je, key)
                if value is None:
                    assert getattr(jg, key) is None
                else:
                    assert getattr(jg, key) == pytest.approx(value, rel=1e-9, abs=1e-12), key
        for mode in ("mode1", "mode2"):
            e, g = expected.estimator_rel_error[mode], got.estimator_rel_error[mode]
            assert (e is None and g is None) or g == pytest.approx(e, rel=1e-6)


def test_metrics_only_batch_gives_the_full_batch_metrics(scenarios):
    full = run_batch(scenarios[:3], "sw", full=True, chunk=1000)
    # Two output slots instead of a chunk, and chunks that do not divide the horizon.
    for chunk in (None, 777):
        out = run_batch(scenarios[:3], "sw", chunk=chunk)
        assert "series" not in out
        for got, expected in zip(out["metrics"], full["metrics"]):
            assert replace(got, wall_s=0.0) == replace(expected, wall_s=0.0)


def test_chunks_are_sized_by_memory():
    long = chunk_for(256, 1, 3)
    assert 1000 < long < 4096 and long * 256 * 2 * 3 * 8 <= CHUNK_BYTES  # the noise block fits
    assert chunk_for(8192, 4096, 3) == 250  # never shorter
    assert chunk_for(1, 1, 3) == 4096  # never longer


def test_mixed_models_are_refused(scenarios):
    other = build(config.from_dict({"horizon_s": 0.3, "mismatch": {"payload_kg": 1.0}}))
    with pytest.raises(InputError, match="payload"):
        run_batch([scenarios[0], other], "sw")


def test_a_diverging_scenario_is_named():
    from ism_robot.errors import SimulationError

    # Euler at T = 2e-3 cannot hold Mode 1's fast pole with KD = 5e3; with KD = 50 it can.
    base = {"sample_time_s": 2e-3, "horizon_s": 2.0}
    stable = build(config.from_dict({**base, "mode1": {"kd": 50.0, "kp": 500.0}}))
    diverging = build(config.from_dict({**base, "seed": 1}))
    assert np.isfinite(run_batch([stable], "dec")["metrics"][0].joints[0].e_rms)
    with pytest.raises(SimulationError, match="scenario 1 of the batch, the state is not finite at t = "):
        run_batch([stable, diverging], "dec")


def test_metrics_only_memory_does_not_grow_with_the_horizon():
    """What a metrics-only batch allocates is set by its chunk, not by its number of samples."""
    import tracemalloc

    def peak(horizon):
        setups = [build(Scenario().replace(horizon_s=horizon, seed=s)) for s in range(4)]
        run_batch(setups[:1], "sw", chunk=4096)  # compiled and warm before measuring
        tracemalloc.start()
        run_batch(setups, "sw", chunk=4096)
        _, top = tracemalloc.get_traced_memory()
        tracemalloc.stop()
        return top

    short, long = peak(1.5), peak(6.0)  # 30,000 and 120,000 samples: many chunks each
    assert long < 1.05 * short, (short, long)
