"""A reaching-law plug-in that fails: the sign law divided by (100 - w), w counting the loop's
samples, so its 100th sample after a (re)start divides by zero (ZeroDivisionError under numba's
Python error model). Mode 1 is active first, so the switched and the decentralized strategies
fail at sample 100 (t = 5 ms at T = 50 us) on joint 1."""

import dataclasses

import numba
import numpy as np

from ism_robot.control import (CompiledFilter, CompiledIndex, CompiledLaw, CompiledRule, DecentralizedISM, SwitchedISM,
                               register, register_filter)

FAILING_SAMPLE = 100


@numba.njit
def failing_law(Sigma, K, a, b, w, dt):
    """-K sgn(Sigma) / (100 - w), w + 1: divides by zero at the loop's 100th sample."""
    return -K * np.sign(Sigma) / (100.0 - w), w + 1.0


def _failing(loop):
    return dataclasses.replace(loop.ism, law=CompiledLaw(failing_law, K=np.asarray(loop.ism.law.K, dtype=float)))


@register
class SwitchedFailing(SwitchedISM):
    """The switched scheme whose Mode-1 law fails."""

    name = "sw_failing"

    @classmethod
    def from_setup(cls, setup):
        sw = SwitchedISM.from_setup(setup)
        sw.dec.ism = _failing(sw.dec)
        return cls(sw.dec, sw.cen, sw.block, initial_mode=sw.initial_mode)


@register
class DecentralizedFailing(DecentralizedISM):
    """The decentralized loop with the failing law."""

    name = "dec_failing"

    @classmethod
    def from_setup(cls, setup):
        dec = super().from_setup(setup)  # an instance of this class
        dec.ism = _failing(dec)
        return dec


@register
class CentralizedWithoutModel(SwitchedISM):
    """An incomplete composition: the switched scheme whose program has no controller model."""

    name = "sw_no_model"

    @classmethod
    def from_setup(cls, setup):
        sw = SwitchedISM.from_setup(setup)
        return cls(sw.dec, sw.cen, sw.block, initial_mode=sw.initial_mode)

    def compile_into(self, program):
        super().compile_into(program)
        program.set_controller(None)


@numba.njit
def failing_rule(mode, index, elapsed, parameters):
    """Never switches; divides by zero at its first evaluation 10 ms after t0 (sample 200)."""
    if elapsed >= 0.0099:
        return 1.0 / (elapsed - elapsed), parameters[0]
    return 0.0, parameters[0]


@register
class SwitchedFailingRule(SwitchedISM):
    """The switched scheme whose rule fails."""

    name = "sw_failing_rule"

    @classmethod
    def from_setup(cls, setup):
        sw = SwitchedISM.from_setup(setup)
        block = dataclasses.replace(sw.block, rule=CompiledRule(failing_rule, (1.0,), ("unused",)))
        return cls(sw.dec, sw.cen, block, initial_mode=sw.initial_mode)


@numba.njit
def nan_law(Sigma, K, a, b, w, dt):
    """The sign law until the loop's 100th sample, then NaN: the torque, then the state, are not finite."""
    return (-K * np.sign(Sigma) if w < 100.0 else np.nan), w + 1.0


@register
class DecentralizedNan(DecentralizedISM):
    """The decentralized loop whose law returns NaN from its 100th sample."""

    name = "dec_nan"

    @classmethod
    def from_setup(cls, setup):
        dec = super().from_setup(setup)
        dec.ism = dataclasses.replace(dec.ism, law=CompiledLaw(nan_law, K=np.asarray(dec.ism.law.K, dtype=float)))
        return dec


@numba.njit
def four_argument_law(Sigma, K, a, b):
    """Not the law signature: four arguments."""
    return -K * np.sign(Sigma), 0.0


def python_law(Sigma, K, a, b, w, dt):
    """Not compiled."""
    return -K * np.sign(Sigma), w


def _with_mode1_law(setup, law, K=None):
    sw = SwitchedISM.from_setup(setup)
    K = np.asarray(sw.dec.ism.law.K, dtype=float) if K is None else K
    sw.dec.ism = dataclasses.replace(sw.dec.ism, law=CompiledLaw(law, K=K))
    return sw


@register
class SwitchedFourArgumentLaw(SwitchedISM):
    name = "sw_fourarg"

    @classmethod
    def from_setup(cls, setup):
        sw = _with_mode1_law(setup, four_argument_law)
        return cls(sw.dec, sw.cen, sw.block, initial_mode=sw.initial_mode)


@register
class SwitchedPythonLaw(SwitchedISM):
    name = "sw_pylaw"

    @classmethod
    def from_setup(cls, setup):
        sw = _with_mode1_law(setup, python_law)
        return cls(sw.dec, sw.cen, sw.block, initial_mode=sw.initial_mode)


@register
class SwitchedShortK(SwitchedISM):
    name = "sw_shortk"

    @classmethod
    def from_setup(cls, setup):
        sw = _with_mode1_law(setup, failing_law, K=np.array([1.0, 2.0]))
        return cls(sw.dec, sw.cen, sw.block, initial_mode=sw.initial_mode)


@numba.njit
def failing_index(h_hat, gravity, parameters):
    """Divides by zero at its first evaluation."""
    return 1.0 / (h_hat[0] - h_hat[0])


@register
class SwitchedFailingIndex(SwitchedISM):
    """The switched scheme whose Mode-1 index fails."""

    name = "sw_failing_index"

    @classmethod
    def from_setup(cls, setup):
        sw = SwitchedISM.from_setup(setup)
        block = dataclasses.replace(sw.block, mode1_index=CompiledIndex(failing_index))
        return cls(sw.dec, sw.cen, block, initial_mode=sw.initial_mode)


@numba.njit
def out_of_bounds_filter(x, parameters, state, dt):
    """Writes past its state (a filter has FILTER_STATES values a joint)."""
    state[10] = x
    return 0.0


@numba.njit
def dividing_filter(x, parameters, state, dt):
    """Divides by zero at its first call."""
    return 1.0 / (x - x)


@register
class DecentralizedOutOfBoundsFilter(DecentralizedISM):
    """The decentralized loop whose filter writes past its state."""

    name = "dec_oob_filter"

    @classmethod
    def from_setup(cls, setup):
        dec = super().from_setup(setup)
        dec.ism = dataclasses.replace(dec.ism, estimator=CompiledFilter(out_of_bounds_filter, (), 0.01, setup.dt))
        return dec


register_filter("failing", lambda cfg, dt: CompiledFilter(dividing_filter, (), cfg.mu_s, dt))
