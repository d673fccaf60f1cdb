"""Plug-ins that fail, for the tests of failures: components that raise, return NaN, write past
their state or do not fit their signature, and compositions that cannot run: without a
controller model, with another robot's, with a friction model of the wrong size.

The main one is a reaching law that fails: the sign law divided by (100 - w), w counting the
loop's samples, so its 100th sample after a (re)start divides by zero (ZeroDivisionError under
numba's Python error model). Mode 1 is active first, so the switched and the decentralized
strategies with it fail at sample 100 (t = 5 ms at T = 50 us) on joint 1."""

import dataclasses

import numba
import numpy as np

from ism_robot.kernels import pieces

from ism_robot.control import (CentralizedISM, CompiledActuator, CompiledFilter, CompiledIndex, CompiledLaw,
                               CompiledNominal, CompiledRule, DecentralizedISM, SwitchedISM, register, register_actuator,
                               register_filter, register_index, register_nominal)

FAILING_SAMPLE = 100


def _switched(name: str, doc: str, change):
    """Register the switched scheme ``name`` as built from a setup, then ``change(sw, setup)``."""

    def from_setup(cls, setup):
        sw = SwitchedISM.from_setup(setup)
        change(sw, setup)
        return cls(sw.dec, sw.cen, sw.block, initial_mode=sw.initial_mode)

    return register(type(f"Switched_{name}", (SwitchedISM,),
                         {"name": name, "__doc__": doc, "from_setup": classmethod(from_setup)}))


def _decentralized(name: str, doc: str, change):
    """Register the decentralized loop ``name`` with its ISM loop ``change(ism, setup)``."""

    def from_setup(cls, setup):
        dec = DecentralizedISM.from_setup.__func__(cls, setup)  # an instance of this class
        dec.ism = change(dec.ism, setup)
        return dec

    return register(type(f"Decentralized_{name}", (DecentralizedISM,),
                         {"name": name, "__doc__": doc, "from_setup": classmethod(from_setup)}))


def _with_law(ism, law, K=None):
    """The loop with ``law`` (gain K, by default the loop's)."""
    return dataclasses.replace(ism, law=CompiledLaw(law, K=np.asarray(ism.law.K, dtype=float) if K is None else K))


def _mode1_law(law, K=None):
    """A change of a switched scheme: ``law`` in Mode 1."""

    def change(sw, setup):
        sw.dec.ism = _with_law(sw.dec.ism, law, K)

    return change


@numba.njit
def failing_law(Sigma, K, a, b, w, dt):
    """-K sgn(Sigma) / (100 - w), w + 1: divides by zero at the loop's 100th sample."""
    return -K * np.sign(Sigma) / (100.0 - w), w + 1.0


@numba.njit
def nan_law(Sigma, K, a, b, w, dt):
    """The sign law until the loop's 100th sample, then NaN: the torque, then the state, are not finite."""
    return (-K * np.sign(Sigma) if w < 100.0 else np.nan), w + 1.0


@numba.njit
def nan_filter(x, parameters, state, dt):
    """A first-order low-pass (time constant parameters[0]) that returns NaN from its 50th call
    on (state[1] counts the calls): no exception, a NaN estimate."""
    state[1] += 1.0
    if state[1] >= 50.0:
        return np.nan
    state[0] += dt / parameters[0] * (x - state[0])
    return state[0]


@numba.njit
def four_argument_law(Sigma, K, a, b):
    """Not the law signature: four arguments."""
    return -K * np.sign(Sigma), 0.0


def python_law(Sigma, K, a, b, w, dt):
    """Not compiled."""
    return -K * np.sign(Sigma), w


@numba.njit
def seven_rule(mode, index, elapsed, parameters):
    """Returns 7.0 as its decision from 10 ms after t0 on: neither switch (1.0) nor stay (0.0)."""
    return (7.0 if elapsed >= 0.0099 else 0.0), parameters[0]


@numba.njit
def failing_rule(mode, index, elapsed, parameters):
    """Never switches; divides by zero at its first evaluation 10 ms after t0 (sample 200)."""
    if elapsed >= 0.0099:
        return 1.0 / (elapsed - elapsed), parameters[0]
    return 0.0, parameters[0]


@numba.njit
def failing_index(h_hat, gravity, parameters):
    """Divides by zero at its first evaluation."""
    return 1.0 / (h_hat[0] - h_hat[0])


@numba.njit
def huge_law(Sigma, K, a, b, w, dt):
    """A law whose output no plant takes: the inverse dynamics of Mode 2 make a NaN torque of it."""
    return -1e300 * (1.0 if Sigma >= 0 else -1.0), w


@numba.njit
def nan_index(h_hat, gravity, parameters):
    """Returns NaN at every evaluation."""
    return np.nan


@numba.njit
def out_of_bounds_filter(x, parameters, state, dt):
    """Writes past its state (a filter has FILTER_STATES values a joint)."""
    state[10] = x
    return 0.0


@numba.njit
def dividing_filter(x, parameters, state, dt):
    """Divides by zero at its first call."""
    return 1.0 / (x - x)


def _block(**changes):
    """A change of a switched scheme: its switching block with ``changes``."""

    def change(sw, setup):
        sw.block = dataclasses.replace(sw.block, **changes)

    return change


_switched("sw_failing", "The switched scheme whose Mode-1 law fails.", _mode1_law(failing_law))
_switched("sw_fourarg", "The switched scheme with a Mode-1 law of four arguments.", _mode1_law(four_argument_law))
_switched("sw_pylaw", "The switched scheme with a Mode-1 law that is not compiled.", _mode1_law(python_law))
_switched("sw_shortk", "The switched scheme whose Mode-1 K has two entries for three joints.",
          _mode1_law(failing_law, K=np.array([1.0, 2.0])))
_switched("sw_nank", "The switched scheme whose Mode-1 K is not a number on joint 2.",
          _mode1_law(failing_law, K=np.array([1.0, np.nan, 2.0])))
_switched("sw_failing_rule", "The switched scheme whose rule fails.",
          _block(rule=CompiledRule(failing_rule, (1.0,), ("unused",))))
_switched("sw_seven_rule", "The switched scheme whose rule decides 7.0.",
          _block(rule=CompiledRule(seven_rule, (1.0,), ("unused",))))
_switched("sw_failing_index", "The switched scheme whose Mode-1 index fails.",
          _block(mode1_index=CompiledIndex(failing_index)))
_switched("sw_huge_mode2", "The switched scheme, started in Mode 2, whose Mode-2 law's output is 1e300.",
          lambda sw, setup: (setattr(sw.cen, "ism", _with_law(sw.cen.ism, huge_law, None)),
                             setattr(sw, "initial_mode", 2)))
_decentralized("dec_failing", "The decentralized loop with the failing law.",
               lambda ism, setup: _with_law(ism, failing_law))
_decentralized("dec_nan", "The decentralized loop whose law returns NaN from its 100th sample.",
               lambda ism, setup: _with_law(ism, nan_law))
_decentralized("dec_oob_filter", "The decentralized loop whose filter writes past its state.",
               lambda ism, setup: dataclasses.replace(
                   ism, estimator=CompiledFilter(out_of_bounds_filter, (), 0.01, setup.dt)))
_decentralized("dec_negative_mu", "The decentralized loop whose filter declares a negative time constant.",
               lambda ism, setup: dataclasses.replace(
                   ism, estimator=CompiledFilter(out_of_bounds_filter, (), -1.0, setup.dt)))


@register
class CentralizedWithoutModel(SwitchedISM):
    """An incomplete composition: the switched scheme whose program has no controller model."""

    name = "sw_no_model"

    def compile_into(self, program):
        super().compile_into(program)
        program.set_controller(None)


@register
class CentralizedWithAnotherRobotsModel(SwitchedISM):
    """An incomplete composition: Mode 2's controller model is a 6-joint arm for a 3-joint robot
    (the driver would read and write past its arrays: a segfault, or wrong numbers)."""

    name = "sw_six_joint_model"

    def compile_into(self, program):
        import pinocchio as pin

        super().compile_into(program)
        program.set_controller(pin.buildSampleModelManipulator())


def _centralized_with_friction(name: str, doc: str, viscous_of):
    """Register Mode 2 ``name`` whose controller model's viscous friction is ``viscous_of(the setup's)``."""

    def from_setup(cls, setup):
        cen = CentralizedISM.from_setup(setup)
        return cls(cen.ism, model=cen.model, viscous_friction=viscous_of(np.array(cen.viscous_friction, dtype=float)),
                   coulomb_friction=cen.coulomb_friction, coulomb_velocity=cen.coulomb_velocity)

    return register(type(f"Centralized_{name}", (CentralizedISM,),
                         {"name": name, "__doc__": doc, "from_setup": classmethod(from_setup)}))


_centralized_with_friction("cen_short_friction", "Mode 2 whose friction model has two values for three joints.",
                           lambda viscous: viscous[:2])
_centralized_with_friction("cen_nan_friction", "Mode 2 whose friction model is NaN on joint 2.",
                           lambda viscous: np.where(np.arange(viscous.size) == 1, np.nan, viscous))


@register
class DecentralizedWithoutInertia(DecentralizedISM):
    """Mode 1 whose nominal inertia is zero: its torque per v would be zero, the loop open."""

    name = "dec_no_inertia"

    @classmethod
    def from_setup(cls, setup):
        dec = DecentralizedISM.from_setup(setup)
        return cls(dec.ism, gear_ratio=dec.gear_ratio, nominal_inertia=np.zeros_like(dec.nominal_inertia))


class _MutatingBandLaw(CompiledLaw):
    """The sign law whose band hook scales what it is given in place (and returns it)."""

    def sliding_band(self, reach, noise):
        reach *= 1e-9
        return reach


class _ExitingBandLaw(CompiledLaw):
    """The sign law whose band hook exits the process (status 0) over two lines of text."""

    def sliding_band(self, reach, noise):
        raise SystemExit("leaving\nnow")


_switched("sw_mutating_band", "The switched scheme whose Mode-1 law's band hook writes into its argument.",
          lambda sw, setup: setattr(sw.dec, "ism", dataclasses.replace(
              sw.dec.ism, law=_MutatingBandLaw(pieces.sign_law, np.asarray(sw.dec.ism.law.K, dtype=float)))))
_switched("sw_exiting_band", "The switched scheme whose Mode-1 law's band hook calls sys.exit.",
          lambda sw, setup: setattr(sw.dec, "ism", dataclasses.replace(
              sw.dec.ism, law=_ExitingBandLaw(pieces.sign_law, np.asarray(sw.dec.ism.law.K, dtype=float)))))

register_filter("failing", lambda cfg, dt: CompiledFilter(dividing_filter, (), cfg.mu_s, dt))
register_index("failing", lambda setup, mode: CompiledIndex(failing_index))
register_index("nan", lambda setup, mode: CompiledIndex(nan_index))
register_filter("nan", lambda cfg, dt: CompiledFilter(nan_filter, (cfg.mu_s,), cfg.mu_s, dt))


@numba.njit
def dividing_actuator(tau, limit, parameters, state, dt):
    """tau / state[1]: state[1] is zero, so it divides by zero at its first call."""
    return tau / state[1]


register_actuator("failing", lambda cfg, limit, dt: CompiledActuator(dividing_actuator, (), limit, cfg.anti_windup))


@numba.njit
def dividing_nominal(e1, e2, parameters, state, dt):
    """e1 / state[1]: state[1] is zero, so it divides by zero at its first call."""
    return e1 / state[1]


register_nominal("failing", lambda cfg: CompiledNominal(dividing_nominal, ()))


@numba.njit
def huge_actuator(tau, limit, parameters, state, dt):
    """The commanded torque until its 100th call on a joint (state[0] counts them), then 1.7e308 N m (near the largest float):
    a finite torque under which the state leaves the finite numbers over one hold interval."""
    state[0] += 1.0
    return tau if state[0] <= 100.0 else 1.7e308


register_actuator("huge", lambda cfg, limit, dt: CompiledActuator(huge_actuator, (), limit, False))
