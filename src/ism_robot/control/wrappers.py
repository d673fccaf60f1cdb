"""Cross-cutting effects as wrappers around any strategy (Gymnasium ``ClipAction`` style)."""

from __future__ import annotations

import numpy as np

from ..kernels import layout as L
from ..kernels.pieces import saturate
from .base import Strategy, takes_ddq_ref


class TorqueSaturation(Strategy):
    """Clip the wrapped strategy's torque to +-limit per joint.

    The ISM loops do not know about the clipping: when it is active the lost torque appears in
    their perturbation h and can break the sliding condition K > |h|; the run's metrics report
    the time share saturated and max |Sigma|.

    Parameters
    ----------
    inner
        Any strategy.
    limit
        Link-side torque limits, shape (n,), N m.
    """

    def __init__(self, inner: Strategy, limit: np.ndarray) -> None:
        self.inner = inner
        self.limit = np.asarray(limit, dtype=float)
        self.name = inner.name
        self.modes = inner.modes
        self._inner_takes_ddq_ref = takes_ddq_ref(inner)  # once, not per sample

    compiles_with_inner = True  # the compiled driver saturates whatever the inner strategy computes

    @property
    def n(self) -> int:
        """Number of joints."""
        return self.limit.shape[0]

    def compile_into(self, program) -> None:
        """The inner strategy's program with the torque limits."""
        self.inner.compile_into(program)
        program.PJ[L.J_LIMIT] = self.limit

    @classmethod
    def from_setup(cls, setup):  # built by the simulator around a registered strategy
        raise TypeError("TorqueSaturation wraps a strategy; it is not built from a setup by itself")

    def new_state(self):
        return self.inner.new_state()

    def start(self, state, t, q, dq, q_ref, dq_ref) -> None:
        self.inner.start(state, t, q, dq, q_ref, dq_ref)

    def compute(self, state, t, q, dq, q_ref, dq_ref, ddq_ref=None) -> np.ndarray:
        if self._inner_takes_ddq_ref:
            tau = self.inner.compute(state, t, q, dq, q_ref, dq_ref, ddq_ref=ddq_ref)
        else:
            tau = self.inner.compute(state, t, q, dq, q_ref, dq_ref)
        tau = np.array(tau, dtype=float)
        saturate(self.limit, tau)
        return tau
