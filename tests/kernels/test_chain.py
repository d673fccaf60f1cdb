"""The compiled chain against Pinocchio: RNEA, mass matrix, forward dynamics, kinematics."""

import numpy as np
import pinocchio as pin
import pytest

from ism_robot import load_robot
from ism_robot.kernels.chain import compile_model, forward_dynamics, mass_matrix, rnea, tool_positions, workspace
from ism_robot.plant import with_mass_scale, with_payload


@pytest.fixture(scope="module", params=["plain", "payload", "scaled"])
def model(request):
    robot = load_robot()
    if request.param == "payload":
        return with_payload(robot.model, robot.tool_frame_id, 4.0)
    if request.param == "scaled":
        return with_mass_scale(robot.model, 1.1)
    return robot.model


def test_dynamics_match_pinocchio_at_random_states(model):
    data = model.createData()
    chain = compile_model(model)
    arrays = chain.arrays()
    E, W, M, L, S = workspace(chain.n)
    rng = np.random.default_rng(7)
    for _ in range(200):
        q, v, a = rng.uniform(-np.pi, np.pi, 3), rng.uniform(-5, 5, 3), rng.uniform(-50, 50, 3)
        tau = np.empty(3)
        rnea(*arrays, q, v, a, True, tau, E, W)
        np.testing.assert_allclose(tau, pin.rnea(model, data, q, v, a), rtol=0, atol=1e-9)
        rnea(*arrays, q, np.zeros(3), np.zeros(3), True, tau, E, W)
        np.testing.assert_allclose(tau, pin.computeGeneralizedGravity(model, data, q), rtol=0, atol=1e-9)
        B = pin.crba(model, data, q)
        B = np.triu(B) + np.triu(B, 1).T
        np.testing.assert_allclose(mass_matrix(*arrays, q, np.empty((3, 3)), E, W, S), B, rtol=0, atol=1e-9)
        torque = rng.uniform(-500, 500, 3)
        ddq = forward_dynamics(*arrays, q, v, torque, np.empty(3), E, W, M, L, S)
        np.testing.assert_allclose(ddq, pin.aba(model, data, q, v, torque), rtol=1e-10, atol=1e-9)


def test_tool_positions_match_pinocchio():
    robot = load_robot()
    qs = np.random.default_rng(3).uniform(-np.pi, np.pi, (300, 3))
    np.testing.assert_allclose(tool_positions(robot, qs), robot.tool_position(qs), rtol=0, atol=1e-12)


def test_unsupported_joints_are_refused():
    model = pin.buildSampleModelHumanoidRandom()  # has a free-flyer root
    with pytest.raises(NotImplementedError):
        compile_model(model)
