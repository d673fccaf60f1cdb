"""The nominal law component: the built-in PID (``modeN.nominal = "pid"``) runs compiled, single
and batched, and equals the numpy oracle on every series; it differs from the paper's PD, which
stays the default; a failing nominal law stops the run by name."""

import numpy as np
import pytest

from ism_robot import Scenario, build, simulate
from ism_robot.engine.batched import run_batch
from ism_robot.errors import ComponentError, InputError
from tests import oracle
from tests.engine.test_fast import assert_equals_oracle
from tests.test_component_failures import plugin  # noqa: F401  (the failing components)

PID = {"mode1.nominal": "pid", "mode1.ki": 1.0e5, "mode2.nominal": "pid", "mode2.ki": 400.0}


@pytest.mark.parametrize("name", ["dec", "cen", "sw"])
def test_the_pid_nominal_law_equals_the_oracle_on_every_engine(name):
    setup = build(Scenario().replace(horizon_s=0.15, **PID))
    expected = oracle.run(setup, name)
    fast = simulate(setup, name, engine="fast")
    assert fast.facts["engine"] == "fast" and "engine_note" not in fast.facts
    assert_equals_oracle(fast.series, expected, f"{name}, compiled")
    assert_equals_oracle(simulate(setup, name, engine="reference").series, expected, f"{name}, Python loop")
    assert_equals_oracle(run_batch([setup, setup], name, full=True)["series"][1], expected, f"{name}, batched")
    pd = simulate(build(Scenario().replace(horizon_s=0.15)), name)
    assert not np.allclose(pd["tau"], fast["tau"])  # the integral acts


def test_an_unregistered_nominal_law_and_a_negative_ki_are_refused_naming_the_key():
    with pytest.raises(InputError, match="'mode1.nominal': unknown nominal law 'nope'; available: pd, pid"):
        simulate(build(Scenario().replace(horizon_s=0.01, **{"mode1.nominal": "nope"})), "cen")
    with pytest.raises(InputError, match="'mode2.ki' must be non-negative"):
        Scenario().replace(**{"mode2.ki": -1.0})


@pytest.mark.parametrize("engine", ["fast", "reference"])
def test_a_failing_nominal_law_stops_the_run_at_its_sample(plugin, engine):  # noqa: F811
    setup = build(Scenario().replace(horizon_s=0.02, **{"mode2.nominal": "failing"}))
    with pytest.raises(ComponentError) as caught:
        simulate(setup, "cen", engine=engine)
    assert str(caught.value) == ("strategy 'cen': Mode 2's nominal law 'dividing_nominal' failed at t = 0 s (sample 0, "
                                 "joint 1): ZeroDivisionError: division by zero")
