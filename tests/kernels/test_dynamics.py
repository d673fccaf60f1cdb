"""The generated dynamics against Pinocchio (RNEA, mass matrix, ABA), the tracer's folding, the
code's cache, and calls through the drivers' addresses."""

import dataclasses
from pathlib import Path

import numba
import numpy as np
import pinocchio as pin
import pytest

from ism_robot import load_robot
from ism_robot.errors import InputError
from ism_robot.kernels import _cache, dynamics
from ism_robot.kernels.chain import CONTINUOUS, REVOLUTE, compile_model
from ism_robot.kernels.dynamics import (
    N_BODY,
    Tracer,
    Traced,
    aba_program,
    call_dynamics,
    dynamics_of,
    for_model,
    generate,
    generate_point,
    load_generated,
    structure,
)
from ism_robot.plant import with_mass_scale, with_payload
from ism_robot.robot import available_robots, continuous_as_revolute

# The test arm with continuous, prismatic and revolute joints (tests/data).
MIXED_JOINTS = Path(__file__).resolve().parents[1] / "data" / "mixed_joints.toml"

# Every robot load_robot ships, the SMART3-S2 as the plant sees it with a payload or mis-scaled
# masses, and the test arm of every joint type. Measured worst errors are ~1e-14 relative
# (Panda), so 1e-12 leaves margin.
MODELS = [*available_robots(), "smart3s2+payload", "smart3s2+mass_scale", "mixed_joints"]
TOLERANCE = 1e-12


def _model(name: str) -> pin.Model:
    if name == "smart3s2+payload":
        robot = load_robot()
        return with_payload(robot.model, robot.tool_frame_id, 4.0)
    if name == "smart3s2+mass_scale":
        return with_mass_scale(load_robot().model, 1.1)
    if name == "mixed_joints":
        return load_robot(MIXED_JOINTS).model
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


def _rnea(dyn, q, v, a, P=None):
    out = np.empty(dyn.n)
    dyn.rnea(dyn.P if P is None else P, q, v, a, out)
    return out


def _aba(dyn, q, v, tau):
    out = np.empty(dyn.n)
    dyn.aba(dyn.P, q, v, tau, out)
    return out


def _mass_matrix(dyn, q):
    """M(q) column by column: RNEA at zero velocity, unit accelerations, gravity set to zero."""
    P = dyn.P.copy()
    P[-3:] = 0.0
    zero = np.zeros(dyn.n)
    return np.column_stack([_rnea(dyn, q, zero, np.eye(dyn.n)[j], P) for j in range(dyn.n)])


def _check_against_pinocchio(model, dyn, count, seed):
    """The generated code against Pinocchio's rnea, gravity, crba and aba on ``model``, at
    random states. ``model`` may have continuous joints (Pinocchio's (cos, sin) coordinates):
    the code runs on their angles (:func:`ism_robot.robot.continuous_as_revolute`), Pinocchio on
    the angles' cos and sin."""
    data = model.createData()
    n = model.nv
    torques = np.random.default_rng(seed + 1).uniform(-500, 500, (count, n))
    for (angles, v, a), torque in zip(_states(n, count, seed), torques):
        q = _pinocchio_configuration(model, angles)
        assert_close_to_scale(_rnea(dyn, angles, v, a), pin.rnea(model, data, q, v, a))
        assert_close_to_scale(_rnea(dyn, angles, np.zeros(n), np.zeros(n)),
                              pin.computeGeneralizedGravity(model, data, q))
        B = pin.crba(model, data, q)
        assert_close_to_scale(_mass_matrix(dyn, angles), np.triu(B) + np.triu(B, 1).T)
        assert_close_to_scale(_aba(dyn, angles, v, torque), pin.aba(model, data, q, v, torque))
        assert_close_to_scale(_aba(dyn, angles, v, _rnea(dyn, angles, v, a)), a)  # round trip through our own RNEA


def _pinocchio_configuration(model, angles):
    """One coordinate per joint as ``model``'s configuration: (cos, sin) for a continuous joint."""
    parts = [[np.cos(x), np.sin(x)] if joint.shortname() in CONTINUOUS else [x]
             for joint, x in zip(model.joints[1:], angles)]
    return np.concatenate(parts)


def test_dynamics_match_pinocchio_at_random_states(model):
    _check_against_pinocchio(model, for_model(model), 200, seed=7)


def _branched_tree(seed: int) -> pin.Model:
    """A random fixed-base tree (two branches off joint 2, a third off joint 1) of revolute
    joints about aligned and unaligned axes, with rotor inertia on every joint and a tilted,
    non-standard gravity: what the compiled layer supports beyond the bundled serial arms.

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


def _every_joint_kind(seed: int) -> pin.Model:
    """A random fixed-base tree of every joint type the compiled layer takes, under random
    placements: revolute (aligned, unaligned), prismatic (aligned, unaligned) and continuous
    (about x and z: Pinocchio's Python bindings build no unaligned one, the URDF test arm has
    it), with rotor inertia everywhere and a tilted gravity. Numbered depth first (see
    :func:`_branched_tree`)."""
    rng = np.random.default_rng(seed)

    def unit():
        direction = rng.normal(size=3)
        return direction / np.linalg.norm(direction)

    joints = [pin.JointModelRUBZ(), pin.JointModelPX(), pin.JointModelRevoluteUnaligned(unit()),
              pin.JointModelPrismaticUnaligned(unit()), pin.JointModelRY(), pin.JointModelRUBX(),
              pin.JointModelPZ(), pin.JointModelRX()]
    parents = [0, 1, 2, 3, 2, 5, 1, 7]
    model = pin.Model()
    for k, (parent, joint) in enumerate(zip(parents, joints)):
        placement = pin.SE3(pin.exp3(rng.uniform(-np.pi, np.pi, 3)), rng.uniform(-0.5, 0.5, 3))
        index = model.addJoint(parent, joint, placement, f"joint{k}")
        spread = rng.normal(size=(3, 3))
        model.appendBodyToJoint(index, pin.Inertia(rng.uniform(0.5, 5.0), rng.uniform(-0.3, 0.3, 3),
                                                   0.1 * spread @ spread.T + 0.01 * np.eye(3)), pin.SE3.Identity())
    model.armature = rng.uniform(0.0, 2.0, model.nv)
    model.gravity = pin.Motion(np.concatenate([rng.normal(size=3) * 5.0, np.zeros(3)]))
    return model


def test_dynamics_of_every_joint_kind_match_pinocchio():
    """Revolute, prismatic and continuous joints, aligned and not: the code (continuous joints
    rebuilt as revolute ones, on angles) against Pinocchio on the original model (on cos, sin)."""
    model = _every_joint_kind(seed=11)
    assert model.nq == model.nv + 2  # two continuous joints
    chain = compile_model(continuous_as_revolute(model))
    assert list(chain.kind) == [0, 1, 0, 1, 0, 0, 1, 0]  # revolute 0, prismatic 1
    _check_against_pinocchio(model, dynamics_of(chain), 100, seed=19)


def test_the_test_arm_matches_pinocchio_on_its_urdf_as_pinocchio_reads_it():
    """The test arm's code (its continuous joints, one about a tilted axis, loaded as revolute
    ones) against Pinocchio's own model of the URDF, continuous joints on (cos, sin)."""
    robot = load_robot(MIXED_JOINTS)
    model = pin.buildModelFromUrdf(str(robot.urdf_path))
    assert [j.shortname() for j in model.joints[1:]] == [
        "JointModelRUBZ", "JointModelPZ", "JointModelRY", "JointModelPX", "JointModelRevoluteUnboundedUnaligned"]
    model.armature = robot.model.armature
    _check_against_pinocchio(model, for_model(robot.model), 100, seed=23)


def test_a_prismatic_joint_costs_no_trigonometry():
    """A prismatic joint's coordinate enters the code as a shift, without cos or sin: one cos per
    revolute joint in each of aba and rnea."""
    chain = compile_model(continuous_as_revolute(_every_joint_kind(seed=11)))
    revolute = int(np.count_nonzero(chain.kind == REVOLUTE))
    source = generate(chain)
    assert source.count("math.cos(") == source.count("math.sin(") == 2 * revolute == 10


def test_dynamics_on_a_branched_tree_with_armature_everywhere():
    model = _branched_tree(seed=5)
    chain = compile_model(model)
    assert list(chain.parent) == [-1, 0, 1, 2, 1, 4, 0, 6]
    assert np.all(chain.armature > 0)
    _check_against_pinocchio(model, dynamics_of(chain), 100, seed=13)


def test_aba_may_write_over_tau_and_rnea_over_a():
    model = load_robot("panda").model
    dyn = for_model(model)
    q, v, a = next(_states(model.nv, 1, seed=17))
    tau = _rnea(dyn, q, v, a)
    in_place = a.copy()
    dyn.rnea(dyn.P, q, v, in_place, in_place)
    np.testing.assert_array_equal(in_place, tau)
    dyn.aba(dyn.P, q, v, in_place, in_place)
    np.testing.assert_array_equal(in_place, _aba(dyn, q, v, tau))


def test_the_code_computes_exactly_what_the_program_does_on_numbers():
    """Folding only drops exact identities (x * 0, x * 1, x + 0), so the generated code and the
    program run on plain floats agree to the last bit."""
    for name in ("smart3s2", "panda", "mixed_joints"):
        chain = compile_model(_model(name))
        dyn = dynamics_of(chain)
        st = structure(chain, [float(x) for x in dyn.P])
        for q, v, a in _states(chain.n, 20, seed=3):
            np.testing.assert_array_equal(_aba(dyn, q, v, a), aba_program(st, list(q), list(v), list(a)))


@numba.njit
def _through_addresses(model, qs, vs, xs, taus, ddqs):
    aba, rnea, P = model
    for k in range(qs.shape[0]):
        call_dynamics(rnea, P, qs[k], vs[k], xs[k], taus[k])
        call_dynamics(aba, P, qs[k], vs[k], taus[k], ddqs[k])


def test_the_drivers_call_through_the_address_what_python_calls():
    model = load_robot("ur5").model
    dyn = for_model(model)
    qs, vs, xs = (np.ascontiguousarray(x) for x in np.random.default_rng(2).uniform(-2, 2, (3, 50, model.nv)))
    taus, ddqs = np.empty((50, model.nv)), np.empty((50, model.nv))
    _through_addresses(dyn.arguments(), qs, vs, xs, taus, ddqs)
    for k in range(50):
        np.testing.assert_array_equal(taus[k], _rnea(dyn, qs[k], vs[k], xs[k]))
        np.testing.assert_array_equal(ddqs[k], _aba(dyn, qs[k], vs[k], taus[k]))
    assert_close_to_scale(ddqs, xs)  # aba inverts rnea


def test_calls_allocate_nothing():
    nrt = pytest.importorskip("numba.core.runtime._nrt_python")
    from numba.core.runtime import rtsys

    model = load_robot("panda").model
    args = (for_model(model).arguments(), *(np.ones((1000, model.nv)) for _ in range(5)))
    _through_addresses(*args)  # compile outside the count

    def allocations(rows):
        was_enabled = nrt.memsys_stats_enabled()
        nrt.memsys_enable_stats()
        try:
            before = rtsys.get_allocation_stats().alloc
            _through_addresses(args[0], *(x[:rows] for x in args[1:]))
            return rtsys.get_allocation_stats().alloc - before
        finally:
            if not was_enabled:
                nrt.memsys_disable_stats()

    # Unboxing the arguments may allocate once per Python call, never per call of the dynamics.
    assert allocations(1000) == allocations(1)


def test_the_tracer_folds_exact_identities_and_records_each_operation_once():
    tracer = Tracer()
    x, y = tracer.load("q", 0), tracer.load("q", 1)
    assert x * 0.0 == 0.0 and 0.0 * x == 0.0 and 0.0 / x == 0.0
    assert x * 1.0 is x and 1.0 * x is x and x + 0.0 is x and 0.0 + x is x and x - 0.0 is x and x / 1.0 is x
    assert (x * -1.0).name == (-x).name == (0.0 - x).name
    assert (x * y).name == (x * y).name and (x * y).name != (y * x).name  # once; order kept (not assumed commutative)
    assert isinstance(x * 2.5, Traced) and 2.0 * 3.0 == 6.0
    assert tracer.lines == ["t0 = q[0]", "t1 = q[1]", "t2 = -t0", "t3 = t0 * t1", "t4 = t1 * t0", "t5 = t0 * (2.5)"]


def test_a_planar_arm_costs_a_fraction_of_the_same_arm_tilted():
    """The SMART3-S2's joints are parallel and its offsets lie in their plane: out-of-plane motion,
    a pure offset's rotation and zero inertia products fold away. Tilting every placement by a
    small general rotation keeps the dynamics' size but defeats the folding."""
    chain = compile_model(load_robot().model)
    tilt = pin.exp3(np.array([1e-3, 2e-3, -1e-3]))
    tilted = dataclasses.replace(chain, rotation=np.array([tilt @ R for R in chain.rotation]))
    planar, general = generate(chain).count("\n"), generate(tilted).count("\n")
    assert planar < 0.5 * general, (planar, general)


def test_a_mass_scale_reuses_the_robot_code_with_other_parameters():
    model = load_robot().model
    nominal, heavier = for_model(model), for_model(with_mass_scale(model, 1.3))
    assert heavier.aba is nominal.aba and heavier.rnea is nominal.rnea
    np.testing.assert_allclose(heavier.P[:N_BODY * 3], 1.3 * nominal.P[:N_BODY * 3], rtol=1e-15)
    _check_against_pinocchio(with_mass_scale(model, 1.3), heavier, 5, seed=1)


def test_generated_modules_are_written_once_atomically_where_configured(tmp_path, monkeypatch):
    monkeypatch.setenv("ISM_ROBOT_CACHE_DIR", str(tmp_path / "cache"))
    chain = compile_model(load_robot().model)
    source = generate_point(chain, 2, (0.125, float(np.random.default_rng().uniform()), 0.0))  # new to this process
    module = load_generated(source)
    files = sorted(p.name for p in (tmp_path / "cache").iterdir() if p.is_file() and p.name != _cache.KEY_NAME)
    assert len(files) == 1 and files[0].startswith("ism_robot_generated_") and files[0].endswith(".py")
    assert (tmp_path / "cache" / files[0]).read_text() == source  # no temporary file left beside it
    assert load_generated(source) is module
    out = np.empty((1, 3))
    module.point(np.zeros((1, 3)), out)
    assert np.all(np.isfinite(out))


def test_an_unusable_default_cache_folder_falls_back_to_the_temporary_one(tmp_path, monkeypatch):
    blocker = tmp_path / "not_a_folder"
    blocker.write_text("")
    monkeypatch.delenv("ISM_ROBOT_CACHE_DIR", raising=False)
    monkeypatch.setenv("XDG_CACHE_HOME", str(blocker / "cache"))
    folder = dynamics.cache_folder()
    assert folder.is_dir() and blocker not in folder.parents


def test_an_unusable_configured_cache_folder_is_refused_naming_the_variable(tmp_path, monkeypatch):
    # The user's own choice is not replaced by another folder without a word (the review).
    blocker = tmp_path / "not_a_folder"
    blocker.write_text("")
    monkeypatch.setenv("ISM_ROBOT_CACHE_DIR", str(blocker / "cache"))
    with pytest.raises(InputError, match=r"ISM_ROBOT_CACHE_DIR=.*not_a_folder/cache cannot be the cache folder"):
        dynamics.cache_folder()
