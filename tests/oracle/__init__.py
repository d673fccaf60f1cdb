"""An independent oracle of the control loop: the readable numpy implementation of the ISM
strategies that the compiled pieces replaced, stepped by the Python loop with Pinocchio's
``aba`` as the plant. The product's engines must equal it to 1e-9 on every series."""

from __future__ import annotations

import dataclasses

import numpy as np

from ism_robot import config
from ism_robot.setup import Setup

from .modes import CentralizedISM, DecentralizedISM
from .switched import SwitchedISM

STRUCTURES = {"sw": SwitchedISM, "dec": DecentralizedISM, "cen": CentralizedISM}
LAWS = {"": None, "_bl": "boundary_layer", "_st": "super_twisting"}


class Saturated:
    """np.clip of the inner strategy's torque."""

    def __init__(self, inner, limit):
        self.inner, self.limit, self.name, self.modes = inner, np.asarray(limit, dtype=float), inner.name, inner.modes

    def new_state(self):
        return self.inner.new_state()

    def start(self, state, *args):
        self.inner.start(state, *args)

    def compute(self, state, *args):
        return np.clip(self.inner.compute(state, *args), -self.limit, self.limit)


def make(name: str, setup: Setup):
    """The oracle of the registered strategy ``name`` (one of the nine built in)."""
    structure, suffix = name[:3].rstrip("_"), name[len(name[:3].rstrip("_")):]
    law = LAWS[suffix]
    if law is not None:
        scenario = config.from_dict({"mode1": {"law": law}, "mode2": {"law": law}}, base=setup.scenario)
        setup = dataclasses.replace(setup, scenario=scenario)
    strategy = STRUCTURES[structure].from_setup(setup)
    if setup.scenario.saturation.enabled:
        strategy = Saturated(strategy, setup.robot.torque_limit)
    return strategy


def run(setup: Setup, name: str, strategy=None) -> dict:
    """The oracle's series of ``name`` on ``setup`` (the keys of the engines' outputs), or of an
    oracle ``strategy`` built by the caller."""
    from ism_robot.engine import reference as reference_engine

    rng = np.random.default_rng(np.random.SeedSequence(setup.scenario.seed))
    t = np.arange(setup.n_steps) * setup.dt
    strategy = strategy if strategy is not None else make(name, setup)
    return reference_engine.run(setup, strategy, setup.new_sensor(rng), t, setup.reference.sample(t), (), 2000)
