"""The reference acceleration reaches a strategy's compute: a computed-torque law in Python.

``Strategy.compute`` takes ``ddq_ref`` by keyword; strategies written before it existed (no such
parameter) are still called, without it.
"""

import numpy as np
import pinocchio as pin
import pytest

from ism_robot import Scenario, build, simulate
from ism_robot.control import Actuated, DecentralizedISM, SaturatingActuator, StepInfo, Strategy, base, register
from ism_robot.control.base import MODE_CEN, takes_ddq_ref

KP, KD = 400.0, 40.0
SEEN: list = []  # the ddq_ref of every compute call of the last run, for the tests to compare


class _State:
    def __init__(self, n: int) -> None:
        self.info = StepInfo(n, mode=MODE_CEN)


class ComputedTorque(Strategy):
    """Computed torque on the controller model: B(q) (ddq_ref + KP e + KD de) + n(q, dq) + Fv dq."""

    name = "test_computed_torque"
    modes = (MODE_CEN,)
    feed_forward = True

    def __init__(self, setup) -> None:
        self.model = setup.controller_model
        self.data = self.model.createData()
        self.viscous = setup.controller_viscous_friction
        self.n = setup.robot.nv

    @classmethod
    def from_setup(cls, setup):
        return cls(setup)

    def new_state(self):
        return _State(self.n)

    def start(self, state, t, q, dq, q_ref, dq_ref) -> None:
        SEEN.clear()

    def compute(self, state, t, q, dq, q_ref, dq_ref, ddq_ref=None):
        SEEN.append(None if ddq_ref is None else ddq_ref.copy())
        a = KP * (q_ref - q) + KD * (dq_ref - dq) + (ddq_ref if self.feed_forward else 0.0)
        return pin.rnea(self.model, self.data, q, dq, a) + self.viscous * dq


class WithoutFeedForward(ComputedTorque):
    """The same law with the reference acceleration left out."""

    name = "test_computed_torque_no_ff"
    feed_forward = False


class OldInterface(ComputedTorque):
    """A strategy written before ddq_ref: its compute has no such parameter."""

    name = "test_computed_torque_old"
    feed_forward = False

    def compute(self, state, t, q, dq, q_ref, dq_ref):
        return super().compute(state, t, q, dq, q_ref, dq_ref)


@pytest.fixture
def registry(monkeypatch):
    monkeypatch.setattr(base, "_REGISTRY", dict(base._REGISTRY))  # nothing registered here outlives the test
    for cls in (ComputedTorque, WithoutFeedForward, OldInterface):
        register(cls)


@pytest.fixture(scope="module")
def exact_setup():
    """The controller model is the plant's, no noise, starting on the reference: only the law's own error."""
    start = list(Scenario().reference.q_start)
    return build(Scenario().with_changes({"horizon_s": 1.0, "noise": {"q_std": 0.0, "dq_std": 0.0},
                                          "mismatch.friction_scale": 1.0, "initial.q": start}))


def test_a_computed_torque_strategy_gets_the_reference_acceleration_of_each_sample(registry, exact_setup):
    with pytest.warns(UserWarning, match="has a Python compute"):
        result = simulate(exact_setup, "test_computed_torque", engine="fast")
    assert result.facts["engine"] == "reference"  # a Python compute runs in the Python loop
    np.testing.assert_array_equal(np.array(SEEN), result["ddq_ref"])
    assert np.abs(result["ddq_ref"]).max() > 0.1  # the reference does accelerate over this run
    without = simulate(exact_setup, "test_computed_torque_no_ff", engine="reference")
    # With the feed-forward the model-exact law tracks to integration error, without it it lags.
    assert np.abs(result["e"]).max() < 2e-6
    assert np.abs(without["e"]).max() > 1e-4


def test_a_strategy_without_the_parameter_still_runs(registry, exact_setup):
    new = simulate(exact_setup, "test_computed_torque_no_ff", engine="reference")
    old = simulate(exact_setup, "test_computed_torque_old", engine="reference")
    assert len(SEEN) == exact_setup.n_steps and all(a is None for a in SEEN)  # called without it
    np.testing.assert_array_equal(old["tau"], new["tau"])


def test_the_actuator_wrapper_passes_ddq_ref_through(registry, exact_setup):
    with_limit = build(exact_setup.scenario.replace(actuator={"name": "saturation"}))
    result = simulate(with_limit, "test_computed_torque", engine="reference")
    np.testing.assert_array_equal(np.array(SEEN), result["ddq_ref"])
    assert np.all(np.abs(result["tau"]) <= with_limit.robot.torque_limit)
    # Around a strategy without the parameter it calls compute without it.
    wrapped = Actuated(OldInterface(with_limit), SaturatingActuator(with_limit.robot.torque_limit), with_limit.dt)
    state, x = wrapped.new_state(), np.zeros(3)
    wrapped.start(state, 0.0, x, x, x, x)
    wrapped.compute(state, 0.0, x, x, x, x, ddq_ref=np.ones(3))
    assert SEEN == [None]


def test_compiled_strategies_accept_and_ignore_ddq_ref(exact_setup):
    strategy = DecentralizedISM.from_setup(exact_setup)
    q, dq = np.array(exact_setup.scenario.initial.q), np.zeros(3)
    taus = []
    for ddq_ref in (None, np.full(3, 5.0)):
        state = strategy.new_state()
        strategy.start(state, 0.0, q, dq, q, dq)
        taus.append(strategy.compute(state, 0.0, q, dq, q, dq, ddq_ref=ddq_ref))
    np.testing.assert_array_equal(*taus)
    assert takes_ddq_ref(strategy)


def test_takes_ddq_ref_reads_the_signature():
    class Plain:
        def compute(self, state, t, q, dq, q_ref, dq_ref): ...

    class Keyword:
        def compute(self, state, t, q, dq, q_ref, dq_ref, ddq_ref=None): ...

    class Anything:
        def compute(self, state, *args, **kwargs): ...

    class OnlyPositional:
        def compute(self, state, *args): ...

    class PositionalOnly:
        def compute(self, state, t, q, dq, q_ref, dq_ref, ddq_ref=None, /): ...

    assert [takes_ddq_ref(cls()) for cls in (Plain, Keyword, Anything, OnlyPositional, PositionalOnly)] == \
        [False, True, True, False, False]
