"""The straightforward per-step loop: Pinocchio and numpy, one sample at a time, with a log.

The plant's forward dynamics is the textbook M(q)^-1 (tau - n(q, dq)): CRBA, nonLinearEffects
and a dense solve, as a first implementation would write it.
"""

from __future__ import annotations

import time

import numpy as np
import pinocchio as pin

from .controller import PlainSwitchedISM


def run(setup) -> dict:
    s = setup.scenario
    robot = setup.robot
    plant_model = setup.new_plant().model
    plant_data = plant_model.createData()
    ctrl_model = setup.controller_model
    ctrl_data = ctrl_model.createData()
    ctrl = PlainSwitchedISM(
        s,
        gear_ratio=robot.gear_ratio,
        nominal_inertia=setup.nominal_inertia,
        friction_hat=(setup.controller_viscous_friction, setup.controller_coulomb_friction),
        inverse_dynamics=lambda q, dq, a: pin.rnea(ctrl_model, ctrl_data, q, dq, a),
        gravity=lambda q: pin.computeGeneralizedGravity(ctrl_model, ctrl_data, q),
    )
    sensor = setup.new_sensor(np.random.default_rng(np.random.SeedSequence(s.seed)))
    N, dt = setup.n_steps, setup.dt
    t_all = np.arange(N) * dt
    q_ref, dq_ref, ddq_ref = setup.reference.sample(t_all)
    q, dq = np.array(s.initial.q, dtype=float), np.array(s.initial.dq, dtype=float)
    fv, fs, vs = robot.viscous_friction, robot.coulomb_friction, s.plant.coulomb_velocity
    log = {"q": [], "tau": [], "h_true": [], "mode": []}
    start = time.perf_counter()
    noise = sensor.noise(N)
    for k in range(N):
        qm, dqm = q + noise[k, 0], dq + noise[k, 1]
        tau, scale, v = ctrl.compute(t_all[k], qm, dqm, q_ref[k], dq_ref[k])
        M = pin.crba(plant_model, plant_data, q)
        M = np.triu(M) + np.triu(M, 1).T
        bias = pin.nonLinearEffects(plant_model, plant_data, q, dq)
        ddq = np.linalg.solve(M, tau - bias - (fv * dq + fs * np.tanh(dq / vs)))
        log["q"].append(q.copy())
        log["tau"].append(tau)
        log["h_true"].append(scale * (ddq_ref[k] - ddq) - v)
        log["mode"].append(ctrl.mode)
        dq = dq + dt * ddq
        q = q + dt * dq
    wall = time.perf_counter() - start
    return {"wall_s": wall, "q": np.array(log["q"]), "tau": np.array(log["tau"]),
            "switch_times_s": ctrl.switch_times}
