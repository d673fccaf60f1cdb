"""Strategies built by name for a setup, with the wrappers the scenario asks for."""

from __future__ import annotations

from typing import TYPE_CHECKING

from .base import Strategy, strategy_class
from .ism import filter_from_config
from .switched import rule_from_config
from .wrappers import TorqueSaturation

if TYPE_CHECKING:
    from ..setup import Setup


def make(name: str, setup: Setup) -> Strategy:
    """Build the registered strategy ``name`` for ``setup``, wrapped in torque saturation if the
    scenario asks.

    Raises
    ------
    InputError
        If the scenario names a rule or filter that is not registered (checked for every
        strategy, also one that would not use it), or the strategy cannot be built.
    """
    scenario = setup.scenario
    rule_from_config(scenario.switching)
    for key in ("mode1", "mode2"):
        filter_from_config(getattr(scenario, key), setup.dt, key=f"{key}.filter")
    strategy = strategy_class(name).from_setup(setup)
    if setup.scenario.saturation.enabled:
        strategy = TorqueSaturation(strategy, setup.robot.torque_limit)
    return strategy
