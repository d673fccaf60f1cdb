"""A new switching rule as a plug-in, compiled into both engines: the paper's hysteresis with a
time budget for the centralized mode,

    Mode 1 -> 2 when p_sw > T_max (after the dwell), as in (13)-(15);
    Mode 2 -> 1 when p_sw < A_min (after the dwell), or once Mode 2 has run for budget_s,

which bounds how long the costly centralized loop (one RNEA a sample) runs at a time, whatever
its index reads. The rule is one compiled function of the documented signature
(``ism_robot.kernels.pieces.RULE_SIGNATURE``), registered under a name for the scenario key
``switching.rule``; the file also registers a strategy that uses it, for a side-by-side run:

    ism-robot compare --import examples/plugin_rule.py --strategies sw,sw_budget
    ism-robot compare --import examples/plugin_rule.py --config examples/budgeted_rule.toml

(``--import`` takes a module name or a file; an installed package can declare it under the
entry-point group ``ism_robot.strategies`` instead.)
"""

from __future__ import annotations

import dataclasses

import numba

from ism_robot.control import CompiledRule, SwitchedISM, register, register_rule

BUDGET_S = 2.0
"""The longest stay in Mode 2, s (the paper's scenario moves joint 3 for about 5 s)."""


@numba.njit  # no cache: this file may be imported under several module names
def budgeted_rule(mode, index, elapsed, parameters):
    """Hysteresis with a dwell, and a time budget in Mode 2: parameters T_max, A_min, dwell, budget."""
    t_max, a_min, dwell, budget = parameters[0], parameters[1], parameters[2], parameters[3]
    dwelt = elapsed >= dwell - 1e-12
    if mode == 1.0:
        return (1.0 if dwelt and index > t_max else 0.0), t_max
    return (1.0 if (dwelt and index < a_min) or elapsed >= budget - 1e-12 else 0.0), a_min


def budgeted(cfg) -> CompiledRule:
    """The rule from the scenario's ``[switching]`` table, with :data:`BUDGET_S`."""
    return CompiledRule(budgeted_rule, (cfg.t_max, cfg.a_min, cfg.dwell_s, BUDGET_S),
                        ("t_max", "a_min", "dwell_s", "budget_s"))


register_rule("budgeted", budgeted)


@register
class SwitchedBudgeted(SwitchedISM):
    """The switched scheme (strategy "Sw") with the budgeted rule."""

    name = "sw_budget"

    @classmethod
    def from_setup(cls, setup) -> "SwitchedBudgeted":
        sw = SwitchedISM.from_setup(setup)
        block = dataclasses.replace(sw.block, rule=budgeted(setup.scenario.switching))
        return cls(sw.dec, sw.cen, block, initial_mode=sw.initial_mode)
