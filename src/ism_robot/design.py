"""Gain checks from the model: how large is h along the reference, is K > sup|h|?

Along perfect tracking (q = q_ref, dq = dq_ref, ddq = ddq_ref) the perturbations of the two
modes have closed forms:

- Mode 1: h_dec = Kr ddq_ref + Kr B-bar^-1 ((B - B-bar) ddq_ref + n) = Kr B-bar^-1 tau_ID, with
  tau_ID = B ddq_ref + n the plant's inverse dynamics (friction included);
- Mode 2: h_cen = B_hat^-1 (tau_ID - n_hat), the controller model against the plant; with
  B_hat = B (the paper's assumption) it is the paper's ddq_ref - B^-1 (n_hat - n).

Their suprema are the existence condition of sliding, K > sup|h| (Section IV). They leave out
the transient from the initial error and the noise, so a margin is added on top.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from .plant import friction_torque
from .simulate import Setup


def perturbation_along_reference(setup: Setup, *, samples: int = 4000) -> dict[str, np.ndarray]:
    """h_dec and h_cen along perfect tracking of the reference.

    Parameters
    ----------
    setup
        The scenario's setup.
    samples
        Number of evenly spaced instants over the horizon.

    Returns
    -------
    dict
        ``"t"`` (samples,), ``"mode1"`` and ``"mode2"`` (samples, n).
    """
    plant = setup.new_plant()
    ctrl_model = setup.controller_model
    ctrl_data = ctrl_model.createData()
    vs = setup.scenario.plant.coulomb_velocity
    t = np.linspace(0.0, setup.scenario.horizon_s, samples)
    q, dq, ddq = setup.reference.sample(t)
    gear, nominal = setup.robot.gear_ratio, setup.nominal_inertia
    h1, h2 = np.empty_like(q), np.empty_like(q)
    zero = np.zeros(setup.robot.nv)
    for k in range(samples):
        tau_id = pin.rnea(plant.model, plant.data, q[k], dq[k], ddq[k]) + friction_torque(
            dq[k], plant.viscous, plant.coulomb, vs
        )
        n_hat = pin.rnea(ctrl_model, ctrl_data, q[k], dq[k], zero) + friction_torque(
            dq[k], setup.controller_viscous_friction, setup.controller_coulomb_friction, vs
        )
        B_hat = pin.crba(ctrl_model, ctrl_data, q[k])
        B_hat = np.triu(B_hat) + np.triu(B_hat, 1).T
        h1[k] = gear / nominal * tau_id
        h2[k] = np.linalg.solve(B_hat, tau_id - n_hat)
    return {"t": t, "mode1": h1, "mode2": h2}


def gain_check(setup: Setup, *, margin: float = 0.3) -> dict[str, dict[str, list[float]]]:
    """sup|h| per joint and mode along the reference, the configured K, and (1 + margin) sup|h|.

    Returns
    -------
    dict
        For ``"mode1"`` and ``"mode2"``: ``sup_abs_h``, ``K``, ``K_suggested`` and ``ok``
        (K > sup|h|), one entry per joint.
    """
    h = perturbation_along_reference(setup)
    out = {}
    for mode in ("mode1", "mode2"):
        sup = np.max(np.abs(h[mode]), axis=0)
        K = np.asarray(getattr(setup.scenario, mode).K)
        out[mode] = {
            "sup_abs_h": sup.tolist(),
            "K": K.tolist(),
            "K_suggested": ((1 + margin) * sup).tolist(),
            "ok": (K > sup).tolist(),
        }
    return out
