"""Model quantities along the reference: the mass matrix, the perturbations of both modes along
perfect tracking, the switching indices there, the Mode-1 scale Kr B-bar^-1 and coupling matrix,
and the sample counts the checks and the switching block use.

Along perfect tracking (q = q_ref, dq = dq_ref, ddq = ddq_ref) the perturbations of the two
modes have closed forms:

- Mode 1: h_dec = Kr ddq_ref + Kr B-bar^-1 ((B - B-bar) ddq_ref + n) = Kr B-bar^-1 tau_ID, with
  tau_ID = B ddq_ref + n the plant's inverse dynamics (friction included); with the gravity
  feed-forward (``mode1.gravity_feedforward``) the torque holds g_hat(q) and
  h_dec = Kr B-bar^-1 (tau_ID - g_hat) (:func:`mode1_gravity`);
- Mode 2: h_cen = B_hat^-1 (tau_ID - n_hat), the controller model against the plant; with
  B_hat = B (the paper's assumption) it is the paper's ddq_ref - B^-1 (n_hat - n).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
import pinocchio as pin

from ..plant import friction_torque

if TYPE_CHECKING:
    from ..setup import Setup


def mass_matrix(model: pin.Model, data, q: np.ndarray) -> np.ndarray:
    """B(q), symmetric (Pinocchio's CRBA fills the upper triangle only)."""
    B = pin.crba(model, data, q)
    return np.triu(B) + np.triu(B, 1).T


def mass_matrices_along_reference(setup: Setup, t: np.ndarray) -> list[np.ndarray]:
    """The controller model's B(q) at about 200 of the instants ``t`` of the reference."""
    model, data = setup.controller_model, setup.controller_model.createData()
    q, _, _ = setup.reference.sample(t[:: max(1, len(t) // 200)])
    return [mass_matrix(model, data, qk) for qk in q]


def mode1_torque_gain(gear_ratio: np.ndarray, nominal_inertia: np.ndarray) -> np.ndarray:
    """Kr B-bar^-1, shape (n,): what a joint torque is in Mode 1's units (motor-side
    acceleration, rad/s^2), e.g. h_dec = Kr B-bar^-1 tau_ID along perfect tracking, or the
    gravity load Kr B-bar^-1 g(q)."""
    return gear_ratio / nominal_inertia


def mode1_coupling(mass: np.ndarray, gear_ratio: np.ndarray, nominal_inertia: np.ndarray) -> np.ndarray:
    """M(q) = Kr B(q)^-1 B-bar Kr^-1, shape (n, n): how Mode 1's switching control of each joint
    enters every joint's Sigma-dot (dSigma/dt = M u_ISM + h; the identity only if B = B-bar).

    Parameters
    ----------
    mass
        B(q), shape (n, n) (:func:`mass_matrix`).
    gear_ratio
        Kr, shape (n,).
    nominal_inertia
        B-bar (its diagonal), shape (n,).
    """
    return (gear_ratio[:, None] * np.linalg.solve(mass, np.diag(nominal_inertia))) / gear_ratio[None, :]


def perturbation_along_reference(setup: Setup, *, samples: int = 4000) -> dict[str, np.ndarray]:
    """h_dec and h_cen along perfect tracking of the reference (the module docstring's forms).

    Parameters
    ----------
    setup
        The scenario's setup.
    samples
        Number of evenly spaced instants over the horizon.

    Returns
    -------
    dict
        ``"t"`` (samples,), ``"mode1"`` and ``"mode2"`` (samples, n), and ``"tau_id"``
        (samples, n): the plant's inverse dynamics tau_ID, the torque perfect tracking takes.
    """
    plant = setup.new_plant()
    ctrl_model = setup.controller_model
    ctrl_data = ctrl_model.createData()
    vs = setup.scenario.plant.coulomb_velocity
    t = np.linspace(0.0, setup.scenario.horizon_s, samples)
    q, dq, ddq = setup.reference.sample(t)
    torque_to_h = mode1_torque_gain(setup.robot.gear_ratio, setup.nominal_inertia)
    feedforward = setup.scenario.mode1.gravity_feedforward
    g_hat = controller_gravity(setup, q) if feedforward else None
    h1, h2, torque = np.empty_like(q), np.empty_like(q), np.empty_like(q)
    zero = np.zeros(setup.robot.nv)
    for k in range(samples):
        tau_id = pin.rnea(plant.model, plant.data, q[k], dq[k], ddq[k]) + friction_torque(
            dq[k], plant.viscous, plant.coulomb, vs
        )
        n_hat = pin.rnea(ctrl_model, ctrl_data, q[k], dq[k], zero) + friction_torque(
            dq[k], setup.controller_viscous_friction, setup.controller_coulomb_friction, vs
        )
        B_hat = mass_matrix(ctrl_model, ctrl_data, q[k])
        h1[k] = torque_to_h * (tau_id - g_hat[k]) if feedforward else torque_to_h * tau_id
        h2[k] = np.linalg.solve(B_hat, tau_id - n_hat)
        torque[k] = tau_id
    return {"t": t, "mode1": h1, "mode2": h2, "tau_id": torque}


def controller_gravity(setup: Setup, q: np.ndarray) -> np.ndarray:
    """g_hat(q) of the controller's model at each row of ``q``, shape (len(q), n), N m."""
    model = setup.controller_model
    data = model.createData()
    return np.array([pin.computeGeneralizedGravity(model, data, qk) for qk in q]).reshape(len(q), setup.robot.nv)


def mode1_gravity(setup: Setup, q: np.ndarray) -> np.ndarray:
    """Kr B-bar^-1 g_hat(q) at each row of ``q``, shape (len(q), n): the controller model's
    gravity in Mode 1's coordinates (motor side, rad/s^2), what its gravity feed-forward takes
    off h_dec."""
    return mode1_torque_gain(setup.robot.gear_ratio, setup.nominal_inertia) * controller_gravity(setup, q)


def index_period_samples(index_period_s: float, dt: float) -> int:
    """Samples between two evaluations of the switching index: ``index_period_s`` rounded to
    whole samples, at least one."""
    return max(1, int(round(index_period_s / dt)))


def reaching_samples(reaching_s: float, dt: float) -> int:
    """First sample after the reaching phase (``checks.reaching_s``, s); at most 2^62, a sample
    beyond any run (``reaching_s = 1e300`` judges no sample, as any value past the horizon does,
    instead of overflowing the compiled layer's integers)."""
    return int(min(np.ceil(reaching_s / dt - 1e-9), 2**62))
