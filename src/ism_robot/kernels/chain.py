"""A Pinocchio model compiled to flat arrays, and rigid-body algorithms on them in numba.

The fast engine runs its whole loop in numba, where Pinocchio cannot be called. It therefore
takes the model apart once (joint placements, axes, inertias, armature, gravity) and evaluates
the same algorithms on those numbers: the recursive Newton-Euler algorithm (:func:`rnea`, and
:func:`mass_matrix` from it), forward dynamics through M and Cholesky (:func:`forward_dynamics`)
and, in O(n), the articulated-body algorithm (:func:`aba`). The tests check each against
Pinocchio at random states of every bundled robot to 1e-12 relative to the numbers' size; the
reference engine (``ism_robot.simulate``) keeps calling Pinocchio itself.

Supported: fixed-base chains of 1-dof revolute joints (any axis), each joint's parent earlier
in the list (Pinocchio's order). Anything else raises ``NotImplementedError`` so that callers
fall back to the reference engine.
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np
import pinocchio as pin


@dataclass(frozen=True)
class Chain:
    """Flat arrays of a serial/tree chain of revolute joints (index i = Pinocchio joint i + 1).

    Attributes
    ----------
    parent
        (n,) parent index, -1 for the base.
    rotation, translation
        (n, 3, 3), (n, 3): joint placement in the parent frame (x_parent = R x + p).
    axis
        (n, 3) unit rotation axis in the joint frame.
    mass, com, inertia
        (n,), (n, 3), (n, 3, 3): body mass, centre of mass and rotational inertia about it, in
        the joint frame.
    armature
        (n,) rotor inertia added to the diagonal.
    gravity
        (3,) gravity vector in the world frame.
    """

    parent: np.ndarray
    rotation: np.ndarray
    translation: np.ndarray
    axis: np.ndarray
    mass: np.ndarray
    com: np.ndarray
    inertia: np.ndarray
    armature: np.ndarray
    gravity: np.ndarray

    @property
    def n(self) -> int:
        return self.parent.shape[0]

    def arrays(self) -> tuple:
        """The arrays in the order the kernels take them."""
        return (self.parent, self.rotation, self.translation, self.axis, self.mass, self.com,
                self.inertia, self.armature, self.gravity)


_AXES = {"JointModelRX": (1.0, 0.0, 0.0), "JointModelRY": (0.0, 1.0, 0.0), "JointModelRZ": (0.0, 0.0, 1.0)}


def compile_model(model: pin.Model) -> Chain:
    """Take a Pinocchio model apart into a :class:`Chain`.

    Raises
    ------
    NotImplementedError
        For joints other than 1-dof revolute ones.
    """
    n = model.njoints - 1
    parent = np.empty(n, dtype=np.int64)
    rotation, translation = np.empty((n, 3, 3)), np.empty((n, 3))
    axis = np.empty((n, 3))
    mass, com, inertia = np.empty(n), np.empty((n, 3)), np.empty((n, 3, 3))
    for i in range(1, model.njoints):
        joint = model.joints[i]
        kind = joint.shortname()
        if kind in _AXES:
            axis[i - 1] = _AXES[kind]
        elif kind == "JointModelRevoluteUnaligned":
            axis[i - 1] = np.asarray(joint.extract().axis).ravel()
        else:
            raise NotImplementedError(f"the fast engine handles revolute joints only, not {kind}")
        if joint.idx_v != i - 1:
            raise NotImplementedError("the fast engine needs joints in velocity order")
        parent[i - 1] = model.parents[i] - 1
        placement = model.jointPlacements[i]
        rotation[i - 1], translation[i - 1] = placement.rotation, placement.translation
        body = model.inertias[i]
        mass[i - 1], com[i - 1], inertia[i - 1] = body.mass, body.lever, body.inertia
    return Chain(parent, rotation, translation, axis, mass, com, inertia,
                 np.array(model.armature, dtype=float), np.array(model.gravity.linear, dtype=float))


def workspace(n: int) -> tuple[np.ndarray, ...]:
    """Scratch arrays (E, W, M, L, scratch) for the kernels, allocated once and reused."""
    return np.empty((n, 3, 3)), np.empty((n, 7, 3)), np.empty((n, n)), np.zeros((n, n)), np.empty((5, n))


@numba.njit(cache=True)
def joint_rotations(rotation, axis, q, E):
    """E[i] = (R_T[i] R_J(q_i))^T: the rotation from parent to joint-i coordinates, into ``E``."""
    for i in range(axis.shape[0]):
        ux, uy, uz = axis[i, 0], axis[i, 1], axis[i, 2]
        c, s = np.cos(q[i]), np.sin(q[i])
        t = 1.0 - c
        j00, j01, j02 = t * ux * ux + c, t * ux * uy - s * uz, t * ux * uz + s * uy
        j10, j11, j12 = t * ux * uy + s * uz, t * uy * uy + c, t * uy * uz - s * ux
        j20, j21, j22 = t * ux * uz - s * uy, t * uy * uz + s * ux, t * uz * uz + c
        RT = rotation[i]
        for row in range(3):
            r0, r1, r2 = RT[row, 0], RT[row, 1], RT[row, 2]
            E[i, 0, row] = r0 * j00 + r1 * j10 + r2 * j20
            E[i, 1, row] = r0 * j01 + r1 * j11 + r2 * j21
            E[i, 2, row] = r0 * j02 + r1 * j12 + r2 * j22
    return E


@numba.njit(cache=True)
def rnea(parent, rotation, translation, axis, mass, com, inertia, armature, gravity, q, v, a, use_gravity, tau,
         E, W, fresh=True):
    """Inverse dynamics tau = M(q) a + C(q, v) v + g(q) (g only if ``use_gravity``), into ``tau``.

    Featherstone's recursive Newton-Euler algorithm, spatial vectors in body coordinates. ``E``
    (n, 3, 3) and ``W`` (n, 7, 3) are scratch space from :func:`workspace`; with
    ``fresh=False`` the joint rotations already in ``E`` (same q) are reused. No allocation.
    """
    n = parent.shape[0]
    # W rows: 0 omega, 1 linear velocity, 2 angular acc, 3 linear acc, 4 moment, 5 force, 6 tmp
    gx, gy, gz = 0.0, 0.0, 0.0
    if use_gravity:
        gx, gy, gz = -gravity[0], -gravity[1], -gravity[2]
    if fresh:
        joint_rotations(rotation, axis, q, E)
    for i in range(n):
        ux, uy, uz = axis[i, 0], axis[i, 1], axis[i, 2]
        px, py, pz = translation[i, 0], translation[i, 1], translation[i, 2]
        p = parent[i]
        if p >= 0:
            pwx, pwy, pwz = W[p, 0, 0], W[p, 0, 1], W[p, 0, 2]
            plx, ply, plz = W[p, 1, 0], W[p, 1, 1], W[p, 1, 2]
            pdx, pdy, pdz = W[p, 2, 0], W[p, 2, 1], W[p, 2, 2]
            pax, pay, paz = W[p, 3, 0], W[p, 3, 1], W[p, 3, 2]
        else:
            pwx = pwy = pwz = plx = ply = plz = pdx = pdy = pdz = 0.0
            pax, pay, paz = gx, gy, gz
        # parent quantities moved to this origin (parent coordinates): v + w x r, a + dw x r
        lx, ly, lz = plx + pwy * pz - pwz * py, ply + pwz * px - pwx * pz, plz + pwx * py - pwy * px
        ax_, ay_, az_ = pax + pdy * pz - pdz * py, pay + pdz * px - pdx * pz, paz + pdx * py - pdy * px
        Ei = E[i]
        qd, qdd = v[i], a[i]
        wx = Ei[0, 0] * pwx + Ei[0, 1] * pwy + Ei[0, 2] * pwz + ux * qd
        wy = Ei[1, 0] * pwx + Ei[1, 1] * pwy + Ei[1, 2] * pwz + uy * qd
        wz = Ei[2, 0] * pwx + Ei[2, 1] * pwy + Ei[2, 2] * pwz + uz * qd
        vx = Ei[0, 0] * lx + Ei[0, 1] * ly + Ei[0, 2] * lz
        vy = Ei[1, 0] * lx + Ei[1, 1] * ly + Ei[1, 2] * lz
        vz = Ei[2, 0] * lx + Ei[2, 1] * ly + Ei[2, 2] * lz
        sx, sy, sz = ux * qd, uy * qd, uz * qd
        dwx = Ei[0, 0] * pdx + Ei[0, 1] * pdy + Ei[0, 2] * pdz + ux * qdd + (wy * sz - wz * sy)
        dwy = Ei[1, 0] * pdx + Ei[1, 1] * pdy + Ei[1, 2] * pdz + uy * qdd + (wz * sx - wx * sz)
        dwz = Ei[2, 0] * pdx + Ei[2, 1] * pdy + Ei[2, 2] * pdz + uz * qdd + (wx * sy - wy * sx)
        alx = Ei[0, 0] * ax_ + Ei[0, 1] * ay_ + Ei[0, 2] * az_ + (vy * sz - vz * sy)
        aly = Ei[1, 0] * ax_ + Ei[1, 1] * ay_ + Ei[1, 2] * az_ + (vz * sx - vx * sz)
        alz = Ei[2, 0] * ax_ + Ei[2, 1] * ay_ + Ei[2, 2] * az_ + (vx * sy - vy * sx)
        W[i, 0, 0], W[i, 0, 1], W[i, 0, 2] = wx, wy, wz
        W[i, 1, 0], W[i, 1, 1], W[i, 1, 2] = vx, vy, vz
        W[i, 2, 0], W[i, 2, 1], W[i, 2, 2] = dwx, dwy, dwz
        W[i, 3, 0], W[i, 3, 1], W[i, 3, 2] = alx, aly, alz
        # spatial inertia about the origin from (m, c, Ic):
        #   I (w, v) = (Ic w + m c x (w x c) + m c x v,  m (v + w x c))
        m = mass[i]
        cx, cy, cz = com[i, 0], com[i, 1], com[i, 2]
        Ic = inertia[i]
        # I a
        tx, ty, tz = dwy * cz - dwz * cy, dwz * cx - dwx * cz, dwx * cy - dwy * cx  # dw x c
        fax, fay, faz = m * (alx + tx), m * (aly + ty), m * (alz + tz)
        nax = Ic[0, 0] * dwx + Ic[0, 1] * dwy + Ic[0, 2] * dwz + m * ((cy * tz - cz * ty) + (cy * alz - cz * aly))
        nay = Ic[1, 0] * dwx + Ic[1, 1] * dwy + Ic[1, 2] * dwz + m * ((cz * tx - cx * tz) + (cz * alx - cx * alz))
        naz = Ic[2, 0] * dwx + Ic[2, 1] * dwy + Ic[2, 2] * dwz + m * ((cx * ty - cy * tx) + (cx * aly - cy * alx))
        # I v
        tx, ty, tz = wy * cz - wz * cy, wz * cx - wx * cz, wx * cy - wy * cx  # w x c
        fvx, fvy, fvz = m * (vx + tx), m * (vy + ty), m * (vz + tz)
        nvx = Ic[0, 0] * wx + Ic[0, 1] * wy + Ic[0, 2] * wz + m * ((cy * tz - cz * ty) + (cy * vz - cz * vy))
        nvy = Ic[1, 0] * wx + Ic[1, 1] * wy + Ic[1, 2] * wz + m * ((cz * tx - cx * tz) + (cz * vx - cx * vz))
        nvz = Ic[2, 0] * wx + Ic[2, 1] * wy + Ic[2, 2] * wz + m * ((cx * ty - cy * tx) + (cx * vy - cy * vx))
        # f = I a + v x* (I v),  v x* (n, f) = (w x n + v x f, w x f)
        W[i, 4, 0] = nax + (wy * nvz - wz * nvy) + (vy * fvz - vz * fvy)
        W[i, 4, 1] = nay + (wz * nvx - wx * nvz) + (vz * fvx - vx * fvz)
        W[i, 4, 2] = naz + (wx * nvy - wy * nvx) + (vx * fvy - vy * fvx)
        W[i, 5, 0] = fax + (wy * fvz - wz * fvy)
        W[i, 5, 1] = fay + (wz * fvx - wx * fvz)
        W[i, 5, 2] = faz + (wx * fvy - wy * fvx)
    for i in range(n - 1, -1, -1):
        tau[i] = axis[i, 0] * W[i, 4, 0] + axis[i, 1] * W[i, 4, 1] + axis[i, 2] * W[i, 4, 2] + armature[i] * a[i]
        p = parent[i]
        if p >= 0:
            Ei = E[i]
            # child -> parent: f_p = E^T f, n_p = E^T n + r x f_p
            fx = Ei[0, 0] * W[i, 5, 0] + Ei[1, 0] * W[i, 5, 1] + Ei[2, 0] * W[i, 5, 2]
            fy = Ei[0, 1] * W[i, 5, 0] + Ei[1, 1] * W[i, 5, 1] + Ei[2, 1] * W[i, 5, 2]
            fz = Ei[0, 2] * W[i, 5, 0] + Ei[1, 2] * W[i, 5, 1] + Ei[2, 2] * W[i, 5, 2]
            nx = Ei[0, 0] * W[i, 4, 0] + Ei[1, 0] * W[i, 4, 1] + Ei[2, 0] * W[i, 4, 2]
            ny = Ei[0, 1] * W[i, 4, 0] + Ei[1, 1] * W[i, 4, 1] + Ei[2, 1] * W[i, 4, 2]
            nz = Ei[0, 2] * W[i, 4, 0] + Ei[1, 2] * W[i, 4, 1] + Ei[2, 2] * W[i, 4, 2]
            px, py, pz = translation[i, 0], translation[i, 1], translation[i, 2]
            W[p, 5, 0] += fx
            W[p, 5, 1] += fy
            W[p, 5, 2] += fz
            W[p, 4, 0] += nx + (py * fz - pz * fy)
            W[p, 4, 1] += ny + (pz * fx - px * fz)
            W[p, 4, 2] += nz + (px * fy - py * fx)
    return tau


@numba.njit(cache=True)
def mass_matrix(parent, rotation, translation, axis, mass, com, inertia, armature, gravity, q, M, E, W, scratch,
                fresh=True):
    """M(q) column by column (RNEA with unit accelerations, no velocity, no gravity).

    ``scratch`` is (3, n): zero velocity, unit acceleration, column. ``fresh=False`` reuses the
    joint rotations in ``E``.
    """
    n = parent.shape[0]
    zero, unit, col = scratch[0], scratch[1], scratch[2]
    zero[:] = 0.0
    for j in range(n):
        unit[:] = 0.0
        unit[j] = 1.0
        rnea(parent, rotation, translation, axis, mass, com, inertia, armature, gravity, q, zero, unit, False, col,
             E, W, fresh and j == 0)
        for i in range(n):
            M[i, j] = col[i]
    return M


@numba.njit(cache=True)
def solve_spd(M, b, out, L, y):
    """Solve M x = b for symmetric positive definite M (Cholesky), into ``out``; L (n, n) and
    y (n,) are scratch."""
    n = M.shape[0]
    for i in range(n):
        for j in range(i + 1):
            s = M[i, j]
            for k in range(j):
                s -= L[i, k] * L[j, k]
            L[i, j] = np.sqrt(s) if i == j else s / L[j, j]
    for i in range(n):
        s = b[i]
        for k in range(i):
            s -= L[i, k] * y[k]
        y[i] = s / L[i, i]
    for i in range(n - 1, -1, -1):
        s = y[i]
        for k in range(i + 1, n):
            s -= L[k, i] * out[k]
        out[i] = s / L[i, i]
    return out


@numba.njit(cache=True)
def forward_dynamics(parent, rotation, translation, axis, mass, com, inertia, armature, gravity, q, v, tau, ddq,
                     E, W, M, L, scratch):
    """ddq = M(q)^-1 (tau - C(q, v) v - g(q)), into ``ddq``.

    Scratch: ``E``, ``W`` from :func:`workspace`; ``M``, ``L`` (n, n); ``scratch`` (5, n).
    """
    n = parent.shape[0]
    zero, bias = scratch[3], scratch[4]
    zero[:] = 0.0
    rnea(parent, rotation, translation, axis, mass, com, inertia, armature, gravity, q, v, zero, True, bias, E, W)
    mass_matrix(parent, rotation, translation, axis, mass, com, inertia, armature, gravity, q, M, E, W, scratch, False)
    for i in range(n):
        bias[i] = tau[i] - bias[i]
    return solve_spd(M, bias, ddq, L, scratch[3])


def aba_workspace(n: int) -> tuple[np.ndarray, ...]:
    """Scratch space of :func:`aba` for an n-joint chain, allocated once and reused.

    Returns
    -------
    tuple of numpy.ndarray
        ``(E, IA, velocity, bias_acceleration, bias_force, U, acceleration)``, per body i:

        - ``E`` (n, 3, 3): joint rotations, as in :func:`workspace` (:func:`joint_rotations`).
        - ``IA`` (n, 6, 6): articulated-body inertia about the joint origin in joint
          coordinates; the backward pass overwrites it.
        - ``velocity``, ``bias_acceleration`` (c = v x S qd), ``bias_force`` (articulated
          p^A), ``U`` (I^A S), ``acceleration``: (n, 6) spatial vectors.

        Spatial vectors and inertias are in (angular, linear) order, as in :func:`rnea`.
    """
    return (np.empty((n, 3, 3)), np.empty((n, 6, 6)), np.empty((n, 6)), np.empty((n, 6)), np.empty((n, 6)),
            np.empty((n, 6)), np.empty((n, 6)))


@numba.njit(cache=True, inline="always")
def _force_to_parent(E, i, px, py, pz, nx, ny, nz, fx, fy, fz):
    """A spatial force (moment n, force f) at joint i's origin in its coordinates, seen at the
    parent's origin in the parent's coordinates: f_p = E_i^T f, n_p = E_i^T n + p x f_p."""
    gx = E[i, 0, 0] * fx + E[i, 1, 0] * fy + E[i, 2, 0] * fz
    gy = E[i, 0, 1] * fx + E[i, 1, 1] * fy + E[i, 2, 1] * fz
    gz = E[i, 0, 2] * fx + E[i, 1, 2] * fy + E[i, 2, 2] * fz
    mx = E[i, 0, 0] * nx + E[i, 1, 0] * ny + E[i, 2, 0] * nz + (py * gz - pz * gy)
    my = E[i, 0, 1] * nx + E[i, 1, 1] * ny + E[i, 2, 1] * nz + (pz * gx - px * gz)
    mz = E[i, 0, 2] * nx + E[i, 1, 2] * ny + E[i, 2, 2] * nz + (px * gy - py * gx)
    return mx, my, mz, gx, gy, gz


@numba.njit(cache=True, inline="always")
def _motion_to_child(E, i, px, py, pz, wx, wy, wz, lx, ly, lz):
    """A spatial motion (angular w, linear l) at the parent's origin in the parent's
    coordinates, seen at joint i's origin in its coordinates: w_i = E_i w, l_i = E_i (l + w x p)."""
    lx, ly, lz = lx + (wy * pz - wz * py), ly + (wz * px - wx * pz), lz + (wx * py - wy * px)
    return (E[i, 0, 0] * wx + E[i, 0, 1] * wy + E[i, 0, 2] * wz,
            E[i, 1, 0] * wx + E[i, 1, 1] * wy + E[i, 1, 2] * wz,
            E[i, 2, 0] * wx + E[i, 2, 1] * wy + E[i, 2, 2] * wz,
            E[i, 0, 0] * lx + E[i, 0, 1] * ly + E[i, 0, 2] * lz,
            E[i, 1, 0] * lx + E[i, 1, 1] * ly + E[i, 1, 2] * lz,
            E[i, 2, 0] * lx + E[i, 2, 1] * ly + E[i, 2, 2] * lz)


@numba.njit(cache=True)
def aba(parent, rotation, translation, axis, mass, com, inertia, armature, gravity, q, v, tau, ddq, WS):
    """Forward dynamics ddq = M(q)^-1 (tau - C(q, v) v - g(q)) in O(n), into ``ddq``.

    Featherstone's articulated-body algorithm, spatial vectors in joint coordinates, as
    Pinocchio's ``aba``: the rotor inertia enters each joint's pivot,
    D_i = S_i^T I^A_i S_i + armature_i, and gravity is the base's acceleration -g. The same
    result as :func:`forward_dynamics` without forming or factorizing M.

    Parameters
    ----------
    parent, rotation, translation, axis, mass, com, inertia, armature, gravity
        The chain, :meth:`Chain.arrays`.
    q, v, tau
        (n,) joint positions, velocities and torques.
    ddq
        (n,) output; may be ``tau`` itself.
    WS
        Scratch from :func:`aba_workspace`. Nothing is allocated here.

    Returns
    -------
    numpy.ndarray
        ``ddq``.
    """
    # Whole-array views are taken once; inside the loops everything is indexed directly, which
    # measured ~12 % faster than taking per-body row views.
    E, IA, velocity, bias_acceleration, bias_force, U, acceleration = WS
    n = parent.shape[0]
    joint_rotations(rotation, axis, q, E)
    # Pass 1, base to tip: velocities, velocity-product accelerations c, rigid-body inertias and
    # bias forces v x* I v.
    for i in range(n):
        ux, uy, uz = axis[i, 0], axis[i, 1], axis[i, 2]
        px, py, pz = translation[i, 0], translation[i, 1], translation[i, 2]
        p = parent[i]
        if p >= 0:
            wx, wy, wz, vx, vy, vz = _motion_to_child(E, i, px, py, pz, velocity[p, 0], velocity[p, 1], velocity[p, 2],
                                                      velocity[p, 3], velocity[p, 4], velocity[p, 5])
        else:
            wx = wy = wz = vx = vy = vz = 0.0
        qd = v[i]
        sx, sy, sz = ux * qd, uy * qd, uz * qd
        wx, wy, wz = wx + sx, wy + sy, wz + sz
        velocity[i, 0], velocity[i, 1], velocity[i, 2] = wx, wy, wz
        velocity[i, 3], velocity[i, 4], velocity[i, 5] = vx, vy, vz
        # c = (w, v) x (S qd, 0) = (w x s, v x s)
        bias_acceleration[i, 0] = wy * sz - wz * sy
        bias_acceleration[i, 1] = wz * sx - wx * sz
        bias_acceleration[i, 2] = wx * sy - wy * sx
        bias_acceleration[i, 3] = vy * sz - vz * sy
        bias_acceleration[i, 4] = vz * sx - vx * sz
        bias_acceleration[i, 5] = vx * sy - vy * sx
        # Spatial inertia about the origin from (m, c, Ic), as in rnea:
        #   [[Ic - m [c]x [c]x, m [c]x], [-m [c]x, m 1]]
        m = mass[i]
        cx, cy, cz = com[i, 0], com[i, 1], com[i, 2]
        mcc = m * (cx * cx + cy * cy + cz * cz)
        IA[i, 0, 0] = inertia[i, 0, 0] + mcc - m * cx * cx
        IA[i, 1, 1] = inertia[i, 1, 1] + mcc - m * cy * cy
        IA[i, 2, 2] = inertia[i, 2, 2] + mcc - m * cz * cz
        IA[i, 0, 1], IA[i, 1, 0] = inertia[i, 0, 1] - m * cx * cy, inertia[i, 1, 0] - m * cy * cx
        IA[i, 0, 2], IA[i, 2, 0] = inertia[i, 0, 2] - m * cx * cz, inertia[i, 2, 0] - m * cz * cx
        IA[i, 1, 2], IA[i, 2, 1] = inertia[i, 1, 2] - m * cy * cz, inertia[i, 2, 1] - m * cz * cy
        IA[i, 0, 3], IA[i, 0, 4], IA[i, 0, 5] = 0.0, -m * cz, m * cy
        IA[i, 1, 3], IA[i, 1, 4], IA[i, 1, 5] = m * cz, 0.0, -m * cx
        IA[i, 2, 3], IA[i, 2, 4], IA[i, 2, 5] = -m * cy, m * cx, 0.0
        for r in range(3):
            for k in range(3):
                IA[i, k + 3, r] = IA[i, r, k + 3]
                IA[i, r + 3, k + 3] = m if r == k else 0.0
        # p^A = v x* (I v),  v x* (n, f) = (w x n + v x f, w x f)
        tx, ty, tz = wy * cz - wz * cy, wz * cx - wx * cz, wx * cy - wy * cx  # w x c
        fx, fy, fz = m * (vx + tx), m * (vy + ty), m * (vz + tz)
        nx = (inertia[i, 0, 0] * wx + inertia[i, 0, 1] * wy + inertia[i, 0, 2] * wz
              + m * ((cy * tz - cz * ty) + (cy * vz - cz * vy)))
        ny = (inertia[i, 1, 0] * wx + inertia[i, 1, 1] * wy + inertia[i, 1, 2] * wz
              + m * ((cz * tx - cx * tz) + (cz * vx - cx * vz)))
        nz = (inertia[i, 2, 0] * wx + inertia[i, 2, 1] * wy + inertia[i, 2, 2] * wz
              + m * ((cx * ty - cy * tx) + (cx * vy - cy * vx)))
        bias_force[i, 0] = (wy * nz - wz * ny) + (vy * fz - vz * fy)
        bias_force[i, 1] = (wz * nx - wx * nz) + (vz * fx - vx * fz)
        bias_force[i, 2] = (wx * ny - wy * nx) + (vx * fy - vy * fx)
        bias_force[i, 3] = wy * fz - wz * fy
        bias_force[i, 4] = wz * fx - wx * fz
        bias_force[i, 5] = wx * fy - wy * fx
    # Pass 2, tip to base: articulated inertias and bias forces, each body's handed to its parent.
    for i in range(n - 1, -1, -1):
        ux, uy, uz = axis[i, 0], axis[i, 1], axis[i, 2]
        for r in range(6):
            U[i, r] = IA[i, r, 0] * ux + IA[i, r, 1] * uy + IA[i, r, 2] * uz  # S = (u, 0)
        D = ux * U[i, 0] + uy * U[i, 1] + uz * U[i, 2] + armature[i]
        u_i = tau[i] - (ux * bias_force[i, 0] + uy * bias_force[i, 1] + uz * bias_force[i, 2])
        ddq[i] = u_i  # held here until pass 3 (tau[i] is read already, so ddq may alias tau)
        p = parent[i]
        if p < 0:
            continue
        # I^a = I^A - U U^T / D (in place), p^a = p^A + I^a c + U u / D
        for r in range(6):
            Ur = U[i, r] / D
            for k in range(6):
                IA[i, r, k] -= Ur * U[i, k]
        for r in range(6):
            bias_force[i, r] += (IA[i, r, 0] * bias_acceleration[i, 0] + IA[i, r, 1] * bias_acceleration[i, 1]
                                 + IA[i, r, 2] * bias_acceleration[i, 2] + IA[i, r, 3] * bias_acceleration[i, 3]
                                 + IA[i, r, 4] * bias_acceleration[i, 4] + IA[i, r, 5] * bias_acceleration[i, 5]
                                 + U[i, r] * (u_i / D))
        px, py, pz = translation[i, 0], translation[i, 1], translation[i, 2]
        nx, ny, nz, fx, fy, fz = _force_to_parent(E, i, px, py, pz, bias_force[i, 0], bias_force[i, 1],
                                                  bias_force[i, 2], bias_force[i, 3], bias_force[i, 4],
                                                  bias_force[i, 5])
        bias_force[p, 0] += nx
        bias_force[p, 1] += ny
        bias_force[p, 2] += nz
        bias_force[p, 3] += fx
        bias_force[p, 4] += fy
        bias_force[p, 5] += fz
        # I^A_p += X^T I^a X, X the motion transform parent -> child. X^T is the force transform,
        # so K = X^T I^a column by column (in place), then X^T K^T = X^T I^a X column by column,
        # column j of K^T being row j of K.
        for k in range(6):
            nx, ny, nz, fx, fy, fz = _force_to_parent(E, i, px, py, pz, IA[i, 0, k], IA[i, 1, k], IA[i, 2, k],
                                                      IA[i, 3, k], IA[i, 4, k], IA[i, 5, k])
            IA[i, 0, k], IA[i, 1, k], IA[i, 2, k], IA[i, 3, k], IA[i, 4, k], IA[i, 5, k] = nx, ny, nz, fx, fy, fz
        for j in range(6):
            nx, ny, nz, fx, fy, fz = _force_to_parent(E, i, px, py, pz, IA[i, j, 0], IA[i, j, 1], IA[i, j, 2],
                                                      IA[i, j, 3], IA[i, j, 4], IA[i, j, 5])
            IA[p, 0, j] += nx
            IA[p, 1, j] += ny
            IA[p, 2, j] += nz
            IA[p, 3, j] += fx
            IA[p, 4, j] += fy
            IA[p, 5, j] += fz
    # Pass 3, base to tip: a_i = X a_parent + c_i + S qdd_i, the base accelerating at -g.
    for i in range(n):
        ux, uy, uz = axis[i, 0], axis[i, 1], axis[i, 2]
        px, py, pz = translation[i, 0], translation[i, 1], translation[i, 2]
        p = parent[i]
        if p >= 0:
            awx, awy, awz, alx, aly, alz = _motion_to_child(E, i, px, py, pz, acceleration[p, 0], acceleration[p, 1],
                                                            acceleration[p, 2], acceleration[p, 3],
                                                            acceleration[p, 4], acceleration[p, 5])
        else:
            awx, awy, awz, alx, aly, alz = _motion_to_child(E, i, px, py, pz, 0.0, 0.0, 0.0, -gravity[0], -gravity[1],
                                                            -gravity[2])
        awx += bias_acceleration[i, 0]
        awy += bias_acceleration[i, 1]
        awz += bias_acceleration[i, 2]
        alx += bias_acceleration[i, 3]
        aly += bias_acceleration[i, 4]
        alz += bias_acceleration[i, 5]
        D = ux * U[i, 0] + uy * U[i, 1] + uz * U[i, 2] + armature[i]  # as in pass 2, cheaper than storing
        qdd = (ddq[i] - (U[i, 0] * awx + U[i, 1] * awy + U[i, 2] * awz + U[i, 3] * alx + U[i, 4] * aly
                         + U[i, 5] * alz)) / D
        ddq[i] = qdd
        acceleration[i, 0], acceleration[i, 1], acceleration[i, 2] = awx + ux * qdd, awy + uy * qdd, awz + uz * qdd
        acceleration[i, 3], acceleration[i, 4], acceleration[i, 5] = alx, aly, alz
    return ddq


@numba.njit(cache=True, nogil=True)
def point_positions(parent, rotation, translation, axis, qs, joint, point, out):
    """World positions of a point fixed to joint ``joint``'s frame, for each row of ``qs``.

    Parameters
    ----------
    qs
        (N, n) joint positions.
    joint
        0-based joint index (Pinocchio joint index - 1).
    point
        (3,) coordinates in that joint's frame.
    out
        (N, 3).
    """
    n = parent.shape[0]
    E = np.empty((n, 3, 3))
    Rw = np.empty((n, 3, 3))
    pw = np.empty((n, 3))
    for k in range(qs.shape[0]):
        joint_rotations(rotation, axis, qs[k], E)
        for i in range(n):
            p = parent[i]
            for a in range(3):
                for b in range(3):
                    # R_world_i = R_world_parent E_i^T
                    acc = 0.0
                    for c in range(3):
                        acc += (Rw[p, a, c] if p >= 0 else (1.0 if a == c else 0.0)) * E[i, b, c]
                    Rw[i, a, b] = acc
                acc = pw[p, a] if p >= 0 else 0.0
                for c in range(3):
                    acc += (Rw[p, a, c] if p >= 0 else (1.0 if a == c else 0.0)) * translation[i, c]
                pw[i, a] = acc
        for a in range(3):
            acc = pw[joint, a]
            for c in range(3):
                acc += Rw[joint, a, c] * point[c]
            out[k, a] = acc
    return out


def tool_tracker(robot):
    """``track(qs, out)``: the tool point's world positions (N, 3) for the configurations ``qs``
    (N, n, C-contiguous) into ``out``, with the robot's compiled chain (built once here).

    Raises
    ------
    NotImplementedError
        If the chain does not compile or the tool frame is not attached to a joint.
    """
    chain = compile_model(robot.model)
    frame = robot.model.frames[robot.tool_frame_id]
    if frame.parentJoint < 1:
        raise NotImplementedError("the tool frame is not attached to a joint")
    joint, point = frame.parentJoint - 1, np.array(frame.placement.translation, dtype=float)

    def track(qs: np.ndarray, out: np.ndarray) -> np.ndarray:
        return point_positions(chain.parent, chain.rotation, chain.translation, chain.axis, qs, joint, point, out)

    return track


def tool_positions(robot, qs: np.ndarray) -> np.ndarray:
    """Tool-point positions for many configurations, (N, 3), with the compiled chain."""
    qs = np.ascontiguousarray(qs, dtype=float)
    return tool_tracker(robot)(qs, np.empty((qs.shape[0], 3)))


def empty_chain() -> tuple:
    """The arrays of a chain of no joints: the controller argument of a strategy that evaluates
    no model (Mode 1 with the plain index)."""
    return (np.zeros(0, dtype=np.int64), np.zeros((0, 3, 3)), np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0),
            np.zeros((0, 3)), np.zeros((0, 3, 3)), np.zeros(0), np.zeros(3))
