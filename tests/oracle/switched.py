"""Test oracle (the readable numpy implementation the compiled pieces replaced): The switched structure (Section III-C): a switching block choosing Mode 1 or Mode 2.

The block reads the active loop's perturbation estimate h_hat (the ISM "perturbation
estimator"), computes an index p_sw from it and compares it with the active mode's threshold,
eq. (13)-(15):

- in Mode 1, switch to Mode 2 when p_sw(h_hat_dec) > T_max;
- in Mode 2, switch to Mode 1 when p_sw(h_hat_cen) < A_min.

At a switch the incoming loop restarts: phi is reset so that Sigma = 0 at the switch instant
(sliding is kept across the switch) and its filter restarts from zero. A fresh filter reads
h_hat ~ 0, so no switch is allowed until the dwell time has passed since t0 or the last switch.
Only the active loop is computed, which is what makes the decentralized mode cheap.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
import pinocchio as pin

from ism_robot.control.base import MODE_CEN, MODE_DEC, StepInfo, Strategy
from .modes import CentralizedISM, DecentralizedISM, ModeState

if TYPE_CHECKING:
    from ism_robot.setup import Setup


class RmsIndex:
    """The paper's index: RMS over joints of the active loop's h_hat."""

    def new_workspace(self):
        """Per-run workspace (none needed)."""
        return None

    def __call__(self, workspace, h_hat: np.ndarray, q: np.ndarray) -> float:
        return float(np.sqrt(np.mean(h_hat * h_hat)))


class RmsMinusGravityIndex(RmsIndex):
    """RMS over joints of h_hat_dec minus the static load its nominal gravity explains.

    In Mode 1, h_dec contains Kr B-bar^-1 g(q): gravity holds it in the hundreds even at rest on
    the SMART3-S2, so the paper's plain RMS cannot tell demand from posture. This index
    subtracts Kr B-bar^-1 g_hat(q) (the controller model's gravity, one Pinocchio call) before
    taking the RMS, so it measures what moving asks of the loop: acceleration, coupling,
    friction.

    Parameters
    ----------
    model
        Controller model (its gravity g_hat).
    gear_ratio, nominal_inertia
        Kr and B-bar of the decentralized loop, shape (n,).
    """

    def __init__(self, model: pin.Model, gear_ratio: np.ndarray, nominal_inertia: np.ndarray) -> None:
        self.model = model
        self._gravity_to_h = np.asarray(gear_ratio) / np.asarray(nominal_inertia)

    def new_workspace(self):
        return self.model.createData()

    def __call__(self, workspace, h_hat: np.ndarray, q: np.ndarray) -> float:
        static = self._gravity_to_h * pin.computeGeneralizedGravity(self.model, workspace, q)
        return super().__call__(None, h_hat - static, q)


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
        Index callables for each mode.
    """

    t_max: float
    a_min: float
    dwell: float
    window: float
    dt: float
    mode1_index: RmsIndex
    mode2_index: RmsIndex
    every: int = 1
    rule: object = None  # rule(mode, index, elapsed) -> (switch, threshold), replacing the hysteresis and dwell

    @property
    def smoothing(self) -> float:
        """Exponential-window gain per evaluation (1 when the index is instantaneous)."""
        return 1.0 if self.window <= 0 else float(-np.expm1(-self.every * self.dt / self.window))

    def threshold(self, mode: int) -> float:
        """The threshold of eq. (15) for the active mode."""
        return self.t_max if mode == MODE_DEC else self.a_min

    def wants_switch(self, mode: int, index: float) -> bool:
        """The rule (13)-(15): does the active mode's index cross its threshold?"""
        return index > self.t_max if mode == MODE_DEC else index < self.a_min


@dataclass
class SwitchedState:
    """State of the switched strategy: both loops' memories, the block's memory."""

    dec: ModeState
    cen: ModeState
    info: StepInfo
    mode: int
    last_switch_t: float
    index_filtered: float
    workspaces: tuple
    samples_to_index: int = 0
    pending_switch: bool = False
    switch_times: list | None = None
    threshold: float = float("nan")
    inactive_torque: np.ndarray | None = None  # both loops running: the inactive loop's own torque


class SwitchedISM(Strategy):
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

    def __init__(self, dec: DecentralizedISM, cen: CentralizedISM, block: SwitchingBlock, *,
                 initial_mode: int = MODE_DEC, both_loops: bool = False):
        self.dec, self.cen, self.block = dec, cen, block
        self.initial_mode = initial_mode
        self.both_loops = both_loops  # both loops at every sample, the inactive fed the applied torque (Fig. 1)
        self._loops = {MODE_DEC: dec, MODE_CEN: cen}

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
            every=max(1, int(round(cfg.index_period_s / setup.dt))),
        )
        return cls(dec, cen, block, initial_mode=cfg.initial_mode, both_loops=cfg.estimators == "both")

    def new_state(self) -> SwitchedState:
        dec_state, cen_state = self.dec.new_state(), self.cen.new_state()
        info = StepInfo(self.dec.n, mode=self.initial_mode)
        workspaces = (self.block.mode1_index.new_workspace(), self.block.mode2_index.new_workspace())
        return SwitchedState(dec_state, cen_state, info, self.initial_mode, 0.0, 0.0, workspaces)

    def _sub(self, state: SwitchedState, mode: int) -> ModeState:
        return state.dec if mode == MODE_DEC else state.cen

    def _enter(self, state: SwitchedState, mode: int, t, q, dq, q_ref, dq_ref) -> None:
        """Make ``mode`` active at t: its loop restarts (Sigma = 0, fresh filter), so does the index."""
        state.mode = mode
        state.last_switch_t = t
        state.index_filtered = float("nan")
        state.samples_to_index = 0
        state.pending_switch = False
        if not self.both_loops:  # with both running, the loops started at t0 and go on
            self._loops[mode].start(self._sub(state, mode), t, q, dq, q_ref, dq_ref)

    def start(self, state: SwitchedState, t, q, dq, q_ref, dq_ref) -> None:
        state.switch_times = []
        self._enter(state, self.initial_mode, t, q, dq, q_ref, dq_ref)
        if self.both_loops:
            for mode in (MODE_DEC, MODE_CEN):
                self._loops[mode].start(self._sub(state, mode), t, q, dq, q_ref, dq_ref)

    def feed_inactive(self, state: SwitchedState, q, dq, applied) -> None:
        """Both loops running: the inactive loop's integral fed the control the ``applied`` torque
        realises in its coordinates (its own torque, computed in :meth:`compute`, is not applied)."""
        from . import applied_control

        mode = MODE_CEN if state.mode == MODE_DEC else MODE_DEC
        loop, sub = self._loops[mode], self._sub(state, mode)
        v_applied = applied_control(loop, sub, q, dq, applied, state.inactive_torque)
        sub.ism.phi -= loop.ism.estimator.dt * (v_applied - sub.info.v)
        sub.info.v = v_applied

    def compute(self, state: SwitchedState, t, q, dq, q_ref, dq_ref) -> np.ndarray:
        if state.pending_switch:
            incoming = MODE_CEN if state.mode == MODE_DEC else MODE_DEC
            self._enter(state, incoming, t, q, dq, q_ref, dq_ref)
            state.switch_times.append(t)
        loop, sub = self._loops[state.mode], self._sub(state, state.mode)
        tau = loop.compute(sub, t, q, dq, q_ref, dq_ref)

        block = self.block
        if state.samples_to_index == 0:
            state.samples_to_index = block.every
            index_fn = block.mode1_index if state.mode == MODE_DEC else block.mode2_index
            raw = index_fn(state.workspaces[state.mode - 1], sub.info.h_hat, q)
            if np.isnan(state.index_filtered):
                state.index_filtered = raw
            else:
                state.index_filtered += block.smoothing * (raw - state.index_filtered)
            if block.rule is not None:
                switch, state.threshold = block.rule(state.mode, state.index_filtered, t - state.last_switch_t)
            else:
                dwelt = t - state.last_switch_t >= block.dwell - 1e-12
                switch, state.threshold = dwelt and block.wants_switch(state.mode, state.index_filtered), \
                    block.threshold(state.mode)
            if switch:
                state.pending_switch = True
        state.samples_to_index -= 1

        info = state.info
        info.mode = state.mode
        info.scale, info.v, info.sigma, info.Sigma, info.h_hat = (
            sub.info.scale,
            sub.info.v,
            sub.info.sigma,
            sub.info.Sigma,
            sub.info.h_hat,
        )
        info.p_sw, info.threshold = state.index_filtered, state.threshold
        if self.both_loops:
            inactive = MODE_CEN if state.mode == MODE_DEC else MODE_DEC
            state.inactive_torque = self._loops[inactive].compute(self._sub(state, inactive), t, q, dq, q_ref, dq_ref)
            info.h_hat_dec, info.h_hat_cen = state.dec.info.h_hat, state.cen.info.h_hat
        return tau
