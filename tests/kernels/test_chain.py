"""The compiled chain: what compile_model keeps of a Pinocchio model, its frames, kinematics."""

from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

from ism_robot import load_robot
from ism_robot.kernels.chain import PRISMATIC, REVOLUTE, _frame_for_axis, compile_model
from ism_robot.kernels.dynamics import tool_positions
from ism_robot.robot import available_robots

MIXED_JOINTS = Path(__file__).resolve().parents[1] / "data" / "mixed_joints.toml"


@pytest.mark.parametrize("name", ["smart3s2", MIXED_JOINTS], ids=["smart3s2", "mixed_joints"])
def test_tool_positions_match_pinocchio(name):
    robot = load_robot(name)
    qs = np.random.default_rng(3).uniform(-np.pi, np.pi, (300, robot.nv))
    np.testing.assert_allclose(tool_positions(robot, qs), robot.tool_position(qs), rtol=0, atol=1e-12)


def test_the_chain_knows_which_joints_slide():
    chain = compile_model(load_robot(MIXED_JOINTS).model)  # turret, lift, shoulder, telescope, wrist
    assert list(chain.kind) == [REVOLUTE, PRISMATIC, REVOLUTE, PRISMATIC, REVOLUTE]
    assert np.array_equal(chain.axis, np.tile([0.0, 0.0, 1.0], (5, 1)))


def test_unsupported_joints_are_refused_by_name():
    model = pin.buildSampleModelHumanoidRandom()  # has a free-flyer root
    with pytest.raises(NotImplementedError, match="joint 'root_joint' is a JointModelFreeFlyer"):
        compile_model(model)


@pytest.mark.parametrize("joint", [pin.JointModelSpherical(), pin.JointModelHX(), pin.JointModelRUBY()],
                         ids=lambda j: j.shortname())
def test_a_joint_the_code_does_not_handle_is_named(joint):
    model = pin.Model()
    model.addJoint(model.addJoint(0, pin.JointModelRZ(), pin.SE3.Identity(), "first"), joint, pin.SE3.Identity(),
                   "second")
    with pytest.raises(NotImplementedError, match=f"joint 'second' is a {joint.shortname()}"):
        compile_model(model)


@pytest.mark.parametrize("axis", [(1, 0, 0), (-1, 0, 0), (0, 1, 0), (0, -1, 0), (0, 0, 1), (0, 0, -1),
                                  (0.6, 0.0, -0.8), (0.2, -0.3, 0.9)])
def test_each_joint_frame_is_turned_to_its_axis(axis):
    u = np.array(axis, dtype=float) / np.linalg.norm(axis)
    Q = _frame_for_axis(u)
    np.testing.assert_allclose(Q @ [0.0, 0.0, 1.0], u, rtol=0, atol=1e-15)
    np.testing.assert_allclose(Q.T @ Q, np.eye(3), rtol=0, atol=1e-15)
    assert np.linalg.det(Q) == pytest.approx(1.0, abs=1e-15)
    if np.count_nonzero(axis) == 1:  # a signed permutation: the chain's numbers are Pinocchio's, exactly
        assert set(np.abs(Q).ravel()) == {0.0, 1.0}


def test_compiled_chains_turn_about_z_and_planar_arms_need_no_rotation():
    for name in available_robots():
        chain = compile_model(load_robot(name).model)
        assert np.array_equal(chain.axis, np.tile([0.0, 0.0, 1.0], (chain.n, 1)))
    # The SMART3-S2's joints all turn about its -y: each placement after the first (from the world
    # to joint 1) is a pure offset, which the generated code folds to rotations about z.
    smart = compile_model(load_robot().model)
    assert all(np.array_equal(R, np.eye(3)) for R in smart.rotation[1:])
