"""The compiled sampled-data loop, for one scenario or B scenarios: the pieces composed.

At each sample t_k = k T (as :mod:`ism_robot.simulate` describes): measure, run the switching
block's entry (a pending switch restarts the incoming loop), the active mode's ISM loop and its
torque, the switching index and rule, the actuator and its anti-windup, and, with both loops
running (``P_BOTH_LOOPS``, the paper's Fig. 1), the inactive loop fed the applied torque; then
the plant over the hold interval with the torque held, the check that the state is finite, the
true perturbation, and, for a metrics-only run, the sample folded into the scenario's streaming
metrics. Every
formula is a call into :mod:`.pieces` (or :mod:`.dynamics`, :mod:`.accumulate`); the nominal
law, reaching law, filter and index of each mode, the rule and the actuator are components
called through the ``components`` address table, and a failed call (or a state that
is not finite) stops its scenario at that sample, recorded in its ``FAIL`` row. This module
only sequences them.

:func:`run_chunk_single` advances every scenario of a batch (or a block of one) over a chunk of
samples, each scenario from the start of the chunk to its end; it releases the GIL, so a batch
runs on several threads, each taking blocks of scenarios in turn (:mod:`ism_robot.engine.drive`):
there is no barrier per sample, so a loaded machine costs the batch its fair share of the cores,
not a collapse. The array layouts are those of :mod:`.layout`.
"""

from __future__ import annotations

import numba
import numpy as np
from numba import types

from . import accumulate, aot
from .dynamics import MODEL
from .layout import (
    ACTUATOR_SLOTS, ACTUATOR_STATES, C_ACTUATOR, C_FILTER, C_INDEX, C_LAW, C_NOMINAL, C_RULE, FILTER_SLOTS,
    FILTER_STATES, F_COMPONENT, F_SAMPLE, INDEX_ROWS, ISM_H_HAT, ISM_SIGMA, ISM_SIGMA_INTEGRAL, ISM_V,
    I_SETTLE, I_STARTS, J_BAND, J_FS, J_FS_HAT, J_FV, J_FV_HAT, J_GEAR, J_INDEX, J_K, J_LAW_A, J_LAW_B, J_LIMIT,
    J_TORQUE_PER_V, L_MODE, L_P_SW, L_THRESHOLD, NISM, NOMINAL_SLOTS, NOMINAL_STATES, O_DDQ, O_DQ, O_E, O_H_HAT,
    O_H_HAT_CEN, O_H_HAT_DEC, O_H_TRUE, O_Q, O_SIGMA, O_SIGMA_INTEGRAL, O_TAU, P_ACTUATOR, P_ANTI_WINDUP,
    P_BOTH_LOOPS, P_DT, P_EVERY, P_FILTER, P_FIXED_MODE, P_GRAVITY_FEEDFORWARD, P_INDEX_GRAVITY, P_INITIAL_MODE,
    P_M, P_NOMINAL, P_PAYLOAD_FROM, P_RULE, P_SMOOTHING, P_SUBSTEPS, P_VS, RULE_SLOTS, S_INDEX, S_LAST_SWITCH,
    S_MODE, S_PENDING, S_STARTED, S_THRESHOLD, S_TO_INDEX, W_APPLIED_V, W_COMMANDED, W_DDQ, W_DDQ_SUBSTEP, W_DQM,
    W_E1, W_E2, W_FRIC, W_GRAV, W_ISM, W_MINUS_V, W_NET, W_ONES, W_OTHER_ISM, W_OTHER_TAU, W_QM, W_TAU, W_ZERO,
    X_ACTUATOR, X_DQ, X_FILTER, X_NOMINAL, X_PHI, X_Q, X_W,
)
from .pieces import (
    ADDRESSES, CompiledOnFirstCall, actuate, add_gravity, anti_windup, borrow, centralized_applied_v,
    centralized_torque, controller_gravity, decentralized_applied_v, decentralized_torque, finite_state,
    forward_dynamics, friction, hold_interval, ism_start, ism_step, mode_errors, smoothed_index, switching_index,
    switching_rule, true_perturbation,
)

_F1, _F2, _F3, _F4 = (types.Array(types.float64, d, "C") for d in (1, 2, 3, 4))
_I1, _I2 = (types.Array(types.int64, d, "C") for d in (1, 2))
ACCUMULATORS = types.Tuple((_F3, _I2, _F2))
"""numba type of the streaming metrics (sums, counts, switches) of :func:`accumulate.new_state`."""


@numba.njit(cache=True, inline="always")
def control(k, p, pj, s, x, q_ref, dq_ref, wk, ctrl, components, fail):
    """The controller at sample ``k`` for one scenario: the measurement is in ``wk[W_QM]``,
    ``wk[W_DQM]``; writes the held torque ``wk[W_TAU]`` and the loop's outputs ``wk[W_ISM:]``;
    returns ``(mode, p_sw, threshold)``. A component that fails is recorded in ``fail``
    (:data:`~.layout.NFAIL`, its sample included) and the controller stops there.

    With ``p[P_BOTH_LOOPS]`` (the switched scheme's ``switching.estimators = "both"``) both loops
    start at t0 and are never restarted, the inactive one runs after the actuator
    (:func:`inactive_loop`, its outputs in ``wk[W_OTHER_ISM]``), and the index still reads the
    active loop's estimate, eq. (14); without it nothing of the inactive loop is computed."""
    t = k * p[P_DT]
    qm, dqm = wk[W_QM], wk[W_DQM]
    fixed = int(p[P_FIXED_MODE])
    both = p[P_BOTH_LOOPS] != 0.0
    # The switching block's entry: a pending switch (or t0) makes a mode active and restarts it.
    if fixed == 0:
        first = s[S_STARTED] == 0.0
        if first:
            s[S_MODE] = p[P_INITIAL_MODE]
            s[S_STARTED] = 1.0
            s[S_PENDING] = 1.0
        restart = s[S_PENDING] != 0.0
        if restart:
            if not first:
                s[S_MODE] = 2.0 if s[S_MODE] == 1.0 else 1.0
            s[S_LAST_SWITCH] = t
            s[S_INDEX] = np.nan
            s[S_TO_INDEX] = 0.0
            s[S_PENDING] = 0.0
        mode = int(s[S_MODE])
        # With both loops running they start at t0 and are never restarted: the incoming loop has
        # run all along, fed the applied control (Fig. 1).
        if both:
            restart = first
    else:
        mode = fixed
        restart = k == 0
    r = mode - 1
    ism = wk[W_ISM:]
    if not loop_step(mode, restart, p, pj, x, qm, dqm, q_ref, dq_ref, wk, ism, components, fail):
        fail[F_SAMPLE] = k
        return mode, np.nan, np.nan
    phi = x[X_PHI + r]
    tau = wk[W_TAU]
    mode_torque(mode, p, pj, qm, dqm, ism[ISM_V], wk, ctrl, tau)
    p_sw, threshold = np.nan, np.nan
    if fixed == 0:
        if s[S_TO_INDEX] == 0.0:
            s[S_TO_INDEX] = p[P_EVERY]
            gravity = controller_gravity(ctrl, qm, wk[W_ZERO], wk[W_GRAV]) if p[P_INDEX_GRAVITY + r] != 0.0 \
                else wk[W_ZERO]
            ok, raw = switching_index(components[C_INDEX + r], C_INDEX + r, ism[ISM_H_HAT], gravity,
                                      pj[J_INDEX + r * INDEX_ROWS:J_INDEX + (r + 1) * INDEX_ROWS], fail)
            if not ok:
                fail[F_SAMPLE] = k
                return mode, np.nan, np.nan
            s[S_INDEX] = smoothed_index(s[S_INDEX], raw, p[P_SMOOTHING])
            ok, switch, s[S_THRESHOLD] = switching_rule(components[C_RULE], mode, s[S_INDEX], t - s[S_LAST_SWITCH],
                                                        p[P_RULE:P_RULE + RULE_SLOTS], fail)
            if not ok:
                fail[F_SAMPLE] = k
                return mode, np.nan, np.nan
            if switch:
                s[S_PENDING] = 1.0
        s[S_TO_INDEX] -= 1.0
        p_sw = s[S_INDEX]
        threshold = s[S_THRESHOLD]
    # The actuator; where it changes the torque, the loop's integral is fed the applied control.
    ok, changed = actuate(components[C_ACTUATOR], pj[J_LIMIT], p[P_ACTUATOR:P_ACTUATOR + ACTUATOR_SLOTS],
                          x[X_ACTUATOR:X_ACTUATOR + ACTUATOR_STATES], p[P_DT], tau, wk[W_COMMANDED], fail)
    if not ok:
        fail[F_SAMPLE] = k
        return mode, np.nan, np.nan
    if changed and p[P_ANTI_WINDUP] != 0.0:
        applied_v = wk[W_APPLIED_V]
        applied_control(mode, pj, qm, dqm, wk[W_COMMANDED], tau, ism[ISM_V], wk, ctrl, applied_v)
        anti_windup(ism[ISM_V], applied_v, p[P_DT], phi, ism[ISM_V])
    if both and not inactive_loop(3 - mode, restart, p, pj, x, qm, dqm, q_ref, dq_ref, wk, ctrl, components, fail):
        fail[F_SAMPLE] = k
        return mode, np.nan, np.nan
    return mode, p_sw, threshold


@numba.njit(cache=True, inline="always")
def loop_step(mode, restart, p, pj, x, qm, dqm, q_ref, dq_ref, wk, out, components, fail):
    """Mode ``mode``'s ISM loop at the sample (:func:`~.pieces.ism_step` on its error coordinates,
    state and components; started first if ``restart``), its rows into ``out`` (:data:`~.layout.ISM_AXIS`).
    Returns False if a component failed (recorded in ``fail``; the caller adds the sample)."""
    r = mode - 1
    scale = pj[J_GEAR] if mode == 1 else wk[W_ONES]
    e1, e2 = wk[W_E1], wk[W_E2]
    mode_errors(scale, qm, dqm, q_ref, dq_ref, e1, e2)
    phi, w = x[X_PHI + r], x[X_W + r]
    filter_state = x[X_FILTER + r * FILTER_STATES:X_FILTER + (r + 1) * FILTER_STATES]
    nominal_state = x[X_NOMINAL + r * NOMINAL_STATES:X_NOMINAL + (r + 1) * NOMINAL_STATES]
    if restart:
        ism_start(p[P_M + r], e1, e2, phi, filter_state, nominal_state, w)
    return ism_step(components[C_NOMINAL + r], p[P_NOMINAL + r * NOMINAL_SLOTS:P_NOMINAL + (r + 1) * NOMINAL_SLOTS],
                    nominal_state, C_NOMINAL + r, p[P_M + r], p[P_DT], pj[J_K + r], pj[J_LAW_A + r],
                    pj[J_LAW_B + r], components[C_LAW + r], C_LAW + r, components[C_FILTER + r],
                    p[P_FILTER + r * FILTER_SLOTS:P_FILTER + (r + 1) * FILTER_SLOTS], C_FILTER + r, e1, e2, phi,
                    filter_state, w, out, fail)


loop_step_apart = numba.njit(cache=True)(loop_step.py_func)
"""The same compiled once apart, for the inactive loop: its inlined copy made the driver's
compile on first use 1.4x as long (63.5 s against 43.9 s here) for a path that only
``switching.estimators = "both"`` takes. (The active loop's copy stays inlined: apart it cost
the batched engine about 15 %.)"""


@numba.njit(cache=True, inline="always")
def inactive_loop(mode, start, p, pj, x, qm, dqm, q_ref, dq_ref, wk, ctrl, components, fail):
    """With both loops running (``P_BOTH_LOOPS``): the inactive Mode ``mode``'s loop at the sample,
    its rows into ``wk[W_OTHER_ISM]``, its integral fed the control that the applied torque
    ``wk[W_TAU]`` realises in its own coordinates, as the anti-windup feeds the active one
    (Mode 1: :func:`~.pieces.decentralized_applied_v` against the loop's own torque; Mode 2:
    :func:`~.pieces.centralized_applied_v`, one articulated-body call), so that its Sigma-dot =
    u_ISM + h holds and its estimate h_hat tracks its h although its torque is not applied.
    Returns False if a component failed (recorded in ``fail``)."""
    other = wk[W_OTHER_ISM:W_OTHER_ISM + NISM]
    if not loop_step_apart(mode, start, p, pj, x, qm, dqm, q_ref, dq_ref, wk, other, components, fail):
        return False
    applied_v = wk[W_APPLIED_V]
    if mode == 1:
        mode_torque(1, p, pj, qm, dqm, other[ISM_V], wk, ctrl, wk[W_OTHER_TAU])
    else:  # the friction model that the centralized torque would have left, without its RNEA
        friction(pj[J_FV_HAT], pj[J_FS_HAT], p[P_VS], dqm, wk[W_FRIC])
    applied_control(mode, pj, qm, dqm, wk[W_OTHER_TAU], wk[W_TAU], other[ISM_V], wk, ctrl, applied_v)
    anti_windup(other[ISM_V], applied_v, p[P_DT], x[X_PHI + mode - 1], other[ISM_V])
    return True


@numba.njit(cache=True, inline="always")
def mode_torque(mode, p, pj, qm, dqm, v, wk, ctrl, tau):
    """Mode ``mode``'s torque for its control ``v``, into ``tau``: Mode 1 -B-bar Kr^-1 v (plus the
    controller model's g_hat(q) with ``P_GRAVITY_FEEDFORWARD``), Mode 2 the inverse dynamics of
    the controller's model with its friction model (left in ``wk[W_FRIC]``)."""
    if mode == 1:
        decentralized_torque(pj[J_TORQUE_PER_V], v, tau)
        if p[P_GRAVITY_FEEDFORWARD] != 0.0:
            add_gravity(ctrl, qm, wk[W_ZERO], wk[W_GRAV], tau)
    else:
        centralized_torque(ctrl, qm, dqm, v, pj[J_FV_HAT], pj[J_FS_HAT], p[P_VS], wk[W_MINUS_V], wk[W_FRIC], tau)


@numba.njit(cache=True, inline="always")
def applied_control(mode, pj, qm, dqm, own, applied, v, wk, ctrl, out):
    """The control that the ``applied`` torque realises in Mode ``mode``'s coordinates, into
    ``out``: Mode 1 from the difference to its ``own`` torque for ``v``, Mode 2 by one
    articulated-body call of the controller's model (its friction model at dqm in ``wk[W_FRIC]``)."""
    if mode == 1:
        decentralized_applied_v(pj[J_TORQUE_PER_V], own, applied, v, out)
    else:
        centralized_applied_v(ctrl, qm, dqm, applied, wk[W_FRIC], wk[W_NET], out)


@numba.njit(cache=True, inline="always")
def plant_interval(t, p, pj, x, wk, plant, plant_before):
    """The plant over the hold interval from ``t`` with ``wk[W_TAU]`` held
    (:func:`~.pieces.hold_interval` with the articulated-body algorithm on the plant's chain:
    ``plant_before`` until the payload is picked up at ``p[P_PAYLOAD_FROM]``); ``wk[W_DDQ]`` is
    the acceleration at the sample."""
    model = plant_before if t < p[P_PAYLOAD_FROM] else plant
    hold_interval(forward_dynamics, model, x[X_Q], x[X_DQ], wk[W_TAU], pj[J_FV], pj[J_FS], p[P_VS],
                  int(p[P_SUBSTEPS]), p[P_DT], wk[W_NET], wk[W_FRIC], wk[W_DDQ], wk[W_DDQ_SUBSTEP])


@numba.njit(cache=True, inline="always")
def sample(k, c, slot, p, pj, ip, s, x, noise, q_ref, dq_ref, ddq_ref, wk, log, logs, fold_metrics, sums, counts,
           switches, plant, plant_before, ctrl, components, fail):
    """One sample of one scenario (``c`` its index in the chunk, outputs in ``log[:, slot]``);
    returns False if a component failed (recorded in ``fail``), before the plant moves."""
    n = x.shape[1]
    for j in range(n):
        wk[W_QM, j] = x[X_Q, j] + noise[c, 0, j]
        wk[W_DQM, j] = x[X_DQ, j] + noise[c, 1, j]
        log[O_Q, slot, j] = x[X_Q, j]
        log[O_DQ, slot, j] = x[X_DQ, j]
        log[O_E, slot, j] = q_ref[j] - x[X_Q, j]
    mode, p_sw, threshold = control(k, p, pj, s, x, q_ref, dq_ref, wk, ctrl, components, fail)
    if fail[F_COMPONENT] != 0.0:
        return False
    ism = wk[W_ISM:]
    plant_interval(k * p[P_DT], p, pj, x, wk, plant, plant_before)
    if not finite_state(x[X_Q], x[X_DQ], wk[W_TAU], fail):
        fail[F_SAMPLE] = k
        return False
    scale = pj[J_GEAR] if mode == 1 else wk[W_ONES]
    true_perturbation(scale, ddq_ref, wk[W_DDQ], ism[ISM_V], log[O_H_TRUE, slot])
    for j in range(n):
        log[O_DDQ, slot, j] = wk[W_DDQ, j]
        log[O_TAU, slot, j] = wk[W_TAU, j]
        log[O_SIGMA, slot, j] = ism[ISM_SIGMA, j]
        log[O_SIGMA_INTEGRAL, slot, j] = ism[ISM_SIGMA_INTEGRAL, j]
        log[O_H_HAT, slot, j] = ism[ISM_H_HAT, j]
    if p[P_BOTH_LOOPS] != 0.0:
        other = wk[W_OTHER_ISM:W_OTHER_ISM + NISM]
        dec, cen = (ism, other) if mode == 1 else (other, ism)
        for j in range(n):
            log[O_H_HAT_DEC, slot, j] = dec[ISM_H_HAT, j]
            log[O_H_HAT_CEN, slot, j] = cen[ISM_H_HAT, j]
    logs[L_P_SW, slot] = p_sw
    logs[L_THRESHOLD, slot] = threshold
    logs[L_MODE, slot] = mode
    if fold_metrics:
        accumulate.fold(k, p[P_DT], ip[I_STARTS:I_STARTS + 2], components[C_FILTER:C_FILTER + 2],
                        p[P_FILTER:P_FILTER + 2 * FILTER_SLOTS], ip[I_SETTLE:I_SETTLE + 2], pj[J_LIMIT:J_BAND + 2],
                        mode, log[O_E, slot], log[O_TAU, slot], log[O_H_TRUE, slot], log[O_H_HAT, slot],
                        log[O_SIGMA_INTEGRAL, slot], sums, counts, switches, fail)
        if fail[F_COMPONENT] != 0.0:
            return False
    return True


@numba.njit(cache=True, inline="always")
def borrow_model(model):
    """A :data:`~.dynamics.MODEL` with its parameters :func:`~.pieces.borrow`-ed."""
    return model[0], model[1], borrow(model[2])


DRIVER_SIGNATURE = types.void(types.int64, types.int64, types.boolean, types.boolean, _F2, _F3, _I2, _F2, _F3, _F4,
                              _F4, _I1, _F3, _F4, _F3, ACCUMULATORS, MODEL, MODEL, MODEL, ADDRESSES, _F2)


def _run_chunk(k0, count, full, fold_metrics, P, PJ, IP, S, X, NOISE, REF, RIDX, WK, LOG, LOGS, accumulators, plant,
               plant_before, ctrl, components, FAIL):
    """Advance B scenarios over samples ``k0 .. k0 + count - 1``; state arrays are updated.
    A scenario whose component fails stops at that sample (``FAIL``); the others go on.

    Parameters
    ----------
    k0, count
        The chunk's first global sample and its length.
    full
        Keep every sample's outputs: ``LOG`` and ``LOGS`` span the horizon and sample k goes to
        slot k; otherwise they hold one slot, the last sample's.
    fold_metrics
        Fold each sample into the streaming metrics ``accumulators``.
    P, PJ, IP, S, X, WK
        Parameters, switching and loop state, work vectors (:mod:`.layout`), batch first.
    NOISE
        (B, count, 2, n) measurement noise of q and dq.
    REF, RIDX
        (3, count, U, n) the distinct references' q, dq, ddq; (B,) each scenario's reference.
    LOG, LOGS
        (B, NLOG, slots, n), (B, NLOGS, slots) outputs: each series contiguous, so that a full
        run's series are views of them (no copy).
    accumulators
        (sums, counts, switches) of :func:`accumulate.new_state`.
    plant, plant_before, ctrl
        The plant's model, the same before its payload is picked up (the same as ``plant``
        without a payload step), and the controller's, as :data:`~.dynamics.MODEL`.
    components
        The compiled components' addresses by their codes (:data:`~.layout.COMPONENTS`): each
        mode's reaching law, filter and index, and the switching rule.
    FAIL
        (B, NFAIL) each scenario's first component failure (:data:`~.layout.NFAIL`); a failed
        scenario is not advanced.
    """
    # Borrowed (the caller holds the arrays): the rows the pieces take cost no reference counts.
    P, PJ, IP, S, X, NOISE, REF, RIDX, WK = (borrow(P), borrow(PJ), borrow(IP), borrow(S), borrow(X), borrow(NOISE),
                                            borrow(REF), borrow(RIDX), borrow(WK))
    LOG, LOGS, FAIL = borrow(LOG), borrow(LOGS), borrow(FAIL)
    plant, plant_before, ctrl = borrow_model(plant), borrow_model(plant_before), borrow_model(ctrl)
    sums, counts, switches = borrow(accumulators[0]), borrow(accumulators[1]), borrow(accumulators[2])
    for b in range(P.shape[0]):
        rb = RIDX[b]
        for c in range(count):
            if FAIL[b, F_COMPONENT] != 0.0:
                break
            sample(k0 + c, c, k0 + c if full else 0, P[b], PJ[b], IP[b], S[b], X[b], NOISE[b], REF[0, c, rb], REF[1, c, rb],
                   REF[2, c, rb], WK[b], LOG[b], LOGS[b], fold_metrics, sums[b], counts[b], switches[b], plant,
                   plant_before, ctrl, components, FAIL[b])


run_chunk_single = aot.load("run_chunk_single") or CompiledOnFirstCall(_run_chunk, DRIVER_SIGNATURE, nogil=True)
"""The driver (see ``_run_chunk``): compiled with the package (:mod:`.aot`) where that build fits
this installation, else on its first call, the components as addresses of their compiled code,
so one compiled driver serves every one. It releases the GIL: a run draws its next chunk's
inputs meanwhile, and a batch runs its blocks of scenarios on several threads
(:mod:`ism_robot.engine.drive`). Not numba's parallel loop: its passes were half of a first
compile (26 -> 13 s here), and they could not be compiled with the package, so a first
campaign compiled for minutes."""
AHEAD_OF_TIME = not isinstance(run_chunk_single, CompiledOnFirstCall)
"""Whether :data:`run_chunk_single` was compiled with the package."""
NOT_AHEAD_OF_TIME_BECAUSE = aot.why_not("run_chunk_single")
"""Why not, if it was not (:func:`.aot.why_not` when this module was imported)."""


CONTROL_SIGNATURE = types.Tuple((types.int64, types.float64, types.float64))(
    types.int64, _F1, _F2, _F1, _F2, _F1, _F1, _F2, MODEL, ADDRESSES, _F1)


def _control_sample(k, p, pj, s, x, q_ref, dq_ref, wk, ctrl, components, fail):
    return control(k, borrow(p), borrow(pj), borrow(s), borrow(x), borrow(q_ref), borrow(dq_ref), borrow(wk),
                   borrow_model(ctrl), borrow(components), borrow(fail))


control_sample = aot.load("control_sample") or CompiledOnFirstCall(_control_sample, CONTROL_SIGNATURE)
""":func:`control` for one scenario, callable from Python (the strategy objects' ``compute``,
which the reference engine steps) with any component, compiled with the package (else once, on
first use: 13 s here, which a first reference-engine run would wait)."""
