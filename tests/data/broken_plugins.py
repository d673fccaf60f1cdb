"""Plug-ins whose own Python code is wrong, for the tests of their messages: a law factory that
raises, one that makes no component, a strategy whose from_setup raises, and Python computes
that raise or return a torque of the wrong shape."""

import numpy as np

from ism_robot.control import DecentralizedISM, SwitchedISM, register, register_law


def exploding_factory(K, *, width, dt):
    raise RuntimeError("factory exploded")


def number_factory(K, *, width, dt):
    return 42


register_law("exploding", exploding_factory)
register_law("number", number_factory)


@register
class BrokenFromSetup(SwitchedISM):
    """A switched scheme whose from_setup raises."""

    name = "broken_from_setup"

    @classmethod
    def from_setup(cls, setup):
        raise ValueError("my strategy is broken")


@register
class ExitingFromSetup(SwitchedISM):
    """A switched scheme whose from_setup exits the process, status 0 (it ended the command silently)."""

    name = "exiting_from_setup"

    @classmethod
    def from_setup(cls, setup):
        raise SystemExit(0)


@register
class NoneFromSetup(SwitchedISM):
    """Its from_setup forgets to return the strategy."""

    name = "none_from_setup"

    @classmethod
    def from_setup(cls, setup):
        SwitchedISM.from_setup(setup)


@register
class ExitingCompute(DecentralizedISM):
    """A Python compute that exits the process, status 0, after 5 ms."""

    name = "exiting_compute"

    def compute(self, state, t, q, dq, q_ref, dq_ref, ddq_ref=None):
        if t > 0.005:
            raise SystemExit(0)
        return super().compute(state, t, q, dq, q_ref, dq_ref, ddq_ref=ddq_ref)


@register
class TwoTorques(DecentralizedISM):
    """A Python compute returning two torques for three joints."""

    name = "two_torques"

    def compute(self, state, t, q, dq, q_ref, dq_ref, ddq_ref=None):
        return np.zeros(2)


@register
class RaisingCompute(DecentralizedISM):
    """A Python compute that raises after 5 ms."""

    name = "raising_compute"

    def compute(self, state, t, q, dq, q_ref, dq_ref, ddq_ref=None):
        if t > 0.005:
            raise ZeroDivisionError("mine")
        return super().compute(state, t, q, dq, q_ref, dq_ref, ddq_ref=ddq_ref)
