"""The README's plug-in (examples/plugin_law.py): a new compiled law runs compiled, single and
batched, and equals the numpy oracle of the same law."""


import numpy as np
import pytest

from ism_robot import Scenario, build, simulate
from ism_robot.engine.batched import run_batch
from tests import examples, oracle
from tests.engine.test_fast import assert_equals_oracle



@pytest.fixture(scope="module")
def plugin():
    with examples.imported("plugin_law") as module:
        yield module


class ProportionalRateOracle:
    """-K sgn(Sigma) - a Sigma in numpy."""

    def __init__(self, K, a):
        self.K, self.a = np.asarray(K, dtype=float), a

    def __call__(self, Sigma, state=None):
        return -self.K * np.sign(Sigma) - self.a * Sigma


def oracle_run(setup, rate):
    import dataclasses

    sw = oracle.make("sw", setup)
    for loop in (sw.dec, sw.cen):
        loop.ism = dataclasses.replace(loop.ism, law=ProportionalRateOracle(loop.ism.law.K, rate))
    return oracle.run(setup, "sw", strategy=sw)


def test_the_plugin_law_runs_compiled_and_equals_its_oracle(plugin):
    setup = build(Scenario().replace(horizon_s=0.3))
    expected = oracle_run(setup, plugin.RATE_PER_S)
    single = simulate(setup, "sw_pr", engine="fast")
    assert single.facts["engine"] == "fast" and "engine_note" not in single.facts
    assert_equals_oracle(single.series, expected, "sw_pr, compiled")
    assert_equals_oracle(run_batch([setup], "sw_pr", full=True)["series"][0], expected, "sw_pr, batched")
    # A genuinely different law: the runs part from the sign law's.
    assert np.max(np.abs(single["tau"] - simulate(setup, "sw")["tau"])) > 1.0
