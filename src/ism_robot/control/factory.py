"""Strategies built by name for a setup, with the wrappers the scenario asks for."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from ..errors import InputError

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
        robot = setup.robot
        unlimited = [j for j, limit in enumerate(robot.torque_limit) if not np.isfinite(limit)]
        if unlimited:
            names = [robot.model.names[i] for i in range(1, robot.model.njoints)]
            raise InputError(f"[saturation] enabled, but joint(s) {', '.join(repr(names[j]) for j in unlimited)} of "
                             f"{robot.urdf_path} have no torque limit (URDF effort 0 or missing): give "
                             "'torque_limit' in the robot data file, or disable saturation")
        strategy = TorqueSaturation(strategy, robot.torque_limit)
    return strategy
