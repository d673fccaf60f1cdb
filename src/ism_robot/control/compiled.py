"""Strategies composed of the compiled pieces: parameters here, arithmetic in the kernels.

A :class:`CompiledStrategy` says which pieces it composes by filling a
:class:`~ism_robot.kernels.program.Program` (:meth:`compile_into`). Its :meth:`compute` runs
the compiled controller of :mod:`ism_robot.kernels.driver` on that program, the same function
the compiled engines run sample by sample, so a strategy object stepped from Python and a
compiled run share every formula. A subclass that overrides :meth:`compute` in Python is run in
the Python loop instead, and the engines say so.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

from ..errors import InputError, counted
from ..kernels import failures
from ..kernels import layout as L
from ..kernels.driver import control_sample
from ..kernels.program import NotCompiled, Program
from ..kernels.program import new_state as new_program_state
from .base import StepInfo, Strategy


@dataclass
class CompiledState:
    """State of a compiled strategy: the switching block's and the loops' memory (layouts of
    :mod:`ism_robot.kernels.layout`), work vectors, the failure row, the sample counter and the
    diagnostics."""

    S: np.ndarray
    X: np.ndarray
    WK: np.ndarray
    info: StepInfo
    k: int = 0
    fail: np.ndarray = field(default_factory=lambda: np.zeros(L.NFAIL))


class CompiledStrategy(Strategy):
    """A strategy whose :meth:`compute` is the compiled controller on its :meth:`program`."""

    n: int
    both_loops = False
    """Whether both ISM loops run at every sample (the switched scheme's ``switching.estimators =
    "both"``): its :class:`~.base.StepInfo` then holds ``h_hat_dec`` and ``h_hat_cen``."""
    actuator = None
    """The actuator (:mod:`ism_robot.control.actuators`) the program runs after the strategy's
    torque, set by :func:`ism_robot.control.factory.make`; ``None``: the ideal one."""

    def compile_into(self, program: Program) -> None:
        """Write the strategy's parameters and pieces into ``program`` (subclasses)."""
        raise NotCompiled(f"{type(self).__name__} does not say which compiled pieces it composes")

    def program(self, n: int | None = None) -> Program:
        """The strategy as the compiled driver runs it (a fresh copy each call), for ``n`` joints
        (the robot's; by default the strategy's own)."""
        program = Program(self.n if n is None else n)
        where = f"strategy '{self.name}'"
        try:
            self.compile_into(program)
            if self.actuator is not None:
                program.set_actuator(self.actuator.function, self.actuator.parameters(), self.actuator.limit,
                                     anti_windup=self.actuator.anti_windup)
            program.check_complete(where)
        except InputError as exc:  # named by its strategy, which compare's several runs need
            if str(exc).startswith(where):
                raise
            raise InputError(f"{where}: {exc}") from exc
        return program

    def prepare(self, n: int) -> None:
        """Build and check what :meth:`compute` runs, for a robot of ``n`` joints, before a run
        steps it (the reference engine): a composition that cannot run is refused before the
        first sample, as the compiled engines refuse it, and what compiles (the controller
        model's generated dynamics, on a first run) does so outside the run's wall time.

        Raises
        ------
        InputError
            If a part does not fit the robot's joints, or the program is incomplete
            (:meth:`~ism_robot.kernels.program.Program.check_complete`).
        """
        if runs_compiled(self) is not None:  # its own Python compute: nothing of ours to prepare
            return
        program = self.program(n)  # every per-joint part checked against the robot's joints
        if self.n != n:  # (a part that says so first, if any, is named above)
            raise InputError(f"strategy '{self.name}' is made for {counted(self.n, 'joint')}; the robot has {n}")
        self.__dict__["_program"] = program
        program.controller  # noqa: B018 (generated, or loaded, now)
        self._addresses  # noqa: B018

    @cached_property
    def _program(self) -> Program:
        return self.program()

    @cached_property
    def _addresses(self) -> np.ndarray:
        return self._program.addresses()

    def new_state(self) -> CompiledState:
        fresh = new_program_state(1, self.n)
        modes = getattr(self, "modes", ())
        return CompiledState(fresh["S"][0], fresh["X"][0], fresh["WK"][0],
                             StepInfo(self.n, mode=modes[0] if modes else 1))

    def start(self, state: CompiledState, t, q, dq, q_ref, dq_ref) -> None:
        """Reset the sample counter: the controller (re)starts its loop at sample 0."""
        state.k = 0
        state.S[:] = 0.0
        state.X[:] = 0.0
        state.fail[:] = 0.0

    def compute(self, state: CompiledState, t, q, dq, q_ref, dq_ref, ddq_ref=None) -> np.ndarray:
        """The torque at the next sample (samples are consecutive from :meth:`start`; ``t`` is
        ``k T``). ``ddq_ref`` is accepted and unused: the compiled controllers have no
        feed-forward of the reference acceleration."""
        program, wk = self._program, state.WK
        wk[L.W_QM] = q
        wk[L.W_DQM] = dq
        mode, p_sw, threshold = control_sample(
            state.k, program.P, program.PJ, state.S, state.X, np.ascontiguousarray(q_ref, dtype=float),
            np.ascontiguousarray(dq_ref, dtype=float), wk, program.controller, self._addresses, state.fail)
        failures.check(state.fail, dt=float(program.P[L.P_DT]), functions=program.components,
                       where=f"strategy '{self.name}'", n=self.n, PJ=program.PJ[None])
        state.k += 1
        info = state.info
        info.mode = mode
        info.scale = program.PJ[L.J_GEAR] if mode == 1 else wk[L.W_ONES]
        ism = wk[L.W_ISM:]
        info.v, info.sigma, info.Sigma, info.h_hat = (ism[L.ISM_V], ism[L.ISM_SIGMA], ism[L.ISM_SIGMA_INTEGRAL],
                                                      ism[L.ISM_H_HAT])
        info.p_sw, info.threshold = p_sw, threshold
        if self.both_loops:
            other = wk[L.W_OTHER_ISM:L.W_OTHER_ISM + L.NISM]
            dec, cen = (ism, other) if mode == 1 else (other, ism)
            info.h_hat_dec, info.h_hat_cen = dec[L.ISM_H_HAT], cen[L.ISM_H_HAT]
        return wk[L.W_TAU].copy()


def runs_compiled(strategy: Strategy) -> str | None:
    """``None`` if the compiled driver runs ``strategy`` as it is; else why not (the engines then
    fall back to the Python loop and say so)."""
    if not isinstance(strategy, CompiledStrategy):
        inner = getattr(strategy, "inner", None)  # a wrapper (the actuator) of a Python strategy: say why that is
        why = runs_compiled(inner) if inner is not None else None
        return why or f"{type(strategy).__name__} has a Python compute(), not compiled pieces"
    cls = type(strategy)
    compute_owner = next(c for c in cls.__mro__ if "compute" in c.__dict__)
    if compute_owner is not CompiledStrategy and issubclass(compute_owner, CompiledStrategy):
        return f"{cls.__name__} overrides compute() in Python"
    return None
