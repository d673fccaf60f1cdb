"""Test oracle (the readable numpy implementation the compiled pieces replaced): The two control structures of the paper, each an ISM loop on its own error coordinates.

- :class:`DecentralizedISM` (Mode 1, Section III-A): per joint, on motor-side errors Kr e1,
  Kr e2, with a constant diagonal nominal inertia B-bar; tau = -B-bar Kr^-1 v_dec. Everything
  else (reference acceleration, friction, configuration-dependent inertia, Coriolis, gravity) is
  the perturbation h_dec, a motor-side acceleration.
- :class:`CentralizedISM` (Mode 2, Section III-B): inverse dynamics
  tau = -B(q) v_cen + n_hat(q, dq), one RNEA call of the controller's model with acceleration
  -v_cen plus its friction model; h_cen = ddq_ref - B^-1 (n_hat - n), joint side.
"""

from __future__ import annotations

from abc import abstractmethod
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
import pinocchio as pin

from ism_robot.control.base import MODE_CEN, MODE_DEC, StepInfo, Strategy
from .ism import IntegralSlidingMode, IsmState

if TYPE_CHECKING:
    from ism_robot.config import IsmConfig
    from ism_robot.setup import Setup


def ism_from_config(cfg: "IsmConfig", dt: float, n: int) -> IntegralSlidingMode:
    """An ISM loop from one mode's configuration; checks that K has one entry per joint."""
    from ism_robot.errors import InputError

    if len(cfg.K) != n:
        raise InputError(f"scenario key 'K' of a mode has {len(cfg.K)} entries; the robot has {n} joints")
    if cfg.nominal not in ("pd", "pid"):
        raise ValueError(f"the oracle has no nominal law '{cfg.nominal}'")
    return IntegralSlidingMode.from_gains(kp=cfg.kp, kd=cfg.kd, K=cfg.K, m=cfg.m, mu=cfg.mu_s, dt=dt, law=cfg.law,
                                          width=cfg.boundary_width, ki=cfg.ki if cfg.nominal == "pid" else None)


@dataclass
class ModeState:
    """State of a single-mode strategy: its ISM memory, a Pinocchio workspace, the diagnostics."""

    ism: IsmState
    info: StepInfo
    data: object = None  # pinocchio.Data of the controller model (Mode 2 only)


class IsmModeStrategy(Strategy):
    """Shared behaviour of the single-mode strategies: errors -> ISM loop -> torque."""

    mode: int = MODE_DEC

    def __init__(self, ism: IntegralSlidingMode) -> None:
        self.ism = ism

    @property
    def n(self) -> int:
        """Number of joints."""
        return self.ism.n

    @abstractmethod
    def errors(self, q, dq, q_ref, dq_ref) -> tuple[np.ndarray, np.ndarray]:
        """Error coordinates (e1, e2) of this mode."""

    @abstractmethod
    def torque(self, state: ModeState, q: np.ndarray, dq: np.ndarray, v: np.ndarray) -> np.ndarray:
        """Joint torque that realises the auxiliary input v."""

    @property
    @abstractmethod
    def scale(self) -> np.ndarray:
        """Error-coordinate scale (see :class:`~ism_robot.control.base.StepInfo`)."""

    def new_state(self) -> ModeState:
        info = StepInfo(self.n, mode=self.mode)
        info.scale = self.scale
        return ModeState(ism=self.ism.new_state(), info=info)

    def start(self, state: ModeState, t, q, dq, q_ref, dq_ref) -> None:
        self.ism.start(state.ism, *self.errors(q, dq, q_ref, dq_ref))

    def compute(self, state: ModeState, t, q, dq, q_ref, dq_ref) -> np.ndarray:
        e1, e2 = self.errors(q, dq, q_ref, dq_ref)
        v = self.ism.step(state.ism, e1, e2)
        info, ism = state.info, state.ism
        info.v, info.sigma, info.Sigma, info.h_hat = v, ism.sigma, ism.Sigma, ism.h_hat
        return self.torque(state, q, dq, v)


class DecentralizedISM(IsmModeStrategy):
    """Mode 1: decentralized ISM per joint on motor-side coordinates (strategy "Dec").

    Parameters
    ----------
    ism
        The ISM loop (motor-side gains).
    gear_ratio
        Kr, shape (n,).
    nominal_inertia
        B-bar, constant diagonal nominal inertia, joint side, shape (n,).
    """

    name = "dec"
    modes = (MODE_DEC,)
    mode = MODE_DEC

    def __init__(self, ism: IntegralSlidingMode, *, gear_ratio: np.ndarray, nominal_inertia: np.ndarray,
                 gravity_model=None) -> None:
        super().__init__(ism)
        self.gear_ratio = np.asarray(gear_ratio, dtype=float)
        self.nominal_inertia = np.asarray(nominal_inertia, dtype=float)
        self.gravity_model = gravity_model  # tau adds its g(q) (mode1.gravity_feedforward)
        # tau = Kr tau_m = -Kr (Kr^-1 B-bar Kr^-1) v = -(B-bar / Kr) v, all diagonal.
        self.torque_per_v = -self.nominal_inertia / self.gear_ratio

    @classmethod
    def from_setup(cls, setup: "Setup") -> "DecentralizedISM":
        robot = setup.robot
        return cls(
            ism_from_config(setup.scenario.mode1, setup.dt, robot.nv),
            gear_ratio=robot.gear_ratio,
            nominal_inertia=setup.nominal_inertia,
            gravity_model=setup.controller_model if setup.scenario.mode1.gravity_feedforward else None,
        )

    @property
    def scale(self) -> np.ndarray:
        return self.gear_ratio

    def errors(self, q, dq, q_ref, dq_ref):
        return self.gear_ratio * (q_ref - q), self.gear_ratio * (dq_ref - dq)

    def new_state(self) -> ModeState:
        state = super().new_state()
        if self.gravity_model is not None:
            state.data = self.gravity_model.createData()
        return state

    def torque(self, state, q, dq, v):
        if self.gravity_model is None:
            return self.torque_per_v * v
        return self.torque_per_v * v + pin.computeGeneralizedGravity(self.gravity_model, state.data, q)


class CentralizedISM(IsmModeStrategy):
    """Mode 2: centralized inverse-dynamics ISM (strategy "Cen").

    Parameters
    ----------
    ism
        The ISM loop (joint-side gains).
    model
        The controller's model of the robot (``pinocchio.Model``): B(q), C, g of n_hat.
    viscous_friction, coulomb_friction
        The controller's friction model, shape (n,), and the velocity of its smooth sign.
    coulomb_velocity
        Smoothing velocity of tanh(dq / coulomb_velocity), rad/s.
    """

    name = "cen"
    modes = (MODE_CEN,)
    mode = MODE_CEN

    def __init__(
        self,
        ism: IntegralSlidingMode,
        *,
        model: pin.Model,
        viscous_friction: np.ndarray,
        coulomb_friction: np.ndarray,
        coulomb_velocity: float,
    ) -> None:
        super().__init__(ism)
        self.model = model
        self.viscous_friction = np.asarray(viscous_friction, dtype=float)
        self.coulomb_friction = np.asarray(coulomb_friction, dtype=float)
        self.coulomb_velocity = float(coulomb_velocity)
        self._ones = np.ones(ism.n)

    @classmethod
    def from_setup(cls, setup: "Setup") -> "CentralizedISM":
        return cls(
            ism_from_config(setup.scenario.mode2, setup.dt, setup.robot.nv),
            model=setup.controller_model,
            viscous_friction=setup.controller_viscous_friction,
            coulomb_friction=setup.controller_coulomb_friction,
            coulomb_velocity=setup.scenario.plant.coulomb_velocity,
        )

    @property
    def scale(self) -> np.ndarray:
        return self._ones

    def new_state(self) -> ModeState:
        state = super().new_state()
        state.data = self.model.createData()
        return state

    def errors(self, q, dq, q_ref, dq_ref):
        return q_ref - q, dq_ref - dq

    def torque(self, state, q, dq, v):
        friction = self.viscous_friction * dq + self.coulomb_friction * np.tanh(dq / self.coulomb_velocity)
        return pin.rnea(self.model, state.data, q, dq, -v) + friction
