"""Strategies built by name for a setup, with the wrappers the scenario asks for."""

from __future__ import annotations

from typing import TYPE_CHECKING

from .base import MODE_CEN, MODE_DEC, Strategy, strategy_class
from .ism import LAWS, filter_from_config
from .switched import index_from_config, rule_from_config
from .wrappers import TorqueSaturation

if TYPE_CHECKING:
    from ..setup import Setup


def make(name: str, setup: Setup) -> Strategy:
    """Build the registered strategy ``name`` for ``setup``, wrapped in torque saturation if the
    scenario asks.

    Raises
    ------
    InputError
        If the scenario names a law, rule, filter or index that is not registered (checked for every
        strategy, also one that would not use it), or the strategy cannot be built.
    """
    scenario = setup.scenario
    rule_from_config(scenario.switching)
    for mode, key in ((MODE_DEC, "mode1"), (MODE_CEN, "mode2")):
        LAWS.factory(getattr(scenario, key).law, key=f"{key}.law")
        filter_from_config(getattr(scenario, key), setup.dt, key=f"{key}.filter")
        index_from_config(setup, mode)
    strategy = strategy_class(name).from_setup(setup)
    if setup.scenario.saturation.enabled:
        strategy = TorqueSaturation(strategy, setup.robot.torque_limit)
    return strategy
