"""The sliding band of the laws a strategy actually runs (a registry variant swaps the
scenario's sign law for its own)."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from ..control.base import MODE_DEC
from ..control.ism import BoundaryLayerLaw
from .band import sigma_noise

if TYPE_CHECKING:
    from ..control.base import Strategy
    from ..control.ism import IntegralSlidingMode
    from ..setup import Setup


def mode_loops(strategy: Strategy) -> dict[int, IntegralSlidingMode]:
    """Row of the band (0: Mode 1, 1: Mode 2) -> the IntegralSlidingMode a strategy runs there."""
    strategy = getattr(strategy, "inner", strategy)  # a wrapper such as TorqueSaturation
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
    s = setup.scenario
    for row, ism in mode_loops(strategy).items():
        if isinstance(ism.law, BoundaryLayerLaw):
            cfg, scale = (s.mode1, setup.robot.gear_ratio) if row == 0 else (s.mode2, 1.0)
            noise = sigma_noise(cfg, s.noise, scale)
            band[row] = np.maximum(band[row], ism.law.width + noise)
    return band
