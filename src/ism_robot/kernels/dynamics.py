"""Rigid-body dynamics of a compiled chain as straight-line numba code, specialised to its structure.

The recursive Newton-Euler algorithm (:func:`rnea_program`), the articulated-body algorithm
(:func:`aba_program`) and the forward kinematics of a point (:func:`point_program`) are written
here once, over scalars. :func:`generate` runs them on :class:`Traced` values that record every
operation instead of computing it, with the chain's kinematics (parents, placements) as numbers:
what is known to be 0 or 1 folds away before any code exists, so a planar arm's out-of-plane
motion, a pure offset's rotation or a diagonal inertia's products cost nothing. The record is
emitted as one numba function per algorithm, loop-free and allocation-free (the approach of
Pinocchio's code generation, without a C++ compiler). The inertial parameters stay run-time
inputs (:func:`parameters`), so a payload or a mass scale reuses the code of its robot: only
their zero pattern is built in. On plain floats the same programs compute the same numbers, to
the last bit (the tests check it).

The compiled drivers call the functions through their addresses (:data:`MODEL`,
:func:`call_dynamics`), as they call the reaching laws, so one compiled driver serves every
robot. The generated source is written once per structure to a cache folder
(:func:`cache_folder`) and numba caches its machine code beside it.

Conventions, as :mod:`.chain`: spatial vectors in joint coordinates, (angular, linear) order;
every joint turns about (revolute) or slides along (prismatic) its own +z
(:func:`~.chain.compile_model`), so its motion subspace is (e_z, 0) or (0, e_z) and q is an
angle or a displacement; gravity is the base's acceleration -g; the rotor inertia (armature)
enters each joint's pivot, as in Pinocchio.
"""

from __future__ import annotations

import hashlib
import math
import threading
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path

import numpy as np
import pinocchio as pin
from numba import types
from numba.extending import intrinsic

from .calls import address_of, call_at
from .chain import PRISMATIC, Chain, compile_model
from ._cache import generated_folder, import_generated
from .compiling import compiling

N_BODY = 10
"""Parameters per body, Pinocchio's dynamic parameters: m, m c (3), the rotational inertia about
the joint origin (xx, xy, yy, xz, yz, zz)."""

_F1 = types.Array(types.float64, 1, "C")
ABA_SIGNATURE = types.void(_F1, _F1, _F1, _F1, _F1)
"""``aba(P, q, v, tau, ddq)``: ddq = M(q)^-1 (tau - C(q, v) v - g(q)); ``ddq`` may be ``tau``."""
RNEA_SIGNATURE = types.void(_F1, _F1, _F1, _F1, _F1)
"""``rnea(P, q, v, a, tau)``: tau = M(q) a + C(q, v) v + g(q); ``tau`` may be ``a``."""
POINT_SIGNATURE = types.void(types.Array(types.float64, 2, "C"), types.Array(types.float64, 2, "C"))
"""``point(qs, out)``: a point's world position, (N, 3), for each configuration of ``qs`` (N, n)."""
MODEL = types.Tuple((types.intp, types.intp, _F1))
"""numba type of a model as an argument of the compiled functions: the addresses of its ``aba``
and ``rnea`` and its parameters (:meth:`Dynamics.arguments`)."""


# ----------------------------------------------------------------------------------------------
# Tracing: scalars that record the operations done on them.

class Tracer:
    """The record of a traced computation: one line of code per operation that is not folded."""

    def __init__(self) -> None:
        self.lines: list[str] = []
        self._names: dict[tuple, Traced] = {}

    def value(self, code: str, key: tuple) -> Traced:
        """The value of ``code``, emitted once per distinct ``key``."""
        known = self._names.get(key)
        if known is None:
            known = Traced(self, f"t{len(self._names)}")
            self._names[key] = known
            self.lines.append(f"{known.name} = {code}")
        return known

    def load(self, array: str, index: int) -> Traced:
        return self.value(f"{array}[{index}]", ("load", array, index))

    def call(self, function: str, x) -> Traced:
        return self.value(f"math.{function}({_code(x)})", ("call", function, _key(x)))


class Traced:
    """A scalar of a :class:`Tracer`'s computation, by name. Arithmetic with numbers folds the
    exact identities (x + 0, x * 0, x * 1, x * -1, 0 - x); with another traced value it is
    recorded."""

    __slots__ = ("tracer", "name")

    def __init__(self, tracer: Tracer, name: str) -> None:
        self.tracer, self.name = tracer, name

    def _binary(self, op: str, a, b):
        return self.tracer.value(f"{_code(a)} {op} {_code(b)}", (op, _key(a), _key(b)))

    def __add__(self, other):
        return self if _is(other, 0.0) else self._binary("+", self, other)

    def __radd__(self, other):
        return self if _is(other, 0.0) else self._binary("+", other, self)

    def __sub__(self, other):
        return self if _is(other, 0.0) else self._binary("-", self, other)

    def __rsub__(self, other):
        return -self if _is(other, 0.0) else self._binary("-", other, self)

    def __mul__(self, other):
        if _is(other, 0.0):
            return 0.0
        if _is(other, 1.0):
            return self
        if _is(other, -1.0):
            return -self
        return self._binary("*", self, other)

    __rmul__ = __mul__

    def __truediv__(self, other):
        return self if _is(other, 1.0) else self._binary("/", self, other)

    def __rtruediv__(self, other):
        return 0.0 if _is(other, 0.0) else self._binary("/", other, self)

    def __neg__(self):
        return self.tracer.value(f"-{self.name}", ("neg", self.name))


def _is(x, number: float) -> bool:
    return not isinstance(x, Traced) and x == number


def _code(x) -> str:
    return x.name if isinstance(x, Traced) else f"({float(x)!r})"


def _key(x):
    return x.name if isinstance(x, Traced) else float(x)


def _cos(x):
    return x.tracer.call("cos", x) if isinstance(x, Traced) else math.cos(x)


def _sin(x):
    return x.tracer.call("sin", x) if isinstance(x, Traced) else math.sin(x)


# ----------------------------------------------------------------------------------------------
# 3-vectors as tuples, 3x3 matrices as row-major 9-tuples; the entries may be numbers or traced.

def _add(a, b):
    return a[0] + b[0], a[1] + b[1], a[2] + b[2]


def _cross(a, b):
    return a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]


def _dot(a, b):
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def _times(M, x):
    """M x."""
    return M[0] * x[0] + M[1] * x[1] + M[2] * x[2], M[3] * x[0] + M[4] * x[1] + M[5] * x[2], \
        M[6] * x[0] + M[7] * x[1] + M[8] * x[2]


def _transpose_times(M, x):
    """M^T x."""
    return M[0] * x[0] + M[3] * x[1] + M[6] * x[2], M[1] * x[0] + M[4] * x[1] + M[7] * x[2], \
        M[2] * x[0] + M[5] * x[1] + M[8] * x[2]


def _column(M, j):
    return M[j], M[3 + j], M[6 + j]


def _from_rows(r0, r1, r2):
    return (*r0, *r1, *r2)


def _symmetric(entry):
    """The symmetric 3x3 matrix with upper-triangle entries ``entry(i, j)``, i <= j."""
    upper = {(i, j): entry(i, j) for i in range(3) for j in range(i, 3)}
    return tuple(upper[min(i, j), max(i, j)] for i in range(3) for j in range(3))


def _congruence(E, M, symmetric: bool):
    """E^T M E (computed once per entry pair if M is symmetric)."""
    ME = [_times(M, _column(E, j)) for j in range(3)]  # columns of M E

    def entry(i, j):
        return _dot(_column(E, i), ME[j])

    if symmetric:
        return _symmetric(entry)
    return tuple(entry(i, j) for i in range(3) for j in range(3))


def joint_rotation(R, c, s):
    """E = (R Rz(q))^T, row-major: a parent's vectors in the joint's coordinates, from the
    joint placement's rotation R and c = cos q, s = sin q."""
    return _from_rows(tuple(c * R[3 * k] + s * R[3 * k + 1] for k in range(3)),
                      tuple(c * R[3 * k + 1] - s * R[3 * k] for k in range(3)),
                      tuple(R[3 * k + 2] for k in range(3)))


def joint_transform(R, p, prismatic: bool, q):
    """(E, r): a parent's vectors in the joint's coordinates (row-major) and the joint origin in
    the parent's, for the placement (R, p) and the joint coordinate q. Revolute: the joint frame
    is the placement turned by Rz(q), E = (R Rz(q))^T and r = p. Prismatic: the placement shifted
    by q along its z, x_parent = R (x + q e_z) + p, so E = R^T and r = p + q R e_z."""
    if prismatic:
        return _from_rows(_column(R, 0), _column(R, 1), _column(R, 2)), tuple(p[k] + q * R[3 * k + 2] for k in range(3))
    return joint_rotation(R, _cos(q), _sin(q)), p


def _subspace(prismatic: bool, x):
    """S x, the joint's motion subspace times x, as (angular, linear): (x e_z, 0) or (0, x e_z)."""
    zero, along = (0.0, 0.0, 0.0), (0.0, 0.0, x)
    return (zero, along) if prismatic else (along, zero)


def _along(prismatic: bool, n, f):
    """S^T (n, f): the spatial force's component the joint transmits (torque or force about or
    along z)."""
    return f[2] if prismatic else n[2]


# ----------------------------------------------------------------------------------------------
# The algorithms, once, over scalars. A body's parameters pi are Pinocchio's dynamic parameters
# (m, h = m c, I about the origin): its spatial inertia maps (w, v) to (I w + h x v, m v - h x w).

@dataclass(frozen=True)
class Structure:
    """What :func:`rnea_program` and :func:`aba_program` read of a chain: parents, joint kinds,
    placements (rotations as row-major 9-tuples, offsets), and per body its parameters, armature
    and the gravity vector, as numbers or traced values."""

    parent: tuple
    prismatic: tuple  # per joint: True if it slides along its z, False if it turns about it
    rotation: tuple
    translation: tuple
    body: tuple  # per joint, the N_BODY dynamic parameters
    armature: tuple
    gravity: tuple

    @property
    def n(self) -> int:
        return len(self.parent)


def _inertia_times(pi, w, v):
    """(I w + h x v, m v - h x w): the body's spatial inertia times (w, v)."""
    m, h = pi[0], (pi[1], pi[2], pi[3])
    xx, xy, yy, xz, yz, zz = pi[4:10]
    Iw = (xx * w[0] + xy * w[1] + xz * w[2], xy * w[0] + yy * w[1] + yz * w[2], xz * w[0] + yz * w[1] + zz * w[2])
    hv, hw = _cross(h, v), _cross(h, w)
    return _add(Iw, hv), (m * v[0] - hw[0], m * v[1] - hw[1], m * v[2] - hw[2])


def _to_joint(E, r, w, lin):
    """A parent's spatial motion (w, lin) at the joint origin, in joint coordinates."""
    return _times(E, w), _times(E, _add(lin, _cross(w, r)))


def _to_parent(E, r, n, f):
    """A joint's spatial force (n, f) in its parent's coordinates, about the parent's origin."""
    fp = _transpose_times(E, f)
    return _add(_transpose_times(E, n), _cross(r, fp)), fp


def rnea_program(st: Structure, q, v, a):
    """Inverse dynamics, Featherstone's recursive Newton-Euler algorithm: tau = M(q) a + C(q, v) v
    + g(q), per joint, for scalars ``q``, ``v``, ``a``."""
    zero = (0.0, 0.0, 0.0)
    motion, force, transforms = [], [], []
    for i in range(st.n):
        prismatic = st.prismatic[i]
        E, r = joint_transform(st.rotation[i], st.translation[i], prismatic, q[i])
        transforms.append((E, r))
        p = st.parent[i]
        if p >= 0:
            pw, pv, pdw, pa = motion[p]
        else:
            pw, pv, pdw, pa = zero, zero, zero, tuple(-g for g in st.gravity)
        w, lin = _to_joint(E, r, pw, pv)
        dw, acc = _to_joint(E, r, pdw, pa)
        # v = X v_p + S qd,  a = X a_p + S qdd + v x S qd,  (w, l) x (sw, sl) = (w x sw, w x sl + l x sw)
        sw, sl = _subspace(prismatic, v[i])
        aw, al = _subspace(prismatic, a[i])
        w, lin = _add(w, sw), _add(lin, sl)
        dw = _add(_add(dw, aw), _cross(w, sw))
        acc = _add(_add(acc, al), _add(_cross(w, sl), _cross(lin, sw)))
        motion.append((w, lin, dw, acc))
        # f = I a + v x* (I v), v x* (n, f) = (w x n + lin x f, w x f)
        na, fa = _inertia_times(st.body[i], dw, acc)
        nv, fv = _inertia_times(st.body[i], w, lin)
        force.append((_add(na, _add(_cross(w, nv), _cross(lin, fv))), _add(fa, _cross(w, fv))))
    tau = [None] * st.n
    for i in range(st.n - 1, -1, -1):
        n_i, f_i = force[i]
        tau[i] = _along(st.prismatic[i], n_i, f_i) + st.armature[i] * a[i]
        p = st.parent[i]
        if p >= 0:
            n_p, f_p = _to_parent(*transforms[i], n_i, f_i)
            force[p] = (_add(force[p][0], n_p), _add(force[p][1], f_p))
    return tau


def aba_program(st: Structure, q, v, tau):
    """Forward dynamics in O(n), Featherstone's articulated-body algorithm: ddq = M(q)^-1 (tau -
    C(q, v) v - g(q)) per joint. The articulated inertias are kept as their 3x3 blocks
    [[A, B], [B^T, C]], each handed to the parent rotated and shifted by the joint's offset."""
    n = st.n
    zero = (0.0, 0.0, 0.0)
    transforms, velocity, bias, A, B, C, pA = [], [], [], [], [], [], []
    # Pass 1, base to tip: velocities, velocity-product accelerations c = v x S qd, rigid-body
    # inertias and bias forces v x* I v.
    for i in range(n):
        prismatic = st.prismatic[i]
        E, r = joint_transform(st.rotation[i], st.translation[i], prismatic, q[i])
        transforms.append((E, r))
        p = st.parent[i]
        w, lin = _to_joint(E, r, *velocity[p]) if p >= 0 else (zero, zero)
        sw, sl = _subspace(prismatic, v[i])
        w, lin = _add(w, sw), _add(lin, sl)
        velocity.append((w, lin))
        bias.append((_cross(w, sw), _add(_cross(w, sl), _cross(lin, sw))))
        pi = st.body[i]
        m, h = pi[0], (pi[1], pi[2], pi[3])
        xx, xy, yy, xz, yz, zz = pi[4:10]
        A.append((xx, xy, xz, xy, yy, yz, xz, yz, zz))
        B.append((0.0, -h[2], h[1], h[2], 0.0, -h[0], -h[1], h[0], 0.0))  # B x = h x x
        C.append((m, 0.0, 0.0, 0.0, m, 0.0, 0.0, 0.0, m))
        nv, fv = _inertia_times(pi, w, lin)
        pA.append((_add(_cross(w, nv), _cross(lin, fv)), _cross(w, fv)))
    # Pass 2, tip to base: articulated inertias and bias forces.
    U, D, u = [None] * n, [None] * n, [None] * n
    for i in range(n - 1, -1, -1):
        Ai, Bi, Ci = A[i], B[i], C[i]
        # U = I^A S: (A e_z, B^T e_z) for S = (e_z, 0), (B e_z, C e_z) for S = (0, e_z)
        prismatic = st.prismatic[i]
        Uw, Ul = (_column(Bi, 2), _column(Ci, 2)) if prismatic else (_column(Ai, 2), tuple(Bi[6:9]))
        U[i] = (Uw, Ul)
        D[i] = _along(prismatic, Uw, Ul) + st.armature[i]
        u[i] = tau[i] - _along(prismatic, *pA[i])
        p = st.parent[i]
        if p < 0:
            continue
        # I^a = I^A - U U^T / D,  p^a = p^A + I^a c + U u / D
        Vw, Vl = tuple(x / D[i] for x in Uw), tuple(x / D[i] for x in Ul)
        Aa = _symmetric(lambda j, k: Ai[3 * j + k] - Vw[j] * Uw[k])
        Ba = tuple(Bi[3 * j + k] - Vw[j] * Ul[k] for j in range(3) for k in range(3))
        Ca = _symmetric(lambda j, k: Ci[3 * j + k] - Vl[j] * Ul[k])
        cw, cl = bias[i]
        k_i = u[i] / D[i]
        n_a = _add(_add(pA[i][0], _add(_times(Aa, cw), _times(Ba, cl))), tuple(x * k_i for x in Uw))
        f_a = _add(_add(pA[i][1], _add(_transpose_times(Ba, cw), _times(Ca, cl))), tuple(x * k_i for x in Ul))
        E, r = transforms[i]
        n_p, f_p = _to_parent(E, r, n_a, f_a)
        pA[p] = (_add(pA[p][0], n_p), _add(pA[p][1], f_p))
        # I^A_p += X^T I^a X, X = [[E, 0], [-E P, E]] the motion transform parent -> child,
        # P = [r]x: rotate the blocks (A', B', C' = E^T . E), then shift by r:
        #   C_p += C',  B_p += B' + P C',  A_p += A' + P B'^T + B' P^T - P C' P.
        Ar, Br, Cr = _congruence(E, Aa, True), _congruence(E, Ba, False), _congruence(E, Ca, True)
        PC = [_cross(r, _column(Cr, j)) for j in range(3)]  # columns of P C'
        PBt = [_cross(r, Br[3 * j:3 * j + 3]) for j in range(3)]  # columns of P B'^T: r x rows of B'
        G = [_cross(r, (PC[0][j], PC[1][j], PC[2][j])) for j in range(3)]  # columns of P (P C')^T = -P C' P
        A[p] = _symmetric(lambda j, k: A[p][3 * j + k] + (Ar[3 * j + k] + (PBt[k][j] + PBt[j][k]) + G[k][j]))
        B[p] = tuple(B[p][3 * j + k] + (Br[3 * j + k] + PC[k][j]) for j in range(3) for k in range(3))
        C[p] = _symmetric(lambda j, k: C[p][3 * j + k] + Cr[3 * j + k])
    # Pass 3, base to tip: a_i = X a_parent + c_i + S qdd_i, the base accelerating at -g.
    acc, ddq = [None] * n, [None] * n
    for i in range(n):
        p = st.parent[i]
        pw, pl = acc[p] if p >= 0 else (zero, tuple(-g for g in st.gravity))
        aw, al = _to_joint(*transforms[i], pw, pl)
        aw, al = _add(aw, bias[i][0]), _add(al, bias[i][1])
        Uw, Ul = U[i]
        ddq[i] = (u[i] - (_dot(Uw, aw) + _dot(Ul, al))) / D[i]
        sw, sl = _subspace(st.prismatic[i], ddq[i])
        acc[i] = (_add(aw, sw), _add(al, sl))
    return ddq


def point_program(st: Structure, q, joint: int, point):
    """Forward kinematics: the world position of ``point`` (fixed in joint ``joint``'s frame)."""
    identity = (1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0)
    rotation, position = [], []  # each joint frame's in the world
    for i in range(joint + 1):
        E, r = joint_transform(st.rotation[i], st.translation[i], st.prismatic[i], q[i])
        p = st.parent[i]
        Rp, pp = (rotation[p], position[p]) if p >= 0 else (identity, (0.0, 0.0, 0.0))
        # R_world_i = R_world_parent E^T: entry (j, k) is row j of R_parent dot row k of E
        rotation.append(tuple(_dot(Rp[3 * j:3 * j + 3], E[3 * k:3 * k + 3]) for j in range(3) for k in range(3)))
        position.append(_add(pp, _times(Rp, r)))
    return _add(position[joint], _times(rotation[joint], point))


def body_parameters(chain: Chain) -> np.ndarray:
    """(n, N_BODY) Pinocchio's dynamic parameters of each body, in the chain's joint frames."""
    return np.array([pin.Inertia(float(chain.mass[i]), chain.com[i], chain.inertia[i]).toDynamicParameters()
                     for i in range(chain.n)]).reshape(chain.n, N_BODY)


def parameters(chain: Chain) -> np.ndarray:
    """The run-time inputs of the generated code: the bodies' parameters (n x N_BODY), the
    armature (n) and gravity (3), flat."""
    return np.concatenate([body_parameters(chain).ravel(), chain.armature, chain.gravity]).astype(float)


def structure(chain: Chain, values) -> Structure:
    """The chain's :class:`Structure` with its kinematics as numbers and its parameters taken
    from ``values`` (the flat :func:`parameters`, as numbers or traced loads)."""
    n = chain.n
    return Structure(tuple(int(p) for p in chain.parent),
                     tuple(bool(k == PRISMATIC) for k in chain.kind),
                     tuple(tuple(float(x) for x in R.ravel()) for R in chain.rotation),
                     tuple(tuple(float(x) for x in t) for t in chain.translation),
                     tuple(tuple(values[N_BODY * i + k] for k in range(N_BODY)) for i in range(n)),
                     tuple(values[N_BODY * n + i] for i in range(n)),
                     tuple(values[(N_BODY + 1) * n + k] for k in range(3)))


# ----------------------------------------------------------------------------------------------
# Code generation.

_HEADER = '''"""Generated by ism_robot.kernels.dynamics for one chain structure; do not edit."""
import math

import numba

from ism_robot.kernels.dynamics import ABA_SIGNATURE, POINT_SIGNATURE, RNEA_SIGNATURE
'''


def _function(name: str, signature: str, arguments: tuple[str, ...], tracer: Tracer, outputs,
              each_row: bool = False) -> str:
    """One generated function: the tracer's lines, then ``outputs`` into the last argument; with
    ``each_row``, the body runs for each row of the first argument (loaded as ``q``)."""
    indent = "        " if each_row else "    "
    out = arguments[-1]
    body = [f"{indent}{line}" for line in tracer.lines]
    body += [f"{indent}{out}[{'k, ' if each_row else ''}{j}] = {_code(x)}" for j, x in enumerate(outputs)]
    head = [f"@numba.njit({signature}, cache=True, nogil=True, error_model='numpy')",
            f"def {name}({', '.join(arguments)}):"]
    if each_row:
        head += [f"    for k in range({arguments[0]}.shape[0]):", f"        q = {arguments[0]}[k]"]
    return "\n".join(head + body) + "\n"


def _traced_dynamics(name: str, program, chain: Chain, known: np.ndarray, arguments: tuple[str, ...]) -> str:
    tracer = Tracer()
    values = [0.0 if value == 0.0 else tracer.load("P", k) for k, value in enumerate(known)]
    inputs = [[tracer.load(array, j) for j in range(chain.n)] for array in arguments[1:4]]
    outputs = program(structure(chain, values), *inputs)
    return _function(name, f"{name.upper()}_SIGNATURE", arguments, tracer, outputs)


def _check_axes(chain: Chain) -> None:
    if chain.n and not np.all(chain.axis == (0.0, 0.0, 1.0)):
        raise ValueError("the generated code needs every joint axis +z (compile_model's frames)")


def generate(chain: Chain) -> str:
    """The source of the chain's dynamics module: ``aba`` and ``rnea`` (:data:`ABA_SIGNATURE`,
    :data:`RNEA_SIGNATURE`), specialised to its kinematics and to the zero pattern of its
    parameters."""
    _check_axes(chain)
    known = parameters(chain)
    return "\n\n".join([_HEADER, _traced_dynamics("aba", aba_program, chain, known, ("P", "q", "v", "tau", "ddq")),
                         _traced_dynamics("rnea", rnea_program, chain, known, ("P", "q", "v", "a", "tau"))])


def generate_point(chain: Chain, joint: int, point) -> str:
    """The source of a module whose ``point(qs, out)`` (:data:`POINT_SIGNATURE`) writes the world
    position of ``point``, fixed in joint ``joint``'s frame, for each row of ``qs``."""
    _check_axes(chain)
    tracer = Tracer()
    q = [tracer.load("q", j) for j in range(chain.n)]
    st = structure(chain, [0.0] * len(parameters(chain)))
    outputs = point_program(st, q, joint, tuple(float(x) for x in point))
    return "\n\n".join([_HEADER, _function("point", "POINT_SIGNATURE", ("qs", "out"), tracer, outputs, each_row=True)])


def cache_folder() -> Path:
    """Where generated modules are written: :func:`._cache.generated_folder` (``$ISM_ROBOT_CACHE_DIR``,
    else the user's cache folder, else a private one in the temporary folder), checked to be
    the user's alone, since what is there is imported and run."""
    return generated_folder()


_MODULES: dict[str, object] = {}  # kept for the process's life: compiled drivers hold their addresses
_LOADING = threading.Lock()


def load_generated(source: str):
    """The module of generated ``source``: written once under its hash (atomically: a temporary
    file, then a rename), imported once per process; numba compiles it or loads it from its
    cache beside the file."""
    digest = hashlib.sha256(source.encode()).hexdigest()[:24]
    with _LOADING:
        module = _MODULES.get(digest)
        if module is None:
            module = _MODULES[digest] = _import(digest, source)
    return module


def _import(digest: str, source: str):
    return import_generated(f"ism_robot_generated_{digest}", source, context=compiling("the robot's generated dynamics"))


@dataclass(frozen=True, eq=False)
class Dynamics:
    """A chain's generated ``aba`` and ``rnea`` and their parameters.

    Attributes
    ----------
    n
        Joints.
    aba, rnea
        The compiled functions, callable from Python and from numba (:data:`ABA_SIGNATURE`,
        :data:`RNEA_SIGNATURE`).
    P
        Their run-time parameters (:func:`parameters`).
    """

    n: int
    aba: object
    rnea: object
    P: np.ndarray

    @cached_property
    def _addresses(self) -> tuple[int, int]:
        return address_of(self.aba, ABA_SIGNATURE), address_of(self.rnea, RNEA_SIGNATURE)

    def arguments(self) -> tuple:
        """The model as the compiled drivers take it (:data:`MODEL`)."""
        return (*self._addresses, self.P)


_DYNAMICS: dict[str, Dynamics] = {}


def dynamics_of(chain: Chain) -> Dynamics:
    """The chain's :class:`Dynamics`, its module generated (or found in the cache); one per
    distinct chain and process, so that a campaign's many runs trace each model once (its
    ``P`` is shared: not to be written)."""
    digest = hashlib.sha256()
    for array in (chain.parent, chain.kind, chain.rotation, chain.translation, chain.axis, chain.mass, chain.com,
                  chain.inertia, chain.armature, chain.gravity):
        digest.update(np.ascontiguousarray(array).tobytes())
    key = digest.hexdigest()
    known = _DYNAMICS.get(key)
    if known is None:
        module = load_generated(generate(chain))
        known = _DYNAMICS[key] = Dynamics(chain.n, module.aba, module.rnea, parameters(chain))
    return known


def for_model(model: pin.Model) -> Dynamics:
    """:func:`dynamics_of` the model's chain (:func:`~.chain.compile_model`)."""
    return dynamics_of(compile_model(model))


def no_dynamics() -> tuple:
    """The :data:`MODEL` argument of a strategy that evaluates no model (never called)."""
    return (0, 0, np.zeros(0))


def tool_tracker(robot):
    """``track(qs, out)``: the tool point's world positions (N, 3) for the configurations ``qs``
    (N, n, C-contiguous) into ``out``, by code generated for the robot's chain and tool point.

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
    return load_generated(generate_point(chain, joint, point)).point


def tool_positions(robot, qs: np.ndarray) -> np.ndarray:
    """Tool-point positions for many configurations, (N, 3)."""
    qs = np.ascontiguousarray(qs, dtype=float)
    out = np.empty((qs.shape[0], 3))
    tool_tracker(robot)(qs, out)
    return out


@intrinsic
def call_dynamics(typingctx, address, P, q, v, x, out):
    """``function(P, q, v, x, out)`` for the generated ``aba`` or ``rnea`` at ``address``, in
    numba's calling convention (as :func:`~.pieces.call_law` calls a law)."""
    arguments = (_F1,) * 5
    if not all(given == _F1 for given in (P, q, v, x, out)):
        return None  # only C-contiguous float64 vectors: a typing error names the call
    signature = types.void(types.intp, *arguments)

    def codegen(context, builder, sig, llargs):
        call_at(context, builder, llargs[0], types.void, arguments, llargs[1:])
        return context.get_dummy_value()

    return signature, codegen
