"""The switched structure (Section III-C): a switching block choosing Mode 1 or Mode 2.

The block reads the active loop's perturbation estimate h_hat (the ISM "perturbation
estimator"), computes an index p_sw from it and compares it with the active mode's threshold,
eq. (13)-(15):

- in Mode 1, switch to Mode 2 when p_sw(h_hat_dec) > T_max;
- in Mode 2, switch to Mode 1 when p_sw(h_hat_cen) < A_min.

At a switch the incoming loop restarts: phi is reset so that Sigma = 0 at the switch instant
(sliding is kept across the switch) and its filter restarts from zero. A fresh filter reads
h_hat ~ 0, so no switch is allowed until the dwell time has passed since t0 or the last switch.
By default only the active loop is computed, which is what makes the decentralized mode cheap;
with ``switching.estimators = "both"`` both loops run at every sample (the paper's Fig. 1,
:class:`SwitchedISM`). The block's sequence is compiled with the loops
(:func:`ism_robot.kernels.driver.control`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from ..analysis.model import index_period_samples, mode1_torque_gain
from ..errors import ComponentError, InputError, shown
from ..kernels import layout as L
from ..kernels import pieces
from ..kernels.program import index_rows
from .base import MODE_CEN, MODE_DEC, Registry, register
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


def hysteresis(t_max: float, a_min: float, dwell_s: float) -> CompiledRule:
    """The paper's rule (13)-(15) with a dwell time (:func:`~ism_robot.kernels.pieces.hysteresis_rule`)."""
    return CompiledRule(pieces.hysteresis_rule, (t_max, a_min, dwell_s), ("t_max", "a_min", "dwell_s"))


RULES = Registry("rule", {"hysteresis": lambda cfg: hysteresis(cfg.t_max, cfg.a_min, cfg.dwell_s)})
"""Switching rules by name (the scenario key ``switching.rule``): each ``factory(switching_config)``
builds a :class:`CompiledRule` from the scenario's ``[switching]`` table."""
register_rule = RULES.register


def rule_from_config(cfg: "SwitchingConfig") -> CompiledRule:
    """The registered rule ``cfg.rule``, built from ``cfg``.

    Raises
    ------
    InputError
        If no rule has that name.
    """
    return RULES.factory(cfg.rule, key="switching.rule")(cfg)


@dataclass(frozen=True)
class CompiledIndex:
    """A switching index as a compiled function: the plug-in point for a new index.

    Parameters
    ----------
    function
        ``@numba.njit`` function ``index(h_hat, gravity, parameters) -> p_sw`` of
        :data:`ism_robot.kernels.pieces.INDEX_SIGNATURE`: the active loop's estimate h_hat (n,),
        the controller model's gravity g_hat(q) at the measured q (n,; zeros unless
        ``gravity``), the rows below (at least one row, zeros if none).
    rows
        Its per-joint parameters, (rows, n) with at most
        :data:`ism_robot.kernels.layout.INDEX_ROWS` rows (``None``: none).
    gravity
        Whether it takes g_hat(q) (one RNEA of the controller model at each evaluation).
    model
        The controller model g_hat comes from (needed if ``gravity``).
    """

    function: object
    rows: np.ndarray | None = None
    gravity: bool = False
    model: object = None

    def compile_into(self, program, mode: int) -> None:
        """Make this ``mode``'s index in the program."""
        program.set_index(mode, self.function, self.rows, gravity=self.gravity)
        if self.gravity and program.controller_model is None:
            program.set_controller(self.model)

    def evaluate(self, h_hat: np.ndarray, gravity: np.ndarray, *, what: str = "the switching index",
                 where: str = "") -> float:
        """The index of one sample, from Python (:meth:`evaluator`, for one call)."""
        return self.evaluator(np.shape(h_hat)[0], what=what)(h_hat, gravity, where)

    def evaluator(self, n: int, *, what: str = "the switching index"):
        """``evaluate(h_hat, gravity, where="") -> float``: the index of one sample of ``n``
        joints, from Python (the analysis of :mod:`ism_robot.analysis` evaluates it along the
        reference), by the same compiled function the run calls, its signature checked once.

        Raises
        ------
        InputError
            If it is not compiled, or does not compile for its signature (``what`` and its name
            said), as before a run.
        ComponentError
            From ``evaluate``, if it raises or returns a value that is not finite (named likewise,
            then ``where``: " along the reference at t = 0.5 s").
        """
        name = getattr(self.function, "__name__", self.function)
        rows = index_rows(self.rows, n, f"{what} '{name}'")
        pieces.compiled_address(self.function, pieces.INDEX_SIGNATURE, what=what)  # refused as a run refuses it
        function = pieces.checked(self.function, pieces.INDEX_SIGNATURE)  # the build the driver runs

        def evaluate(h_hat: np.ndarray, gravity: np.ndarray, where: str = "") -> float:
            try:
                value = float(function(np.ascontiguousarray(h_hat, dtype=float),
                                       np.ascontiguousarray(gravity, dtype=float), rows))
            except Exception as exc:  # its own error (numba's ZeroDivisionError, IndexError, ...)
                raise ComponentError(f"{what} '{name}' failed{where}: {type(exc).__name__}: {shown(str(exc))}") from exc
            if not np.isfinite(value):
                raise ComponentError(f"{what} '{name}' failed{where}: it returned {value}, not a finite number")
            return value

        return evaluate


def rms_index(setup: "Setup", mode: int) -> CompiledIndex:
    """The paper's index: RMS over joints of the active loop's h_hat, eq. (13)
    (:func:`~ism_robot.kernels.pieces.rms_index`)."""
    return CompiledIndex(pieces.rms_index)


def rms_minus_gravity_index(setup: "Setup", mode: int) -> CompiledIndex:
    """RMS over joints of h_hat_dec minus the static load its nominal gravity explains
    (:func:`~ism_robot.kernels.pieces.rms_minus_gravity_index`), Mode 1's.

    In Mode 1, h_dec contains Kr B-bar^-1 g(q): gravity holds it in the hundreds even at rest on
    the SMART3-S2, so the paper's plain RMS cannot tell demand from posture. This index
    subtracts Kr B-bar^-1 g_hat(q) (the controller model's gravity, one RNEA) before taking the
    RMS, so it measures what moving asks of the loop: acceleration, coupling, friction.
    """
    if mode != MODE_DEC:
        raise InputError("scenario key 'switching.mode2_index': 'rms_minus_gravity' is Mode 1's index (it removes "
                         "Kr B-bar^-1 g_hat(q), a motor-side term of h_dec)")
    rows = mode1_torque_gain(setup.robot.gear_ratio, setup.nominal_inertia)[None]
    return CompiledIndex(pieces.rms_minus_gravity_index, rows, gravity=True, model=setup.controller_model)


INDICES = Registry("index", {"rms": rms_index, "rms_minus_gravity": rms_minus_gravity_index})
"""Switching indices by name (the scenario keys ``switching.mode1_index`` and
``switching.mode2_index``): each ``factory(setup, mode)`` builds one for that mode."""
register_index = INDICES.register


def index_from_config(setup: "Setup", mode: int) -> CompiledIndex:
    """The registered index ``switching.mode{mode}_index`` of the setup's scenario, for ``mode``.

    Raises
    ------
    InputError
        If no index has that name.
    """
    key = f"mode{mode}_index"
    return INDICES.factory(getattr(setup.scenario.switching, key), key=f"switching.{key}")(setup, mode)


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
        The index of each mode (:class:`CompiledIndex`).
    rule
        The rule the index goes through (:class:`CompiledRule`); by default the paper's
        hysteresis with ``t_max``, ``a_min`` and ``dwell``.
    """

    t_max: float
    a_min: float
    dwell: float
    window: float
    dt: float
    mode1_index: CompiledIndex
    mode2_index: CompiledIndex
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
        (self.rule or hysteresis(self.t_max, self.a_min, self.dwell)).compile_into(program)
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
    both_loops
        Run both ISM loops at every sample (``switching.estimators = "both"``), the paper's
        Fig. 1, where both ISM blocks feed the switching block and Fig. 2 draws h_dec-hat and
        h_cen-hat over the whole run. Both loops start at t0 (Sigma = 0) and are never restarted;
        the inactive loop computes its own control v and torque, which are not applied: its
        integral is fed the control the applied torque realises in its coordinates (Mode 1:
        v + (tau_applied - tau_dec) / (-B-bar / Kr) per joint; Mode 2: -B^-1 (tau_applied - n_hat
        - friction model), the anti-windup's inverses), so that its Sigma-dot = u_ISM + h holds
        and its estimate h_hat = -u~ tracks its own h. The rule sees what eq. (14) says: in Mode
        1 the index of h_dec-hat, in Mode 2 that of h_cen-hat, each from a loop that has run since
        t0, so right after a switch it reads the incoming loop's settled estimate, not a fresh
        filter's zero; the index's smoothing restarts at a switch (it smooths another signal
        from then on), and the rule keeps its dwell. The run logs both estimates at every sample
        (series ``h_hat_dec``, ``h_hat_cen``); ``h_hat``, ``sigma``, ``Sigma`` and ``h_true`` stay
        the active loop's. ``False`` (``"active"``, the default): only the active loop runs,
        and the incoming one restarts at Sigma = 0 at a switch.
    """

    name = "sw"
    modes = (MODE_DEC, MODE_CEN)

    def __init__(self, dec: DecentralizedISM, cen: CentralizedISM, block: SwitchingBlock, *,
                 initial_mode: int = MODE_DEC, both_loops: bool = False):
        self.dec, self.cen, self.block = dec, cen, block
        self.initial_mode = initial_mode
        self.both_loops = both_loops

    @property
    def n(self) -> int:
        """Number of joints."""
        return self.dec.n

    @classmethod
    def from_setup(cls, setup: "Setup") -> "SwitchedISM":
        cfg = setup.scenario.switching
        dec = DecentralizedISM.from_setup(setup)
        cen = CentralizedISM.from_setup(setup)
        block = SwitchingBlock(
            t_max=cfg.t_max,
            a_min=cfg.a_min,
            dwell=cfg.dwell_s,
            window=cfg.window_s,
            dt=setup.dt,
            mode1_index=index_from_config(setup, MODE_DEC),
            mode2_index=index_from_config(setup, MODE_CEN),
            every=index_period_samples(cfg.index_period_s, setup.dt),
            rule=rule_from_config(cfg),
        )
        return cls(dec, cen, block, initial_mode=cfg.initial_mode, both_loops=cfg.estimators == "both")

    def compile_into(self, program) -> None:
        """Both loops with their torques, the block, and the mode active at t0."""
        self.dec.compile_mode_into(program)
        self.cen.compile_mode_into(program)
        self.block.compile_into(program)
        program.P[L.P_FIXED_MODE] = 0.0
        program.P[L.P_INITIAL_MODE] = self.initial_mode
        program.P[L.P_BOTH_LOOPS] = 1.0 if self.both_loops else 0.0
