"""A new equivalent-control filter as a plug-in, compiled into both engines: a second-order
Butterworth low-pass designed with ``scipy.signal`` in place of the paper's first-order filter
(21). Its roll-off of 40 dB a decade (against 20) takes more of the sign law's switching out of
the estimate h_hat = -y at the same cut-off, for a little more lag.

The cut-off is the mode's ``1 / (2 pi mu_s)`` Hz, so the scenario's ``mu_s`` keeps its meaning
of a time constant. The filter is one compiled function of the documented signature
(``ism_robot.kernels.pieces.FILTER_SIGNATURE``), here the transposed direct form II of the
designed (b, a); it is registered under a name for the scenario keys ``mode1.filter`` and
``mode2.filter``:

    ism-robot compare --import examples/plugin_filter.py --config examples/butterworth_filter.toml

(``--import`` takes a module name or a file; an installed package can declare it under the
entry-point group ``ism_robot.strategies`` instead.)
"""

from __future__ import annotations

import numba
import numpy as np
from scipy import signal

from ism_robot.control import CompiledFilter, register_filter


@numba.njit  # no cache: this file may be imported under several module names
def butterworth2_filter(x, parameters, state, dt):
    """y = b0 x + s0; s0 <- b1 x - a1 y + s1; s1 <- b2 x - a2 y (parameters b0, b1, b2, a1, a2)."""
    b0, b1, b2, a1, a2 = parameters[0], parameters[1], parameters[2], parameters[3], parameters[4]
    y = b0 * x + state[0]
    state[0] = b1 * x - a1 * y + state[1]
    state[1] = b2 * x - a2 * y
    return y


def design(mu_s: float, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """(b, a) of the second-order Butterworth low-pass with cut-off 1 / (2 pi mu_s) Hz at the
    sample rate 1 / dt (bilinear transform, pre-warped at the cut-off: scipy.signal.butter)."""
    return signal.butter(2, 1.0 / (2.0 * np.pi * mu_s), btype="low", fs=1.0 / dt)


def butterworth2(cfg, dt: float) -> CompiledFilter:
    """The filter of the mode's table ``cfg`` (its ``mu_s``) at the sample time ``dt``."""
    b, a = design(cfg.mu_s, dt)
    return CompiledFilter(butterworth2_filter, (b[0], b[1], b[2], a[1], a[2]), time_constant_s=cfg.mu_s, dt=dt)


register_filter("butterworth2", butterworth2)
