"""The batched engine: B scenarios of one robot stepped in lockstep.

Per sample, the controllers of all B scenarios run in one parallel numba call (their formulas
are those of :mod:`ism_robot.control`, scenario by scenario; the centralized loop's inverse
dynamics is the controller model's RNEA compiled into it, or Pinocchio's ``rneaInParallel`` with
``inverse_dynamics="pinocchio"``), and the plant's dynamics run in Pinocchio's ``abaInParallel``
on a ``pinocchio.ModelPool``. The same call integrates the previous sample and folds it into each
scenario's metrics, so a metrics-only run (the default) keeps two samples of output and needs
memory independent of the horizon; ``full=True`` also returns every run's time series. The
scenarios may differ in anything but the models (robot, payload, mass scale), the sample time,
the horizon and the strategy: seeds, noise, gains, filter constants, thresholds, dwell, friction
mismatch, initial state and reference.
"""

from __future__ import annotations

import os
import time
from concurrent.futures import ThreadPoolExecutor

import numba
import numpy as np
import pinocchio as pin

from ..errors import InputError
from ..checks import run_bounds
from ..metrics import settle_samples
from . import accumulate
from ..reference import ProfileBatch
from .chain import compile_model, rnea
from .fast import FastPathUnavailable, plan
from .kernel import (KIND_DEC, KIND_SW, P_AMIN, P_DWELL, P_EVERY, P_INDEX, P_INITIAL, P_SMOOTH, P_TMAX,
                     S_COUNT, S_INDEX, S_LAST, S_MODE, S_PENDING, S_STARTED, tanh)

# Scalar parameters per scenario: columns of ``P`` (B, NP).
KP1, KP2, KD1, KD2, M1, M2, A1, A2, VS = range(9)
SW0 = 9  # the 7 switching parameters follow
NP = SW0 + 7
# Per-joint parameters per scenario: rows of ``PJ`` (B, NPJ, n).
# J_LIMIT .. J_BAND2 are the metrics' ``bounds`` (accumulate.B_LIMIT ..), in that order.
J_K1, J_K2, J_KR, J_TPV, J_FVH, J_FSH, J_G2H, J_LIMIT, J_BAND1, J_BAND2, J_FV, J_FS = range(12)
NPJ = 12
# Vector outputs per sample: rows of ``OUT`` (slots, B, NOUT, n); O_E is the tracking error.
O_Q, O_DQ, O_DDQ, O_TAU, O_SIGMA, O_SIG, O_HHAT, O_HTRUE, O_E = range(9)
NOUT = 9
# State and per-sample work vectors: rows of ``WK`` (NWK, B, n); ``WK[i].T`` is what Pinocchio
# takes. W_Q, W_DQ are the plant's state; W_ZERO stays zero.
(W_Q, W_DQ, W_QM, W_DQM, W_V, W_TAU, W_MINUS_V, W_TAU_ID, W_NET, W_DDQ, W_FHAT, W_FTRUE, W_GRAV,
 W_ZERO) = range(14)
NWK = 14


@numba.njit(cache=True, inline="always")
def _advance(b, k, dt, ddqr, STARTS, P, PJ, SETTLE, WK, MODE, OUT, FLAG, slot, sums, counts, switches):
    """Scenario ``b`` after the plant's ABA of sample ``k`` (outputs in ``OUT[slot]``): the true
    perturbation, semi-implicit Euler over the hold interval, and the sample folded into the
    scenario's metrics."""
    n = WK.shape[2]
    mode = MODE[b]
    for j in range(n):
        ddq = WK[W_DDQ, b, j]
        OUT[slot, b, O_DDQ, j] = ddq
        scale = PJ[b, J_KR, j] if mode == 1 else 1.0
        OUT[slot, b, O_HTRUE, j] = scale * (ddqr[j] - ddq) - WK[W_V, b, j]
        WK[W_DQ, b, j] = WK[W_DQ, b, j] + dt * ddq
        WK[W_Q, b, j] = WK[W_Q, b, j] + dt * WK[W_DQ, b, j]
    FLAG[slot, b] = 1 if mode == 1 else -1
    o = OUT[slot, b]
    accumulate.fold(k, dt, STARTS[b], P[b, A1:A2 + 1], SETTLE[b], PJ[b, J_LIMIT:J_BAND2 + 1], mode, o[O_E], o[O_TAU], o[O_HTRUE],
                    o[O_HHAT], o[O_SIG], sums[b], counts[b], switches[b])


@numba.njit(cache=True, inline="always")
def _finish_torque(b, PJ, WK, OUT, slot):
    """Saturate scenario ``b``'s torque and subtract the plant's true friction: the torque ABA takes."""
    n = WK.shape[2]
    for j in range(n):
        tau, lim = WK[W_TAU, b, j], PJ[b, J_LIMIT, j]
        if tau > lim:
            tau = lim
        elif tau < -lim:
            tau = -lim
        WK[W_TAU, b, j] = tau
        WK[W_NET, b, j] = tau - WK[W_FTRUE, b, j]
        OUT[slot, b, O_TAU, j] = tau


@numba.njit(cache=True, parallel=True)
def _control(kind, own_rnea, k, c, slot, prev, dt, STARTS, NOISE, REF, RIDX, P, PJ, SETTLE, ISM, SW, WK, MODE, OUT, PSW,
             FLAG, E, W, sums, counts, switches, c_parent, c_rot, c_trans, c_axis, c_mass, c_com, c_inertia, c_arm,
             c_grav):
    """Sample ``k`` (``c`` in the chunk, outputs in ``OUT[slot]``) for every scenario: the
    previous sample's integration and metrics (``c`` > 0, its outputs in ``OUT[prev]``),
    measurement, switching and ISM, both friction terms, and the torques: Mode 1's, and Mode 2's
    too if ``own_rnea`` (the controller model's RNEA compiled here). Returns how many scenarios
    wait for Pinocchio's RNEA (Mode 2 without ``own_rnea``). No allocation: ``E``, ``W`` are
    per-scenario scratch of the compiled RNEA."""
    B, n = WK.shape[1], WK.shape[2]
    t = k * dt
    for b in numba.prange(B):
        rb = RIDX[b]
        if c > 0:
            _advance(b, k - 1, dt, REF[2, c - 1, rb], STARTS, P, PJ, SETTLE, WK, MODE, OUT, FLAG, prev, sums, counts,
                     switches)
        vs = P[b, VS]
        for j in range(n):
            q, dq = WK[W_Q, b, j], WK[W_DQ, b, j]
            WK[W_QM, b, j] = q + NOISE[b, c, 0, j]
            WK[W_DQM, b, j] = dq + NOISE[b, c, 1, j]
            WK[W_FTRUE, b, j] = PJ[b, J_FV, j] * dq + PJ[b, J_FS, j] * tanh(dq / vs)
            OUT[slot, b, O_Q, j] = q
            OUT[slot, b, O_DQ, j] = dq
            OUT[slot, b, O_E, j] = REF[0, c, rb, j] - q
        if kind == KIND_SW:
            first = SW[b, S_STARTED] == 0.0
            if first:
                SW[b, S_MODE] = P[b, SW0 + P_INITIAL]
                SW[b, S_STARTED] = 1.0
                SW[b, S_PENDING] = 1.0
            if SW[b, S_PENDING] != 0.0:
                if not first:
                    SW[b, S_MODE] = 2.0 if SW[b, S_MODE] == 1.0 else 1.0
                SW[b, S_LAST] = t
                SW[b, S_INDEX] = np.nan
                SW[b, S_COUNT] = 0.0
                SW[b, S_PENDING] = 0.0
                restart = True
            else:
                restart = False
            mode = int(SW[b, S_MODE])
        else:
            mode = 1 if kind == KIND_DEC else 2
            restart = k == 0
        MODE[b] = mode
        r = mode - 1
        kp, kd, mm, alpha = P[b, KP1 + r], P[b, KD1 + r], P[b, M1 + r], P[b, A1 + r]
        for j in range(n):
            e1 = REF[0, c, rb, j] - WK[W_QM, b, j]
            e2 = REF[1, c, rb, j] - WK[W_DQM, b, j]
            if mode == 1:
                e1 *= PJ[b, J_KR, j]
                e2 *= PJ[b, J_KR, j]
            if restart:
                ISM[0, b, r, j] = -(mm * e1 + e2)
                ISM[1, b, r, j] = 0.0
            u = -kp * e1 - kd * e2
            sigma = mm * e1 + e2
            Sig = sigma + ISM[0, b, r, j]
            u_ism = -PJ[b, J_K1 + r, j] * np.sign(Sig)
            OUT[slot, b, O_HHAT, j] = -ISM[1, b, r, j]
            ISM[0, b, r, j] += dt * (-(mm * e2 + u))
            ISM[1, b, r, j] = ISM[1, b, r, j] + alpha * (u_ism - ISM[1, b, r, j])
            v = u + u_ism
            WK[W_V, b, j] = v
            WK[W_MINUS_V, b, j] = -v
            OUT[slot, b, O_SIGMA, j] = sigma
            OUT[slot, b, O_SIG, j] = Sig
            if mode == 1:
                WK[W_TAU, b, j] = PJ[b, J_TPV, j] * v
            else:
                dqm = WK[W_DQM, b, j]
                WK[W_FHAT, b, j] = PJ[b, J_FVH, j] * dqm + PJ[b, J_FSH, j] * tanh(dqm / vs)
        if mode == 2 and own_rnea:
            rnea(c_parent, c_rot, c_trans, c_axis, c_mass, c_com, c_inertia, c_arm, c_grav,
                 WK[W_QM, b], WK[W_DQM, b], WK[W_MINUS_V, b], True, WK[W_TAU_ID, b], E[b], W[b])
            for j in range(n):
                WK[W_TAU, b, j] = WK[W_TAU_ID, b, j] + WK[W_FHAT, b, j]
        if mode == 1 or own_rnea:
            _finish_torque(b, PJ, WK, OUT, slot)
        if kind == KIND_SW and SW[b, S_COUNT] == 0.0:
            # The switching index, on the estimate of this sample.
            SW[b, S_COUNT] = P[b, SW0 + P_EVERY]
            acc = 0.0
            if mode == 1 and P[b, SW0 + P_INDEX] == 1.0:
                rnea(c_parent, c_rot, c_trans, c_axis, c_mass, c_com, c_inertia, c_arm, c_grav,
                     WK[W_QM, b], WK[W_ZERO, b], WK[W_ZERO, b], True, WK[W_GRAV, b], E[b], W[b])
                for j in range(n):
                    d = OUT[slot, b, O_HHAT, j] - PJ[b, J_G2H, j] * WK[W_GRAV, b, j]
                    acc += d * d
            else:
                for j in range(n):
                    acc += OUT[slot, b, O_HHAT, j] * OUT[slot, b, O_HHAT, j]
            raw = np.sqrt(acc / n)
            if np.isnan(SW[b, S_INDEX]):
                SW[b, S_INDEX] = raw
            else:
                SW[b, S_INDEX] += P[b, SW0 + P_SMOOTH] * (raw - SW[b, S_INDEX])
            dwelt = t - SW[b, S_LAST] >= P[b, SW0 + P_DWELL] - 1e-12
            crosses = SW[b, S_INDEX] > P[b, SW0 + P_TMAX] if mode == 1 else SW[b, S_INDEX] < P[b, SW0 + P_AMIN]
            if dwelt and crosses:
                SW[b, S_PENDING] = 1.0
        if kind == KIND_SW:
            SW[b, S_COUNT] -= 1.0
            PSW[slot, b, 0] = SW[b, S_INDEX]
            PSW[slot, b, 1] = P[b, SW0 + P_TMAX] if mode == 1 else P[b, SW0 + P_AMIN]
        else:
            PSW[slot, b, 0] = np.nan
            PSW[slot, b, 1] = np.nan
    waiting = 0  # counted after the parallel loop: a prange reduction costs more
    if not own_rnea:
        for b in range(B):
            if MODE[b] == 2:
                waiting += 1
    return waiting


@numba.njit(cache=True)
def _torque(PJ, WK, MODE, OUT, slot):
    """Mode 2's torques: RNEA's inverse dynamics plus the nominal friction, then saturation."""
    B, n = MODE.shape[0], WK.shape[2]
    for b in range(B):
        if MODE[b] == 2:
            for j in range(n):
                WK[W_TAU, b, j] = WK[W_TAU_ID, b, j] + WK[W_FHAT, b, j]
            _finish_torque(b, PJ, WK, OUT, slot)


@numba.njit(cache=True, parallel=True)
def _integrate(k, c, slot, dt, STARTS, REF, RIDX, P, PJ, SETTLE, WK, MODE, OUT, FLAG, sums, counts, switches):
    """The last sample of a chunk: what the next :func:`_control` would do first."""
    for b in numba.prange(WK.shape[1]):
        _advance(b, k, dt, REF[2, c, RIDX[b]], STARTS, P, PJ, SETTLE, WK, MODE, OUT, FLAG, slot, sums, counts, switches)


def _inverse_dynamics_in_mode2(threads, pool, in_mode2, MODE, WK, views):
    """rneaInParallel for the scenarios in Mode 2 only: only the active loop is computed."""
    if in_mode2 == MODE.size:
        pin.rneaInParallel(threads, pool, *views)
    else:
        rows = np.flatnonzero(MODE == 2)
        out = np.empty((rows.size, WK.shape[2]))
        pin.rneaInParallel(threads, pool, WK[W_QM, rows].T, WK[W_DQM, rows].T, WK[W_MINUS_V, rows].T, out.T)
        WK[W_TAU_ID, rows] = out


def _fill_noise(executor, threads, sensors, count, out):
    """Each scenario's next ``count`` noise samples into ``out[b, :count]``, the scenarios split
    across ``threads`` threads (numpy draws the variates without the GIL)."""
    parts = np.array_split(np.arange(len(sensors)), threads)

    def fill(part):
        for b in part:
            sensors[b].noise(count, out=out[b, :count])

    list(executor.map(fill, [p for p in parts if p.size]))


def _model_key(setup):
    s = setup.scenario
    return (str(setup.robot.urdf_path), str(setup.robot.data_path), s.mismatch.payload_kg, s.mismatch.payload_from_s,
            s.mismatch.mass_scale,
            s.sample_time_s, setup.n_steps, s.plant.substeps)


def _parameters(setups, strategy: str):
    """Stack the per-scenario parameters read off each scenario's own strategy objects."""
    B, n = len(setups), setups[0].robot.nv
    P, PJ = np.zeros((B, NP)), np.zeros((B, NPJ, n))
    kind = None
    for b, setup in enumerate(setups):
        built = setup.new_strategy(strategy)
        p = plan(setup, built)  # raises FastPathUnavailable for what no kernel implements
        if kind is None:
            kind = p.kind
        (kp, kd, K, mm, alpha, Kr, tpv, fvh, fsh, vs, sw, g2h, limit, fv, fs, substeps) = p.params
        if substeps != 1:
            raise FastPathUnavailable("the batched engine integrates without substeps")
        P[b, KP1:KP1 + 2], P[b, KD1:KD1 + 2], P[b, M1:M1 + 2], P[b, A1:A1 + 2] = kp, kd, mm, alpha
        P[b, VS] = vs
        P[b, SW0:SW0 + 7] = sw
        PJ[b, J_K1], PJ[b, J_K2] = K[0], K[1]
        PJ[b, J_KR], PJ[b, J_TPV], PJ[b, J_FVH], PJ[b, J_FSH] = Kr, tpv, fvh, fsh
        PJ[b, J_G2H], PJ[b, J_LIMIT], PJ[b, J_FV], PJ[b, J_FS] = g2h, limit, fv, fs
    return kind, P, PJ


INVERSE_DYNAMICS = ("kernel", "pinocchio")
CHUNK_BYTES = 32 * 2**20


def chunk_for(batch: int, distinct_references: int, n: int, full: bool) -> int:
    """Samples per chunk that keep its buffers near :data:`CHUNK_BYTES` (250 to 4096).

    Long chunks amortize the per-chunk work, above all the noise draws, whose threads compete
    with the OpenMP workers still spinning after the last parallel call for a few milliseconds.
    """
    per_sample = batch * 2 * n * 8 + 3 * distinct_references * n * 8  # noise, reference
    if full:
        per_sample += batch * (NOUT * n * 8 + 2 * 8 + 1)
    return int(np.clip(CHUNK_BYTES // per_sample, 250, 4096))


def run_batch(setups, strategy: str, *, threads: int | None = None, chunk: int | None = None, full: bool = False,
              inverse_dynamics: str = "kernel", observers=()):
    """Run one strategy on B scenarios in lockstep.

    Parameters
    ----------
    setups
        B setups of one robot and model mismatch, one sample time and horizon.
    strategy
        Registry name; it must be one the kernels implement (``sw``, ``dec``, ``cen``, optionally
        saturated), otherwise :class:`~ism_robot.engine.fast.FastPathUnavailable` is raised.
    threads
        Threads of Pinocchio's parallel algorithms (default: the machine's cores).
    chunk
        Samples of noise and reference drawn at a time (and, with ``full``, the length of the
        output buffers); the metrics are folded in sample by sample. Default: as many as fit
        in about 32 MB, at most 4096 (see :func:`chunk_for`).
    full
        Also return each scenario's full time series.
    inverse_dynamics
        Where the centralized loop's inverse dynamics B̂(q)y + n̂(q, q̇) is computed:
        ``"kernel"`` (default), the controller model's RNEA compiled into the controllers'
        parallel kernel (one call per sample fewer); ``"pinocchio"``, ``rneaInParallel`` on a
        ``ModelPool`` of the controller model. Both agree to rounding (tested); the plant's
        dynamics are Pinocchio's ``abaInParallel`` either way.

    Returns
    -------
    dict
        ``"metrics"``: one metrics dict per scenario (as :func:`ism_robot.metrics.summarize`,
        without controller timing); ``"wall_s"``; with ``full``, ``"series"``: one dict of
        arrays per scenario (the keys of the reference engine's output).
    """
    setups = list(setups)
    if not setups:
        raise InputError("run_batch needs at least one scenario")
    keys = {_model_key(s) for s in setups}
    if len(keys) != 1:
        raise InputError("a batch must share robot, payload, mass scale, sample time, horizon and substeps")
    if inverse_dynamics not in INVERSE_DYNAMICS:
        raise InputError(f"inverse_dynamics must be one of {', '.join(INVERSE_DYNAMICS)}, not {inverse_dynamics!r}")
    own_rnea = inverse_dynamics == "kernel"
    kind, P, PJ = _parameters(setups, strategy)
    first = setups[0]
    B, n, N, dt = len(setups), first.robot.nv, first.n_steps, first.dt
    threads = threads or os.cpu_count() or 1
    plant_pool = pin.ModelPool(first.new_plant().model, max(threads, 1))
    ctrl_model = first.controller_model
    ctrl_pool = pin.ModelPool(ctrl_model, max(threads, 1))
    ctrl_chain = compile_model(ctrl_model).arrays()
    references = ProfileBatch(s.reference for s in setups)
    sensors = [s.new_sensor(np.random.default_rng(np.random.SeedSequence(s.scenario.seed))) for s in setups]

    WK = np.zeros((NWK, B, n))
    WK[W_Q] = [s.scenario.initial.q for s in setups]
    WK[W_DQ] = [s.scenario.initial.dq for s in setups]
    ISM, SW = np.zeros((2, B, 2, n)), np.zeros((B, 6))  # ISM[0] the integral terms, ISM[1] the filters
    E, W = np.zeros((B, n, 3, 3)), np.zeros((B, n, 7, 3))
    MODE = np.zeros(B, dtype=np.int64)
    size = min(chunk or chunk_for(B, references.distinct, n, full), N)
    # Time first, scenarios side by side: each sample writes one contiguous block. Without the
    # full log, two slots (this sample and the previous) are all the kernels need.
    slots = size if full else 2

    def slot_of(c):
        return c % slots
    OUT = np.empty((slots, B, NOUT, n))
    PSW = np.empty((slots, B, 2))
    FLAG = np.empty((slots, B), dtype=np.int8)
    NOISE = np.empty((B, size, 2, n))  # each scenario's block contiguous: drawn in place
    # The views Pinocchio's parallel algorithms read and write, made once.
    rnea_views = (WK[W_QM].T, WK[W_DQM].T, WK[W_MINUS_V].T, WK[W_TAU_ID].T)
    aba_views = (WK[W_Q].T, WK[W_DQ].T, WK[W_NET].T, WK[W_DDQ].T)

    mu = [(s.scenario.mode1.mu_s, s.scenario.mode2.mu_s) for s in setups]
    settle = np.array([[settle_samples(m1, dt), settle_samples(m2, dt)] for m1, m2 in mu], dtype=np.int64)
    sums, counts, switches = accumulate.new_state(B, n)
    STARTS = np.empty((B, 2), dtype=np.int64)
    for b, setup in enumerate(setups):
        STARTS[b], PJ[b, J_LIMIT:J_BAND2 + 1] = run_bounds(setup, PJ[b, J_LIMIT])
    series = [{} for _ in range(B)] if full else None
    if full:
        for rec in series:
            for name in ("q", "dq", "ddq", "tau", "sigma", "Sigma", "h_hat", "h_true"):
                rec[name] = np.empty((N, n))
            rec["p_sw"], rec["threshold"] = np.empty(N), np.empty(N)
            rec["mode_flag"] = np.empty(N, dtype=np.int8)

    for obs in observers:
        obs.on_start(strategy, N * B)
    wall0 = time.perf_counter()
    with ThreadPoolExecutor(max_workers=threads) as executor:
        for start in range(0, N, size):
            stop = min(start + size, N)
            count = stop - start
            sampled, ridx = references.sample_distinct(np.arange(start, stop) * dt)
            REF = np.stack(sampled)  # (3, count, U, n): q, dq, ddq of the distinct references
            _fill_noise(executor, threads, sensors, count, NOISE)
            for c in range(count):
                slot, prev = slot_of(c), slot_of(c - 1)
                waiting = _control(kind, own_rnea, start + c, c, slot, prev, dt, STARTS, NOISE, REF, ridx, P, PJ, settle,
                                   ISM, SW, WK, MODE, OUT, PSW, FLAG, E, W, sums, counts, switches, *ctrl_chain)
                if waiting:
                    _inverse_dynamics_in_mode2(threads, ctrl_pool, waiting, MODE, WK, rnea_views)
                    _torque(PJ, WK, MODE, OUT, slot)
                pin.abaInParallel(threads, plant_pool, *aba_views)
            _integrate(stop - 1, count - 1, slot_of(count - 1), dt, STARTS, REF, ridx, P, PJ, settle, WK, MODE, OUT, FLAG,
                       sums, counts, switches)
            finite = np.all(np.isfinite(WK[W_Q:W_DQ + 1]), axis=(0, 2))  # per scenario
            if not finite.all():
                from ..simulate import SimulationError

                bad = int(np.flatnonzero(~finite)[0])
                raise SimulationError(
                    f"scenario {bad} of the batch: the state is not finite at t = {(stop - 1) * dt:.6g} s")
            if full:
                names = {"q": O_Q, "dq": O_DQ, "ddq": O_DDQ, "tau": O_TAU, "sigma": O_SIGMA, "Sigma": O_SIG,
                         "h_hat": O_HHAT, "h_true": O_HTRUE}
                for b, rec in enumerate(series):
                    for name, row in names.items():
                        rec[name][start:stop] = OUT[:count, b, row]
                    rec["p_sw"][start:stop], rec["threshold"][start:stop] = PSW[:count, b, 0], PSW[:count, b, 1]
                    rec["mode_flag"][start:stop] = FLAG[:count, b]
            for obs in observers:
                obs.on_progress(stop * B)
    wall = time.perf_counter() - wall0
    for obs in observers:
        obs.on_end()
    metrics = []
    for b in range(B):
        m = accumulate.summary(sums[b], counts[b], switches[b], dt=dt, mu=mu[b])
        m["controller_us_per_step"] = {"mode1": None, "mode2": None}
        m["wall_s"] = wall / B
        metrics.append(m)
    out = {"metrics": metrics, "wall_s": wall}
    if full:
        out["series"] = series
    return out
