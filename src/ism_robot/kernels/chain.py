"""A Pinocchio model taken apart into flat arrays: what the compiled layer knows of a robot.

The fast engine runs its whole loop in numba, where Pinocchio cannot be called. It therefore
takes the model apart once (joint placements, axes, inertias, armature, gravity) into a
:class:`Chain`; :mod:`.dynamics` generates the rigid-body algorithms of that chain. The tests
check them against Pinocchio at random states of every bundled robot; the reference engine
(``ism_robot.simulate``) keeps calling Pinocchio itself.

Supported: fixed-base chains of 1-dof revolute and prismatic joints (any axis), each joint's
parent earlier in the list (Pinocchio's order). A continuous joint (Pinocchio's unbounded
revolute, ``nq = 2``: cos and sin) is not: :func:`ism_robot.robot.load_robot` rebuilds it as a
revolute joint without position limits, so that q is a vector of angles and displacements.
Anything else raises ``NotImplementedError`` naming the joint, so that callers fall back to the
reference engine. :func:`compile_model` turns each joint frame so that the joint turns about, or
slides along, its z axis.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin


@dataclass(frozen=True)
class Chain:
    """Flat arrays of a serial/tree chain of 1-dof joints (index i = Pinocchio joint i + 1).

    Attributes
    ----------
    parent
        (n,) parent index, -1 for the base.
    kind
        (n,) :data:`REVOLUTE` (q an angle about the axis) or :data:`PRISMATIC` (q a displacement
        along it).
    rotation, translation
        (n, 3, 3), (n, 3): joint placement in the parent frame (x_parent = R x + p).
    axis
        (n, 3) unit joint axis in the joint frame: +z for every joint (see ``frame``).
    mass, com, inertia
        (n,), (n, 3), (n, 3, 3): body mass, centre of mass and rotational inertia about it, in
        the joint frame.
    armature
        (n,) rotor inertia added to the diagonal.
    gravity
        (3,) gravity vector in the world frame.
    frame
        (n, 3, 3): each joint frame of the chain in Pinocchio's joint frame (x_pinocchio =
        frame x_chain). :func:`compile_model` turns every joint frame so that its axis is +z
        (exactly, by a signed permutation, for axes along x, y or z), which the generated
        dynamics of :mod:`.dynamics` assume.
    """

    parent: np.ndarray
    kind: np.ndarray
    rotation: np.ndarray
    translation: np.ndarray
    axis: np.ndarray
    mass: np.ndarray
    com: np.ndarray
    inertia: np.ndarray
    armature: np.ndarray
    gravity: np.ndarray
    frame: np.ndarray

    @property
    def n(self) -> int:
        return self.parent.shape[0]


REVOLUTE, PRISMATIC = 0, 1
"""Values of :attr:`Chain.kind`."""

JOINT_KINDS = {
    **dict.fromkeys(("JointModelRX", "JointModelRY", "JointModelRZ", "JointModelRevoluteUnaligned"), REVOLUTE),
    **dict.fromkeys(("JointModelPX", "JointModelPY", "JointModelPZ", "JointModelPrismaticUnaligned"), PRISMATIC),
}
"""The Pinocchio joint models a chain takes (by ``shortname()``), each to its kind."""

CONTINUOUS = {"JointModelRUBX": "JointModelRX", "JointModelRUBY": "JointModelRY", "JointModelRUBZ": "JointModelRZ",
              "JointModelRevoluteUnboundedUnaligned": "JointModelRevoluteUnaligned"}
"""Pinocchio's continuous (unbounded revolute) joint models, each to the revolute one with the
same axis that :func:`ism_robot.robot.load_robot` rebuilds it as."""


def joint_axis(joint) -> np.ndarray:
    """The unit axis of a 1-dof revolute, continuous or prismatic joint model, in its frame: the
    angular (revolute) or linear (prismatic) part of its motion subspace, which is constant."""
    data = joint.createData()
    joint.calc(data, np.array([1.0, 0.0]) if joint.nq == 2 else np.zeros(1))  # cos, sin of 0 if continuous
    S = np.asarray(data.S, dtype=float).ravel()  # Pinocchio's (linear, angular) order
    return S[3:] if joint.shortname() in CONTINUOUS or JOINT_KINDS.get(joint.shortname()) == REVOLUTE else S[:3]


def compile_model(model: pin.Model) -> Chain:
    """Take a Pinocchio model apart into a :class:`Chain`.

    Raises
    ------
    NotImplementedError
        For a joint that is not a 1-dof revolute or prismatic one (continuous joints included:
        see the module's note), naming it.
    """
    n = model.njoints - 1
    parent, kind = np.empty(n, dtype=np.int64), np.empty(n, dtype=np.int64)
    rotation, translation = np.empty((n, 3, 3)), np.empty((n, 3))
    axis = np.empty((n, 3))
    mass, com, inertia = np.empty(n), np.empty((n, 3)), np.empty((n, 3, 3))
    for i in range(1, model.njoints):
        joint = model.joints[i]
        name = joint.shortname()
        if name not in JOINT_KINDS:
            why = (" (continuous: load it with ism_robot.load_robot, which rebuilds it as a revolute joint)"
                   if name in CONTINUOUS else "")
            raise NotImplementedError(f"joint '{model.names[i]}' is a {name}{why}; the compiled dynamics handle "
                                      "1-dof revolute and prismatic joints only")
        kind[i - 1], axis[i - 1] = JOINT_KINDS[name], joint_axis(joint)
        if joint.idx_v != i - 1:
            raise NotImplementedError(f"joint '{model.names[i]}': the compiled dynamics need joints in velocity order")
        parent[i - 1] = model.parents[i] - 1
        placement = model.jointPlacements[i]
        rotation[i - 1], translation[i - 1] = placement.rotation, placement.translation
        body = model.inertias[i]
        mass[i - 1], com[i - 1], inertia[i - 1] = body.mass, body.lever, body.inertia
    # Turn each joint frame so that its axis is +z: x_old = Q x_new, Q e_z = axis. The joint's
    # motion is then Rz(q) (Q^T R_u(q) Q = Rz(q)) or a shift q e_z (Q^T q u = q e_z), placements
    # become Q_parent^T R Q and Q_parent^T p, and the body's centre of mass and inertia Q^T c
    # and Q^T I Q.
    frame = np.stack([_frame_for_axis(u) for u in axis]) if n else np.empty((0, 3, 3))
    for i in range(n):
        turn_parent = frame[parent[i]] if parent[i] >= 0 else np.eye(3)
        rotation[i] = turn_parent.T @ rotation[i] @ frame[i]
        translation[i] = turn_parent.T @ translation[i]
        com[i] = frame[i].T @ com[i]
        inertia[i] = frame[i].T @ inertia[i] @ frame[i]
    axis[:] = (0.0, 0.0, 1.0)
    return Chain(parent, kind, rotation, translation, axis, mass, com, inertia,
                 np.array(model.armature, dtype=float), np.array(model.gravity.linear, dtype=float), frame)


def _frame_for_axis(axis: np.ndarray) -> np.ndarray:
    """A rotation Q with Q e_z = ``axis`` (unit): a signed permutation, exact, for +-x, +-y, +-z."""
    u = np.asarray(axis, dtype=float)
    principal = np.flatnonzero(u)
    if principal.size == 1 and abs(u[principal[0]]) == 1.0:
        k = int(principal[0])
        a, b = np.zeros(3), np.zeros(3)
        if u[k] > 0:  # (e_k+1, e_k+2, e_k), cyclic
            a[(k + 1) % 3], b[(k + 2) % 3] = 1.0, 1.0
        else:  # (e_k+2, e_k+1, -e_k)
            a[(k + 2) % 3], b[(k + 1) % 3] = 1.0, 1.0
        return np.column_stack([a, b, u])
    u = u / np.linalg.norm(u)
    helper = np.eye(3)[int(np.argmin(np.abs(u)))]
    a = np.cross(helper, u)
    a /= np.linalg.norm(a)
    return np.column_stack([a, np.cross(u, a), u])
