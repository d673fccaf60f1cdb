"""The switched ISM controller written plainly, per step, for the peer loops.

It is a second, independent writing of the paper's scheme (Mode 1 decentralized on motor-side
errors, Mode 2 inverse dynamics, the switching block with the gravity-discounted index, dwell
and restart at a switch), parameterized by two dynamics callbacks so that one writing serves
both peers: ``inverse_dynamics(q, dq, ddq)`` (B ddq + C dq + g, no friction) and
``gravity(q)``.
"""

from __future__ import annotations

import numpy as np


class PlainSwitchedISM:
    def __init__(self, scenario, *, gear_ratio, nominal_inertia, friction_hat, inverse_dynamics, gravity):
        self.s = scenario
        self.Kr = np.asarray(gear_ratio, dtype=float)
        self.Bbar = np.asarray(nominal_inertia, dtype=float)
        self.fv_hat, self.fs_hat = friction_hat
        self.inverse_dynamics, self.gravity = inverse_dynamics, gravity
        self.dt = scenario.sample_time_s
        self.vs = scenario.plant.coulomb_velocity
        self.cfg = {1: scenario.mode1, 2: scenario.mode2}
        self.alpha = {m: -np.expm1(-self.dt / c.mu_s) for m, c in self.cfg.items()}
        sw = scenario.switching
        self.every = max(1, int(round(sw.index_period_s / self.dt)))
        self.smooth = 1.0 if sw.window_s <= 0 else -np.expm1(-self.every * self.dt / sw.window_s)
        self.mode = sw.initial_mode
        self.phi = {1: None, 2: None}
        self.uf = {1: None, 2: None}
        self.pending, self.last, self.index, self.countdown = True, 0.0, np.nan, 0
        self.switch_times = []
        self.started = False

    def _errors(self, mode, q, dq, qr, dqr):
        scale = self.Kr if mode == 1 else 1.0
        return scale * (qr - q), scale * (dqr - dq)

    def compute(self, t, q, dq, qr, dqr):
        """Torque, and (scale, v) to compute the true h with."""
        s = self.s.switching
        if self.pending:
            if self.started:
                self.mode = 2 if self.mode == 1 else 1
                self.switch_times.append(t)
            self.started, self.pending, self.last, self.index, self.countdown = True, False, t, np.nan, 0
            e1, e2 = self._errors(self.mode, q, dq, qr, dqr)
            cfg = self.cfg[self.mode]
            self.phi[self.mode] = -(cfg.m * e1 + e2)
            self.uf[self.mode] = np.zeros_like(e1)
        mode, cfg = self.mode, self.cfg[self.mode]
        e1, e2 = self._errors(mode, q, dq, qr, dqr)
        u = -cfg.kp * e1 - cfg.kd * e2
        Sigma = cfg.m * e1 + e2 + self.phi[mode]
        u_ism = -np.asarray(cfg.K) * np.sign(Sigma)
        h_hat = -self.uf[mode]
        self.phi[mode] = self.phi[mode] + self.dt * (-(cfg.m * e2 + u))
        self.uf[mode] = self.uf[mode] + self.alpha[mode] * (u_ism - self.uf[mode])
        v = u + u_ism
        if mode == 1:
            tau = -(self.Bbar / self.Kr) * v
        else:
            tau = self.inverse_dynamics(q, dq, -v) + self.fv_hat * dq + self.fs_hat * np.tanh(dq / self.vs)
        if self.countdown == 0:
            self.countdown = self.every
            h = h_hat - self.Kr / self.Bbar * self.gravity(q) if mode == 1 else h_hat
            raw = float(np.sqrt(np.mean(h * h)))
            self.index = raw if np.isnan(self.index) else self.index + self.smooth * (raw - self.index)
            crosses = self.index > s.t_max if mode == 1 else self.index < s.a_min
            if t - self.last >= s.dwell_s - 1e-12 and crosses:
                self.pending = True
        self.countdown -= 1
        return tau, (self.Kr if mode == 1 else 1.0), v
