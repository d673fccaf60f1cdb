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


def applied_control(loop, sub, q, dq, applied, commanded):
    """The control the ``applied`` torque realises in ``loop``'s coordinates, where the loop's own
    torque is ``commanded`` (numpy): Mode 1 v + (applied - commanded) / (-B-bar / Kr); Mode 2
    -B^-1 (tau - n_hat - friction) with Pinocchio's CRBA and a dense solve."""
    v = np.asarray(sub.info.v, dtype=float)
    if isinstance(loop, DecentralizedISM):
        return v + (applied - commanded) / loop.torque_per_v
    import pinocchio as pin

    B = pin.crba(loop.model, sub.data, q)
    B = np.triu(B) + np.triu(B, 1).T
    n_hat = pin.rnea(loop.model, sub.data, q, dq, np.zeros_like(q))
    friction = loop.viscous_friction * dq + loop.coulomb_friction * np.tanh(dq / loop.coulomb_velocity)
    return -np.linalg.solve(B, applied - n_hat - friction)


class Actuated:
    """The inner strategy's torque through an actuator ``step(memory, commanded) -> applied``
    (numpy, ``memory`` a dict kept per run); with ``anti_windup``, the active loop's integral phi
    fed the control the applied torque realises (Mode 1: v + dtau / (-B-bar / Kr); Mode 2:
    -B^-1 (tau - n_hat - friction) with Pinocchio's CRBA and a dense solve), and its v replaced
    by it (the true h's reference). With both loops running, the inactive loop is then fed the
    applied torque (:meth:`SwitchedISM.feed_inactive`)."""

    def __init__(self, inner, step, *, dt, anti_windup=True):
        self.inner, self.step, self.name, self.modes = inner, step, inner.name, inner.modes
        self.dt, self.anti_windup = dt, anti_windup
        self.both_loops = getattr(inner, "both_loops", False)

    def new_state(self):
        state = self.inner.new_state()
        state.actuator = {}
        return state

    def start(self, state, *args):
        state.actuator = {}
        self.inner.start(state, *args)

    def _active(self, state):
        """The active loop (an oracle single-mode strategy) and its state."""
        if isinstance(self.inner, SwitchedISM):
            return (self.inner.dec, state.dec) if state.mode == 1 else (self.inner.cen, state.cen)
        return self.inner, state

    def compute(self, state, t, q, dq, *args):
        commanded = np.asarray(self.inner.compute(state, t, q, dq, *args), dtype=float)
        applied = self.step(state.actuator, commanded)
        if self.anti_windup and np.any(applied != commanded):
            loop, sub = self._active(state)
            v_applied = applied_control(loop, sub, q, dq, applied, commanded)
            sub.ism.phi -= self.dt * (v_applied - sub.info.v)
            sub.info.v = v_applied
            state.info.v = v_applied
        if getattr(self.inner, "both_loops", False):
            self.inner.feed_inactive(state, q, dq, applied)
        return applied


def saturation(limit, rate, dt):
    """The built-in saturation: rate-limited (``rate`` N m/s, 0: none) from zero at t0, then clipped."""
    limit = np.asarray(limit, dtype=float)

    def step(memory, commanded):
        applied = commanded
        if rate > 0:
            previous = memory.get("applied", np.zeros_like(commanded))
            applied = np.clip(applied, previous - rate * dt, previous + rate * dt)
        applied = np.clip(applied, -limit, limit)
        memory["applied"] = applied
        return applied

    return step


def make(name: str, setup: Setup):
    """The oracle of the registered strategy ``name`` (one of the nine built in)."""
    structure, suffix = name[:3].rstrip("_"), name[len(name[:3].rstrip("_")):]
    law = LAWS[suffix]
    if law is not None:
        scenario = config.from_dict({"mode1": {"law": law}, "mode2": {"law": law}}, base=setup.scenario)
        setup = dataclasses.replace(setup, scenario=scenario)
    strategy = STRUCTURES[structure].from_setup(setup)
    actuator = setup.scenario.actuator
    if actuator.name == "none" and getattr(strategy, "both_loops", False):  # the inactive loop is fed the torque
        strategy = Actuated(strategy, lambda memory, commanded: commanded, dt=setup.dt)
    elif actuator.name == "saturation":
        strategy = Actuated(strategy, saturation(setup.robot.torque_limit, actuator.rate_limit_nm_per_s, setup.dt),
                            dt=setup.dt, anti_windup=actuator.anti_windup)
    elif actuator.name != "none":  # a plug-in's: the caller wraps the oracle in its own
        raise ValueError(f"the oracle has no actuator '{actuator.name}'")
    return strategy


def run(setup: Setup, name: str, strategy=None) -> dict:
    """The oracle's series of ``name`` on ``setup`` (the keys of the engines' outputs), or of an
    oracle ``strategy`` built by the caller."""
    from ism_robot.engine import reference as reference_engine

    rng = np.random.default_rng(np.random.SeedSequence(setup.scenario.seed))
    t = np.arange(setup.n_steps) * setup.dt
    strategy = strategy if strategy is not None else make(name, setup)
    return reference_engine.run(setup, strategy, setup.new_sensor(rng), t, setup.reference.sample(t), (), 2000)
