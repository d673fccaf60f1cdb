"""The two control structures of the paper, each an ISM loop on its own error coordinates.

- :class:`DecentralizedISM` (Mode 1, Section III-A): per joint, on motor-side errors Kr e1,
  Kr e2, with a constant diagonal nominal inertia B-bar; tau = -B-bar Kr^-1 v_dec. Everything
  else (reference acceleration, friction, configuration-dependent inertia, Coriolis, gravity) is
  the perturbation h_dec, a motor-side acceleration.
- :class:`CentralizedISM` (Mode 2, Section III-B): inverse dynamics
  tau = -B(q) v_cen + n_hat(q, dq), one RNEA call of the controller's model with acceleration
  -v_cen plus its friction model; h_cen = ddq_ref - B^-1 (n_hat - n), joint side.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np
import pinocchio as pin

from ..analysis.model import mode1_torque_gain
from ..errors import InputError, counted, shown
from ..kernels import layout as L
from .base import MODE_CEN, MODE_DEC, register
from .compiled import CompiledStrategy
from .ism import LAWS, NOMINALS, IntegralSlidingMode, filter_from_config

if TYPE_CHECKING:
    from ..config import IsmConfig
    from ..setup import Setup


def ism_from_config(cfg: "IsmConfig", dt: float, n: int, *, mode_key: str = "a mode") -> IntegralSlidingMode:
    """An ISM loop from one mode's configuration (``mode_key``, ``"mode1"`` or ``"mode2"``, names
    it in messages); checks that K has one entry per joint and that the law, filter and nominal
    law are registered."""
    if len(cfg.K) != n:
        raise InputError(f"scenario key 'K' of {mode_key} has {counted(len(cfg.K), 'entry', 'entries')}; "
                         f"the robot has {counted(n, 'joint')}")
    LAWS.factory(cfg.law, key=f"{mode_key}.law")
    nominal = NOMINALS.factory(cfg.nominal, key=f"{mode_key}.nominal")(cfg)
    return IntegralSlidingMode.from_gains(kp=cfg.kp, kd=cfg.kd, K=cfg.K, m=cfg.m, mu=cfg.mu_s, dt=dt, law=cfg.law,
                                          width=cfg.boundary_width,
                                          estimator=filter_from_config(cfg, dt, key=f"{mode_key}.filter"),
                                          nominal=nominal, key=f"{mode_key}.law")


class IsmModeStrategy(CompiledStrategy):
    """Shared behaviour of the single-mode strategies: errors -> ISM loop -> torque."""

    mode: int = MODE_DEC

    def __init__(self, ism: IntegralSlidingMode) -> None:
        self.ism = ism

    @property
    def n(self) -> int:
        """Number of joints."""
        return self.ism.n

    def compile_into(self, program) -> None:
        """This mode's loop and torque, and the strategy fixed in this mode."""
        self.compile_mode_into(program)
        program.P[L.P_FIXED_MODE] = self.mode

    def compile_mode_into(self, program) -> None:
        """This mode's loop and torque (what the switched strategy composes)."""
        self.ism.compile_into(program, self.mode)


@register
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
    gravity_model
        A controller model whose gravity g_hat(q) the torque adds (``mode1.gravity_feedforward``),
        or ``None`` for the paper's tau = -B-bar Kr^-1 v.
    """

    name = "dec"
    modes = (MODE_DEC,)
    mode = MODE_DEC

    def __init__(self, ism: IntegralSlidingMode, *, gear_ratio: np.ndarray, nominal_inertia: np.ndarray,
                 gravity_model: pin.Model | None = None) -> None:
        super().__init__(ism)
        self.gear_ratio = np.asarray(gear_ratio, dtype=float)
        self.nominal_inertia = np.asarray(nominal_inertia, dtype=float)
        self.gravity_model = gravity_model
        # tau = Kr tau_m = -Kr (Kr^-1 B-bar Kr^-1) v = -(B-bar / Kr) v, all diagonal. (A zero or
        # non-finite inertia or gear gives no torque: compile_mode_into refuses it by name.)
        with np.errstate(divide="ignore", invalid="ignore"):
            self.torque_per_v = -1.0 / mode1_torque_gain(self.gear_ratio, self.nominal_inertia)

    @classmethod
    def from_setup(cls, setup: "Setup") -> "DecentralizedISM":
        robot = setup.robot
        return cls(
            ism_from_config(setup.scenario.mode1, setup.dt, robot.nv, mode_key="mode1"),
            gear_ratio=robot.gear_ratio,
            nominal_inertia=setup.nominal_inertia,
            gravity_model=setup.controller_model if setup.scenario.mode1.gravity_feedforward else None,
        )

    @property
    def scale(self) -> np.ndarray:
        """Error-coordinate scale (see :class:`~ism_robot.control.base.StepInfo`): Kr."""
        return self.gear_ratio

    def compile_mode_into(self, program) -> None:
        super().compile_mode_into(program)
        program.set_joints(L.J_GEAR, self.gear_ratio, f"strategy '{self.name}': its gear ratio", sign="positive")
        program.set_joints(L.J_TORQUE_PER_V, self.torque_per_v, f"strategy '{self.name}': its torque per v, "
                           "-B-bar / Kr (from its nominal inertia)", sign="nonzero")
        if self.gravity_model is not None:
            program.P[L.P_GRAVITY_FEEDFORWARD] = 1.0
            program.set_controller(self.gravity_model)


@register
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

    @classmethod
    def from_setup(cls, setup: "Setup") -> "CentralizedISM":
        return cls(
            ism_from_config(setup.scenario.mode2, setup.dt, setup.robot.nv, mode_key="mode2"),
            model=setup.controller_model,
            viscous_friction=setup.controller_viscous_friction,
            coulomb_friction=setup.controller_coulomb_friction,
            coulomb_velocity=setup.scenario.plant.coulomb_velocity,
        )

    @property
    def scale(self) -> np.ndarray:
        """Error-coordinate scale: ones (joint side)."""
        return np.ones(self.n)

    def compile_mode_into(self, program) -> None:
        super().compile_mode_into(program)
        program.set_joints(L.J_FV_HAT, self.viscous_friction, f"strategy '{self.name}': its viscous friction",
                           sign="non-negative")
        program.set_joints(L.J_FS_HAT, self.coulomb_friction, f"strategy '{self.name}': its Coulomb friction",
                           sign="non-negative")
        velocity = self.coulomb_velocity
        if not (isinstance(velocity, (int, float, np.floating)) and math.isfinite(velocity) and velocity > 0):
            raise InputError(f"strategy '{self.name}': its Coulomb smoothing velocity must be a positive finite "
                             f"number, got {shown(velocity)}")
        program.P[L.P_VS] = velocity
        program.set_controller(self.model)
