"""The trapezoidal velocity profile (TVP) of the paper, sampled in compiled code.

:class:`ism_robot.reference.TrapezoidalProfile` and
:class:`~ism_robot.reference.ProfileBatch` sample their references here, and every engine
takes them from there. A run samples its reference chunk by chunk on the helper thread while the
driver runs (:func:`ism_robot.engine.drive.advance`): in NumPy (every branch of the profile
evaluated everywhere, then chosen) that was about as long as the driver's own loop, so on a busy
machine, where the two cannot overlap, it nearly doubled the run.
"""

from __future__ import annotations

import numpy as np
from numba import types

from . import aot
from .pieces import CompiledOnFirstCall


def _trapezoid(t, t_start, duration, blend, acceleration, q_start, q_end, out):
    """The TVPs at the times ``t`` into ``out``.

    Parameters
    ----------
    t
        (N,) times, s.
    t_start, duration, blend, acceleration, q_start, q_end
        (U, n) each profile's start time, duration (arrival minus start), blend time, signed
        blend acceleration, start and end positions, per joint.
    out
        (3, N, U, n): q, dq, ddq of profile u, joint j at time t[i] in ``out[:, i, u, j]``.
        Before the start and from the arrival on, the profile holds still (dq = ddq = 0).
    """
    U, n = q_start.shape
    for i in range(t.shape[0]):
        for u in range(U):
            for j in range(n):
                rel = t[i] - t_start[u, j]
                d, tb, a = duration[u, j], blend[u, j], acceleration[u, j]
                tau = min(max(rel, 0.0), d)  # the time into the move, held at its ends
                if tau < tb:  # accelerating
                    q, dq, ddq = q_start[u, j] + 0.5 * a * (tau * tau), a * tau, a
                elif tau > d - tb:  # decelerating
                    left = d - tau
                    q, dq, ddq = q_end[u, j] - 0.5 * a * (left * left), a * left, -a
                else:  # cruising
                    q, dq, ddq = q_start[u, j] + a * tb * (tau - 0.5 * tb), a * tb, 0.0
                if rel < 0.0 or rel >= d:
                    ddq = 0.0
                out[0, i, u, j], out[1, i, u, j], out[2, i, u, j] = q, dq, ddq


_F1, _F2, _F4 = (types.Array(types.float64, d, "C") for d in (1, 2, 4))
TRAPEZOID_SIGNATURE = types.void(_F1, _F2, _F2, _F2, _F2, _F2, _F2, _F4)

trapezoid_into = aot.load("trapezoid") or CompiledOnFirstCall(_trapezoid, TRAPEZOID_SIGNATURE, nogil=True)
""":func:`_trapezoid`, compiled with the package (:mod:`.aot`) or on its first call."""


def trapezoid(t: np.ndarray, t_start, duration, blend, acceleration, q_start, q_end) -> np.ndarray:
    """The TVPs at the times ``t`` (N,), shape (3, N, U, n) (q, dq, ddq): each parameter
    broadcasts to (U, n) (see :func:`_trapezoid`)."""
    q_start = np.asarray(q_start, dtype=float)
    shape = np.broadcast_shapes(*(np.shape(p) for p in (t_start, duration, blend, acceleration, q_end)),
                                q_start.shape)
    if len(shape) == 1:
        shape = (1,) + shape
    parameters = [np.array(np.broadcast_to(np.asarray(p, dtype=float), shape))  # a copy: writable, as typed
                  for p in (t_start, duration, blend, acceleration, q_start, q_end)]
    t = np.ascontiguousarray(t, dtype=float)
    out = np.empty((3, t.shape[0]) + shape)
    trapezoid_into(t, *parameters, out)
    return out
