"""The reference engine: the sampled-data loop in Python, the strategy objects stepped one sample
at a time with Pinocchio's ``aba`` as the plant (``simulate(..., engine="reference")``).

At each sample t_k = k T: the sensor measures the plant, the strategy computes the torque, the
plant integrates over [t_k, t_k + T) with that torque held (ZOH). The true perturbation of the
active mode follows from the plant's acceleration: scale * (ddq_ref - ddq) - v, the definition
of h in de2/dt = v + h, which only a simulator can know; it measures the estimator. It also
measures the controller's compute time per step from Python.
"""

from __future__ import annotations

import time
from typing import TYPE_CHECKING, Sequence

import numpy as np

from ..control.base import MODE_DEC, takes_ddq_ref
from ..kernels import pieces
from ..kernels.failures import state_not_finite
from ..kernels.layout import BOTH_LOOPS_SERIES
from ..plant import PlantState
from ..errors import ComponentError, SimulationError, counted, shown

if TYPE_CHECKING:
    from ..control.base import Strategy
    from ..plant import Sensor
    from ..setup import Setup
    from ..simulate import Observer


def run(setup: Setup, ctrl: Strategy, sensor: Sensor, t: np.ndarray, references, observers: Sequence[Observer],
        chunk: int) -> dict:
    """Run ``ctrl`` on ``setup``'s plant over the samples ``t``, one sample at a time.

    Parameters
    ----------
    setup
        The scenario's setup.
    ctrl
        The strategy (its ``new_state``, ``start`` and ``compute``).
    sensor
        The sensor the strategy reads (its noise already seeded).
    t
        The sample instants, shape (N,).
    references
        ``(q_ref, dq_ref, ddq_ref)`` at ``t``, each shape (N, n).
    observers
        Progress hooks (:class:`~ism_robot.simulate.Observer`), called every ``chunk`` samples.
    chunk
        Samples between observer calls and finiteness checks.

    Returns
    -------
    dict
        The series ``q``, ``dq``, ``ddq``, ``tau``, ``sigma``, ``Sigma``, ``h_hat``, ``h_true``
        (N, n), ``p_sw``, ``threshold`` (N,), ``mode_flag`` (N,, int8: 1 in Mode 1),
        ``controller_ns`` (N,, int64) and ``wall_s``; with both loops running (the strategy's
        ``both_loops``), also ``h_hat_dec`` and ``h_hat_cen`` (N, n).

    Raises
    ------
    SimulationError
        If the state stops being finite.
    """
    scenario = setup.scenario
    plant = setup.new_plant()
    n, N = setup.robot.nv, setup.n_steps
    q_ref, dq_ref, ddq_ref = references
    out = {name: np.empty((N, n)) for name in ("q", "dq", "ddq", "tau", "sigma", "Sigma", "h_hat", "h_true")}
    p_sw, threshold = np.empty(N), np.empty(N)
    mode_flag = np.empty(N, dtype=np.int8)
    controller_ns = np.empty(N, dtype=np.int64)

    prepare = getattr(ctrl, "prepare", None)
    if prepare is not None:  # a compiled strategy: refused (or compiled) before the first sample
        prepare(n)
    state = PlantState(q=np.array(scenario.initial.q, dtype=float), dq=np.array(scenario.initial.dq, dtype=float))
    cstate = ctrl.new_state()
    info = cstate.info
    with_ddq_ref = takes_ddq_ref(ctrl)  # a strategy written before ddq_ref is called without it
    both = bool(getattr(ctrl, "both_loops", False))
    if both:
        out.update({name: np.empty((N, n)) for name in BOTH_LOOPS_SERIES})
    for obs in observers:
        obs.on_start(ctrl.name, N)
    wall0 = time.perf_counter()
    clock = time.perf_counter_ns
    for k in range(N):
        q_meas, dq_meas = sensor.measure(state)
        if k == 0:
            ctrl.start(cstate, t[0], q_meas, dq_meas, q_ref[0], dq_ref[0])
        c0 = clock()
        try:
            if with_ddq_ref:
                tau = ctrl.compute(cstate, t[k], q_meas, dq_meas, q_ref[k], dq_ref[k], ddq_ref=ddq_ref[k])
            else:
                tau = ctrl.compute(cstate, t[k], q_meas, dq_meas, q_ref[k], dq_ref[k])
        except ComponentError:
            # A component given a state that had already left the finite numbers: the state's
            # failure comes first, as the compiled driver, which checks it every sample, says.
            if k and not (np.all(np.isfinite(state.q)) and np.all(np.isfinite(state.dq))):
                out.update(p_sw=p_sw, threshold=threshold, mode_flag=mode_flag, controller_ns=controller_ns)
                raise _not_finite(ctrl.name, out, references, state, k - 1, chunk, setup.dt) from None
            raise
        except (SimulationError, KeyboardInterrupt):
            raise
        except (Exception, SystemExit) as exc:  # a strategy's own Python compute (or exit): named in one line
            failure = ComponentError(f"strategy '{ctrl.name}': its compute failed at t = {t[k]:.6g} s (sample {k}): "
                                     f"{type(exc).__name__}: {shown(str(exc))}")
            failure.time_s = float(t[k])
            raise failure from exc
        if np.shape(tau) != (n,):
            failure = ComponentError(f"strategy '{ctrl.name}': its compute returned a torque of shape "
                                     f"{np.shape(tau)} at t = {t[k]:.6g} s (sample {k}); "
                                     f"the robot has {counted(n, 'joint')}")
            failure.time_s = float(t[k])
            raise failure
        controller_ns[k] = clock() - c0
        out["q"][k], out["dq"][k], out["tau"][k] = state.q, state.dq, tau
        ddq = plant.step(state, tau, t[k])
        out["ddq"][k] = ddq
        pieces.true_perturbation(np.ascontiguousarray(info.scale, dtype=float), ddq_ref[k], ddq,
                                 np.ascontiguousarray(info.v, dtype=float), out["h_true"][k])
        out["sigma"][k], out["Sigma"][k], out["h_hat"][k] = info.sigma, info.Sigma, info.h_hat
        p_sw[k], threshold[k] = info.p_sw, info.threshold
        if both:
            out["h_hat_dec"][k], out["h_hat_cen"][k] = info.h_hat_dec, info.h_hat_cen
        mode_flag[k] = 1 if info.mode == MODE_DEC else -1
        if (k + 1) % chunk == 0 or k + 1 == N:
            if not (np.all(np.isfinite(state.q)) and np.all(np.isfinite(state.dq))):
                out.update(p_sw=p_sw, threshold=threshold, mode_flag=mode_flag, controller_ns=controller_ns)
                raise _not_finite(ctrl.name, out, references, state, k, chunk, setup.dt)
            for obs in observers:
                obs.on_progress(k + 1)
    wall = time.perf_counter() - wall0
    for obs in observers:
        obs.on_end()
    out.update(p_sw=p_sw, threshold=threshold, mode_flag=mode_flag, controller_ns=controller_ns, wall_s=wall)
    return out


def _not_finite(name: str, out: dict, references, state, k: int, chunk: int, dt: float) -> SimulationError:
    """The error of a state found not finite after sample ``k``: the first sample of the chunk
    after whose hold interval it was, as the compiled driver reports it. The error carries, as
    ``partial_series``, the series of the samples before that one (the compiled engine's
    :func:`~ism_robot.engine.fast.run` keeps the same), so that the caller may keep them."""
    first = k - (k % chunk)
    logged = ~(np.isfinite(out["q"][first + 1:k + 1]) & np.isfinite(out["dq"][first + 1:k + 1]))
    rows = np.flatnonzero(logged.any(axis=1))
    if rows.size:  # the logged state at sample s + 1 is the state after the interval of sample s
        sample, bad = first + int(rows[0]), logged[rows[0]]
    else:
        sample, bad = k, ~(np.isfinite(state.q) & np.isfinite(state.dq))
    exc = state_not_finite(f"strategy '{name}': ", sample, int(np.flatnonzero(bad)[0]), dt, out["tau"][sample])
    kept = {key: value[:sample] for key, value in out.items()}
    kept.update(zip(("q_ref", "dq_ref", "ddq_ref"), (x[:sample] for x in references)))
    exc.partial_series = {**kept, "tool": None, "wall_s": float("nan")}
    return exc
