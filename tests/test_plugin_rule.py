"""The README's plug-in rule (examples/plugin_rule.py): a new compiled switching rule runs
compiled, single and batched, equals a numpy oracle of the same rule on every series, and is
chosen by name through the scenario key ``switching.rule``."""

import dataclasses

import numpy as np
import pytest

from ism_robot import Scenario, build, simulate
from ism_robot.engine.batched import run_batch
from tests import examples, oracle
from tests.engine.test_fast import assert_equals_oracle

BUDGET_S = 0.1  # short enough that the budget ends a stay in Mode 2 within the run


@pytest.fixture(scope="module")
def plugin():
    with examples.imported("plugin_rule") as module:
        module.BUDGET_S = BUDGET_S
        yield module


def budgeted_oracle(t_max, a_min, dwell, budget):
    """The budgeted rule in plain Python: (mode, index, elapsed) -> (switch, threshold)."""

    def rule(mode, index, elapsed):
        dwelt = elapsed >= dwell - 1e-12
        if mode == 1:
            return dwelt and index > t_max, t_max
        return (dwelt and index < a_min) or elapsed >= budget - 1e-12, a_min

    return rule


def oracle_run(setup):
    sw = oracle.make("sw", setup)
    cfg = setup.scenario.switching
    sw.block = dataclasses.replace(sw.block, rule=budgeted_oracle(cfg.t_max, cfg.a_min, cfg.dwell_s, BUDGET_S))
    return oracle.run(setup, "sw", strategy=sw)


def assert_same_run(series, expected, what):
    assert_equals_oracle(series, expected, what)
    np.testing.assert_allclose(series["threshold"], expected["threshold"], rtol=0, atol=0, err_msg=what)


def test_the_plugin_rule_runs_compiled_and_equals_its_oracle(plugin):
    setup = build(Scenario().replace(horizon_s=0.4))
    expected = oracle_run(setup)
    single = simulate(setup, "sw_budget", engine="fast")
    assert single.facts["engine"] == "fast" and "engine_note" not in single.facts
    assert_same_run(single.series, expected, "sw_budget, compiled")
    assert_same_run(run_batch([setup], "sw_budget", full=True)["series"][0], expected, "sw_budget, batched B = 1")
    assert_same_run(run_batch([setup, setup], "sw_budget", full=True)["series"][1], expected, "sw_budget, batched")
    # A genuinely different rule: the budget ends the stay in Mode 2 the paper's rule keeps.
    switches = np.flatnonzero(np.diff(single["mode_flag"])) * setup.dt
    assert len(switches) >= 2 and switches[1] - switches[0] == pytest.approx(BUDGET_S, abs=2e-3)
    paper = simulate(setup, "sw")
    assert not np.array_equal(single["mode_flag"], paper["mode_flag"])


def test_the_rule_is_chosen_by_its_name_in_the_scenario(plugin):
    setup = build(Scenario().replace(horizon_s=0.4, **{"switching.rule": "budgeted"}))
    by_name = simulate(setup, "sw", engine="fast")
    assert_same_run(by_name.series, oracle_run(setup), "switching.rule = 'budgeted'")
    assert by_name.scenario["switching"]["rule"] == "budgeted"  # the configuration travels with the result
