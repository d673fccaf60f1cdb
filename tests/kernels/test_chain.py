"""The compiled chain against Pinocchio: RNEA, mass matrix, forward dynamics (both the
mass-matrix route and the articulated-body algorithm), kinematics."""

import numba
import numpy as np
import pinocchio as pin
import pytest

from ism_robot import load_robot
from ism_robot.kernels.chain import (
    _frame_for_axis,
    _rotate,
    _rotate_symmetric,
    _rotate_symmetric_z,
    _rotate_z,
    _times,
    _times_z,
    _transpose_times,
    _transpose_times_z,
    aba,
    aba_workspace,
    compile_model,
    forward_dynamics,
    mass_matrix,
    rnea,
    tool_positions,
    workspace,
)
from ism_robot.plant import with_mass_scale, with_payload
from ism_robot.robot import available_robots

# Every robot load_robot ships, and the SMART3-S2 as the plant sees it with a payload or
# mis-scaled masses. Measured worst errors are ~1e-14 relative (Panda), so 1e-12 leaves margin.
MODELS = [*available_robots(), "smart3s2+payload", "smart3s2+mass_scale"]
TOLERANCE = 1e-12


def _model(name: str) -> pin.Model:
    if name == "smart3s2+payload":
        robot = load_robot()
        return with_payload(robot.model, robot.tool_frame_id, 4.0)
    if name == "smart3s2+mass_scale":
        return with_mass_scale(load_robot().model, 1.1)
    return load_robot(name).model


@pytest.fixture(scope="module", params=MODELS)
def model(request):
    return _model(request.param)


def assert_close_to_scale(actual, expected, tolerance=TOLERANCE):
    """max |actual - expected| <= tolerance * max(1, max |expected|): relative to the size of
    the numbers, absolute below 1."""
    scale = max(1.0, float(np.abs(expected).max()))
    error = float(np.abs(np.asarray(actual) - expected).max())
    assert error <= tolerance * scale, f"max error {error:.3e} > {tolerance:g} x {scale:.3g}"


def _states(n, count, seed):
    """Random (q, v, a): q in +-pi, v in +-5 rad/s, a in +-50 rad/s^2."""
    rng = np.random.default_rng(seed)
    for _ in range(count):
        yield rng.uniform(-np.pi, np.pi, n), rng.uniform(-5, 5, n), rng.uniform(-50, 50, n)


def test_dynamics_match_pinocchio_at_random_states(model):
    data = model.createData()
    chain = compile_model(model)
    arrays, n = chain.arrays(), chain.n
    E, W, M, L, S = workspace(n)
    torques = np.random.default_rng(8).uniform(-500, 500, (200, n))
    for (q, v, a), torque in zip(_states(n, 200, seed=7), torques):
        tau = np.empty(n)
        rnea(*arrays, q, v, a, True, tau, E, W)
        assert_close_to_scale(tau, pin.rnea(model, data, q, v, a))
        rnea(*arrays, q, np.zeros(n), np.zeros(n), True, tau, E, W)
        assert_close_to_scale(tau, pin.computeGeneralizedGravity(model, data, q))
        B = pin.crba(model, data, q)
        B = np.triu(B) + np.triu(B, 1).T
        assert_close_to_scale(mass_matrix(*arrays, q, np.empty((n, n)), E, W, S), B)
        ddq = forward_dynamics(*arrays, q, v, torque, np.empty(n), E, W, M, L, S)
        assert_close_to_scale(ddq, pin.aba(model, data, q, v, torque))


def test_aba_matches_pinocchio_and_inverts_rnea(model):
    data = model.createData()
    chain = compile_model(model)
    arrays, n = chain.arrays(), chain.n
    E, W, _, _, _ = workspace(n)
    WS = aba_workspace(n)
    for q, v, a in _states(n, 300, seed=11):
        tau = pin.rnea(model, data, q, v, a)
        assert_close_to_scale(aba(*arrays, q, v, tau, np.empty(n), WS), pin.aba(model, data, q, v, tau))
        # round trip through our own inverse dynamics
        ours = rnea(*arrays, q, v, a, True, np.empty(n), E, W)
        assert_close_to_scale(aba(*arrays, q, v, ours, np.empty(n), WS), a)


def _branched_tree(seed: int) -> pin.Model:
    """A random fixed-base tree (two branches off joint 2, a third off joint 1) of revolute
    joints about aligned and unaligned axes, with rotor inertia on every joint and a tilted,
    non-standard gravity: what the kernels support beyond the bundled serial arms.

    Numbered depth first, as Pinocchio numbers a URDF's joints: its crba assumes every subtree
    is contiguous (ours do not, nor do Pinocchio's rnea and aba)."""
    rng = np.random.default_rng(seed)
    model = pin.Model()
    parents = [0, 1, 2, 3, 2, 5, 1, 7]
    for k, parent in enumerate(parents):
        kind = k % 4
        if kind == 3:
            direction = rng.normal(size=3)
            joint = pin.JointModelRevoluteUnaligned(direction / np.linalg.norm(direction))
        else:
            joint = (pin.JointModelRX(), pin.JointModelRY(), pin.JointModelRZ())[kind]
        placement = pin.SE3(pin.exp3(rng.uniform(-np.pi, np.pi, 3)), rng.uniform(-0.5, 0.5, 3))
        index = model.addJoint(parent, joint, placement, f"joint{k}")
        spread = rng.normal(size=(3, 3))
        rotational = 0.1 * spread @ spread.T + 0.01 * np.eye(3)
        model.appendBodyToJoint(index, pin.Inertia(rng.uniform(0.5, 5.0), rng.uniform(-0.3, 0.3, 3), rotational),
                                pin.SE3.Identity())
    model.armature = rng.uniform(0.0, 2.0, model.nv)
    model.gravity = pin.Motion(np.concatenate([rng.normal(size=3) * 5.0, np.zeros(3)]))
    return model


def test_dynamics_on_a_branched_tree_with_armature_everywhere():
    model = _branched_tree(seed=5)
    data = model.createData()
    chain = compile_model(model)
    assert list(chain.parent) == [-1, 0, 1, 2, 1, 4, 0, 6]
    assert np.all(chain.armature > 0)
    arrays, n = chain.arrays(), chain.n
    E, W, M, L, S = workspace(n)
    WS = aba_workspace(n)
    for q, v, a in _states(n, 200, seed=13):
        tau = pin.rnea(model, data, q, v, a)
        assert_close_to_scale(rnea(*arrays, q, v, a, True, np.empty(n), E, W), tau)
        B = pin.crba(model, data, q)
        assert_close_to_scale(mass_matrix(*arrays, q, np.empty((n, n)), E, W, S), np.triu(B) + np.triu(B, 1).T)
        reference = pin.aba(model, data, q, v, tau)
        assert_close_to_scale(aba(*arrays, q, v, tau, np.empty(n), WS), reference)
        assert_close_to_scale(aba(*arrays, q, v, tau, np.empty(n), WS), a)
        assert_close_to_scale(forward_dynamics(*arrays, q, v, tau, np.empty(n), E, W, M, L, S), reference)


def test_aba_ignores_stale_workspace_and_may_write_over_tau():
    model = load_robot("panda").model
    chain = compile_model(model)
    arrays, n = chain.arrays(), chain.n
    q, v, a = next(_states(n, 1, seed=17))
    tau = pin.rnea(model, model.createData(), q, v, a)
    fresh = aba(*arrays, q, v, tau, np.empty(n), aba_workspace(n))
    stale = tuple(np.full_like(array, np.nan) for array in aba_workspace(n))
    in_place = tau.copy()
    aba(*arrays, q, v, in_place, in_place, stale)
    np.testing.assert_array_equal(in_place, fresh)
    np.testing.assert_array_equal(aba(*arrays, q, v, tau, np.empty(n), stale), fresh)  # reused workspace


@numba.njit
def _repeat_aba(parent, rotation, translation, axis, mass, com, inertia, armature, gravity, q, v, tau, ddq, WS,
                calls):
    for _ in range(calls):
        aba(parent, rotation, translation, axis, mass, com, inertia, armature, gravity, q, v, tau, ddq, WS)
    return ddq


def test_aba_allocates_nothing():
    nrt = pytest.importorskip("numba.core.runtime._nrt_python")
    from numba.core.runtime import rtsys

    chain = compile_model(load_robot("panda").model)
    arrays, n = chain.arrays(), chain.n
    args = (*arrays, np.full(n, 0.3), np.full(n, -1.0), np.full(n, 2.0), np.empty(n), aba_workspace(n))
    _repeat_aba(*args, 1)  # compile outside the count

    def allocations(calls):
        was_enabled = nrt.memsys_stats_enabled()
        nrt.memsys_enable_stats()
        try:
            before = rtsys.get_allocation_stats().alloc
            _repeat_aba(*args, calls)
            return rtsys.get_allocation_stats().alloc - before
        finally:
            if not was_enabled:
                nrt.memsys_disable_stats()

    # Unboxing the arguments may allocate once per Python call, never per aba call.
    assert allocations(1000) == allocations(1)


def test_tool_positions_match_pinocchio():
    robot = load_robot()
    qs = np.random.default_rng(3).uniform(-np.pi, np.pi, (300, 3))
    np.testing.assert_allclose(tool_positions(robot, qs), robot.tool_position(qs), rtol=0, atol=1e-12)


def test_unsupported_joints_are_refused():
    model = pin.buildSampleModelHumanoidRandom()  # has a free-flyer root
    with pytest.raises(NotImplementedError):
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
    # to joint 1) is a pure offset, the kernels' fast path.
    smart = compile_model(load_robot().model)
    assert all(np.array_equal(R, np.eye(3)) for R in smart.rotation[1:])


def test_the_rotations_about_z_equal_the_general_ones():
    rng = np.random.default_rng(7)
    for angle in rng.uniform(-np.pi, np.pi, 20):
        c, s = np.cos(angle), np.sin(angle)
        R = (c, s, 0.0, -s, c, 0.0, 0.0, 0.0, 1.0)  # E = Rz(q)^T, row-major
        S, M, x = tuple(rng.normal(size=6)), tuple(rng.normal(size=9)), rng.normal(size=3)
        np.testing.assert_allclose(_rotate_symmetric_z(c, s, S), _rotate_symmetric(R, S), rtol=0, atol=1e-14)
        np.testing.assert_allclose(_rotate_z(c, s, M), _rotate(R, M), rtol=0, atol=1e-14)
        np.testing.assert_allclose(_times_z(c, s, *x), _times(R, *x), rtol=0, atol=1e-15)
        np.testing.assert_allclose(_transpose_times_z(c, s, *x), _transpose_times(R, *x), rtol=0, atol=1e-15)
