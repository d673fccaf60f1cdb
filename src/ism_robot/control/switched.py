"""The switched structure (Section III-C): a switching block choosing Mode 1 or Mode 2.

The block reads the active loop's perturbation estimate h_hat (the ISM "perturbation
estimator"), computes an index p_sw from it and compares it with the active mode's threshold,
eq. (13)-(15):

- in Mode 1, switch to Mode 2 when p_sw(h_hat_dec) > T_max;
- in Mode 2, switch to Mode 1 when p_sw(h_hat_cen) < A_min.

At a switch the incoming loop restarts: phi is reset so that Sigma = 0 at the switch instant
(sliding is kept across the switch) and its filter restarts from zero. A fresh filter reads
h_hat ~ 0, so no switch is allowed until the dwell time has passed since t0 or the last switch.
Only the active loop is computed, which is what makes the decentralized mode cheap. The block's
sequence is compiled with the loops (:func:`ism_robot.kernels.driver.control`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Callable

import numpy as np
import pinocchio as pin

from ..analysis.model import index_period_samples
from ..errors import InputError
from ..kernels import layout as L
from ..kernels import pieces
from .base import MODE_CEN, MODE_DEC, register
from .compiled import CompiledStrategy
from .modes import CentralizedISM, DecentralizedISM

if TYPE_CHECKING:
    from ..config import SwitchingConfig
    from ..setup import Setup


@dataclass(frozen=True)
class CompiledRule:
    """A switching rule as a compiled function: the plug-in point for a new rule.

    Parameters
    ----------
    function
        ``@numba.njit`` function ``rule(mode, index, elapsed, parameters) -> (switch, threshold)``
        of :data:`ism_robot.kernels.pieces.RULE_SIGNATURE`: ``mode`` the active mode (1.0 or 2.0),
        ``index`` the smoothed switching index, ``elapsed`` the time since t0 or the last switch
        (s), ``parameters`` the values below; it returns 1.0 to switch (0.0 to stay) and the
        threshold the index is compared with (logged beside it, Fig. 2).
    parameters
        The rule's parameters, in the order the function reads them (at most
        :data:`ism_robot.kernels.layout.RULE_SLOTS`).
    names
        Their names, for messages and documentation (as many as ``parameters``).
    """

    function: object
    parameters: tuple = ()
    names: tuple = ()

    def __post_init__(self) -> None:
        if len(self.names) != len(self.parameters):
            raise InputError(f"rule '{getattr(self.function, '__name__', self.function)}': {len(self.parameters)} "
                             f"parameters but {len(self.names)} names")

    def compile_into(self, program) -> None:
        """The rule and its parameters in the program."""
        program.set_rule(self.function, self.parameters)


def hysteresis_rule(cfg: "SwitchingConfig") -> CompiledRule:
    """The paper's rule (13)-(15) with a dwell time (:func:`~ism_robot.kernels.pieces.hysteresis_rule`)."""
    return CompiledRule(pieces.hysteresis_rule, (cfg.t_max, cfg.a_min, cfg.dwell_s), ("t_max", "a_min", "dwell_s"))


RULES: dict[str, Callable[["SwitchingConfig"], CompiledRule]] = {"hysteresis": hysteresis_rule}
"""Switching rules by name (the scenario key ``switching.rule``): each builds a
:class:`CompiledRule` from the scenario's ``[switching]`` table."""


def register_rule(name: str, factory: Callable[["SwitchingConfig"], CompiledRule]) -> None:
    """Make a rule available as ``switching.rule = name``; ``factory(switching_config)`` builds it.
    Registering a name again replaces it (a notebook may redefine its rule)."""
    if not name or name != name.lower():
        raise ValueError(f"rule name {name!r} must be non-empty and lowercase")
    RULES[name] = factory


def rule_from_config(cfg: "SwitchingConfig") -> CompiledRule:
    """The registered rule ``cfg.rule``, built from ``cfg``.

    Raises
    ------
    InputError
        If no rule has that name.
    """
    factory = RULES.get(str(cfg.rule).lower())
    if factory is None:
        raise InputError(f"scenario key 'switching.rule': unknown rule '{cfg.rule}'; available: "
                         f"{', '.join(sorted(RULES))}")
    return factory(cfg)


class RmsIndex:
    """The paper's index: RMS over joints of the active loop's h_hat
    (:func:`~ism_robot.kernels.pieces.rms`)."""

    def compile_into(self, program, mode: int) -> None:
        """Make this ``mode``'s index in the program."""
        if mode == MODE_DEC:
            program.P[L.P_GRAVITY_INDEX] = 0.0


class RmsMinusGravityIndex(RmsIndex):
    """RMS over joints of h_hat_dec minus the static load its nominal gravity explains
    (:func:`~ism_robot.kernels.pieces.rms_minus_gravity`).

    In Mode 1, h_dec contains Kr B-bar^-1 g(q): gravity holds it in the hundreds even at rest on
    the SMART3-S2, so the paper's plain RMS cannot tell demand from posture. This index
    subtracts Kr B-bar^-1 g_hat(q) (the controller model's gravity, one RNEA) before taking the
    RMS, so it measures what moving asks of the loop: acceleration, coupling, friction.

    Parameters
    ----------
    model
        Controller model (its gravity g_hat).
    gear_ratio, nominal_inertia
        Kr and B-bar of the decentralized loop, shape (n,).
    """

    def __init__(self, model: pin.Model, gear_ratio: np.ndarray, nominal_inertia: np.ndarray) -> None:
        self.model = model
        self.gravity_to_h = np.asarray(gear_ratio, dtype=float) / np.asarray(nominal_inertia, dtype=float)

    def compile_into(self, program, mode: int) -> None:
        if mode != MODE_DEC:
            raise ValueError("the gravity index is Mode 1's")
        program.P[L.P_GRAVITY_INDEX] = 1.0
        program.PJ[L.J_GRAVITY_TO_H] = self.gravity_to_h
        if program.controller_model is None:
            program.set_controller(self.model)


@dataclass(frozen=True)
class SwitchingBlock:
    """Hysteresis rule by mode with a dwell time and optional index smoothing.

    Parameters
    ----------
    t_max
        Mode 1 -> Mode 2 when the Mode-1 index exceeds it.
    a_min
        Mode 2 -> Mode 1 when the Mode-2 index falls below it.
    dwell
        Minimum time in a mode (from t0 or the last switch) before the rule may fire, s.
    window
        Time constant of the exponential smoothing of the index, s (0: instantaneous).
    dt
        Sample time, s.
    every
        The index is evaluated (and the rule applied) every ``every`` samples.
    mode1_index, mode2_index
        The index of each mode (:class:`RmsIndex` or :class:`RmsMinusGravityIndex`).
    rule
        The rule the index goes through (:class:`CompiledRule`); by default the paper's
        hysteresis with ``t_max``, ``a_min`` and ``dwell``.
    """

    t_max: float
    a_min: float
    dwell: float
    window: float
    dt: float
    mode1_index: RmsIndex
    mode2_index: RmsIndex
    every: int = 1
    rule: CompiledRule | None = None

    @property
    def smoothing(self) -> float:
        """Exponential-window gain per evaluation (1 when the index is instantaneous)."""
        return 1.0 if self.window <= 0 else float(-np.expm1(-self.every * self.dt / self.window))

    def threshold(self, mode: int) -> float:
        """The threshold of eq. (15) for the active mode."""
        return self.t_max if mode == MODE_DEC else self.a_min

    def compile_into(self, program) -> None:
        """The block's thresholds, dwell, smoothing, period and indices in the program."""
        P = program.P
        rule = self.rule or CompiledRule(pieces.hysteresis_rule, (self.t_max, self.a_min, self.dwell),
                                         ("t_max", "a_min", "dwell_s"))
        rule.compile_into(program)
        P[L.P_SMOOTHING], P[L.P_EVERY] = self.smoothing, self.every
        self.mode1_index.compile_into(program, MODE_DEC)
        self.mode2_index.compile_into(program, MODE_CEN)


@register
class SwitchedISM(CompiledStrategy):
    """The switched structure control scheme (strategy "Sw"): Mode 1 or Mode 2, chosen online.

    Parameters
    ----------
    dec, cen
        The two loops.
    block
        The switching block.
    initial_mode
        Mode active at t0 (1 or 2).
    """

    name = "sw"
    modes = (MODE_DEC, MODE_CEN)

    def __init__(self, dec: DecentralizedISM, cen: CentralizedISM, block: SwitchingBlock, *, initial_mode: int = MODE_DEC):
        self.dec, self.cen, self.block = dec, cen, block
        self.initial_mode = initial_mode

    @property
    def n(self) -> int:
        """Number of joints."""
        return self.dec.n

    @classmethod
    def from_setup(cls, setup: "Setup") -> "SwitchedISM":
        cfg = setup.scenario.switching
        dec = DecentralizedISM.from_setup(setup)
        cen = CentralizedISM.from_setup(setup)
        if cfg.mode1_index == "rms_minus_gravity":
            index1 = RmsMinusGravityIndex(setup.controller_model, dec.gear_ratio, dec.nominal_inertia)
        else:
            index1 = RmsIndex()
        block = SwitchingBlock(
            t_max=cfg.t_max,
            a_min=cfg.a_min,
            dwell=cfg.dwell_s,
            window=cfg.window_s,
            dt=setup.dt,
            mode1_index=index1,
            mode2_index=RmsIndex(),
            every=index_period_samples(cfg.index_period_s, setup.dt),
            rule=rule_from_config(cfg),
        )
        return cls(dec, cen, block, initial_mode=cfg.initial_mode)

    def compile_into(self, program) -> None:
        """Both loops with their torques, the block, and the mode active at t0."""
        self.dec.compile_mode_into(program)
        self.cen.compile_mode_into(program)
        self.block.compile_into(program)
        program.P[L.P_FIXED_MODE] = 0.0
        program.P[L.P_INITIAL_MODE] = self.initial_mode
