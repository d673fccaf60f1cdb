"""Strategies built by name for a setup, with the wrappers the scenario asks for."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from ..errors import ComponentError, InputError, shown
from .actuators import actuator_from_config
from .base import MODE_CEN, MODE_DEC, Strategy, strategy_class
from .compiled import CompiledStrategy, runs_compiled
from .ism import LAWS, NOMINALS, filter_from_config
from .switched import index_from_config, rule_from_config
from .wrappers import Actuated

if TYPE_CHECKING:
    from ..setup import Setup


def make(name: str, setup: Setup) -> Strategy:
    """Build the registered strategy ``name`` for ``setup`` with the scenario's actuator: in its
    compiled program, or (a strategy with a Python ``compute``) as an :class:`Actuated` wrapper.

    Raises
    ------
    InputError
        If the scenario names a nominal law, law, rule, filter, index or actuator that is not registered
        (checked for every strategy, also one that would not use it), or the strategy cannot be
        built.
    """
    scenario = setup.scenario
    rule_from_config(scenario.switching)
    for mode, key in ((MODE_DEC, "mode1"), (MODE_CEN, "mode2")):
        LAWS.factory(getattr(scenario, key).law, key=f"{key}.law")
        NOMINALS.factory(getattr(scenario, key).nominal, key=f"{key}.nominal")
        filter_from_config(getattr(scenario, key), setup.dt, key=f"{key}.filter")
        index_from_config(setup, mode)
    actuator = actuator_from_config(scenario.actuator, setup.robot.torque_limit, setup.dt)
    cls = strategy_class(name)
    try:
        strategy = cls.from_setup(setup)
    except (InputError, ComponentError):
        raise
    except (Exception, SystemExit) as exc:  # a plug-in strategy's own code (or exit): named in one line
        raise InputError(f"strategy '{name}' ({cls.__module__}.{cls.__qualname__}) could not be built: its "
                         f"from_setup raised {type(exc).__name__}: {shown(str(exc))}") from exc
    if not isinstance(strategy, Strategy):
        raise InputError(f"strategy '{name}' ({cls.__module__}.{cls.__qualname__}) could not be built: its "
                         f"from_setup returned {shown(repr(strategy))} ({type(strategy).__name__}), not a strategy")
    if getattr(actuator, "needs_torque_limit", False):
        robot = setup.robot
        unlimited = [j for j, limit in enumerate(robot.torque_limit) if not np.isfinite(limit)]
        if unlimited:
            names = [robot.model.names[i] for i in range(1, robot.model.njoints)]
            raise InputError(f"[actuator] name = \"{scenario.actuator.name}\" applies the torque limits, but joint(s) "
                             f"{', '.join(repr(names[j]) for j in unlimited)} of {robot.urdf_path} have no torque limit "
                             "(URDF effort 0 or missing): give 'torque_limit' in the robot data file, or another "
                             "actuator")
    if isinstance(strategy, CompiledStrategy) and runs_compiled(strategy) is None:
        strategy.actuator = actuator
        return strategy
    return Actuated(strategy, actuator, setup.dt)
