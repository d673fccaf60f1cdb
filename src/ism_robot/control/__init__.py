"""Controllers as strategy classes: ISM pieces, the two modes, the switched scheme, wrappers."""

from .actuators import (ACTUATORS, CompiledActuator, IdealActuator, SaturatingActuator, actuator_from_config,
                        register_actuator)
from .base import MODE_CEN, MODE_DEC, StepInfo, Strategy, available, register, strategy_class
from .factory import make
from .ism import (
    BoundaryLayerLaw,
    CompiledFilter,
    CompiledLaw,
    EquivalentControlFilter,
    FILTERS,
    LAWS,
    IntegralManifold,
    IntegralSlidingMode,
    IsmState,
    NominalPD,
    SignLaw,
    SuperTwistingLaw,
    filter_from_config,
    register_filter,
    register_law,
)
from .compiled import CompiledStrategy, runs_compiled
from .modes import CentralizedISM, DecentralizedISM, IsmModeStrategy
from .switched import (INDICES, RULES, CompiledIndex, CompiledRule, SwitchedISM, SwitchingBlock, index_from_config,
                       register_index, register_rule, rule_from_config)
from .wrappers import Actuated
from . import variants  # noqa: F401  (registers sw_bl, sw_st, dec_bl, ...)

__all__ = [
    "ACTUATORS",
    "Actuated",
    "CompiledActuator",
    "IdealActuator",
    "SaturatingActuator",
    "actuator_from_config",
    "register_actuator",
    "BoundaryLayerLaw",
    "CompiledFilter",
    "CompiledLaw",
    "FILTERS",
    "LAWS",
    "CompiledRule",
    "CompiledStrategy",
    "runs_compiled",
    "SuperTwistingLaw",
    "MODE_CEN",
    "MODE_DEC",
    "CentralizedISM",
    "DecentralizedISM",
    "EquivalentControlFilter",
    "IntegralManifold",
    "IntegralSlidingMode",
    "IsmModeStrategy",
    "IsmState",
    "NominalPD",
    "RULES",
    "INDICES",
    "CompiledIndex",
    "SignLaw",
    "StepInfo",
    "Strategy",
    "SwitchedISM",
    "SwitchingBlock",
    "available",
    "make",
    "register",
    "register_filter",
    "register_law",
    "register_index",
    "index_from_config",
    "register_rule",
    "filter_from_config",
    "rule_from_config",
    "strategy_class",
]
