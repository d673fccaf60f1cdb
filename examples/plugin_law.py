"""A new reaching law as a plug-in, compiled into both engines: the switched scheme with the
constant-plus-proportional rate law (Gao and Hung, 1993) in both modes,

    u_ISM = -K sgn(Sigma) - a Sigma,

which keeps the sign law's robustness (sliding while K > |h|) and adds a linear pull towards
Sigma = 0 that shortens the reaching phase after the initial error and after each switch. The
law is one compiled function of the documented signature
(``ism_robot.kernels.pieces.LAW_SIGNATURE``); the strategy is a small class that puts it in
both loops. Nothing else is needed for it to run compiled, single and batched:

    ism-robot run --import examples/plugin_law.py --strategy sw_pr --out sw_pr.npz
    ism-robot compare --import examples/plugin_law.py --strategies sw,sw_pr

(``--import`` takes a module name or a file; an installed package can declare it under the
entry-point group ``ism_robot.strategies`` instead.)
"""

from __future__ import annotations

import dataclasses

import numba
import numpy as np

from ism_robot.control import CompiledLaw, SwitchedISM, register

RATE_PER_S = 2000.0
"""a, 1/s: the linear term's rate; a T = 0.1 at T = 50 us, well inside the discrete limit a T < 2."""


@numba.njit  # no cache: this file may be imported under several module names
def proportional_rate_law(Sigma, K, a, b, w, dt):
    """u_ISM = -K sgn(Sigma) - a Sigma, for one joint; no state of its own."""
    return -K * np.sign(Sigma) - a * Sigma, w


@register
class SwitchedProportionalRate(SwitchedISM):
    """The switched scheme (strategy "Sw") with the proportional-rate reaching law in both modes."""

    name = "sw_pr"

    @classmethod
    def from_setup(cls, setup) -> "SwitchedProportionalRate":
        sw = SwitchedISM.from_setup(setup)
        for loop in (sw.dec, sw.cen):
            K = np.asarray(loop.ism.law.K, dtype=float)
            law = CompiledLaw(proportional_rate_law, K=K, a=np.full(K.shape, RATE_PER_S))
            loop.ism = dataclasses.replace(loop.ism, law=law)
        return cls(sw.dec, sw.cen, sw.block, initial_mode=sw.initial_mode)
