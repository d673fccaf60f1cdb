"""What needs the strategy classes: the sliding band of the laws a strategy actually runs (a
registry variant swaps the scenario's sign law for its own), and the scenario's switching
indices along the reference (each index evaluates itself, the compiled function a run calls)."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from ..control.base import MODE_CEN, MODE_DEC
from ..control.ism import BoundaryLayerLaw
from ..control.switched import index_from_config
from ..kernels import pieces
from ..kernels.dynamics import for_model
from .band import noise_allowance

if TYPE_CHECKING:
    from ..control.base import Strategy
    from ..control.ism import IntegralSlidingMode
    from ..setup import Setup


def mode_loops(strategy: Strategy) -> dict[int, IntegralSlidingMode]:
    """Row of the band (0: Mode 1, 1: Mode 2) -> the IntegralSlidingMode a strategy runs there."""
    strategy = getattr(strategy, "inner", strategy)  # a wrapper such as Actuated
    loops = {}
    for part in (getattr(strategy, "dec", None), getattr(strategy, "cen", None), strategy):
        ism = getattr(part, "ism", None)
        if ism is not None:
            loops.setdefault(0 if part.mode == MODE_DEC else 1, ism)
    return loops


def strategy_band(setup: Setup, strategy: Strategy) -> np.ndarray:
    """:func:`~ism_robot.analysis.band.sliding_band` for the laws the strategy actually runs:
    inside a boundary layer |Sigma| settles within the layer plus the noise, whatever the sign
    law's reach.

    Returns
    -------
    numpy.ndarray
        Shape (2, n), as the scenario's band (``setup.sliding_band``).
    """
    band = setup.sliding_band.copy()
    noise = noise_allowance(setup)
    for row, ism in mode_loops(strategy).items():
        if isinstance(ism.law, BoundaryLayerLaw):
            band[row] = np.maximum(band[row], ism.law.width + noise[row])
    return band


def switching_indices_along_reference(setup: Setup, h: dict) -> tuple[np.ndarray, np.ndarray]:
    """The switching block's two indices along perfect tracking, the run's own: each mode's as the
    scenario's ``switching.modeN_index`` names it, evaluated by its compiled function
    (:meth:`~ism_robot.control.switched.CompiledIndex.evaluate`).

    Parameters
    ----------
    setup
        The scenario's setup.
    h
        ``"t"``, and the estimates ``"mode1"``, ``"mode2"`` at those instants (h along the
        reference for the indices perfect tracking gives; zeros for what a restarted filter
        reads).

    Returns
    -------
    tuple of numpy.ndarray
        Mode 1's index and Mode 2's, each shape (len(h["t"]),).
    """
    n = setup.robot.nv
    q, _, _ = setup.reference.sample(h["t"])
    indices = []
    for mode, key in ((MODE_DEC, "mode1"), (MODE_CEN, "mode2")):
        index = index_from_config(setup, mode)
        model = for_model(setup.controller_model).arguments() if index.gravity else None
        zero, gravity = np.zeros(n), np.zeros(n)
        values = np.ascontiguousarray(h[key], dtype=float)
        indices.append(np.array([
            index.evaluate(values[k], pieces.controller_gravity(model, np.ascontiguousarray(q[k]), zero, gravity)
                           if model is not None else zero) for k in range(q.shape[0])]))
    return indices[0], indices[1]
