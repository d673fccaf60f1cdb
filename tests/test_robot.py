"""The bundled SMART3-S2 against the identified closed-form model (independent reference)."""

from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

from ism_robot import InputError, load_robot
from ism_robot.robot import (
    bundled_urdf_dir,
    check_joints,
    configuration_angles,
    home_configuration,
    mean_inertia_diagonal,
)

# Identified base parameters and lengths, written out here independently of the URDF.
G1, G2, G3, G4, G5, G6 = 0.2973, 10.066, 87.9151, 57.0347, 9.2148, 0.3163
L1, L2 = 0.65, 0.6576
G0 = 9.81


def _inertia_terms():
    """B(q) = B0 + c2 A2 + c3 A3 + c23 A23 (upper triangle mirrored)."""
    B0 = np.array([[G3, G2, G1], [G2, G2, G1], [G1, G1, G1]])
    A2 = np.array([[2 * G5 * L1, G5 * L1, 0], [G5 * L1, 0, 0], [0, 0, 0]])
    A3 = np.array([[2 * G6 * L2, 2 * G6 * L2, G6 * L2], [2 * G6 * L2, 2 * G6 * L2, G6 * L2], [G6 * L2, G6 * L2, 0]])
    A23 = np.array([[2 * G6 * L1, G6 * L1, G6 * L1], [G6 * L1, 0, 0], [G6 * L1, 0, 0]])
    return B0, A2, A3, A23


def closed_form_B(q):
    B0, A2, A3, A23 = _inertia_terms()
    return B0 + np.cos(q[1]) * A2 + np.cos(q[2]) * A3 + np.cos(q[1] + q[2]) * A23


def closed_form_dB(q):
    """dB/dq_k for k = 1, 2, 3 (B does not depend on q1)."""
    _, A2, A3, A23 = _inertia_terms()
    s2, s3, s23 = np.sin(q[1]), np.sin(q[2]), np.sin(q[1] + q[2])
    return [np.zeros((3, 3)), -s2 * A2 - s23 * A23, -s3 * A3 - s23 * A23]


def closed_form_g(q):
    s1, s12, s123 = np.sin(q[0]), np.sin(q[0] + q[1]), np.sin(q.sum())
    return np.array(
        [G4 * s1 + G0 * G5 * s12 + G0 * G6 * s123, G0 * G5 * s12 + G0 * G6 * s123, G0 * G6 * s123]
    )


def closed_form_coriolis(q, dq):
    """C(q, dq) dq from the Christoffel symbols of B."""
    dB = closed_form_dB(q)
    out = np.zeros(3)
    for i in range(3):
        for j in range(3):
            for k in range(3):
                out[i] += (dB[k][i, j] - 0.5 * dB[i][j, k]) * dq[j] * dq[k]
    return out


STATES = np.random.default_rng(20240601).uniform(-np.pi, np.pi, size=(50, 6)) * [1, 1, 1, 2, 2, 2]


@pytest.mark.parametrize("state", STATES, ids=lambda s: f"q={s[:3].round(2)}")
def test_pinocchio_matches_closed_form(robot, state):
    q, dq = state[:3], state[3:]
    data = robot.model.createData()
    B = pin.crba(robot.model, data, q)
    B = np.triu(B) + np.triu(B, 1).T
    np.testing.assert_allclose(B, closed_form_B(q), rtol=0, atol=1e-9)
    np.testing.assert_allclose(pin.computeGeneralizedGravity(robot.model, data, q), closed_form_g(q), rtol=0, atol=1e-9)
    coriolis = pin.rnea(robot.model, data, q, dq, np.zeros(3)) - closed_form_g(q)
    np.testing.assert_allclose(coriolis, closed_form_coriolis(q, dq), rtol=0, atol=1e-9)
    # ABA (the plant) inverts RNEA including the armature.
    ddq = np.array([0.3, -1.2, 2.0])
    tau = pin.rnea(robot.model, data, q, dq, ddq)
    np.testing.assert_allclose(pin.aba(robot.model, data, q, dq, tau), ddq, atol=1e-9)


def test_closed_form_is_checked_against_a_finite_difference():
    """Guard the test's own reference: the hand-written dB/dq agrees with differences of B."""
    q = np.array([0.1, 0.7, -1.3])
    eps = 1e-6
    for k in range(3):
        step = np.zeros(3)
        step[k] = eps
        numeric = (closed_form_B(q + step) - closed_form_B(q - step)) / (2 * eps)
        np.testing.assert_allclose(closed_form_dB(q)[k], numeric, atol=1e-7)


def test_q_zero_is_the_stable_equilibrium_hanging_down(robot):
    np.testing.assert_allclose(closed_form_g(np.zeros(3)), 0, atol=1e-12)
    base = robot.tool_position(np.zeros(3))
    # At q = 0 the links point along gravity: the tool is l1 + l2 + l3 below joint 1.
    np.testing.assert_allclose(base, [0.0, 0.0, 2.0 - (0.65 + 0.6576 + 0.34)], atol=1e-12)
    # Gravity is Pinocchio's default, not flipped.
    np.testing.assert_allclose(robot.model.gravity.linear, [0, 0, -9.81])


def test_transmission_friction_limits_come_from_the_data_files(robot):
    np.testing.assert_allclose(robot.gear_ratio, [207.114, 60.004, 37.152])
    np.testing.assert_allclose(robot.viscous_friction, [190.4790, 20.9745, 4.6565])
    np.testing.assert_allclose(robot.coulomb_friction, [66.3430, 14.7050, 8.2911])
    np.testing.assert_allclose(robot.torque_limit, [1424, 413, 39])
    assert robot.model.armature[0] > 0 and robot.model.armature[1] == robot.model.armature[2] == 0


def test_nominal_inertia_is_the_constant_part_of_diag_B(robot):
    np.testing.assert_allclose(robot.mean_inertia_diagonal(), [G3, G2, G1], atol=1e-9)


def test_bundled_files_are_found_inside_the_installed_package():
    folder = bundled_urdf_dir()
    assert (folder / "smart3s2.urdf").is_file() and (folder / "smart3s2.toml").is_file()


def test_missing_urdf_is_named(tmp_path):
    missing = tmp_path / "nope.urdf"
    with pytest.raises(InputError, match="nope.urdf"):
        load_robot(missing)


def test_unparsable_urdf_is_named(tmp_path):
    bad = tmp_path / "broken.urdf"
    bad.write_text("<robot name='x'><link name='a'></robot>")
    with pytest.raises(InputError, match="broken.urdf"):
        load_robot(bad)


def test_data_file_with_wrong_sizes_or_keys_is_named(tmp_path):
    urdf = bundled_urdf_dir() / "smart3s2.urdf"
    data = tmp_path / "d.toml"
    data.write_text(f'urdf = "{urdf}"\ngear_ratio = [1.0, 2.0]\n')
    with pytest.raises(InputError, match="gear_ratio"):
        load_robot(data)
    data.write_text(f'urdf = "{urdf}"\ngear_ratios = [1.0, 2.0, 3.0]\n')
    with pytest.raises(InputError, match="gear_ratios"):
        load_robot(data)


def test_bare_urdf_gets_direct_drive_defaults(tmp_path):
    urdf = bundled_urdf_dir() / "smart3s2.urdf"
    bare = load_robot(urdf)
    np.testing.assert_allclose(bare.gear_ratio, 1.0)
    np.testing.assert_allclose(bare.model.armature, 0.0)
    np.testing.assert_allclose(bare.viscous_friction, [190.4790, 20.9745, 4.6565])


# ----------------------------------------------------------------------------------------------
# Joint types: continuous joints as revolute ones, prismatic joints, and the ones refused.

MIXED_JOINTS = Path(__file__).resolve().parent / "data" / "mixed_joints.toml"


def test_continuous_joints_load_as_revolute_ones_without_limits():
    robot = load_robot(MIXED_JOINTS)  # turret (continuous), lift, shoulder, telescope, wrist (continuous, tilted)
    model = robot.model
    assert [j.shortname() for j in model.joints[1:]] == [
        "JointModelRZ", "JointModelPZ", "JointModelRY", "JointModelPX", "JointModelRevoluteUnaligned"]
    np.testing.assert_array_equal(model.joints[5].extract().axis, [0.6, 0.0, 0.8])
    assert model.nq == model.nv == robot.nv == 5
    np.testing.assert_array_equal(model.lowerPositionLimit, [-np.inf, -0.5, -2.6, -0.45, -np.inf])
    np.testing.assert_array_equal(model.upperPositionLimit, [np.inf, 0.5, 2.6, 0.45, np.inf])
    # What the URDF's <limit> and <dynamics> say of every joint, the continuous ones included.
    np.testing.assert_array_equal(robot.torque_limit, [300, 800, 200, 300, 30])
    np.testing.assert_array_equal(model.velocityLimit, [3, 0.5, 2, 0.5, 4])
    np.testing.assert_array_equal(robot.viscous_friction, [20, 200, 10, 80, 1])
    np.testing.assert_array_equal(robot.coulomb_friction, [5, 30, 3, 10, 0.5])
    np.testing.assert_allclose(robot.gear_ratio[[1, 3]], 2 * np.pi / 0.01)
    pinocchios = pin.buildModelFromUrdf(str(robot.urdf_path))
    assert [(f.name, f.parentJoint, f.parentFrame, f.type) for f in model.frames] == \
        [(f.name, f.parentJoint, f.parentFrame, f.type) for f in pinocchios.frames]
    assert all(a.isApprox(b, 0.0) for a, b in zip(model.inertias, pinocchios.inertias))


def test_the_rebuilt_model_is_pinocchios_at_every_angle():
    """Same dynamics and tool point as Pinocchio's model of the URDF with (cos q, sin q), also
    for angles past a turn (the rebuilt coordinate is unwrapped)."""
    robot = load_robot(MIXED_JOINTS)
    model = robot.model
    theirs = pin.buildModelFromUrdf(str(robot.urdf_path))
    theirs.armature = model.armature
    ours_data, their_data = model.createData(), theirs.createData()
    rng = np.random.default_rng(4)
    for _ in range(20):
        q, v, a = rng.uniform(-10, 10, 5), rng.uniform(-3, 3, 5), rng.uniform(-20, 20, 5)
        q_pin = np.array([np.cos(q[0]), np.sin(q[0]), q[1], q[2], q[3], np.cos(q[4]), np.sin(q[4])])
        wrapped = np.where([True, False, False, False, True], np.angle(np.exp(1j * q)), q)  # continuous: in (-pi, pi]
        np.testing.assert_allclose(configuration_angles(theirs, q_pin), wrapped, rtol=0, atol=1e-12)
        tau = pin.rnea(model, ours_data, q, v, a)
        np.testing.assert_allclose(tau, pin.rnea(theirs, their_data, q_pin, v, a), rtol=1e-12, atol=1e-10)
        np.testing.assert_allclose(pin.crba(model, ours_data, q), pin.crba(theirs, their_data, q_pin), rtol=0, atol=1e-12)
        np.testing.assert_allclose(pin.aba(model, ours_data, q, v, tau), a, rtol=0, atol=1e-9)
        pin.framesForwardKinematics(theirs, their_data, q_pin)
        np.testing.assert_allclose(robot.tool_position(q), their_data.oMf[robot.tool_frame_id].translation,
                                   rtol=0, atol=1e-12)


def _urdf_with(tmp_path, joint_xml: str, massless: bool = False) -> Path:
    """A one-link arm, then a second link hung from it by ``joint_xml`` (parent a, child b)."""
    mass = "0" if massless else "1"
    inertial = (f'<inertial><mass value="{mass}"/><inertia ixx="{mass}" ixy="0" ixz="0" iyy="{mass}" iyz="0" '
                f'izz="{mass}"/></inertial>')
    path = tmp_path / "arm.urdf"
    path.write_text(f"""<robot name="arm"><link name="world"/>
      <joint name="first" type="revolute"><parent link="world"/><child link="a"/><axis xyz="0 0 1"/>
        <limit lower="-1" upper="1" effort="10" velocity="1"/></joint>
      <link name="a">{inertial}</link>
      {joint_xml}
      <link name="b">{inertial}</link></robot>""")
    return path


@pytest.mark.parametrize("urdf_type, what, kind", [("floating", "a floating joint", "JointModelFreeFlyer"),
                                                   ("planar", "a planar joint", "JointModelPlanar")])
def test_the_loader_refuses_other_joint_types_by_name(tmp_path, urdf_type, what, kind):
    joint = f'<joint name="odd" type="{urdf_type}"><parent link="a"/><child link="b"/><axis xyz="0 0 1"/></joint>'
    # The links have no mass: the joint is refused first, before the mass matrix is looked at.
    with pytest.raises(InputError, match=rf"arm\.urdf: joint 'odd' is {what} \(\d dof\) \({kind}\)"):
        load_robot(_urdf_with(tmp_path, joint, massless=True))


@pytest.mark.parametrize("joint", [pin.JointModelSpherical(), pin.JointModelHelicalUnaligned(np.array([0.0, 0, 1]), 0.1),
                                   pin.JointModelHZ(0.1), pin.JointModelUniversal(np.array([1.0, 0, 0]), np.array([0.0, 1, 0])),
                                   pin.JointModelTranslation()], ids=lambda j: j.shortname())
def test_models_of_other_joint_types_are_refused_by_name(joint):
    model = pin.Model()
    model.addJoint(model.addJoint(0, pin.JointModelPX(), pin.SE3.Identity(), "slide"), joint, pin.SE3.Identity(), "odd")
    with pytest.raises(InputError, match=rf"source: joint 'odd' is a .* \({joint.shortname()}\); only"):
        check_joints(model, "source")
    composite = pin.JointModelComposite()
    composite.addJoint(pin.JointModelRX())
    composite.addJoint(pin.JointModelRY())
    model.addJoint(0, composite, pin.SE3.Identity(), "pair")
    with pytest.raises(InputError, match=r"joint 'odd' is .*; joint 'pair' is a composite joint \(JointModelComposite\)"):
        check_joints(model, "source")


def test_a_prismatic_or_continuous_urdf_loads_without_a_data_file(tmp_path):
    slide = ('<joint name="slide" type="prismatic"><parent link="a"/><child link="b"/><axis xyz="0 1 0"/>'
             '<limit lower="0.1" upper="0.5" effort="50" velocity="1"/></joint>')
    robot = load_robot(_urdf_with(tmp_path, slide))
    assert [j.shortname() for j in robot.model.joints[1:]] == ["JointModelRZ", "JointModelPY"]
    np.testing.assert_array_equal(home_configuration(robot.model), [0.0, 0.3])  # 0 is off the stroke: its middle
    turn = '<joint name="turn" type="continuous"><parent link="a"/><child link="b"/><axis xyz="1 0 0"/></joint>'
    robot = load_robot(_urdf_with(tmp_path, turn))
    assert [j.shortname() for j in robot.model.joints[1:]] == ["JointModelRZ", "JointModelRX"]
    np.testing.assert_array_equal(robot.torque_limit, [10, np.inf])  # no <limit>: no effort bound
    np.testing.assert_array_equal(home_configuration(robot.model), [0.0, 0.0])


def test_nominal_inertia_of_a_mixed_arm_takes_each_prismatic_joint_at_home():
    """The mean over a full turn of the revolute joints (an 8-point grid here, exact as the
    4-point one), the prismatic ones where the arm starts from."""
    model = load_robot(MIXED_JOINTS).model
    data = model.createData()
    grid = np.arange(8) * (np.pi / 4)
    means = np.mean([np.diag(pin.crba(model, data, np.array([0.0, 0.0, a, 0.0, b]))) for a in grid for b in grid],
                    axis=0)
    np.testing.assert_allclose(mean_inertia_diagonal(model), means, rtol=1e-13)


def test_nominal_inertia_of_a_branched_tree_equals_the_full_grid():
    """The recursion over mean composite inertias against the 4-point grid over every angle."""
    import itertools

    from tests.kernels.test_dynamics import _branched_tree

    model = _branched_tree(3)
    data = model.createData()
    grid = np.arange(4) * (np.pi / 2)
    roots = [model.joints[i].idx_v for i in range(1, model.njoints) if model.parents[i] == 0]
    axes = [[0.0] if v in roots else grid for v in range(model.nv)]  # B does not depend on a root's angle
    means = np.mean([np.diag(pin.crba(model, data, np.array(q))) for q in itertools.product(*axes)], axis=0)
    np.testing.assert_allclose(mean_inertia_diagonal(model), means, rtol=1e-12)


def test_nominal_inertia_of_a_long_chain_is_not_a_grid_over_every_joint():
    """A 14-joint chain (a grid over its angles would be 4^13 = 67 million CRBA calls): the last
    four joints' B_jj depend on the last three angles only, so a small grid checks them."""
    import itertools

    rng = np.random.default_rng(5)
    model = pin.Model()
    parent = 0
    for k in range(14):
        joint = (pin.JointModelRX(), pin.JointModelRY(), pin.JointModelRZ())[k % 3]
        placement = pin.SE3(pin.exp3(rng.uniform(-1, 1, 3)), rng.uniform(-0.3, 0.3, 3))
        parent = model.addJoint(parent, joint, placement, f"joint{k}")
        model.appendBodyToJoint(parent, pin.Inertia.Random(), pin.SE3.Identity())
    data = model.createData()
    grid = np.arange(4) * (np.pi / 2)
    tail = np.mean([np.diag(pin.crba(model, data, np.concatenate([np.zeros(11), q])))[10:]
                    for q in itertools.product(grid, grid, grid)], axis=0)
    np.testing.assert_allclose(mean_inertia_diagonal(model)[10:], tail, rtol=1e-12)
