"""Strategies built by name for a setup, with the wrappers the scenario asks for."""

from __future__ import annotations

from typing import TYPE_CHECKING

from .base import Strategy, strategy_class
from .wrappers import TorqueSaturation

if TYPE_CHECKING:
    from ..setup import Setup


def make(name: str, setup: Setup) -> Strategy:
    """Build the registered strategy ``name`` for ``setup``, wrapped in torque saturation if the
    scenario asks."""
    strategy = strategy_class(name).from_setup(setup)
    if setup.scenario.saturation.enabled:
        strategy = TorqueSaturation(strategy, setup.robot.torque_limit)
    return strategy
