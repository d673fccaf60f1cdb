"""The simulated robot: true dynamics with friction, model mismatch, and noisy sensors.

The plant is B(q) ddq + C(q, dq) dq + g(q) + Fv dq + Fs tanh(dq / v_s) = tau, integrated with
semi-implicit Euler under a torque held over each sample interval (ZOH), optionally in
substeps. Pinocchio's ABA gives ddq (it includes ``model.armature``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from .kernels import pieces
from .robot import Robot


def with_payload(model: pin.Model, frame_id: int, mass: float) -> pin.Model:
    """A copy of ``model`` carrying a point mass at frame ``frame_id`` (no change if mass is 0)."""
    out = pin.Model(model)
    if mass > 0:
        frame = out.frames[frame_id]
        joint = frame.parentJoint
        point = pin.Inertia(mass, frame.placement.translation, np.zeros((3, 3)))
        out.appendBodyToJoint(joint, point, pin.SE3.Identity())
    return out


def with_mass_scale(model: pin.Model, scale: float) -> pin.Model:
    """A copy of ``model`` with every link's mass and rotational inertia multiplied by ``scale``."""
    out = pin.Model(model)
    if scale != 1.0:
        for i in range(1, out.njoints):
            inertia = out.inertias[i]
            out.inertias[i] = pin.Inertia(inertia.mass * scale, inertia.lever, inertia.inertia * scale)
    return out


def friction_torque(dq: np.ndarray, viscous: np.ndarray, coulomb: np.ndarray, coulomb_velocity: float) -> np.ndarray:
    """Fv dq + Fs tanh(dq / v_s): viscous plus smoothed Coulomb friction, shape (n,)
    (:func:`ism_robot.kernels.pieces.friction`, the engines' formula)."""
    dq = np.ascontiguousarray(dq, dtype=float)
    return pieces.friction(np.ascontiguousarray(viscous, dtype=float), np.ascontiguousarray(coulomb, dtype=float),
                           float(coulomb_velocity), dq, np.empty(dq.shape[0]))


@dataclass
class PlantState:
    """True joint positions and velocities, shape (n,)."""

    q: np.ndarray
    dq: np.ndarray


class Plant:
    """The true robot.

    Parameters
    ----------
    robot
        The robot (model and friction).
    dt
        Sample time T, s (the torque is held over it).
    payload_kg
        Point mass at the tool frame that the plant carries.
    coulomb_velocity
        Smoothing velocity v_s of tanh(dq / v_s), rad/s.
    substeps
        Integration substeps per sample.
    payload_from_s
        The payload is carried from this time on (0: from the start).
    """

    def __init__(self, robot: Robot, *, dt: float, payload_kg: float = 0.0, coulomb_velocity: float = 1e-3,
                 substeps: int = 1, payload_from_s: float = 0.0):
        self.robot = robot
        self.model = with_payload(robot.model, robot.tool_frame_id, payload_kg)
        self.data = self.model.createData()
        self.payload_from_s = float(payload_from_s) if payload_kg > 0 else 0.0
        if self.payload_from_s > 0:
            self.model_before = pin.Model(robot.model)
            self.data_before = self.model_before.createData()
        self.dt = float(dt)
        self.substeps = int(substeps)
        self.viscous = np.ascontiguousarray(robot.viscous_friction, dtype=float)
        self.coulomb = np.ascontiguousarray(robot.coulomb_friction, dtype=float)
        self.coulomb_velocity = float(coulomb_velocity)

    def _model_at(self, t: float) -> tuple[pin.Model, pin.Data]:
        """The plant's model and its data at time ``t`` (before the payload is picked up, or after)."""
        if t < self.payload_from_s:
            return self.model_before, self.data_before
        return self.model, self.data

    def step(self, state: PlantState, tau: np.ndarray, t: float = 0.0) -> np.ndarray:
        """Advance ``state`` by one sample interval from time ``t`` under the held torque ``tau``:
        the compiled engines' substep loop (:func:`~ism_robot.kernels.pieces.hold_interval`, its
        Python source) with Pinocchio's ``aba`` as the dynamics.

        Returns
        -------
        numpy.ndarray
            The acceleration at the start of the interval, shape (n,) (the plant's true ddq at
            the sample instant, which defines the true perturbation h).
        """
        state.q, state.dq = np.array(state.q, dtype=float), np.array(state.dq, dtype=float)
        tau = np.ascontiguousarray(tau, dtype=float)
        n = state.q.shape[0]
        net, fric, first, substep = (np.empty(n) for _ in range(4))
        pieces.hold_interval.py_func(_pinocchio_aba, self._model_at(t), state.q, state.dq, tau, self.viscous,
                                     self.coulomb, self.coulomb_velocity, self.substeps, self.dt, net, fric, first,
                                     substep)
        return first


def _pinocchio_aba(model: tuple[pin.Model, pin.Data], q: np.ndarray, dq: np.ndarray, tau: np.ndarray,
                   out: np.ndarray) -> None:
    """Pinocchio's articulated-body algorithm into ``out``: the reference engine's dynamics, apart
    from the compiled engines' generated one (the ``accelerate`` of
    :func:`~ism_robot.kernels.pieces.hold_interval`)."""
    out[:] = pin.aba(model[0], model[1], q, dq, tau)


class Sensor:
    """Joint position and velocity measurements with white Gaussian noise.

    Parameters
    ----------
    q_std, dq_std
        Standard deviations, rad and rad/s.
    rng
        The run's random generator (seeded from the scenario's seed).
    n
        Number of joints.
    block
        Number of samples of noise :meth:`measure` draws at once (consecutive variates: the
        sequence depends only on the generator, not on how it is drawn).
    """

    def __init__(self, *, q_std: float, dq_std: float, rng: np.random.Generator, n: int, block: int = 4096):
        self.std = np.array([q_std, dq_std])[:, None]
        self.rng = rng
        self.n = n
        self.block = block
        self._buffer = np.empty((0, 2, n))
        self._next = 0

    def noise(self, count: int, out: np.ndarray | None = None) -> np.ndarray:
        """The next ``count`` samples of noise, shape (count, 2, n): [:, 0] on q, [:, 1] on dq.

        Successive calls continue one sequence, the same whatever the call sizes, and the same
        that :meth:`measure` adds (the fast engines use this). ``out``, if given, is an array of
        that shape to write into and return: samples :meth:`measure` left buffered come first,
        the rest are drawn straight into it (no copy if it is C-contiguous).
        """
        if out is None:
            out = np.empty((count, 2, self.n))
        take = min(count, self._buffer.shape[0] - self._next)
        if take > 0:
            out[:take] = self._buffer[self._next : self._next + take]
            self._next += take
        rest = out[take:]
        if rest.shape[0]:
            if rest.flags.c_contiguous:
                self.rng.standard_normal(out=rest)
                rest *= self.std  # the same products as std * variates
            else:
                rest[...] = self.std * self.rng.standard_normal(rest.shape)
        return out

    def measure(self, state: PlantState) -> tuple[np.ndarray, np.ndarray]:
        """Noisy (q, dq), each shape (n,)."""
        if self._next >= self._buffer.shape[0]:
            self._buffer = self.std * self.rng.standard_normal((self.block, 2, self.n))
            self._next = 0
        noise = self._buffer[self._next]
        self._next += 1
        return state.q + noise[0], state.dq + noise[1]


class LevantDifferentiator:
    """Levant's first-order robust exact differentiator, per joint, sampled at ``dt``.

    With f the measured position and L >= |f''|:
    dz0/dt = -1.5 L^(1/2) |z0 - f|^(1/2) sgn(z0 - f) + z1,  dz1/dt = -1.1 L sgn(z0 - f);
    z1 estimates f' in finite time, exactly without noise, within O(L^(1/2) eps^(1/2)) with noise of
    size eps (Levant 1998). Integrated with explicit Euler at the sample time.
    """

    def __init__(self, *, lipschitz: float, dt: float, n: int):
        self.L, self.dt = float(lipschitz), float(dt)
        self.z0 = None
        self.z1 = np.zeros(n)

    def __call__(self, f: np.ndarray) -> np.ndarray:
        if self.z0 is None:
            self.z0 = f.copy()  # start on the first sample, at rest
        err = self.z0 - f
        v0 = -1.5 * np.sqrt(self.L * np.abs(err)) * np.sign(err) + self.z1
        z1 = self.z1.copy()
        self.z0 = self.z0 + self.dt * v0
        self.z1 = self.z1 + self.dt * (-1.1 * self.L * np.sign(err))
        return z1


class DifferentiatingSensor:
    """A sensor whose velocity is differentiated from its position (wraps a :class:`Sensor`)."""

    def __init__(self, sensor: Sensor, differentiator: LevantDifferentiator):
        self.sensor, self.differentiator = sensor, differentiator

    def measure(self, state: PlantState) -> tuple[np.ndarray, np.ndarray]:
        q, _ = self.sensor.measure(state)
        return q, self.differentiator(q)
