"""The batched engine: B scenarios of one robot stepped in lockstep.

Per sample, the controllers of all B scenarios run in one numba call (their formulas are those
of :mod:`ism_robot.control`, scenario by scenario), and the dynamics run in Pinocchio's parallel
algorithms on a ``pinocchio.ModelPool``: ``rneaInParallel`` for the centralized loop's inverse
dynamics and ``abaInParallel`` for the plant. The scenarios may differ in anything but the
models (robot, payload, mass scale), the sample time, the horizon and the strategy: seeds,
noise, gains, filter constants, thresholds, dwell, friction mismatch, initial state and
reference. Runs are metrics-only by default (memory independent of the horizon); ``full=True``
also returns every run's time series.
"""

from __future__ import annotations

import os
import time

import numba
import numpy as np
import pinocchio as pin

from ..errors import InputError
from ..metrics import late_from, settle_samples
from . import accumulate
from ..reference import ProfileBatch
from .chain import compile_model, rnea
from .fast import FastPathUnavailable, plan
from .kernel import (KIND_DEC, KIND_SW, P_AMIN, P_DWELL, P_EVERY, P_INDEX, P_INITIAL, P_SMOOTH, P_TMAX,
                     S_COUNT, S_INDEX, S_LAST, S_MODE, S_PENDING, S_STARTED)

# Scalar parameters per scenario: columns of ``P`` (B, NP).
KP1, KP2, KD1, KD2, M1, M2, A1, A2, VS = range(9)
SW0 = 9  # the 7 switching parameters follow
NP = SW0 + 7
# Per-joint parameters per scenario: rows of ``PJ`` (B, NPJ, n).
J_K1, J_K2, J_KR, J_TPV, J_FVH, J_FSH, J_G2H, J_LIMIT, J_FV, J_FS = range(10)
NPJ = 10
# Vector outputs per sample: rows of ``OUT`` (B, count, NOUT, n).
O_Q, O_DQ, O_DDQ, O_TAU, O_SIGMA, O_SIG, O_HHAT, O_HTRUE = range(8)
NOUT = 8


@numba.njit(cache=True, parallel=True)
def _control(kind, k, dt, noise, qr, dqr, P, PJ, X, PHI, UF, SW, QM, DQM, V, TAU, MINUS_V, MODE, OUT, c,
             c_parent, c_rot, c_trans, c_axis, c_mass, c_com, c_inertia, c_arm, c_grav):
    """Measurement, switching and ISM for every scenario; Mode-1 torques. Mode 2 waits for RNEA."""
    B, n = QM.shape
    t = k * dt
    for b in numba.prange(B):
        E, W = np.empty((n, 3, 3)), np.empty((n, 7, 3))
        e1, e2, grav, zero = np.empty(n), np.empty(n), np.empty(n), np.zeros(n)
        for j in range(n):
            QM[b, j] = X[0, b, j] + noise[b, 0, j]
            DQM[b, j] = X[1, b, j] + noise[b, 1, j]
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
        for j in range(n):
            if mode == 1:
                e1[j] = PJ[b, J_KR, j] * (qr[b, j] - QM[b, j])
                e2[j] = PJ[b, J_KR, j] * (dqr[b, j] - DQM[b, j])
            else:
                e1[j] = qr[b, j] - QM[b, j]
                e2[j] = dqr[b, j] - DQM[b, j]
        kp, kd, mm, alpha = P[b, KP1 + r], P[b, KD1 + r], P[b, M1 + r], P[b, A1 + r]
        if restart:
            for j in range(n):
                PHI[b, r, j] = -(mm * e1[j] + e2[j])
                UF[b, r, j] = 0.0
        for j in range(n):
            u = -kp * e1[j] - kd * e2[j]
            sigma = mm * e1[j] + e2[j]
            Sig = sigma + PHI[b, r, j]
            u_ism = -PJ[b, J_K1 + r, j] * np.sign(Sig)
            OUT[c, b, O_HHAT, j] = -UF[b, r, j]
            PHI[b, r, j] += dt * (-(mm * e2[j] + u))
            UF[b, r, j] = UF[b, r, j] + alpha * (u_ism - UF[b, r, j])
            V[b, j] = u + u_ism
            MINUS_V[b, j] = -V[b, j]
            OUT[c, b, O_SIGMA, j] = sigma
            OUT[c, b, O_SIG, j] = Sig
            if mode == 1:
                TAU[b, j] = PJ[b, J_TPV, j] * V[b, j]
        if kind == KIND_SW and SW[b, S_COUNT] == 0.0:
            # The switching index, on the estimate of this sample.
            SW[b, S_COUNT] = P[b, SW0 + P_EVERY]
            acc = 0.0
            if mode == 1 and P[b, SW0 + P_INDEX] == 1.0:
                rnea(c_parent, c_rot, c_trans, c_axis, c_mass, c_com, c_inertia, c_arm, c_grav,
                     QM[b], zero, zero, True, grav, E, W)
                for j in range(n):
                    d = OUT[c, b, O_HHAT, j] - PJ[b, J_G2H, j] * grav[j]
                    acc += d * d
            else:
                for j in range(n):
                    acc += OUT[c, b, O_HHAT, j] * OUT[c, b, O_HHAT, j]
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


@numba.njit(cache=True, parallel=True)
def _torque(kind, P, PJ, X, SW, DQM, TAU, TAU_ID, MODE, NET, OUT, PSW, c):
    """Mode-2 torques from RNEA, saturation, and the net torque the plant's ABA takes."""
    B, n = DQM.shape
    for b in numba.prange(B):
        mode = MODE[b]
        for j in range(n):
            if mode == 2:
                TAU[b, j] = TAU_ID[b, j] + (PJ[b, J_FVH, j] * DQM[b, j]
                                            + PJ[b, J_FSH, j] * np.tanh(DQM[b, j] / P[b, VS]))
            lim = PJ[b, J_LIMIT, j]
            if TAU[b, j] > lim:
                TAU[b, j] = lim
            elif TAU[b, j] < -lim:
                TAU[b, j] = -lim
            dq = X[1, b, j]
            NET[b, j] = TAU[b, j] - (PJ[b, J_FV, j] * dq + PJ[b, J_FS, j] * np.tanh(dq / P[b, VS]))
            OUT[c, b, O_Q, j] = X[0, b, j]
            OUT[c, b, O_DQ, j] = X[1, b, j]
            OUT[c, b, O_TAU, j] = TAU[b, j]
        if kind == KIND_SW:
            PSW[c, b, 0] = SW[b, S_INDEX]
            PSW[c, b, 1] = P[b, SW0 + P_TMAX] if mode == 1 else P[b, SW0 + P_AMIN]
        else:
            PSW[c, b, 0] = np.nan
            PSW[c, b, 1] = np.nan


@numba.njit(cache=True)
def _integrate(dt, ddqr, PJ, X, V, DDQ, MODE, OUT, FLAG, c):
    """True perturbation, then semi-implicit Euler over the hold interval."""
    B, n = V.shape
    for b in range(B):
        for j in range(n):
            OUT[c, b, O_DDQ, j] = DDQ[b, j]
            scale = PJ[b, J_KR, j] if MODE[b] == 1 else 1.0
            OUT[c, b, O_HTRUE, j] = scale * (ddqr[b, j] - DDQ[b, j]) - V[b, j]
            X[1, b, j] = X[1, b, j] + dt * DDQ[b, j]
            X[0, b, j] = X[0, b, j] + dt * X[1, b, j]
        FLAG[c, b] = 1 if MODE[b] == 1 else -1


def _inverse_dynamics_in_mode2(threads, pool, MODE, QM, DQM, MINUS_V, TAU_ID):
    """rneaInParallel for the scenarios in Mode 2 only: only the active loop is computed."""
    rows = np.flatnonzero(MODE == 2)
    if rows.size == MODE.size:
        pin.rneaInParallel(threads, pool, QM.T, DQM.T, MINUS_V.T, TAU_ID.T)
    elif rows.size:
        out = np.empty((rows.size, QM.shape[1]))
        pin.rneaInParallel(threads, pool, QM[rows].T, DQM[rows].T, MINUS_V[rows].T, out.T)
        TAU_ID[rows] = out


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


def run_batch(setups, strategy: str, *, threads: int | None = None, chunk: int = 250, full: bool = False,
              observers=()):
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
        Samples between metric updates (and the length of the output buffers).
    full
        Also return each scenario's full time series.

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

    # X[0] positions, X[1] velocities, each (B, n) C-contiguous: X[i].T is what Pinocchio takes.
    X = np.stack([np.array([s.scenario.initial.q for s in setups], dtype=float),
                  np.array([s.scenario.initial.dq for s in setups], dtype=float)])
    PHI, UF, SW = np.zeros((B, 2, n)), np.zeros((B, 2, n)), np.zeros((B, 6))
    QM, DQM, V, TAU, MINUS_V = (np.zeros((B, n)) for _ in range(5))
    TAU_ID, NET, DDQ = np.zeros((B, n)), np.zeros((B, n)), np.zeros((B, n))
    MODE = np.zeros(B, dtype=np.int64)
    size = min(chunk, N)
    # Time first, scenarios side by side: each sample writes one contiguous block.
    OUT = np.empty((size, B, NOUT, n))
    PSW = np.empty((size, B, 2))
    FLAG = np.empty((size, B), dtype=np.int8)

    mu = [(s.scenario.mode1.mu_s, s.scenario.mode2.mu_s) for s in setups]
    alpha = P[:, [A1, A2]].copy()
    settle = np.array([[settle_samples(m1, dt), settle_samples(m2, dt)] for m1, m2 in mu], dtype=np.int64)
    limit = PJ[:, J_LIMIT].copy()
    sums, counts, switches = accumulate.new_state(B, n)
    late = late_from(np.arange(N) * dt)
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
    for start in range(0, N, size):
        stop = min(start + size, N)
        count = stop - start
        t = np.arange(start, stop) * dt
        q_ref, dq_ref, ddq_ref = references.sample(t)  # (count, B, n)
        noise = np.ascontiguousarray(np.stack([s.noise(count) for s in sensors], axis=1))  # (count, B, 2, n)
        for c in range(count):
            k = start + c
            _control(kind, k, dt, noise[c], q_ref[c], dq_ref[c], P, PJ, X, PHI, UF, SW, QM, DQM, V, TAU, MINUS_V,
                     MODE, OUT, c, *ctrl_chain)
            if kind != KIND_DEC:
                _inverse_dynamics_in_mode2(threads, ctrl_pool, MODE, QM, DQM, MINUS_V, TAU_ID)
            _torque(kind, P, PJ, X, SW, DQM, TAU, TAU_ID, MODE, NET, OUT, PSW, c)
            pin.abaInParallel(threads, plant_pool, X[0].T, X[1].T, NET.T, DDQ.T)
            _integrate(dt, ddq_ref[c], PJ, X, V, DDQ, MODE, OUT, FLAG, c)
        if not np.all(np.isfinite(X)):
            from ..simulate import SimulationError

            bad = int(np.flatnonzero(~np.all(np.isfinite(X), axis=(0, 2)))[0])
            raise SimulationError(f"scenario {bad} of the batch: the state is not finite at t = {(stop - 1) * dt:.6g} s")
        e = q_ref - OUT[:count, :, O_Q]
        accumulate.update(start, dt, late, alpha, settle, limit, e, OUT[:count, :, O_TAU], OUT[:count, :, O_HTRUE],
                          OUT[:count, :, O_HHAT], OUT[:count, :, O_SIG], FLAG[:count], sums, counts, switches)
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
