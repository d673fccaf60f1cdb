"""Robots: a URDF and its data file turned into a Pinocchio model plus transmission data.

The bundled robot is the COMAU SMART3-S2 restricted to vertical planar motion
(``urdf/smart3s2.urdf`` and ``urdf/smart3s2.toml``). What a URDF can hold (viscous and Coulomb
friction in ``<dynamics>``, effort limits in ``<limit>``) is read from the URDF; the data file
holds the rest (gear ratios, rotor inertia as ``model.armature``) and may override friction or
limits of a URDF that has none.

Joints: revolute, prismatic and continuous ones, about or along any axis; the state q holds one
coordinate per joint, an angle (rad) or a displacement (m), and "torque" means force (N) for a
prismatic joint. A continuous joint, which Pinocchio models as an unbounded revolute joint with
(cos, sin) as its coordinates (``nq = 2``), is rebuilt as a revolute joint about the same axis
without position limits (:func:`continuous_as_revolute`): its coordinate is the angle itself,
unwrapped, and the dynamics are the same at every angle. Other joint types (floating, planar,
spherical, helical, composite, mimic, ...) are refused by name when the URDF is loaded.
"""

from __future__ import annotations

import contextlib
import math
import os
import sys
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pinocchio as pin

from ._io import read_toml, regular_file
from .errors import InputError, counted
from .kernels.chain import CONTINUOUS, JOINT_KINDS, PRISMATIC, joint_axis

DEFAULT_ROBOT = "smart3s2"
_DATA_KEYS = {
    "urdf",
    "tool_frame",
    "gear_ratio",
    "armature",
    "viscous_friction",
    "coulomb_friction",
    "torque_limit",
    "provenance",
    "package_dirs",
}


def bundled_urdf_dir() -> Path:
    """Folder of the bundled robot descriptions (inside the wheel, or the source tree's ``urdf/``)."""
    here = Path(__file__).resolve().parent
    for candidate in (here / "urdf", here.parents[1] / "urdf"):
        if (candidate / f"{DEFAULT_ROBOT}.urdf").is_file():
            return candidate
    raise FileNotFoundError("the bundled urdf/ folder is missing from this installation")


@dataclass(frozen=True, eq=False)
class Robot:
    """A fixed-base serial arm: Pinocchio model plus the data a URDF does not carry.

    Attributes
    ----------
    name
        Robot name (the URDF's).
    model
        ``pinocchio.Model`` with ``armature`` set (joint-side rotor inertia).
    urdf_path
        The URDF it was built from.
    gear_ratio
        Kr, shape (n,): motor angle = Kr * joint coordinate (rad/rad, or rad/m for a prismatic
        joint).
    viscous_friction
        Fv diagonal, shape (n,), N m s/rad (N s/m for a prismatic joint), joint side.
    coulomb_friction
        Fs diagonal, shape (n,), N m (N for a prismatic joint), joint side.
    torque_limit
        Link-side peak torques, shape (n,), N m (N for a prismatic joint; used only by optional
        saturation).
    tool_frame
        Name of the tool-point frame.
    """

    name: str
    model: pin.Model
    urdf_path: Path
    gear_ratio: np.ndarray
    viscous_friction: np.ndarray
    coulomb_friction: np.ndarray
    torque_limit: np.ndarray
    tool_frame: str
    data_path: Path | None = None
    provenance: dict = field(default_factory=dict)
    package_dirs: tuple[str, ...] = ()  # where package:// mesh names resolve (visual geometry)

    @property
    def nv(self) -> int:
        """Number of joints."""
        return self.model.nv

    @property
    def tool_frame_id(self) -> int:
        """Pinocchio frame index of the tool point."""
        return self.model.getFrameId(self.tool_frame)

    def mean_inertia_diagonal(self) -> np.ndarray:
        """Constant part of diag B(q) of this robot's model (:func:`mean_inertia_diagonal`)."""
        return mean_inertia_diagonal(self.model)

    def tool_position(self, q: np.ndarray) -> np.ndarray:
        """Tool-point position(s) in the world frame.

        Parameters
        ----------
        q
            Joint coordinates (angles, displacements), shape (n,) or (N, n).

        Returns
        -------
        numpy.ndarray
            Shape (3,) or (N, 3), metres.
        """
        q = np.asarray(q, dtype=float)
        data = self.model.createData()
        fid = self.tool_frame_id
        rows = np.atleast_2d(q)
        out = np.empty((rows.shape[0], 3))
        for i, qi in enumerate(rows):
            pin.framesForwardKinematics(self.model, data, qi)
            out[i] = data.oMf[fid].translation
        return out[0] if q.ndim == 1 else out


def mean_inertia_diagonal(model: pin.Model) -> np.ndarray:
    """Constant part of diag B(q): its mean over a full turn of every revolute joint, with every
    prismatic joint at its :func:`home_configuration` coordinate.

    B_jj = S_j^T Ic_j S_j + armature_j, with Ic_j the composite inertia of the subtree beyond
    joint j in its frame, which depends on the angles of that subtree only. Ic_j = I_j + the sum
    over its children c of X_c(q_c)^T Ic_c X_c(q_c), linear in Ic_c, with Ic_c independent of q_c:
    so over independent uniform angles the mean of Ic_j follows the same recursion with each
    child's transform averaged, E[X^T M X] over q_c, which is a trigonometric polynomial of
    degree 2 in q_c and is averaged exactly by 4 equispaced angles. That is 4 kinematic passes
    and O(n) small products, where a grid over every angle would take 4^(n-1) CRBA calls. A
    prismatic coordinate enters B as a polynomial with no mean to take: B is taken where the arm
    starts from. For the SMART3-S2 this is (gamma3, gamma2, gamma1), the paper's nominal inertia
    B-bar of the decentralized loop.

    Parameters
    ----------
    model
        A fixed-base tree of 1-dof joints (armature included in B).

    Returns
    -------
    numpy.ndarray
        Shape (n,), kg m^2 (kg for a prismatic joint), joint side.
    """
    data = model.createData()
    home = home_configuration(model)
    angles = np.arange(4) * (np.pi / 2)
    prismatic = [_is_prismatic(model, v) for v in range(model.nv)]
    # Each joint's transform to its parent at each of the 4 angles (prismatic joints: at home).
    to_child = [[None] * model.njoints for _ in angles]
    for k, angle in enumerate(angles):
        q = np.where(prismatic, home, angle)
        pin.forwardKinematics(model, data, q)
        for i in range(1, model.njoints):
            to_child[k][i] = data.liMi[i].inverse().action  # parent-frame motion -> child frame
    composite = [None] + [np.array(model.inertias[i].matrix()) for i in range(1, model.njoints)]
    for i in range(model.njoints - 1, 0, -1):  # Pinocchio numbers every parent before its children
        parent = model.parents[i]
        if parent > 0:
            poses = [to_child[0][i]] if prismatic[model.joints[i].idx_v] else [to_child[k][i] for k in range(4)]
            composite[parent] = composite[parent] + sum(X.T @ composite[i] @ X for X in poses) / len(poses)
    diagonal = np.empty(model.nv)
    for i in range(1, model.njoints):
        v = model.joints[i].idx_v
        axis = joint_axis(model.joints[i])
        S = np.concatenate([axis, np.zeros(3)] if prismatic[v] else [np.zeros(3), axis])
        diagonal[v] = S @ composite[i] @ S + model.armature[v]
    return diagonal


def home_configuration(model: pin.Model) -> np.ndarray:
    """Where a move of the arm starts from: q = 0, but the middle of a joint's position limits
    for a joint whose limits exclude 0.

    Parameters
    ----------
    model
        A fixed-base chain of 1-dof joints (``nq = nv``).

    Returns
    -------
    numpy.ndarray
        Shape (n,).
    """
    lower, upper = np.array(model.lowerPositionLimit, dtype=float), np.array(model.upperPositionLimit, dtype=float)
    home = np.zeros(model.nq)
    outside = (lower > 0) | (upper < 0)  # a continuous joint's (-inf, inf) never is
    home[outside] = 0.5 * (lower[outside] + upper[outside])
    return home


def _is_prismatic(model: pin.Model, index: int) -> bool:
    """Whether the joint of velocity index ``index`` slides (a chain's joint index + 1)."""
    return JOINT_KINDS.get(model.joints[index + 1].shortname()) == PRISMATIC


def prismatic_joints(model: pin.Model) -> list[int]:
    """The joints that slide, numbered from 1 as the tables number them (their coordinates are in
    m, their torques in N)."""
    return [v + 1 for v in range(model.nv) if _is_prismatic(model, v)]


def _vector(data: dict, key: str, n: int, source: Path) -> np.ndarray | None:
    if key not in data:
        return None
    raw = data[key]
    items = raw if isinstance(raw, list) else [raw]
    if not isinstance(raw, list) or any(isinstance(x, bool) or not isinstance(x, (int, float)) for x in items):
        raise InputError(f"{source}: '{key}' must be an array of {counted(n, 'number')} (one per joint), got {raw!r}")
    value = np.asarray(raw, dtype=float)
    if value.shape != (n,):
        raise InputError(f"{source}: '{key}' must have {counted(n, 'entry', 'entries')} (one per joint), "
                         f"got shape {value.shape}")
    if not np.all(np.isfinite(value)):
        raise InputError(f"{source}: '{key}' must be finite")
    return value


def _read_data_file(path: Path) -> dict:
    data = read_toml(path, "robot data file")
    unknown = sorted(set(data) - _DATA_KEYS)
    if unknown:
        raise InputError(f"robot data file {path}: unknown key(s) {unknown}; known: {sorted(_DATA_KEYS)}")
    for key in ("urdf", "tool_frame"):
        if key in data and not (isinstance(data[key], str) and data[key]):
            raise InputError(f"robot data file {path}: '{key}' must be a non-empty string "
                             f"({'a path to the URDF' if key == 'urdf' else 'a frame name'}), got {data[key]!r}")
    dirs = data.get("package_dirs", [])
    if not isinstance(dirs, list) or not all(isinstance(d, str) and d for d in dirs):
        raise InputError(f"robot data file {path}: 'package_dirs' must be an array of folder paths (relative to the "
                         f"file; each holds package://NAME/ meshes as NAME/), got {dirs!r}")
    if "provenance" in data and not isinstance(data["provenance"], dict):
        raise InputError(f"robot data file {path}: 'provenance' must be a table, got {data['provenance']!r}")
    return data


def _build_model(urdf: Path) -> pin.Model:
    regular_file(urdf, "URDF")
    _check_urdf_xml(urdf)
    with native_stderr() as said:  # urdfdom prints its reasons on the process's stderr, in C++
        try:
            model = pin.buildModelFromUrdf(str(urdf))
            failure = None
        except (RuntimeError, ValueError) as exc:
            failure = exc
    if failure is not None:
        reasons = [line.split(":", 1)[1].strip() for line in said() if line.startswith("Error:")]
        reason = f"{'; '.join(reasons)} (urdfdom)" if reasons else str(failure)
        raise InputError(f"URDF {urdf} does not parse: {reason}") from failure
    check_joints(model, urdf)
    return continuous_as_revolute(model)


@contextlib.contextmanager
def native_stderr():
    """Collect what native code writes to file descriptor 2 in the block, instead of the
    terminal; yields a function returning those lines (after the block)."""
    import tempfile

    sys.stderr.flush()
    saved = os.dup(2)
    lines: list[str] = []
    with tempfile.TemporaryFile() as sink:
        os.dup2(sink.fileno(), 2)
        try:
            yield lambda: lines
        finally:
            os.dup2(saved, 2)
            os.close(saved)
            sink.seek(0)
            lines.extend(sink.read(1 << 20).decode(errors="replace").splitlines())


def _check_urdf_xml(urdf: Path) -> None:
    """Refuse mimic joints (Pinocchio's model ignores ``<mimic>``, so the joint would move freely),
    a ``<dynamics>`` damping or friction or a ``<limit>`` effort that is not a finite,
    non-negative number (a run would take it as given, or Pinocchio refuse it without the joint's
    name), an ``<axis>`` that is zero or not finite, naming the joint, and a link ``<mass>`` that
    is not a finite number from 0 to :data:`MAX_LINK_MASS_KG` or an ``<inertia>`` that is not a
    finite positive semi-definite matrix, naming the link."""
    import xml.etree.ElementTree as ET

    try:
        root = ET.parse(urdf).getroot()
    except (ET.ParseError, OSError) as exc:
        raise InputError(f"URDF {urdf} does not parse: {exc}") from exc
    for joint in root.iter("joint"):
        for tag, attribute in (("dynamics", "damping"), ("dynamics", "friction"), ("limit", "effort")):
            read = _number(joint.find(tag), attribute)
            if read is None:
                continue
            text, value = read
            if not (math.isfinite(value) and value >= 0):
                raise InputError(f"URDF {urdf}: <{tag} {attribute}> of joint '{joint.get('name')}' ({text!r}) must be "
                                 "a finite, non-negative number")
        axis = joint.find("axis")
        if axis is not None and axis.get("xyz") is not None:
            try:
                xyz = [float(x) for x in axis.get("xyz").split()]
            except ValueError:
                xyz = []
            if len(xyz) != 3 or not all(math.isfinite(x) for x in xyz) or not any(xyz):
                raise InputError(f"URDF {urdf}: <axis xyz> of joint '{joint.get('name')}' ({axis.get('xyz')!r}) must "
                                 "be three finite numbers, not all zero")
        mimic = joint.find("mimic")
        if mimic is not None:
            raise InputError(
                f"URDF {urdf}: joint '{joint.get('name')}' mimics joint '{mimic.get('joint')}'; mimic joints are "
                "not supported (the model would let the mimicking joint move freely): make it fixed or an "
                "independent joint"
            )
    for link in root.iter("link"):
        if link.find("inertial") is None:
            continue
        read = _number(link.find("inertial/mass"), "value")
        if read is None:  # (urdfdom reads the inertial as none at all, silently)
            raise InputError(f"URDF {urdf}: the <inertial> of link '{link.get('name')}' has no <mass value>")
        text, value = read
        # urdfdom reads a mass that is not a number as no inertial at all (a massless link), silently.
        if not (math.isfinite(value) and 0 <= value <= MAX_LINK_MASS_KG):
            raise InputError(f"URDF {urdf}: <mass value> of link '{link.get('name')}' ({text!r}) must be a finite, "
                             f"non-negative number of kg, at most {MAX_LINK_MASS_KG:g}")
        _check_link_inertia(urdf, link)


_INERTIA_ATTRIBUTES = ("ixx", "ixy", "ixz", "iyy", "iyz", "izz")


def _check_link_inertia(urdf: Path, link) -> None:
    """A link's ``<inertia>``: six finite numbers (urdfdom reads one that is not as no inertial at
    all, silently; Pinocchio refuses a negative one without the link's name) forming a positive
    semi-definite matrix (an indefinite one has no body, yet can give a B(q) that looks fine)."""
    element = link.find("inertial/inertia")
    if element is None:
        return
    values = {}
    for attribute in _INERTIA_ATTRIBUTES:
        read = _number(element, attribute)
        text, value = read if read is not None else ("(missing)", math.nan)
        if not math.isfinite(value):
            raise InputError(f"URDF {urdf}: <inertia {attribute}> of link '{link.get('name')}' ({text!r}) must be a "
                             "finite number of kg m^2")
        values[attribute] = value
    v = values
    tensor = np.array([[v["ixx"], v["ixy"], v["ixz"]], [v["ixy"], v["iyy"], v["iyz"]], [v["ixz"], v["iyz"], v["izz"]]])
    smallest = float(np.linalg.eigvalsh(tensor)[0])
    if min(v["ixx"], v["iyy"], v["izz"]) < 0:  # (Pinocchio refuses any, without the link's name)
        smallest = min(smallest, v["ixx"], v["iyy"], v["izz"])
    if smallest < -1e-12 * max(1.0, float(np.max(np.abs(tensor)))) or min(v["ixx"], v["iyy"], v["izz"]) < 0:
        raise InputError(f"URDF {urdf}: <inertia> of link '{link.get('name')}' is not positive semi-definite (its "
                         f"smallest principal moment is {smallest:.4g} kg m^2): no body has it")


def _number(element, attribute: str) -> tuple[str, float] | None:
    """An XML attribute's text and its value (NaN if it is not a number); ``None`` if absent."""
    text = None if element is None else element.get(attribute)
    if text is None:
        return None
    try:
        return text, float(text)
    except ValueError:
        return text, math.nan


MAX_LINK_MASS_KG = 1e9
"""The largest link mass taken (kg): beyond it B(q) holds numbers whose sums lose the small terms."""


def _check_inertia(model: pin.Model, source: Path) -> None:
    """Every link mass non-negative and finite, and B(q) (armature included) positive definite."""
    for i, inertia in enumerate(model.inertias[1:], start=1):
        if not (np.isfinite(inertia.mass) and inertia.mass >= 0):
            raise InputError(f"{source}: link of joint '{model.names[i]}' has mass {inertia.mass:g} kg; "
                             "a mass must be finite and non-negative")
    data = model.createData()
    rng = np.random.default_rng(0)
    for _ in range(5):
        q = rng.uniform(-np.pi, np.pi, model.nq)
        B = pin.crba(model, data, q)
        B = np.triu(B) + np.triu(B, 1).T
        try:
            np.linalg.cholesky(B)
            ok = np.all(np.isfinite(B)) and np.linalg.cond(B) < 1e12
        except np.linalg.LinAlgError:
            ok = False
        if not ok:
            raise InputError(f"{source}: the mass matrix B(q) is singular, not positive definite or ill-conditioned "
                             f"(condition number at least 1e12) at q = {np.round(q, 3).tolist()}: a link without mass "
                             "and inertia (and no armature) leaves its joint's acceleration undefined, and masses or "
                             "inertias of very different scales make it lose precision")


# What a refused joint is, by parts of its Pinocchio name.
_REFUSED = ((("FreeFlyer",), "a floating joint (6 dof)"), (("Planar",), "a planar joint (3 dof)"),
            (("Spherical",), "a spherical joint (3 dof)"), (("Translation",), "a 3-dof translation joint"),
            (("Universal",), "a universal joint (2 dof)"), (("Composite",), "a composite joint"),
            (("Helical", "JointModelHX", "JointModelHY", "JointModelHZ"), "a helical joint (screw)"),
            (("Mimic",), "a mimic joint"), (("Ellipsoid",), "an ellipsoid joint"))


def check_joints(model: pin.Model, source: Path | str) -> None:
    """Refuse a model with a joint other than a revolute, continuous or prismatic one.

    Parameters
    ----------
    model
        The Pinocchio model of a URDF.
    source
        What it was read from, for the message.

    Raises
    ------
    InputError
        If the model has no joint, or naming every joint of another type and its Pinocchio type.
    """
    if model.nv == 0:
        raise InputError(f"URDF {source} has no actuated joint")
    refused = []
    for joint in model.joints[1:]:
        kind = joint.shortname()
        if kind not in JOINT_KINDS and kind not in CONTINUOUS:
            what = next((text for parts, text in _REFUSED if any(part in kind for part in parts)),
                        "not a revolute, continuous or prismatic joint")
            refused.append(f"'{model.names[joint.id]}' is {what} ({kind})")
    if refused:
        raise InputError(f"URDF {source}: joint {'; joint '.join(refused)}; only fixed-base arms of revolute, "
                         "continuous and prismatic joints are supported")


def continuous_as_revolute(model: pin.Model) -> pin.Model:
    """The model with every continuous joint rebuilt as a revolute joint without position limits.

    Pinocchio's continuous joint (an unbounded revolute one) has the configuration (cos q, sin q),
    ``nq = 2``; the revolute joint about the same axis has q itself, ``nq = 1``, with the same
    dynamics at every q. The rebuilt joint's position limits are (-inf, inf): q is the unwrapped
    angle, any real number. Everything else (joints, placements, inertias, frames, per-joint
    effort, velocity, friction and rotor data, gravity) is kept, under the same indices.

    Parameters
    ----------
    model
        A model that passed :func:`check_joints`.

    Returns
    -------
    pinocchio.Model
        ``model`` itself if it has no continuous joint, else a new model with ``nq = nv``.
    """
    joints = model.joints[1:]
    if not any(joint.shortname() in CONTINUOUS for joint in joints):
        return model
    rebuilt = pin.Model()
    rebuilt.name = model.name
    lower, upper, margin = [], [], []
    for joint in joints:
        kind, i, span = joint.shortname(), joint.id, slice(joint.idx_q, joint.idx_q + joint.nq)
        if kind in CONTINUOUS:
            revolute = getattr(pin, CONTINUOUS[kind])
            joint_model = revolute(joint_axis(joint)) if kind.endswith("Unaligned") else revolute()
            lower.append(-np.inf), upper.append(np.inf), margin.append(0.0)
        else:
            joint_model = joint
            lower.extend(model.lowerPositionLimit[span]), upper.extend(model.upperPositionLimit[span])
            margin.extend(np.asarray(getattr(model, "positionLimitMargin", np.zeros(model.nq)))[span])
        rebuilt.addJoint(model.parents[i], joint_model, model.jointPlacements[i], model.names[i])
        rebuilt.inertias[i] = model.inertias[i]
    for frame in model.frames[1:]:  # joint and frame indices are unchanged: the frames carry over
        rebuilt.addFrame(frame, False)  # their inertia is in the joints' already
    rebuilt.lowerPositionLimit, rebuilt.upperPositionLimit = np.array(lower), np.array(upper)
    if hasattr(model, "positionLimitMargin"):  # Pinocchio 4
        rebuilt.positionLimitMargin = np.array(margin)
    for key in _PER_VELOCITY:  # nv is unchanged
        if hasattr(model, key):
            setattr(rebuilt, key, np.array(getattr(model, key), dtype=float))
    rebuilt.gravity = model.gravity
    for name, q in dict(model.referenceConfigurations).items():
        rebuilt.referenceConfigurations[name] = configuration_angles(model, q)
    return rebuilt


# The per-velocity data of a model: effort, velocity and dry-friction bounds (Pinocchio 3 has one
# bound of each, Pinocchio 4 both and the older names as aliases), viscous friction, rotor data.
_PER_VELOCITY = ("effortLimit", "velocityLimit", "friction", "lowerEffortLimit", "upperEffortLimit",
                 "lowerVelocityLimit", "upperVelocityLimit", "lowerDryFrictionLimit", "upperDryFrictionLimit",
                 "damping", "armature", "rotorInertia", "rotorGearRatio")


def configuration_angles(model: pin.Model, q: np.ndarray) -> np.ndarray:
    """A configuration of ``model`` (continuous joints as (cos, sin)) as the coordinates of
    :func:`continuous_as_revolute`'s model: each continuous joint's angle atan2(sin, cos), in
    (-pi, pi]; the other coordinates as they are.

    Parameters
    ----------
    model
        A model that passed :func:`check_joints`.
    q
        Shape (model.nq,).

    Returns
    -------
    numpy.ndarray
        Shape (model.nv,).
    """
    q = np.asarray(q, dtype=float)
    return np.array([math.atan2(q[j.idx_q + 1], q[j.idx_q]) if j.shortname() in CONTINUOUS else q[j.idx_q]
                     for j in model.joints[1:]])


# Arms that example-robot-data ships: URDF under its robots/ folder, tool frame, joints locked.
EXAMPLE_ROBOTS = {
    "ur5": ("ur_description/urdf/ur5_robot.urdf", "tool0", ()),
    "panda": ("panda_description/urdf/panda.urdf", "panda_hand_tcp", ("panda_finger_joint1", "panda_finger_joint2")),
    "double_pendulum": ("double_pendulum_description/urdf/double_pendulum.urdf", "link2", ()),
}


def example_robots_dir() -> Path:
    """The robots/ folder of the installed example-robot-data package (offline)."""
    import importlib.metadata as md

    try:
        dist = md.distribution("example-robot-data")
    except md.PackageNotFoundError as exc:
        raise InputError("robot names other than 'smart3s2' need example-robot-data: "
                         "pip install example-robot-data") from exc
    folder = Path(dist.locate_file("cmeel.prefix/share/example-robot-data/robots"))
    if not folder.is_dir():
        raise InputError(f"example-robot-data is installed but its robots are not at {folder}")
    return folder


def available_robots() -> list[str]:
    """Names :func:`load_robot` accepts."""
    return [DEFAULT_ROBOT, *EXAMPLE_ROBOTS]


def urdf_friction(model: pin.Model, attribute: str, urdf: Path | str) -> np.ndarray:
    """A URDF's ``<dynamics damping>`` (``attribute = "damping"``) or ``friction`` per joint,
    checked finite and non-negative (as the data file's friction is).

    Raises
    ------
    InputError
        Naming the URDF, the joint and the value.
    """
    values = np.array(getattr(model, attribute), dtype=float)
    bad = [j for j in range(model.nv) if not (np.isfinite(values[j]) and values[j] >= 0)]
    if bad:
        joints = ", ".join(f"'{model.names[_joint_of_velocity(model, j)]}' ({values[j]:g})" for j in bad)
        raise InputError(f"URDF {urdf}: <dynamics {attribute}> of joint {joints} must be a finite, non-negative "
                         "number")
    return values


def urdf_torque_limit(model: pin.Model, urdf: Path | str) -> np.ndarray:
    """A URDF's ``<limit effort>`` per joint; ``effort="0"`` (what URDFs write for "not given")
    is no limit, ``inf`` (saturation then refuses the joint by name: see
    :func:`ism_robot.control.factory.make`).

    Raises
    ------
    InputError
        For a negative or NaN effort, naming the URDF and the joint.
    """
    effort = np.array(model.effortLimit, dtype=float)
    bad = [j for j in range(model.nv) if np.isnan(effort[j]) or effort[j] < 0]
    if bad:
        joints = ", ".join(f"'{model.names[_joint_of_velocity(model, j)]}' ({effort[j]:g})" for j in bad)
        raise InputError(f"URDF {urdf}: <limit effort> of joint {joints} must be a non-negative number")
    return np.where(effort > 0, effort, np.inf)


def _joint_of_velocity(model: pin.Model, v: int) -> int:
    """The joint whose velocity index is ``v`` (1-dof joints)."""
    return next(i for i in range(1, model.njoints) if model.joints[i].idx_v == v)


def _example_robot(name: str) -> Robot:
    relative, tool, locked = EXAMPLE_ROBOTS[name]
    urdf = example_robots_dir() / relative
    model = pin.buildModelFromUrdf(str(urdf))
    if locked:
        # The gripper's fingers are not part of the arm's motion control: lock them open.
        ids = [model.getJointId(j) for j in locked]
        model = pin.buildReducedModel(model, ids, pin.neutral(model))
    check_joints(model, urdf)
    model = continuous_as_revolute(model)
    _check_inertia(model, urdf)
    n = model.nv
    return Robot(
        name=name,
        model=model,
        urdf_path=urdf,
        gear_ratio=np.ones(n),  # no transmission data: direct drive
        viscous_friction=urdf_friction(model, "damping", urdf),
        coulomb_friction=urdf_friction(model, "friction", urdf),
        torque_limit=urdf_torque_limit(model, urdf),
        tool_frame=tool,
        provenance={"source": f"example-robot-data, {relative}", "gear_ratio": "none given: direct drive (Kr = 1)",
                    "locked_joints": list(locked)},
        package_dirs=(str(example_robots_dir().parents[1]),),
    )


def load_robot(name_or_path: str | Path | None = None, *, data: str | Path | None = None) -> Robot:
    """Load a robot: the bundled SMART3-S2 by default, or a URDF file.

    Parameters
    ----------
    name_or_path
        ``None`` or ``"smart3s2"`` for the bundled robot; otherwise a path to a ``.urdf`` file or
        to a robot data file (``.toml``) that names its URDF.
    data
        Optional data file (TOML) with ``gear_ratio``, ``armature``, ``tool_frame`` and optional
        friction and limit overrides. For a bare URDF without one: direct drive (Kr = 1), no
        armature, friction and limits from the URDF, the last frame as tool point.

    Returns
    -------
    Robot

    Raises
    ------
    InputError
        If a file does not exist or does not parse, a key is unknown or an array has the wrong
        size.
    """
    if name_or_path is not None and str(name_or_path) in EXAMPLE_ROBOTS and data is None:
        return _example_robot(str(name_or_path))
    if name_or_path is None or str(name_or_path) == DEFAULT_ROBOT:
        data_path = bundled_urdf_dir() / f"{DEFAULT_ROBOT}.toml"
        urdf_path = None
    else:
        path = Path(name_or_path)
        if path.suffix == ".toml":
            data_path, urdf_path = path, None
        else:
            urdf_path = path.resolve()  # a result names it wherever it is read from
            data_path = Path(data) if data is not None else None
            if urdf_path.suffix != ".urdf" and not urdf_path.exists():
                raise InputError(f"unknown robot '{name_or_path}': not one of {available_robots()} "
                                 "and not an existing URDF file")
    if data is not None:
        data_path = Path(data)

    values: dict = {}
    if data_path is not None:
        values = _read_data_file(data_path)
        if urdf_path is None:
            if "urdf" not in values:
                raise InputError(f"robot data file {data_path} names no 'urdf'")
            urdf_path = (data_path.parent / values["urdf"]).resolve()
    assert urdf_path is not None

    model = _build_model(urdf_path)
    n = model.nv
    source = data_path if data_path is not None else urdf_path

    armature = _vector(values, "armature", n, source)
    if armature is not None:
        if np.any(armature < 0):
            raise InputError(f"{source}: 'armature' must be non-negative")
        model.armature = armature
    _check_inertia(model, source)
    gear = _vector(values, "gear_ratio", n, source)
    if gear is None:
        gear = np.ones(n)
    if np.any(gear <= 0):
        raise InputError(f"{source}: 'gear_ratio' must be positive")
    viscous = _vector(values, "viscous_friction", n, source)
    coulomb = _vector(values, "coulomb_friction", n, source)
    limit = _vector(values, "torque_limit", n, source)
    for key, value in (("viscous_friction", viscous), ("coulomb_friction", coulomb)):
        if value is not None and np.any(value < 0):
            raise InputError(f"{source}: '{key}' must be non-negative, got {value.tolist()}")
    if limit is not None and np.any(limit <= 0):
        raise InputError(f"{source}: 'torque_limit' must be positive (a peak torque per joint), got {limit.tolist()}")
    tool_frame = values.get("tool_frame", model.frames[len(model.frames) - 1].name)
    if not model.existFrame(tool_frame):
        raise InputError(f"{source}: tool_frame '{tool_frame}' is not a frame of {urdf_path}")
    return Robot(
        name=model.name,
        model=model,
        urdf_path=urdf_path,
        gear_ratio=gear,
        viscous_friction=urdf_friction(model, "damping", urdf_path) if viscous is None else viscous,
        coulomb_friction=urdf_friction(model, "friction", urdf_path) if coulomb is None else coulomb,
        torque_limit=urdf_torque_limit(model, urdf_path) if limit is None else limit,
        tool_frame=tool_frame,
        data_path=data_path,
        provenance=dict(values.get("provenance", {})),
        package_dirs=tuple(str((data_path.parent / d).resolve()) for d in values.get("package_dirs", [])),
    )
