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
fall back to the reference engine. :func:`compile_model` turns each joint frame so that the
joint turns about its z axis; where, in addition, a joint's placement is a pure offset (as along
a planar arm), the kernels rotate about z only instead of by a general rotation.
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
    frame
        (n, 3, 3): each joint frame of the chain in Pinocchio's joint frame (x_pinocchio =
        frame x_chain). :func:`compile_model` turns every joint frame so that its axis is +z
        (exactly, by a signed permutation, for axes along x, y or z), which the kernels' fast
        path for a joint turning about z in its parent's axes uses.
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
    frame: np.ndarray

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
    # Turn each joint frame so that its axis is +z: x_old = Q x_new, Q e_z = axis. The joint's
    # rotation is then Rz(q) (Q^T R_u(q) Q = Rz(q)), placements become Q_parent^T R Q and
    # Q_parent^T p, and the body's centre of mass and inertia Q^T c and Q^T I Q.
    frame = np.stack([_frame_for_axis(u) for u in axis])
    for i in range(n):
        turn_parent = frame[parent[i]] if parent[i] >= 0 else np.eye(3)
        rotation[i] = turn_parent.T @ rotation[i] @ frame[i]
        translation[i] = turn_parent.T @ translation[i]
        com[i] = frame[i].T @ com[i]
        inertia[i] = frame[i].T @ inertia[i] @ frame[i]
    axis[:] = (0.0, 0.0, 1.0)
    return Chain(parent, rotation, translation, axis, mass, com, inertia,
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


def workspace(n: int) -> tuple[np.ndarray, ...]:
    """Scratch arrays (E, W, M, L, scratch) for the kernels, allocated once and reused."""
    return np.empty((n, 3, 3)), np.empty((n, 7, 3)), np.empty((n, n)), np.zeros((n, n)), np.empty((5, n))


@numba.njit(cache=True)
def joint_rotations(rotation, axis, q, E):
    """E[i] = (R_T[i] R_J(q_i))^T: the rotation from parent to joint-i coordinates, into ``E``."""
    for i in range(axis.shape[0]):
        ux, uy, uz = axis[i, 0], axis[i, 1], axis[i, 2]
        c, s = np.cos(q[i]), np.sin(q[i])
        RT = rotation[i]
        if ux == 0.0 and uy == 0.0 and uz == 1.0:  # R_J = Rz(q): E's rows are R_T Rz's columns
            for k in range(3):
                E[i, 0, k] = c * RT[k, 0] + s * RT[k, 1]
                E[i, 1, k] = c * RT[k, 1] - s * RT[k, 0]
                E[i, 2, k] = RT[k, 2]
            continue
        t = 1.0 - c
        j00, j01, j02 = t * ux * ux + c, t * ux * uy - s * uz, t * ux * uz + s * uy
        j10, j11, j12 = t * ux * uy + s * uz, t * uy * uy + c, t * uy * uz - s * ux
        j20, j21, j22 = t * ux * uz - s * uy, t * uy * uz + s * ux, t * uz * uz + c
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
        qd, qdd = v[i], a[i]
        # The parent's quantities in this joint's axes (E_i), then this joint's motion added.
        if _turns_about_z(rotation, axis, i):
            c, s = E[i, 0, 0], E[i, 0, 1]
            wx, wy, wz = _times_z(c, s, pwx, pwy, pwz)
            vx, vy, vz = _times_z(c, s, lx, ly, lz)
            dwx, dwy, dwz = _times_z(c, s, pdx, pdy, pdz)
            alx, aly, alz = _times_z(c, s, ax_, ay_, az_)
        else:
            R = _rotation(E, i)
            wx, wy, wz = _times(R, pwx, pwy, pwz)
            vx, vy, vz = _times(R, lx, ly, lz)
            dwx, dwy, dwz = _times(R, pdx, pdy, pdz)
            alx, aly, alz = _times(R, ax_, ay_, az_)
        wx, wy, wz = wx + ux * qd, wy + uy * qd, wz + uz * qd
        sx, sy, sz = ux * qd, uy * qd, uz * qd
        dwx, dwy, dwz = dwx + ux * qdd + (wy * sz - wz * sy), dwy + uy * qdd + (wz * sx - wx * sz), \
            dwz + uz * qdd + (wx * sy - wy * sx)
        alx, aly, alz = alx + (vy * sz - vz * sy), aly + (vz * sx - vx * sz), alz + (vx * sy - vy * sx)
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
            # child -> parent: f_p = E^T f, n_p = E^T n + r x f_p
            if _turns_about_z(rotation, axis, i):
                c, s = E[i, 0, 0], E[i, 0, 1]
                fx, fy, fz = _transpose_times_z(c, s, W[i, 5, 0], W[i, 5, 1], W[i, 5, 2])
                nx, ny, nz = _transpose_times_z(c, s, W[i, 4, 0], W[i, 4, 1], W[i, 4, 2])
            else:
                R = _rotation(E, i)
                fx, fy, fz = _transpose_times(R, W[i, 5, 0], W[i, 5, 1], W[i, 5, 2])
                nx, ny, nz = _transpose_times(R, W[i, 4, 0], W[i, 4, 1], W[i, 4, 2])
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
        - ``IA`` (n, 21): articulated-body inertia about the joint origin in joint coordinates,
          its three 3x3 blocks [[A, B], [B^T, C]] stored as A (symmetric, 6), B (row-major, 9)
          and C (symmetric, 6); symmetric blocks as (xx, yy, zz, xy, xz, yz). The backward pass
          overwrites it.
        - ``velocity``, ``bias_acceleration`` (c = v x S qd), ``bias_force`` (articulated
          p^A), ``U`` (I^A S), ``acceleration``: (n, 6) spatial vectors.

        Spatial vectors and inertias are in (angular, linear) order, as in :func:`rnea`.
    """
    return (np.empty((n, 3, 3)), np.empty((n, 21)), np.empty((n, 6)), np.empty((n, 6)), np.empty((n, 6)),
            np.empty((n, 6)), np.empty((n, 6)))


# Small fixed-size algebra on tuples of floats: numba keeps them in registers, where the same
# arithmetic on rows of the scratch arrays is loaded and stored at every step.

@numba.njit(cache=True, inline="always")
def _cross(ax, ay, az, bx, by, bz):
    return ay * bz - az * by, az * bx - ax * bz, ax * by - ay * bx


@numba.njit(cache=True, inline="always")
def _rotation(E, i):
    """E[i] as a row-major 9-tuple."""
    return (E[i, 0, 0], E[i, 0, 1], E[i, 0, 2], E[i, 1, 0], E[i, 1, 1], E[i, 1, 2], E[i, 2, 0], E[i, 2, 1],
            E[i, 2, 2])


@numba.njit(cache=True, inline="always")
def _times(M, x, y, z):
    """M (x, y, z) for M a row-major 9-tuple."""
    return M[0] * x + M[1] * y + M[2] * z, M[3] * x + M[4] * y + M[5] * z, M[6] * x + M[7] * y + M[8] * z


@numba.njit(cache=True, inline="always")
def _transpose_times(M, x, y, z):
    """M^T (x, y, z)."""
    return M[0] * x + M[3] * y + M[6] * z, M[1] * x + M[4] * y + M[7] * z, M[2] * x + M[5] * y + M[8] * z


@numba.njit(cache=True, inline="always")
def _symmetric_times(S, x, y, z):
    """S (x, y, z) for S symmetric as (xx, yy, zz, xy, xz, yz)."""
    return S[0] * x + S[3] * y + S[4] * z, S[3] * x + S[1] * y + S[5] * z, S[4] * x + S[5] * y + S[2] * z


@numba.njit(cache=True, inline="always")
def _rotate_symmetric(R, S):
    """R^T S R for S symmetric, as (xx, yy, zz, xy, xz, yz)."""
    a0 = _symmetric_times(S, R[0], R[3], R[6])  # S times the columns of R
    a1 = _symmetric_times(S, R[1], R[4], R[7])
    a2 = _symmetric_times(S, R[2], R[5], R[8])
    return (R[0] * a0[0] + R[3] * a0[1] + R[6] * a0[2], R[1] * a1[0] + R[4] * a1[1] + R[7] * a1[2],
            R[2] * a2[0] + R[5] * a2[1] + R[8] * a2[2], R[0] * a1[0] + R[3] * a1[1] + R[6] * a1[2],
            R[0] * a2[0] + R[3] * a2[1] + R[6] * a2[2], R[1] * a2[0] + R[4] * a2[1] + R[7] * a2[2])


@numba.njit(cache=True, inline="always")
def _rotate(R, M):
    """R^T M R, row-major."""
    a0 = _times(M, R[0], R[3], R[6])
    a1 = _times(M, R[1], R[4], R[7])
    a2 = _times(M, R[2], R[5], R[8])
    return (R[0] * a0[0] + R[3] * a0[1] + R[6] * a0[2], R[0] * a1[0] + R[3] * a1[1] + R[6] * a1[2],
            R[0] * a2[0] + R[3] * a2[1] + R[6] * a2[2], R[1] * a0[0] + R[4] * a0[1] + R[7] * a0[2],
            R[1] * a1[0] + R[4] * a1[1] + R[7] * a1[2], R[1] * a2[0] + R[4] * a2[1] + R[7] * a2[2],
            R[2] * a0[0] + R[5] * a0[1] + R[8] * a0[2], R[2] * a1[0] + R[5] * a1[1] + R[8] * a1[2],
            R[2] * a2[0] + R[5] * a2[1] + R[8] * a2[2])


# The same for a joint whose placement is a pure offset (R_T = 1, as every joint of a planar arm
# after compile_model): E = Rz(q)^T = [[c, s, 0], [-s, c, 0], [0, 0, 1]].

@numba.njit(cache=True, inline="always")
def _turns_about_z(rotation, axis, i):
    """Joint i turns about z in its parent's axes: axis +z and R_T = 1 (an orthogonal matrix with
    a unit diagonal is the identity)."""
    return (axis[i, 2] == 1.0 and rotation[i, 0, 0] == 1.0 and rotation[i, 1, 1] == 1.0
            and rotation[i, 2, 2] == 1.0)


@numba.njit(cache=True, inline="always")
def _times_z(c, s, x, y, z):
    """E (x, y, z) for E = Rz(q)^T."""
    return c * x + s * y, c * y - s * x, z


@numba.njit(cache=True, inline="always")
def _transpose_times_z(c, s, x, y, z):
    """E^T (x, y, z) for E = Rz(q)^T."""
    return c * x - s * y, s * x + c * y, z


@numba.njit(cache=True, inline="always")
def _rotate_symmetric_z(c, s, S):
    """E^T S E for E = Rz(q)^T and S symmetric (as :func:`_rotate_symmetric`)."""
    t1, t2 = S[0] * c - S[3] * s, S[3] * c - S[1] * s  # S E, first column (x, y)
    u1, u2 = S[0] * s + S[3] * c, S[3] * s + S[1] * c  # second column
    return (c * t1 - s * t2, s * u1 + c * u2, S[2], c * u1 - s * u2, c * S[4] - s * S[5], s * S[4] + c * S[5])


@numba.njit(cache=True, inline="always")
def _rotate_z(c, s, M):
    """E^T M E for E = Rz(q)^T, row-major (as :func:`_rotate`)."""
    a0, a1, a2 = M[0] * c - M[1] * s, M[3] * c - M[4] * s, M[6] * c - M[7] * s  # M E, first column
    b0, b1, b2 = M[0] * s + M[1] * c, M[3] * s + M[4] * c, M[6] * s + M[7] * c  # second column
    return (c * a0 - s * a1, c * b0 - s * b1, c * M[2] - s * M[5], s * a0 + c * a1, s * b0 + c * b1,
            s * M[2] + c * M[5], a2, b2, M[8])


@numba.njit(cache=True)
def aba(parent, rotation, translation, axis, mass, com, inertia, armature, gravity, q, v, tau, ddq, WS):
    """Forward dynamics ddq = M(q)^-1 (tau - C(q, v) v - g(q)) in O(n), into ``ddq``.

    Featherstone's articulated-body algorithm, spatial vectors in joint coordinates, as
    Pinocchio's ``aba``: the rotor inertia enters each joint's pivot,
    D_i = S_i^T I^A_i S_i + armature_i, and gravity is the base's acceleration -g. The same
    result as :func:`forward_dynamics` without forming or factorizing M. The articulated
    inertias are handled as their three 3x3 blocks (two of them symmetric), so each is handed to
    the parent by rotating the blocks and shifting them by the joint's offset, not by a 6x6
    congruence.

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
    E, IA, velocity, c_, pA, U, acc = WS
    n = parent.shape[0]
    joint_rotations(rotation, axis, q, E)
    # Pass 1, base to tip: velocities, velocity-product accelerations c, rigid-body inertias and
    # bias forces v x* I v.
    for i in range(n):
        ux, uy, uz = axis[i, 0], axis[i, 1], axis[i, 2]
        p = parent[i]
        if p >= 0:
            px, py, pz = translation[i, 0], translation[i, 1], translation[i, 2]
            w0, w1, w2 = velocity[p, 0], velocity[p, 1], velocity[p, 2]
            t0, t1, t2 = _cross(w0, w1, w2, px, py, pz)  # parent's velocity at this origin: v + w x p
            if _turns_about_z(rotation, axis, i):
                c, s = E[i, 0, 0], E[i, 0, 1]
                wx, wy, wz = _times_z(c, s, w0, w1, w2)
                vx, vy, vz = _times_z(c, s, velocity[p, 3] + t0, velocity[p, 4] + t1, velocity[p, 5] + t2)
            else:
                R = _rotation(E, i)
                wx, wy, wz = _times(R, w0, w1, w2)
                vx, vy, vz = _times(R, velocity[p, 3] + t0, velocity[p, 4] + t1, velocity[p, 5] + t2)
        else:
            wx = wy = wz = vx = vy = vz = 0.0
        qd = v[i]
        sx, sy, sz = ux * qd, uy * qd, uz * qd
        wx, wy, wz = wx + sx, wy + sy, wz + sz
        velocity[i, 0], velocity[i, 1], velocity[i, 2] = wx, wy, wz
        velocity[i, 3], velocity[i, 4], velocity[i, 5] = vx, vy, vz
        # c = (w, v) x (S qd, 0) = (w x s, v x s)
        c_[i, 0], c_[i, 1], c_[i, 2] = _cross(wx, wy, wz, sx, sy, sz)
        c_[i, 3], c_[i, 4], c_[i, 5] = _cross(vx, vy, vz, sx, sy, sz)
        # The rigid body about the origin: A = Ic + m (|c|^2 1 - c c^T), B = m [c]x, C = m 1.
        m = mass[i]
        cx, cy, cz = com[i, 0], com[i, 1], com[i, 2]
        mx, my, mz = m * cx, m * cy, m * cz
        IA[i, 0] = inertia[i, 0, 0] + (my * cy + mz * cz)
        IA[i, 1] = inertia[i, 1, 1] + (mx * cx + mz * cz)
        IA[i, 2] = inertia[i, 2, 2] + (mx * cx + my * cy)
        IA[i, 3] = inertia[i, 0, 1] - mx * cy
        IA[i, 4] = inertia[i, 0, 2] - mx * cz
        IA[i, 5] = inertia[i, 1, 2] - my * cz
        IA[i, 6], IA[i, 7], IA[i, 8] = 0.0, -mz, my
        IA[i, 9], IA[i, 10], IA[i, 11] = mz, 0.0, -mx
        IA[i, 12], IA[i, 13], IA[i, 14] = -my, mx, 0.0
        IA[i, 15], IA[i, 16], IA[i, 17], IA[i, 18], IA[i, 19], IA[i, 20] = m, m, m, 0.0, 0.0, 0.0
        # p^A = v x* (I v), I v = (Ic w + m c x (w x c + v), m (v + w x c)),
        # v x* (n, f) = (w x n + v x f, w x f)
        tx, ty, tz = _cross(wx, wy, wz, cx, cy, cz)
        fx, fy, fz = m * (vx + tx), m * (vy + ty), m * (vz + tz)
        a0, a1, a2 = _cross(cx, cy, cz, tx + vx, ty + vy, tz + vz)
        nx = inertia[i, 0, 0] * wx + inertia[i, 0, 1] * wy + inertia[i, 0, 2] * wz + m * a0
        ny = inertia[i, 1, 0] * wx + inertia[i, 1, 1] * wy + inertia[i, 1, 2] * wz + m * a1
        nz = inertia[i, 2, 0] * wx + inertia[i, 2, 1] * wy + inertia[i, 2, 2] * wz + m * a2
        e0, e1, e2 = _cross(wx, wy, wz, nx, ny, nz)
        g0, g1, g2 = _cross(vx, vy, vz, fx, fy, fz)
        pA[i, 0], pA[i, 1], pA[i, 2] = e0 + g0, e1 + g1, e2 + g2
        pA[i, 3], pA[i, 4], pA[i, 5] = _cross(wx, wy, wz, fx, fy, fz)
    # Pass 2, tip to base: articulated inertias and bias forces, each body's handed to its parent.
    for i in range(n - 1, -1, -1):
        ux, uy, uz = axis[i, 0], axis[i, 1], axis[i, 2]
        A = (IA[i, 0], IA[i, 1], IA[i, 2], IA[i, 3], IA[i, 4], IA[i, 5])
        B = (IA[i, 6], IA[i, 7], IA[i, 8], IA[i, 9], IA[i, 10], IA[i, 11], IA[i, 12], IA[i, 13], IA[i, 14])
        C = (IA[i, 15], IA[i, 16], IA[i, 17], IA[i, 18], IA[i, 19], IA[i, 20])
        U0, U1, U2 = _symmetric_times(A, ux, uy, uz)  # U = I^A S, S = (u, 0)
        U3, U4, U5 = _transpose_times(B, ux, uy, uz)
        U[i, 0], U[i, 1], U[i, 2], U[i, 3], U[i, 4], U[i, 5] = U0, U1, U2, U3, U4, U5
        D = ux * U0 + uy * U1 + uz * U2 + armature[i]
        u_i = tau[i] - (ux * pA[i, 0] + uy * pA[i, 1] + uz * pA[i, 2])
        ddq[i] = u_i  # held here until pass 3 (tau[i] is read already, so ddq may alias tau)
        p = parent[i]
        if p < 0:
            continue
        # I^a = I^A - U U^T / D, p^a = p^A + I^a c + U u / D
        V0, V1, V2, V3, V4, V5 = U0 / D, U1 / D, U2 / D, U3 / D, U4 / D, U5 / D
        A = (A[0] - V0 * U0, A[1] - V1 * U1, A[2] - V2 * U2, A[3] - V0 * U1, A[4] - V0 * U2, A[5] - V1 * U2)
        B = (B[0] - V0 * U3, B[1] - V0 * U4, B[2] - V0 * U5, B[3] - V1 * U3, B[4] - V1 * U4, B[5] - V1 * U5,
             B[6] - V2 * U3, B[7] - V2 * U4, B[8] - V2 * U5)
        C = (C[0] - V3 * U3, C[1] - V4 * U4, C[2] - V5 * U5, C[3] - V3 * U4, C[4] - V3 * U5, C[5] - V4 * U5)
        c0, c1, c2, c3, c4, c5 = c_[i, 0], c_[i, 1], c_[i, 2], c_[i, 3], c_[i, 4], c_[i, 5]
        k = u_i / D
        a0, a1, a2 = _symmetric_times(A, c0, c1, c2)
        b0, b1, b2 = _times(B, c3, c4, c5)
        d0, d1, d2 = _transpose_times(B, c0, c1, c2)
        e0, e1, e2 = _symmetric_times(C, c3, c4, c5)
        n0, n1, n2 = pA[i, 0] + a0 + b0 + U0 * k, pA[i, 1] + a1 + b1 + U1 * k, pA[i, 2] + a2 + b2 + U2 * k
        f0, f1, f2 = pA[i, 3] + d0 + e0 + U3 * k, pA[i, 4] + d1 + e1 + U4 * k, pA[i, 5] + d2 + e2 + U5 * k
        # To the parent: f_p = R^T f, n_p = R^T n + p x f_p.
        px, py, pz = translation[i, 0], translation[i, 1], translation[i, 2]
        if _turns_about_z(rotation, axis, i):
            c, s = E[i, 0, 0], E[i, 0, 1]
            g0, g1, g2 = _transpose_times_z(c, s, f0, f1, f2)
            m0, m1, m2 = _transpose_times_z(c, s, n0, n1, n2)
            Ar, Br, Cr = _rotate_symmetric_z(c, s, A), _rotate_z(c, s, B), _rotate_symmetric_z(c, s, C)
        else:
            R = _rotation(E, i)
            g0, g1, g2 = _transpose_times(R, f0, f1, f2)
            m0, m1, m2 = _transpose_times(R, n0, n1, n2)
            Ar, Br, Cr = _rotate_symmetric(R, A), _rotate(R, B), _rotate_symmetric(R, C)
        t0, t1, t2 = _cross(px, py, pz, g0, g1, g2)
        pA[p, 0] += m0 + t0
        pA[p, 1] += m1 + t1
        pA[p, 2] += m2 + t2
        pA[p, 3] += g0
        pA[p, 4] += g1
        pA[p, 5] += g2
        # I^A_p += X^T I^a X, X = [[R, 0], [-R P, R]] the motion transform parent -> child,
        # P = [p]x: rotate the blocks (A', B', C' = R^T . R), then shift by p:
        #   C_p += C',  B_p += B' + P C',  A_p += A' + Q + Q^T - P C' P,  Q = P B'^T.
        q00, q10, q20 = _cross(px, py, pz, Cr[0], Cr[3], Cr[4])  # P C', column by column
        q01, q11, q21 = _cross(px, py, pz, Cr[3], Cr[1], Cr[5])
        q02, q12, q22 = _cross(px, py, pz, Cr[4], Cr[5], Cr[2])
        h00, h10, h20 = _cross(px, py, pz, Br[0], Br[1], Br[2])  # Q = P B'^T: p x the rows of B'
        h01, h11, h21 = _cross(px, py, pz, Br[3], Br[4], Br[5])
        h02, h12, h22 = _cross(px, py, pz, Br[6], Br[7], Br[8])
        g00, g10, g20 = _cross(px, py, pz, q00, q01, q02)  # P (P C')^T = -P C' P
        g01, g11, g21 = _cross(px, py, pz, q10, q11, q12)
        g02, g12, g22 = _cross(px, py, pz, q20, q21, q22)
        IA[p, 0] += Ar[0] + 2.0 * h00 + g00
        IA[p, 1] += Ar[1] + 2.0 * h11 + g11
        IA[p, 2] += Ar[2] + 2.0 * h22 + g22
        IA[p, 3] += Ar[3] + (h01 + h10) + g01
        IA[p, 4] += Ar[4] + (h02 + h20) + g02
        IA[p, 5] += Ar[5] + (h12 + h21) + g12
        IA[p, 6] += Br[0] + q00
        IA[p, 7] += Br[1] + q01
        IA[p, 8] += Br[2] + q02
        IA[p, 9] += Br[3] + q10
        IA[p, 10] += Br[4] + q11
        IA[p, 11] += Br[5] + q12
        IA[p, 12] += Br[6] + q20
        IA[p, 13] += Br[7] + q21
        IA[p, 14] += Br[8] + q22
        for r in range(6):
            IA[p, 15 + r] += Cr[r]
    # Pass 3, base to tip: a_i = X a_parent + c_i + S qdd_i, the base accelerating at -g.
    for i in range(n):
        ux, uy, uz = axis[i, 0], axis[i, 1], axis[i, 2]
        px, py, pz = translation[i, 0], translation[i, 1], translation[i, 2]
        p = parent[i]
        if p >= 0:
            w0, w1, w2, l0, l1, l2 = acc[p, 0], acc[p, 1], acc[p, 2], acc[p, 3], acc[p, 4], acc[p, 5]
        else:
            w0, w1, w2, l0, l1, l2 = 0.0, 0.0, 0.0, -gravity[0], -gravity[1], -gravity[2]
        t0, t1, t2 = _cross(w0, w1, w2, px, py, pz)
        if _turns_about_z(rotation, axis, i):
            c, s = E[i, 0, 0], E[i, 0, 1]
            aw0, aw1, aw2 = _times_z(c, s, w0, w1, w2)
            al0, al1, al2 = _times_z(c, s, l0 + t0, l1 + t1, l2 + t2)
        else:
            R = _rotation(E, i)
            aw0, aw1, aw2 = _times(R, w0, w1, w2)
            al0, al1, al2 = _times(R, l0 + t0, l1 + t1, l2 + t2)
        aw0, aw1, aw2 = aw0 + c_[i, 0], aw1 + c_[i, 1], aw2 + c_[i, 2]
        al0, al1, al2 = al0 + c_[i, 3], al1 + c_[i, 4], al2 + c_[i, 5]
        D = ux * U[i, 0] + uy * U[i, 1] + uz * U[i, 2] + armature[i]  # as in pass 2, cheaper than storing
        qdd = (ddq[i] - (U[i, 0] * aw0 + U[i, 1] * aw1 + U[i, 2] * aw2 + U[i, 3] * al0 + U[i, 4] * al1
                         + U[i, 5] * al2)) / D
        ddq[i] = qdd
        acc[i, 0], acc[i, 1], acc[i, 2] = aw0 + ux * qdd, aw1 + uy * qdd, aw2 + uz * qdd
        acc[i, 3], acc[i, 4], acc[i, 5] = al0, al1, al2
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
    joint = frame.parentJoint - 1
    point = chain.frame[joint].T @ np.array(frame.placement.translation, dtype=float)  # in the chain's frame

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
