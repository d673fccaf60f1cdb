"""What needs the strategy classes: the sliding band of the laws a strategy actually runs (a
registry variant swaps the scenario's sign law for its own), and the scenario's switching
indices along the reference (each index evaluates itself, the compiled function a run calls)."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from ..control.base import MODE_CEN, MODE_DEC
from ..control.ism import law_band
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
    """The sliding band of the laws the strategy actually runs: each loop's law's own band
    (:meth:`~ism_robot.control.ism.ReachingLaw.sliding_band`, checked by
    :func:`~ism_robot.control.ism.law_band`) over the sampled reach of
    :func:`~ism_robot.analysis.band.sliding_band`; a mode the strategy does not run keeps the reach.

    Returns
    -------
    numpy.ndarray
        Shape (2, n), as the scenario's band (``setup.sliding_band``).
    """
    reach = setup.sliding_band
    band = reach.copy()
    noise = noise_allowance(setup)
    for row, ism in mode_loops(strategy).items():
        band[row] = law_band(ism.law, reach[row], noise[row], what=f"Mode {row + 1}'s reaching law {_name(ism.law)}")
    return band


def _name(law) -> str:
    function = getattr(law, "function", None)
    return repr(getattr(function, "__name__", type(law).__name__))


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
        along = np.empty(q.shape[0])
        evaluate = index.evaluator(n, what=f"Mode {mode}'s switching index")
        for k in range(q.shape[0]):
            g = zero if model is None else pieces.controller_gravity(model, np.ascontiguousarray(q[k]), zero, gravity)
            along[k] = evaluate(values[k], g, f" along the reference at t = {h['t'][k]:.6g} s")
        indices.append(along)
    return indices[0], indices[1]
