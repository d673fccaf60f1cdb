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

from .errors import InputError
from .plant import friction_torque
from .setup import Setup


def mass_matrix(model: pin.Model, data, q: np.ndarray) -> np.ndarray:
    """B(q), symmetric (Pinocchio's CRBA fills the upper triangle only)."""
    B = pin.crba(model, data, q)
    return np.triu(B) + np.triu(B, 1).T


def _mass_matrices_along_reference(setup: Setup, t: np.ndarray) -> list[np.ndarray]:
    """The controller model's B(q) at about 200 instants of the reference."""
    model, data = setup.controller_model, setup.controller_model.createData()
    q, _, _ = setup.reference.sample(t[:: max(1, len(t) // 200)])
    return [mass_matrix(model, data, qk) for qk in q]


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
        B_hat = mass_matrix(ctrl_model, ctrl_data, q[k])
        h1[k] = gear / nominal * tau_id
        h2[k] = np.linalg.solve(B_hat, tau_id - n_hat)
    return {"t": t, "mode1": h1, "mode2": h2}


def check_margin(margin) -> float:
    """The design margin: a finite number >= 0 (K = (1 + margin) sup|h|)."""
    import math

    if isinstance(margin, bool) or not isinstance(margin, (int, float)) or not math.isfinite(margin) or margin < 0:
        raise InputError(f"margin (--margin) must be a finite number >= 0 (K = (1 + margin) sup|h|), got {margin!r}")
    return float(margin)


def gain_check(setup: Setup, *, margin: float = 0.3) -> dict[str, dict[str, list[float]]]:
    """sup|h| per joint and mode along the reference, the configured K, and (1 + margin) sup|h|.

    Returns
    -------
    dict
        For ``"mode1"`` and ``"mode2"``: ``sup_abs_h``, ``K``, ``K_suggested`` and ``ok``
        (K > sup|h|), one entry per joint.
    """
    margin = check_margin(margin)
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


def _indices_along_reference(setup: Setup, h: dict) -> tuple[np.ndarray, np.ndarray]:
    """The switching block's two indices along perfect tracking, the run's own: Mode 1's as the
    scenario's ``switching.mode1_index`` says (the compiled pieces the run evaluates)."""
    from .kernels import pieces
    from .kernels.chain import compile_model, workspace

    n = setup.robot.nv
    q, _, _ = setup.reference.sample(h["t"])
    chain = compile_model(setup.controller_model).arrays()
    g2h = np.ascontiguousarray(setup.robot.gear_ratio / setup.nominal_inertia, dtype=float)
    E, W = workspace(n)[:2]
    zero, grav = np.zeros(n), np.zeros(n)
    gravity_index = setup.scenario.switching.mode1_index == "rms_minus_gravity"
    h1, h2 = np.ascontiguousarray(h["mode1"], dtype=float), np.ascontiguousarray(h["mode2"], dtype=float)
    index1 = np.array([pieces.rms_minus_gravity(*chain, h1[k], np.ascontiguousarray(q[k]), g2h, zero, grav, E, W)
                       if gravity_index else pieces.rms(h1[k]) for k in range(q.shape[0])])
    index2 = np.array([pieces.rms(h2[k]) for k in range(q.shape[0])])
    return index1, index2


def _mode1_pd(setup: Setup, masses: list[np.ndarray]) -> tuple[float, float]:
    """Mode-1 PD gains: the scenario's, with KD lowered where the sampled loop would ring.

    With the constant nominal inertia B-bar the fast closed-loop rates of the decentralized loop
    are KD times the eigenvalues of B(q)^-1 B-bar; semi-implicit Euler at step T follows them
    without oscillation while T KD lambda_max <= 1. KP keeps the scenario's KP / KD (the slow
    pole, 5 rad/s in the paper). ``masses``: B(q) along the reference.
    """
    cfg = setup.scenario.mode1
    nominal = np.diag(setup.nominal_inertia)
    lam = max(float(np.max(np.abs(np.linalg.eigvals(np.linalg.solve(B, nominal))))) for B in masses)
    kd = min(cfg.kd, 1.0 / (setup.dt * lam))
    return cfg.kp * kd / cfg.kd, kd


def _mode1_gains(setup: Setup, masses: list[np.ndarray], needed: np.ndarray) -> tuple[np.ndarray, float]:
    """Mode-1 K with the joints' coupling through their own switching.

    In Mode 1 each joint's sign law enters every joint's Sigma through
    M(q) = Kr B(q)^-1 B-bar Kr^-1 (identity only if B = B-bar): dSigma/dt = M u_ISM + h. Sliding
    on every joint is guaranteed when K_j M_jj - sum_i |M_ji| K_i exceeds what the joint must
    reject, for all q along the reference: K = D^-1 (needed + O K), D = min diag M, O = max
    |off-diagonal M|, which has a positive solution when the spectral radius of D^-1 O is below
    1 (diagonal dominance; 0.58 on the geared SMART3-S2). Above 1, as on direct-drive arms, no
    constant K guarantees it: the needed K is returned unchanged with the radius, to report.
    ``masses``: B(q) along the reference.
    """
    gear, nominal = setup.robot.gear_ratio, np.diag(setup.nominal_inertia)
    n = setup.robot.nv
    D, O = np.full(n, np.inf), np.zeros((n, n))
    for B in masses:
        M = (gear[:, None] * np.linalg.solve(B, nominal)) / gear[None, :]
        D = np.minimum(D, np.diag(M))
        O = np.maximum(O, np.abs(M - np.diag(np.diag(M))))
    R = O / D[:, None]
    rho = float(np.max(np.abs(np.linalg.eigvals(R)))) if n > 1 else 0.0
    if rho >= 1.0 or np.any(D <= 0):
        return needed, rho
    return np.linalg.solve(np.eye(n) - R, needed / D), rho


def design(setup: Setup, *, margin: float = 0.3) -> dict:
    """Gains, filter constant and thresholds designed from the model along the reference.

    - Mode-1 PD: see :func:`_mode1_pd` (the paper's gains where they are safe);
    - K per mode and joint: (1 + margin) sup|h| along perfect tracking (the existence
      condition K > sup|h| with a margin for noise and the tracking error), in Mode 1 raised for
      the joints' coupling (:func:`_mode1_gains`);
    - mu: the geometric mean of 20 T (enough samples to average the switching) and
      min blend time / 20 (fast enough not to distort the reference's accelerations), and a
      dwell of 5 mu;
    - T_max: half the largest Mode-1 index along the reference (the cruise of the slowest
      joints stays below it, the demanding phases above); A_min: a quarter of the largest
      Mode-2 index. The design then checks that the rule does not toggle: wherever the Mode-2
      index is below A_min the Mode-1 index must be below T_max.

    Returns
    -------
    dict
        ``mode1_K``, ``mode2_K``, ``mu_s``, ``dwell_s``, ``t_max``, ``a_min``, ``toggle_free``,
        ``sup_abs_h`` and the index ranges, all JSON-ready.
    """
    margin = check_margin(margin)
    h = perturbation_along_reference(setup)
    masses = _mass_matrices_along_reference(setup, h["t"])
    kp1, kd1 = _mode1_pd(setup, masses)
    sup1, sup2 = np.max(np.abs(h["mode1"]), axis=0), np.max(np.abs(h["mode2"]), axis=0)
    floor = 1e-3  # a joint the motion never disturbs still needs a positive gain
    K2 = np.maximum((1 + margin) * sup2, floor)
    K1, rho = _mode1_gains(setup, masses, np.maximum((1 + margin) * sup1, floor))
    blends = setup.reference.blend_time
    min_blend = float(np.min(blends[blends > 0])) if np.any(blends > 0) else setup.scenario.horizon_s
    mu = float(np.sqrt(20 * setup.dt * min_blend / 20))
    mu = max(mu, 20 * setup.dt)
    index1, index2 = _indices_along_reference(setup, h)
    t_max, a_min = 0.5 * float(np.max(index1)), 0.25 * float(np.max(index2))
    toggle_free = bool(np.all(index1[index2 < a_min] < t_max))
    return {
        "mode1_kp": kp1,
        "mode1_kd": kd1,
        "mode1_K": K1.tolist(),
        "mode2_K": K2.tolist(),
        "mu_s": mu,
        "dwell_s": 5 * mu,
        "t_max": t_max,
        "a_min": a_min,
        "toggle_free": toggle_free,
        "mode1_coupling": rho,
        "mode1_sliding_guaranteed": bool(rho < 1.0),
        "margin": margin,
        "sup_abs_h": {"mode1": sup1.tolist(), "mode2": sup2.tolist()},
        "index_range": {"mode1": [float(index1.min()), float(index1.max())],
                        "mode2": [float(index2.min()), float(index2.max())]},
    }


def apply_design(scenario, designed: dict):
    """The scenario with the designed gains, mu, dwell and thresholds."""
    from . import config

    return config.from_dict(
        {
            "mode1": {"K": designed["mode1_K"], "mu_s": designed["mu_s"], "kp": designed["mode1_kp"],
                      "kd": designed["mode1_kd"]},
            "mode2": {"K": designed["mode2_K"], "mu_s": designed["mu_s"]},
            "switching": {"t_max": designed["t_max"], "a_min": designed["a_min"], "dwell_s": designed["dwell_s"]},
        },
        base=scenario,
    )
