"""The compiled controller alone: a run's measurements replayed through
:func:`ism_robot.kernels.driver.control`, sample after sample, in one compiled loop.

The measurements (q and dq plus the run's noise) and the references of a recorded run go in;
the controller's state is reset at the start of each repetition, so every repetition computes
the run's torques again (the benchmark checks that it does). Timing the call with
``time.perf_counter`` and dividing by the samples gives the controller's cost per step without
the plant, the log or the interpreter. Compiled on import (explicit signature, cached), so
imported only by the benchmark that needs it.
"""

from __future__ import annotations

import numba
import numpy as np
from numba import types

from ism_robot.kernels.driver import borrow_model, control
from ism_robot.kernels.dynamics import MODEL
from ism_robot.kernels.layout import NFAIL, W_DQM, W_QM, W_TAU
from ism_robot.kernels.pieces import ADDRESSES, borrow

_F1, _F2 = (types.Array(types.float64, d, "C") for d in (1, 2))

REPLAY_SIGNATURE = types.float64(types.int64, _F1, _F2, _F1, _F2, _F2, _F2, _F2, _F2, _F2, MODEL, ADDRESSES, _F2)


@numba.njit(REPLAY_SIGNATURE)  # not cached: numba's stamp would be this file's, not the kernels' it inlines
def replay(repetitions, p, pj, s, x, qm, dqm, q_ref, dq_ref, wk, ctrl, components, tau_out):
    """``repetitions`` passes of :func:`control` over the recorded samples (``qm``, ``dqm``,
    ``q_ref``, ``dq_ref``: (N, n)); the last pass's torques go to ``tau_out``. Returns the sum of
    the last pass's torques (kept, so that nothing is optimized away)."""
    # Borrowed, as the driver's arguments are (kernels.driver.run_chunk_single): the same views.
    p, pj, s, x, qm, dqm, q_ref, dq_ref, wk, tau_out = (borrow(p), borrow(pj), borrow(s), borrow(x), borrow(qm),
                                                        borrow(dqm), borrow(q_ref), borrow(dq_ref), borrow(wk),
                                                        borrow(tau_out))
    ctrl = borrow_model(ctrl)
    N, n = qm.shape
    fail = np.zeros(NFAIL)  # the built-in laws do not fail
    total = 0.0
    for _ in range(repetitions):
        s[:] = 0.0
        x[:] = 0.0
        total = 0.0
        for k in range(N):
            for j in range(n):
                wk[W_QM, j] = qm[k, j]
                wk[W_DQM, j] = dqm[k, j]
            control(k, p, pj, s, x, q_ref[k], dq_ref[k], wk, ctrl, components, fail)
            for j in range(n):
                tau_out[k, j] = wk[W_TAU, j]
                total += wk[W_TAU, j]
    return total


def prepare(setup, strategy_name: str, result) -> dict:
    """The arguments of :func:`replay` for ``result``, a run of ``strategy_name`` on ``setup``:
    its program (:func:`ism_robot.engine.plan.program`), fresh state and work vectors, and the
    measurements the run's controller saw (the logged q, dq plus the sensor's noise of the
    scenario's seed, the sequence every engine draws)."""
    from ism_robot.control import make
    from ism_robot.engine import plan
    from ism_robot.kernels.program import new_state

    prog = plan.program(setup, make(strategy_name, setup))
    n, N = setup.robot.nv, result["q"].shape[0]
    state = new_state(1, n)
    sensor = setup.new_sensor(np.random.default_rng(np.random.SeedSequence(setup.scenario.seed)))
    noise = sensor.noise(N)

    def c(a):
        return np.ascontiguousarray(a, dtype=float)

    return {
        "p": prog.P, "pj": prog.PJ, "s": state["S"][0], "x": state["X"][0],
        "qm": c(result["q"] + noise[:, 0]), "dqm": c(result["dq"] + noise[:, 1]),
        "q_ref": c(result["q_ref"]), "dq_ref": c(result["dq_ref"]),
        "wk": state["WK"][0], "ctrl": prog.controller,
        "components": prog.addresses(),  # the built-in components are module-level: alive while used
        "tau_out": np.zeros((N, n)),
    }


def call(args: dict, repetitions: int) -> float:
    """One :func:`replay` call on :func:`prepare`'s arguments."""
    a = args
    return replay(repetitions, a["p"], a["pj"], a["s"], a["x"], a["qm"], a["dqm"], a["q_ref"], a["dq_ref"], a["wk"],
                  a["ctrl"], a["components"], a["tau_out"])
