"""The README's plug-in filter (examples/plugin_filter.py): a second-order Butterworth low-pass
designed with scipy.signal, chosen by name through ``mode1.filter`` / ``mode2.filter``, runs
compiled, single and batched, and equals an oracle that filters with ``scipy.signal.lfilter``
sample by sample, on every series; the metrics' F[h] goes through the same filter."""

import dataclasses

import numpy as np
import pytest
from scipy import signal

from ism_robot import Scenario, build, simulate
from ism_robot.engine.batched import run_batch
from ism_robot.metrics import filtered_true_h
from tests import examples, oracle
from tests.engine.test_fast import assert_equals_oracle

BUTTERWORTH = {"mode1.filter": "butterworth2", "mode2.filter": "butterworth2"}


@pytest.fixture(scope="module")
def plugin():
    with examples.imported("plugin_filter") as module:
        yield module


class LfilterOracle:
    """The same low-pass as scipy.signal.lfilter with its state carried from sample to sample."""

    def __init__(self, b, a, dt):
        self.b, self.a, self.dt = b, a, dt

    def reset(self, state):
        state.zi = np.zeros((state.phi.shape[0], 2))

    def output(self, state, u_ism):
        y = np.empty_like(u_ism)
        for j in range(u_ism.shape[0]):
            out, state.zi[j] = signal.lfilter(self.b, self.a, [u_ism[j]], zi=state.zi[j])
            y[j] = out[0]
        return y


def oracle_run(setup, plugin):
    sw = oracle.make("sw", setup)
    for loop, cfg in ((sw.dec, setup.scenario.mode1), (sw.cen, setup.scenario.mode2)):
        b, a = plugin.design(cfg.mu_s, setup.dt)
        loop.ism = dataclasses.replace(loop.ism, estimator=LfilterOracle(b, a, setup.dt))
    return oracle.run(setup, "sw", strategy=sw)


def test_the_plugin_filter_runs_compiled_and_equals_its_scipy_oracle(plugin):
    setup = build(Scenario().replace(horizon_s=0.3, **BUTTERWORTH))
    expected = oracle_run(setup, plugin)
    single = simulate(setup, "sw", engine="fast")
    assert single.facts["engine"] == "fast" and "engine_note" not in single.facts
    assert_equals_oracle(single.series, expected, "sw with butterworth2, compiled")
    assert_equals_oracle(run_batch([setup], "sw", full=True)["series"][0], expected, "butterworth2, batched B = 1")
    assert_equals_oracle(run_batch([setup, setup], "sw", full=True)["series"][1], expected, "butterworth2, batched")
    # A genuinely different estimator: h_hat parts from the first-order filter's.
    paper = simulate(build(Scenario().replace(horizon_s=0.3)), "sw")
    assert np.max(np.abs(single["h_hat"] - paper["h_hat"])) > 1.0


def test_the_metrics_filter_the_true_h_through_the_runs_filter(plugin):
    setup = build(Scenario().replace(horizon_s=0.2, **BUTTERWORTH))
    result = simulate(setup, "dec", engine="fast")
    b, a = plugin.design(setup.scenario.mode1.mu_s, setup.dt)
    # One segment (Mode 1 throughout): F[h] is lfilter of the true h from zero, per joint.
    np.testing.assert_allclose(filtered_true_h(result), signal.lfilter(b, a, result["h_true"], axis=0), rtol=0,
                               atol=1e-9 * np.max(np.abs(result["h_true"])))
    # The streaming metrics (metrics-only run) and the full result's agree.
    streamed = run_batch([setup], "dec")["metrics"][0]
    from ism_robot.metrics import summarize

    full = summarize(result)
    assert streamed.joints[0].h_dec_rms == pytest.approx(full.joints[0].h_dec_rms, rel=1e-12)


def test_an_unknown_filter_name_is_refused_naming_the_key():
    from ism_robot.errors import InputError

    with pytest.raises(InputError, match=r"'mode2.filter': unknown filter 'nope'; available: .*first_order"):
        simulate(build(Scenario().replace(horizon_s=0.01, **{"mode2.filter": "nope"})), "sw")
