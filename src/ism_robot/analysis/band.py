"""The discrete sliding band of each mode: how far from zero a sampled sign law keeps Sigma.

A sampled sign law cannot keep Sigma at zero: one sample moves it by T (M u_ISM + h)_j, where
M(q) maps the mode's own switching control into Sigma-dot (Mode 1: M = Kr B(q)^-1 B-bar Kr^-1,
:func:`~ism_robot.analysis.model.mode1_coupling`; Mode 2: M = B(q)^-1 B-hat(q), with the
plant's B). While sliding, Sigma turns back at every crossing, so |Sigma_j| stays within a
sample or two's reach (:func:`sliding_band`); beyond it after the reaching phase, sliding was
lost.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from .model import mass_matrix, mode1_coupling, perturbation_along_reference

if TYPE_CHECKING:
    from ..config import IsmConfig, NoiseConfig
    from ..setup import Setup

NOISE_SIGMAS = 6.0  # noise allowed in sigma: a Gaussian exceeds 6 std devs once in ~5e8 samples


def sigma_noise(cfg: IsmConfig, noise: NoiseConfig, scale) -> np.ndarray | float:
    """The measurement noise allowed in a mode's sigma: :data:`NOISE_SIGMAS` standard deviations
    of sigma = scale (m e + de) under the sensor's noise.

    Parameters
    ----------
    cfg
        The mode's ISM settings (its sliding-surface slope ``m``).
    noise
        The scenario's sensor noise (``q_std``, ``dq_std``).
    scale
        The mode's error scale: Kr (shape (n,)) in Mode 1, 1 in Mode 2.
    """
    return NOISE_SIGMAS * sigma_noise_std(cfg.m, noise, scale)


def sigma_noise_std(m: float, noise: NoiseConfig, scale=1.0) -> np.ndarray | float:
    """The standard deviation of sigma = scale (m e + de) under the sensor's white noise on q
    and dq (``noise.q_std``, ``noise.dq_std``)."""
    return scale * np.hypot(m * noise.q_std, noise.dq_std)


def noise_allowance(setup: Setup) -> np.ndarray:
    """The measurement noise each mode's band allows (:func:`sigma_noise`), shape (2, n): row 0
    Mode 1 (motor side, scale Kr), row 1 Mode 2 (joint side); reported beside the band."""
    s = setup.scenario
    return np.array([sigma_noise(s.mode1, s.noise, setup.robot.gear_ratio) * np.ones(setup.robot.nv),
                     sigma_noise(s.mode2, s.noise, 1.0) * np.ones(setup.robot.nv)])


def sliding_band(setup: Setup) -> np.ndarray:
    """The discrete sliding band of each mode, per joint, in that mode's Sigma units.

    One sample moves Sigma_j by T (sum_i M_ji u_ISM,i + h_j) with |u_ISM,i| = K_i: at most
    r_j = T (max_q sum_i |M_ji(q)| K_i + sup|h_j|), with M the map of the mode's switching
    control into Sigma-dot and sup|h| along perfect tracking of the reference
    (:func:`~ism_robot.analysis.model.perturbation_along_reference`). While the sign law holds
    Sigma it turns back after each crossing: within one step where the joint's own term
    dominates the others' and h, within two where it does so only barely (Table I's K_2,
    K_3 = 500 against sup|h| of about 400). The band is those two steps, 2 r_j, plus the
    measurement noise of sigma (:func:`sigma_noise`); a Sigma beyond it is drifting, not
    sliding. This is the band of a sampled discontinuous law, whatever the scenario names: a law
    that is continuous near Sigma = 0 widens it through its own hook
    (:meth:`~ism_robot.control.ism.ReachingLaw.sliding_band`, applied for the laws a run's
    strategy runs by :func:`~ism_robot.analysis.laws.strategy_band`).

    Parameters
    ----------
    setup
        A :class:`~ism_robot.setup.Setup`.

    Returns
    -------
    numpy.ndarray
        Shape (2, n): row 0 Mode 1 (motor side), row 1 Mode 2 (joint side).
    """
    s = setup.scenario
    plant, ctrl = setup.new_plant().model, setup.controller_model
    pdata, cdata = plant.createData(), ctrl.createData()
    h = perturbation_along_reference(setup, samples=400)
    q, _, _ = setup.reference.sample(h["t"])
    gear, nominal = setup.robot.gear_ratio, setup.nominal_inertia
    K1, K2 = np.asarray(s.mode1.K), np.asarray(s.mode2.K)
    reach1, reach2 = np.zeros(setup.robot.nv), np.zeros(setup.robot.nv)
    for qk in q:
        B = mass_matrix(plant, pdata, qk)
        B_inv = np.linalg.inv(B)
        M1 = mode1_coupling(B, gear, nominal)
        M2 = B_inv @ mass_matrix(ctrl, cdata, qk)
        reach1 = np.maximum(reach1, np.abs(M1) @ K1)
        reach2 = np.maximum(reach2, np.abs(M2) @ K2)
    band = np.empty((2, setup.robot.nv))
    allowance = noise_allowance(setup)
    for row, (reach, h_mode) in enumerate(((reach1, h["mode1"]), (reach2, h["mode2"]))):
        band[row] = 2 * setup.dt * (reach + np.max(np.abs(h_mode), axis=0)) + allowance[row]
    return band
