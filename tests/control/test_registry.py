"""The strategy registry: names, errors, and a new strategy as a small class."""

import numpy as np
import pytest

from ism_robot import InputError, simulate
from ism_robot.control import DecentralizedISM, available, register, strategy_class


def test_paper_strategies_are_registered():
    assert {"sw", "dec", "cen"} <= set(available())
    assert strategy_class("SW").name == "sw"


def test_unknown_strategy_lists_the_known_ones():
    with pytest.raises(InputError, match="unknown strategy 'zz'; available: cen, .*dec, .*sw"):
        strategy_class("zz")


def test_a_name_cannot_be_taken_twice():
    class Impostor(DecentralizedISM):
        name = "dec"

    with pytest.raises(ValueError, match="already registered"):
        register(Impostor)


def test_a_new_strategy_is_a_small_class(short_setup):
    """The README's example, run end to end."""

    @register
    class StiffDec(DecentralizedISM):
        """Mode 1 with twice the sliding gain."""

        name = "test_stiffdec"

        @classmethod
        def from_setup(cls, setup):
            base = DecentralizedISM.from_setup(setup)
            ism = type(base.ism).from_gains(kp=base.ism.nominal.kp, kd=base.ism.nominal.kd,
                                            K=2 * base.ism.law.K, m=1.0, mu=0.01, dt=setup.dt)
            return cls(ism, gear_ratio=base.gear_ratio, nominal_inertia=base.nominal_inertia)

    result = simulate(short_setup, "test_stiffdec")
    base = simulate(short_setup, "dec")
    assert result.strategy == "test_stiffdec"
    # Twice K: the sign law's torque amplitude doubles at joint 3 once sliding.
    late = result["t"] > 0.2
    amplitude = np.ptp(result["tau"][late, 2]), np.ptp(base["tau"][late, 2])
    assert amplitude[0] > 1.5 * amplitude[1]
