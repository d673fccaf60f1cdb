"""The sampled-data loop of the three ISM strategies as one numba kernel.

It implements, operation for operation, what :mod:`ism_robot.control` and
:func:`ism_robot.simulate.simulate` do (the same formulas in the same order), on the flat model
arrays of :mod:`.chain`. It advances a chunk of samples at a time so that the caller can stream
the noise in and the outputs out (memory independent of the horizon).
"""

from __future__ import annotations

import numba
import numpy as np

from .chain import forward_dynamics, rnea

KIND_DEC, KIND_CEN, KIND_SW = 0, 1, 2
# Layout of the switched state vector.
S_MODE, S_LAST, S_INDEX, S_COUNT, S_PENDING, S_STARTED = range(6)
# Layout of the switching parameters.
P_TMAX, P_AMIN, P_DWELL, P_SMOOTH, P_EVERY, P_INITIAL, P_INDEX = range(7)


@numba.njit(cache=True, inline="always")
def tanh(x):
    """``np.tanh(x)``, skipping the libm call where the result is exactly ±1: for |x| ≥ 22,
    1 − tanh|x| < 1.6e-19 is below half an ulp of 1. The Coulomb terms' tanh(dq / v_s), with
    v_s = 1 mm/s, are there whenever a joint moves; the numbers are unchanged, bit for bit."""
    if x >= 22.0:
        return 1.0
    if x <= -22.0:
        return -1.0
    return np.tanh(x)


@numba.njit(cache=True)
def _errors(mode, Kr, qm, dqm, qr, dqr, e1, e2):
    n = qm.shape[0]
    for j in range(n):
        if mode == 1:
            e1[j] = Kr[j] * (qr[j] - qm[j])
            e2[j] = Kr[j] * (dqr[j] - dqm[j])
        else:
            e1[j] = qr[j] - qm[j]
            e2[j] = dqr[j] - dqm[j]


@numba.njit(cache=True)
def _start(mode, mm, e1, e2, phi, ufilt):
    r = mode - 1
    for j in range(e1.shape[0]):
        phi[r, j] = -(mm[r] * e1[j] + e2[j])
        ufilt[r, j] = 0.0


@numba.njit(cache=True)
def run_chunk(kind, k0, dt, noise, q_ref, dq_ref, ddq_ref,
              kp, kd, K, mm, alpha, Kr, tpv, fv_hat, fs_hat, vs, sw, g2h, limit,
              fv, fs, substeps,
              p_parent, p_rot, p_trans, p_axis, p_mass, p_com, p_inertia, p_arm, p_grav,
              c_parent, c_rot, c_trans, c_axis, c_mass, c_com, c_inertia, c_arm, c_grav,
              x, phi, ufilt, swstate,
              o_q, o_dq, o_ddq, o_tau, o_sigma, o_Sigma, o_hhat, o_htrue, o_psw, o_thr, o_flag):
    """Advance ``noise.shape[0]`` samples from global sample ``k0``; state arrays are updated."""
    count, n = noise.shape[0], noise.shape[2]
    qm, dqm = np.empty(n), np.empty(n)
    e1, e2 = np.empty(n), np.empty(n)
    v, tau, ddq = np.empty(n), np.empty(n), np.empty(n)
    fric, minus_v, grav = np.empty(n), np.empty(n), np.empty(n)
    hhat = np.empty(n)
    zero = np.zeros(n)
    E, W = np.empty((n, 3, 3)), np.empty((n, 7, 3))
    M, L, scratch = np.empty((n, n)), np.zeros((n, n)), np.empty((5, n))
    h = dt / substeps
    for c in range(count):
        k = k0 + c
        t = k * dt
        for j in range(n):
            qm[j] = x[0, j] + noise[c, 0, j]
            dqm[j] = x[1, j] + noise[c, 1, j]
        qr, dqr = q_ref[c], dq_ref[c]
        # --- the strategy ---
        if kind == KIND_SW:
            if swstate[S_STARTED] == 0.0:
                swstate[S_MODE] = sw[P_INITIAL]
                swstate[S_STARTED] = 1.0
                swstate[S_PENDING] = 1.0  # enter the initial mode below, without a switch
                first = True
            else:
                first = False
            if swstate[S_PENDING] != 0.0:
                if not first:
                    swstate[S_MODE] = 2.0 if swstate[S_MODE] == 1.0 else 1.0
                swstate[S_LAST] = t
                swstate[S_INDEX] = np.nan
                swstate[S_COUNT] = 0.0
                swstate[S_PENDING] = 0.0
                mode = int(swstate[S_MODE])
                _errors(mode, Kr, qm, dqm, qr, dqr, e1, e2)
                _start(mode, mm, e1, e2, phi, ufilt)
            mode = int(swstate[S_MODE])
        else:
            mode = 1 if kind == KIND_DEC else 2
            if k == 0:
                _errors(mode, Kr, qm, dqm, qr, dqr, e1, e2)
                _start(mode, mm, e1, e2, phi, ufilt)
        r = mode - 1
        _errors(mode, Kr, qm, dqm, qr, dqr, e1, e2)
        for j in range(n):
            u = -kp[r] * e1[j] - kd[r] * e2[j]
            sigma = mm[r] * e1[j] + e2[j]
            Sig = sigma + phi[r, j]
            u_ism = -K[r, j] * np.sign(Sig)
            hhat[j] = -ufilt[r, j]
            phi[r, j] += dt * (-(mm[r] * e2[j] + u))
            ufilt[r, j] = ufilt[r, j] + alpha[r] * (u_ism - ufilt[r, j])
            v[j] = u + u_ism
            o_sigma[c, j] = sigma
            o_Sigma[c, j] = Sig
            o_hhat[c, j] = hhat[j]
        if mode == 1:
            for j in range(n):
                tau[j] = tpv[j] * v[j]
        else:
            for j in range(n):
                minus_v[j] = -v[j]
            rnea(c_parent, c_rot, c_trans, c_axis, c_mass, c_com, c_inertia, c_arm, c_grav,
                 qm, dqm, minus_v, True, tau, E, W)
            for j in range(n):
                tau[j] = tau[j] + (fv_hat[j] * dqm[j] + fs_hat[j] * tanh(dqm[j] / vs))
        if kind == KIND_SW:
            if swstate[S_COUNT] == 0.0:
                swstate[S_COUNT] = sw[P_EVERY]
                acc = 0.0
                if mode == 1 and sw[P_INDEX] == 1.0:
                    rnea(c_parent, c_rot, c_trans, c_axis, c_mass, c_com, c_inertia, c_arm, c_grav,
                         qm, zero, zero, True, grav, E, W)
                    for j in range(n):
                        d = hhat[j] - g2h[j] * grav[j]
                        acc += d * d
                else:
                    for j in range(n):
                        acc += hhat[j] * hhat[j]
                raw = np.sqrt(acc / n)
                if np.isnan(swstate[S_INDEX]):
                    swstate[S_INDEX] = raw
                else:
                    swstate[S_INDEX] += sw[P_SMOOTH] * (raw - swstate[S_INDEX])
                dwelt = t - swstate[S_LAST] >= sw[P_DWELL] - 1e-12
                crosses = swstate[S_INDEX] > sw[P_TMAX] if mode == 1 else swstate[S_INDEX] < sw[P_AMIN]
                if dwelt and crosses:
                    swstate[S_PENDING] = 1.0
            swstate[S_COUNT] -= 1.0
            o_psw[c] = swstate[S_INDEX]
            o_thr[c] = sw[P_TMAX] if mode == 1 else sw[P_AMIN]
        else:
            o_psw[c] = np.nan
            o_thr[c] = np.nan
        for j in range(n):
            if tau[j] > limit[j]:
                tau[j] = limit[j]
            elif tau[j] < -limit[j]:
                tau[j] = -limit[j]
        # --- the plant over the hold interval ---
        for j in range(n):
            o_q[c, j] = x[0, j]
            o_dq[c, j] = x[1, j]
            o_tau[c, j] = tau[j]
        for s in range(substeps):
            for j in range(n):
                fric[j] = tau[j] - (fv[j] * x[1, j] + fs[j] * tanh(x[1, j] / vs))
            forward_dynamics(p_parent, p_rot, p_trans, p_axis, p_mass, p_com, p_inertia, p_arm, p_grav,
                             x[0], x[1], fric, ddq, E, W, M, L, scratch)
            if s == 0:
                for j in range(n):
                    o_ddq[c, j] = ddq[j]
            for j in range(n):
                x[1, j] = x[1, j] + h * ddq[j]
                x[0, j] = x[0, j] + h * x[1, j]
        for j in range(n):
            scale = Kr[j] if mode == 1 else 1.0
            o_htrue[c, j] = scale * (ddq_ref[c, j] - o_ddq[c, j]) - v[j]
        o_flag[c] = 1 if mode == 1 else -1
