"""More of the ISM family as registry strategies: the three structures with a boundary-layer
(saturated sign) or a super-twisting law in both modes. Each is a small class: it builds its
parent with the law switched in the scenario (``mode1.law``, ``mode2.law``), which any scenario
file can also set for the plain ``sw``, ``dec``, ``cen``."""

from __future__ import annotations

import dataclasses

from .. import config
from .base import register
from .modes import CentralizedISM, DecentralizedISM
from .switched import SwitchedISM


def with_law(setup, law: str):
    """The setup with ``law`` in both modes."""
    scenario = config.from_dict({"mode1": {"law": law}, "mode2": {"law": law}}, base=setup.scenario)
    return dataclasses.replace(setup, scenario=scenario)


def _variant(base, name: str, law: str, label: str):
    def from_setup(cls, setup):
        return super(cls, cls).from_setup.__func__(cls, with_law(setup, law))

    doc = f"{base.__doc__.strip().splitlines()[0]} With the {label} law in both modes."
    cls = type(base.__name__ + law.title().replace("_", ""), (base,),
               {"name": name, "__doc__": doc, "from_setup": classmethod(from_setup), "__module__": __name__})
    return register(cls)


for _base, _short in ((SwitchedISM, "sw"), (DecentralizedISM, "dec"), (CentralizedISM, "cen")):
    _variant(_base, f"{_short}_bl", "boundary_layer", "boundary-layer (saturated sign)")
    _variant(_base, f"{_short}_st", "super_twisting", "super-twisting")
