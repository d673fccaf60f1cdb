"""The actuator between a strategy's torque and the plant: a component kind of its own.

A real arm cannot give the torque the controller asks at the first sample of the paper's
scenario (the nominal PD meets the initial error with -4.6e5 N m on joint 1, 323 times its
limit). The actuator maps the controller's torque to the torque the joint receives, per joint,
over each hold interval: :class:`IdealActuator` passes it through (the paper's simulation);
:class:`SaturatingActuator` clips it at the robot's torque limits after an optional rate limit.

With ``anti_windup`` (the default), the compiled driver feeds the active ISM loop's integral
the control the applied torque realises (:func:`ism_robot.kernels.pieces.anti_windup`): then
dSigma/dt = u_ISM + h holds while the torque is limited, sliding is kept through saturation, and
the nominal loop sees its control limited. Without it the lost torque enters the loop's
perturbation and its integral winds up.

Each actuator holds parameters; its arithmetic is one compiled function of
:data:`ism_robot.kernels.pieces.ACTUATOR_SIGNATURE`, and a plug-in (:class:`CompiledActuator`,
registered with :func:`register_actuator`) runs exactly as the built-ins do. Beside it an
actuator declares what the analysis needs of it: ``needs_torque_limit`` (it applies the robot's
limits, so each must be finite) and ``changed(applied, dt)``, where in a run's applied torque it
may have changed the controller's (the samples where the anti-windup fed the integral another
control, which the closed-loop error bound of :mod:`ism_robot.explain` must count apart);
``None`` where it cannot tell, and then no bound is claimed.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import InputError
from ..kernels import pieces
from .base import Registry, component_parameters


@dataclass(frozen=True)
class IdealActuator:
    """The joint receives the controller's torque (:func:`~ism_robot.kernels.pieces.ideal_actuator`).

    Parameters
    ----------
    limit
        The robot's torque limits, N m (n,): not applied; the metrics report the share of the
        run at or over them.
    """

    limit: np.ndarray
    anti_windup: bool = True
    function = staticmethod(pieces.ideal_actuator)
    needs_torque_limit = False

    def parameters(self) -> tuple[float, ...]:
        return ()

    def changed(self, applied: np.ndarray, dt: float) -> np.ndarray:
        """Nowhere: the joint receives the controller's torque (shape of ``applied``, all False)."""
        return np.zeros(np.shape(applied), dtype=bool)


@dataclass(frozen=True)
class SaturatingActuator:
    """The torque clipped at the robot's limits, after an optional rate limit
    (:func:`~ism_robot.kernels.pieces.saturating_actuator`).

    Parameters
    ----------
    limit
        Torque limits, N m (n,).
    rate_limit
        The largest |d tau / dt|, N m / s; 0 for none.
    anti_windup
        Feed the ISM integral the applied control (see the module docstring).
    """

    limit: np.ndarray
    rate_limit: float = 0.0
    anti_windup: bool = True
    function = staticmethod(pieces.saturating_actuator)
    needs_torque_limit = True

    def parameters(self) -> tuple[float, ...]:
        return (np.inf if self.rate_limit == 0.0 else float(self.rate_limit),)

    def changed(self, applied: np.ndarray, dt: float) -> np.ndarray:
        """Where the applied torque (N, n) is at a limit, or moved by the whole rate limit's step
        from the previous sample's (zero before t0, as the actuator's state starts): the samples
        where it may have clipped the controller's torque (a torque that only touches a bound
        counts too, which is on the safe side)."""
        applied = np.asarray(applied, dtype=float)
        at_limit = np.abs(applied) >= np.asarray(self.limit, dtype=float) * (1 - 1e-12)
        if self.rate_limit == 0.0:
            return at_limit
        step = np.abs(np.diff(applied, axis=0, prepend=np.zeros((1, applied.shape[1]))))
        return at_limit | (step >= self.rate_limit * dt * (1 - 1e-9))


@dataclass(frozen=True)
class CompiledActuator:
    """An actuator brought as a compiled function: the plug-in point for a new actuator.

    Parameters
    ----------
    function
        ``@numba.njit`` function ``actuator(tau, limit, parameters, state, dt) -> applied`` for
        one joint, of :data:`ism_robot.kernels.pieces.ACTUATOR_SIGNATURE`: its state (at most
        :data:`ism_robot.kernels.layout.ACTUATOR_STATES` values per joint, zero at t0) advanced
        in place over the hold interval.
    values
        Its parameters, in the order it reads them (at most
        :data:`ism_robot.kernels.layout.ACTUATOR_SLOTS`).
    limit
        The robot's torque limits, N m (n,), passed to it joint by joint.
    anti_windup
        Feed the ISM integral the applied control.
    needs_torque_limit
        It applies the robot's limits: a robot without a finite limit on every joint is refused.

    A plug-in that can tell where it changed the controller's torque from the applied one
    subclasses this and defines ``changed(applied, dt)`` as :class:`SaturatingActuator` does;
    without it, no closed-loop error bound is claimed for its runs.
    """

    function: object
    values: tuple
    limit: np.ndarray
    anti_windup: bool = True
    needs_torque_limit: bool = False

    def parameters(self) -> tuple[float, ...]:
        return component_parameters("actuator", self.function, self.values)

    def changed(self, applied: np.ndarray, dt: float) -> None:
        """Unknown for a compiled function alone (see the class)."""
        return None


def _ideal(cfg, limit: np.ndarray, dt: float) -> IdealActuator:
    _no_own_numbers(cfg)
    if cfg.rate_limit_nm_per_s:
        raise InputError("scenario key 'actuator.rate_limit_nm_per_s': the 'none' actuator limits nothing (the "
                         f"saturation's rate limit), got {cfg.rate_limit_nm_per_s:g}")
    return IdealActuator(limit, cfg.anti_windup)


def _saturating(cfg, limit: np.ndarray, dt: float) -> SaturatingActuator:
    _no_own_numbers(cfg)
    return SaturatingActuator(limit, cfg.rate_limit_nm_per_s, cfg.anti_windup)


def _no_own_numbers(cfg) -> None:
    """A built-in actuator takes no ``parameters`` (a plug-in's): given, they would be ignored."""
    if len(cfg.parameters):
        raise InputError(f"scenario key 'actuator.parameters': the '{cfg.name}' actuator takes none (they are a "
                         f"plug-in actuator's own numbers), got {list(cfg.parameters)}")


ACTUATORS = Registry("actuator", {"none": _ideal, "saturation": _saturating})
"""Actuators by name (the scenario key ``actuator.name``): each ``factory(actuator_config,
limit, dt)`` builds one from the ``[actuator]`` table, the robot's torque limits (n,) and the
sample time (a :class:`CompiledActuator` for a plug-in)."""
register_actuator = ACTUATORS.register


def actuator_from_config(cfg, limit: np.ndarray, dt: float):
    """The registered actuator ``cfg.name`` for the robot's torque ``limit``.

    Raises
    ------
    InputError
        If no actuator has that name (naming the key ``actuator.name``).
    """
    return ACTUATORS.factory(cfg.name, key="actuator.name")(cfg, np.asarray(limit, dtype=float), dt)
