"""A new actuator as a plug-in, compiled into both engines: a motor whose torque follows the
command through its current loop, a first-order lag of bandwidth f_c, and saturates at the
robot's limits.

The actuator is one compiled function of the documented signature
(``ism_robot.kernels.pieces.ACTUATOR_SIGNATURE``): per joint, the torque applied over the hold
interval is the lag's output, which then moves towards the clipped command,
y <- y + alpha (sat(tau) - y) with alpha = 1 - exp(-2 pi f_c T) (the lag exactly discretised
with the command held). It is registered under a name for the scenario key ``actuator.name``;
its bandwidth is ``actuator.parameters[0]``, Hz:

    ism-robot compare --import examples/plugin_actuator.py --config examples/motor_lag.toml

With ``actuator.anti_windup`` on (the default) the ISM integral is fed the control the lagged
torque realises, as it is for the built-in saturation.
"""

from __future__ import annotations

import numba
import numpy as np

from ism_robot.control import CompiledActuator, register_actuator
from ism_robot.errors import InputError


@numba.njit  # no cache: this file may be imported under several module names
def motor_lag_actuator(tau, limit, parameters, state, dt):
    """The lag's output y = state[0]; then y <- y + alpha (clip(tau, +-limit) - y), alpha = parameters[0]."""
    applied = state[0]
    command = min(max(tau, -limit), limit)
    state[0] = applied + parameters[0] * (command - applied)
    return applied


def lag_gain(bandwidth_hz: float, dt: float) -> float:
    """alpha = 1 - exp(-2 pi f_c T): the first-order lag of bandwidth f_c over one held sample."""
    return float(-np.expm1(-2.0 * np.pi * bandwidth_hz * dt))


def motor_lag(cfg, limit, dt: float) -> CompiledActuator:
    """The actuator of the ``[actuator]`` table ``cfg`` (its ``parameters = [bandwidth_hz]``)."""
    if len(cfg.parameters) != 1 or not cfg.parameters[0] > 0:
        raise InputError("scenario key 'actuator.parameters': the motor_lag actuator takes one positive number, the "
                         f"current loop's bandwidth in Hz; got {list(cfg.parameters)}")
    # It clips at the robot's limits, so each joint must have one (needs_torque_limit).
    return CompiledActuator(motor_lag_actuator, (lag_gain(cfg.parameters[0], dt),), limit, cfg.anti_windup,
                            needs_torque_limit=True)


register_actuator("motor_lag", motor_lag)
