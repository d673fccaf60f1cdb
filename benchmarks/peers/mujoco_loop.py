"""The same switched ISM loop written against MuJoCo, loading the same URDF.

MuJoCo compiles the URDF itself; the rotor inertia (armature) is set on its dofs, gravity and
the semi-implicit Euler integrator match ours, and friction (viscous and smoothed Coulomb) is
applied as a generalized force, as in our plant. The controller's inverse dynamics is
``mj_rne`` on a second MjData.
"""

from __future__ import annotations

import time

import numpy as np

from .controller import PlainSwitchedISM


def load(setup):
    import mujoco

    robot = setup.robot
    xml = robot.urdf_path.read_text()
    # Keep the links as bodies (no fusing of the fixed mount) and ignore the visual meshes.
    xml = xml.replace("<robot name=\"smart3s2\">",
                      "<robot name=\"smart3s2\"><mujoco><compiler discardvisual=\"true\" fusestatic=\"false\"/></mujoco>", 1)
    model = mujoco.MjModel.from_xml_string(xml)
    model.opt.timestep = setup.dt
    model.opt.integrator = mujoco.mjtIntegrator.mjINT_EULER
    model.opt.gravity[:] = robot.model.gravity.linear
    model.dof_armature[:] = robot.model.armature
    model.dof_damping[:] = 0.0
    model.dof_frictionloss[:] = 0.0
    model.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_CONTACT
    return model


def run(setup) -> dict:
    import mujoco

    s = setup.scenario
    if s.mismatch.payload_kg or s.mismatch.mass_scale != 1.0:
        raise NotImplementedError("the MuJoCo peer runs the paper's mismatch (friction only)")
    robot = setup.robot
    model = load(setup)
    plant, ctrl_data, grav_data = mujoco.MjData(model), mujoco.MjData(model), mujoco.MjData(model)
    out = np.zeros(model.nv)

    def inverse_dynamics(q, dq, a):
        ctrl_data.qpos[:], ctrl_data.qvel[:], ctrl_data.qacc[:] = q, dq, a
        mujoco.mj_fwdPosition(model, ctrl_data)
        mujoco.mj_rne(model, ctrl_data, 1, out)
        return out + model.dof_armature * a

    def gravity(q):
        grav_data.qpos[:] = q
        grav_data.qvel[:] = 0.0
        mujoco.mj_fwdPosition(model, grav_data)
        mujoco.mj_rne(model, grav_data, 0, out)
        return out.copy()

    ctrl = PlainSwitchedISM(
        s,
        gear_ratio=robot.gear_ratio,
        nominal_inertia=setup.nominal_inertia,
        friction_hat=(setup.controller_viscous_friction, setup.controller_coulomb_friction),
        inverse_dynamics=inverse_dynamics,
        gravity=gravity,
    )
    sensor = setup.new_sensor(np.random.default_rng(np.random.SeedSequence(s.seed)))
    N, dt = setup.n_steps, setup.dt
    t_all = np.arange(N) * dt
    q_ref, dq_ref, ddq_ref = setup.reference.sample(t_all)
    plant.qpos[:], plant.qvel[:] = s.initial.q, s.initial.dq
    fv, fs, vs = robot.viscous_friction, robot.coulomb_friction, s.plant.coulomb_velocity
    log_q, log_tau, log_h = np.empty((N, model.nv)), np.empty((N, model.nv)), np.empty((N, model.nv))
    start = time.perf_counter()
    noise = sensor.noise(N)
    for k in range(N):
        q, dq = plant.qpos.copy(), plant.qvel.copy()
        tau, scale, v = ctrl.compute(t_all[k], q + noise[k, 0], dq + noise[k, 1], q_ref[k], dq_ref[k])
        plant.qfrc_applied[:] = tau - (fv * dq + fs * np.tanh(dq / vs))
        mujoco.mj_step(model, plant)
        log_q[k], log_tau[k] = q, tau
        log_h[k] = scale * (ddq_ref[k] - plant.qacc) - v
    wall = time.perf_counter() - start
    return {"wall_s": wall, "q": log_q, "tau": log_tau, "switch_times_s": ctrl.switch_times}
