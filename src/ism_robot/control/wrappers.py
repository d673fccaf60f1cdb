"""Cross-cutting effects as wrappers around a strategy (Gymnasium ``ClipAction`` style)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import ComponentError
from ..kernels import layout as L
from .base import Strategy, takes_ddq_ref


@dataclass
class ActuatedState:
    """State of :class:`Actuated`: the inner strategy's and the actuator's (ACTUATOR_STATES, n)."""

    inner: object
    actuator: np.ndarray

    @property
    def info(self):
        """The inner strategy's diagnostics."""
        return self.inner.info


class Actuated(Strategy):
    """A strategy with a Python ``compute`` followed by an actuator
    (:mod:`ism_robot.control.actuators`), called joint by joint from Python.

    A compiled strategy takes its actuator into its program instead (the driver then feeds the
    ISM integral the applied control); here the inner strategy's loops do not know of it: the
    torque the actuator takes away appears in their perturbation h.

    Parameters
    ----------
    inner
        A strategy that runs in Python.
    actuator
        The actuator (``function``, ``parameters()``, ``limit``).
    dt
        Sample time, s (the actuator's hold interval).
    """

    def __init__(self, inner: Strategy, actuator, dt: float) -> None:
        self.inner = inner
        self.actuator = actuator
        self.dt = float(dt)
        self.name = inner.name
        self.modes = inner.modes
        self._parameters = np.zeros(L.ACTUATOR_SLOTS)
        values = np.asarray(actuator.parameters(), dtype=float)
        self._parameters[:values.size] = values
        self._limit = np.asarray(actuator.limit, dtype=float)
        self._inner_takes_ddq_ref = takes_ddq_ref(inner)  # once, not per sample

    @property
    def n(self) -> int:
        """Number of joints."""
        return self._limit.shape[0]

    @classmethod
    def from_setup(cls, setup):  # built by the factory around a registered strategy
        raise TypeError("Actuated wraps a strategy; it is not built from a setup by itself")

    def new_state(self) -> ActuatedState:
        return ActuatedState(self.inner.new_state(), np.zeros((L.ACTUATOR_STATES, self.n)))

    def start(self, state, t, q, dq, q_ref, dq_ref) -> None:
        state.actuator[:] = 0.0
        self.inner.start(state.inner, t, q, dq, q_ref, dq_ref)

    def compute(self, state, t, q, dq, q_ref, dq_ref, ddq_ref=None) -> np.ndarray:
        if self._inner_takes_ddq_ref:
            tau = self.inner.compute(state.inner, t, q, dq, q_ref, dq_ref, ddq_ref=ddq_ref)
        else:
            tau = self.inner.compute(state.inner, t, q, dq, q_ref, dq_ref)
        tau = np.array(tau, dtype=float)
        function = self.actuator.function
        for j in range(tau.shape[0]):
            column = state.actuator[:, j]
            try:
                tau[j] = function(tau[j], self._limit[j], self._parameters, column, self.dt)
            except Exception as exc:  # the component's own error: stop by name
                raise ComponentError(
                    f"strategy '{self.name}': the actuator '{getattr(function, '__name__', function)}' failed at "
                    f"t = {t:.6g} s (joint {j + 1}): {type(exc).__name__}: {exc}") from exc
        return tau
