"""A new switching index as a plug-in, compiled into both engines: the peak, not the RMS, of
Mode 1's estimate once the static load its nominal gravity explains is removed,

    p_sw = max_j | h_hat_j - (Kr / B-bar)_j g_hat_j(q) |,

so that one joint's demand alone can call for the centralized mode, where the RMS over three
joints would dilute it. The index is one compiled function of the documented signature
(``ism_robot.kernels.pieces.INDEX_SIGNATURE``: the active loop's h_hat, the controller model's
gravity at the measured q, its per-joint rows); it declares that it takes the gravity and its
row Kr / B-bar, and is registered under a name for the scenario keys ``switching.mode1_index``
and ``switching.mode2_index``:

    ism-robot compare --import examples/plugin_index.py --config examples/peak_index.toml

(``--import`` takes a module name or a file; an installed package can declare it under the
entry-point group ``ism_robot.strategies`` instead.)
"""

from __future__ import annotations

import numba

from ism_robot.analysis.model import mode1_torque_gain
from ism_robot.control import CompiledIndex, register_index
from ism_robot.errors import InputError


@numba.njit  # no cache: this file may be imported under several module names
def peak_minus_gravity_index(h_hat, gravity, parameters):
    """max_j |h_hat_j - parameters[0, j] gravity_j| (row 0: Kr / B-bar)."""
    peak = 0.0
    for j in range(h_hat.shape[0]):
        d = abs(h_hat[j] - parameters[0, j] * gravity[j])
        if d > peak:
            peak = d
    return peak


def peak_minus_gravity(setup, mode: int) -> CompiledIndex:
    """The index for Mode 1 of ``setup`` (Kr and B-bar of its decentralized loop)."""
    if mode != 1:
        raise InputError("scenario key 'switching.mode2_index': 'peak_minus_gravity' is Mode 1's index")
    rows = mode1_torque_gain(setup.robot.gear_ratio, setup.nominal_inertia)[None]
    return CompiledIndex(peak_minus_gravity_index, rows, gravity=True, model=setup.controller_model)


register_index("peak_minus_gravity", peak_minus_gravity)
