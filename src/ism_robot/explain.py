"""Why an entry of our Table II is far from the paper's: bounds evaluated on our own run.

Each function computes one quantity from the setup and the run that bounds, or makes up most
of, one Table II column; :func:`reasons` attaches them to the entries beyond 3x of the paper's.
"""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin

from .analysis.model import mode1_torque_gain, perturbation_along_reference
from .fit import entries

BEYOND_FACTOR = 3.0  # entries further than this from the paper's get a reason


def first_sample_floor(peak_abs_tau: float, n_samples: int) -> float:
    """tau_RMS >= max|tau| / sqrt(N): one sample of the peak torque alone (at t0 the nominal PD
    meets the initial error) keeps the RMS over N samples above this."""
    return peak_abs_tau / math.sqrt(n_samples)


def switching_amplitude(setup) -> np.ndarray:
    """B-bar_j K_j / Kr_j, shape (n,): the torque Mode 1's sign law switches by, at every sample,
    while it slides (N m); its RMS cannot fall far below it in Mode 1."""
    return setup.nominal_inertia * np.asarray(setup.scenario.mode1.K) / setup.robot.gear_ratio


def gravity_share(setup, q: np.ndarray) -> np.ndarray:
    """RMS over the run of Kr B-bar^-1 g(q), shape (n,): the static part of h_dec that holding
    the arm against the controller model's gravity takes (motor side, rad/s^2)."""
    model = setup.controller_model
    data = model.createData()
    rows = q[:: max(1, len(q) // 2000)]
    g = np.array([pin.computeGeneralizedGravity(model, data, qk) for qk in rows])
    return np.sqrt(np.mean((mode1_torque_gain(setup.robot.gear_ratio, setup.nominal_inertia) * g) ** 2, axis=0))


def along_reference(setup) -> dict:
    """Both modes' h along perfect tracking (:func:`ism_robot.analysis.model.perturbation_along_reference`),
    the input of :func:`tracking_torque` and :func:`h_cen_along_reference`."""
    return perturbation_along_reference(setup, samples=2000)


def tracking_torque(setup, along: dict) -> np.ndarray:
    """RMS of the plant's inverse dynamics along the reference, shape (n,): the torque any
    controller that tracks must supply, on average (N m). ``along``: :func:`along_reference`;
    h_dec there is Kr B-bar^-1 tau_ID."""
    return np.sqrt(np.mean((setup.nominal_inertia / setup.robot.gear_ratio * along["mode1"]) ** 2, axis=0))


def h_cen_along_reference(along: dict) -> np.ndarray:
    """RMS of h_cen along perfect tracking of the reference, shape (n,): what the scenario's
    model mismatch n-hat - n alone makes of it (rad/s^2). ``along``: :func:`along_reference`."""
    return np.sqrt(np.mean(along["mode2"] ** 2, axis=0))


def initial_error_rms(e0: float, kp: float, kd: float, horizon_s: float) -> float:
    """RMS over the horizon of an initial error e0 decaying at the nominal PD's slow pole
    lambda = (KD - sqrt(KD^2 - 4 KP)) / 2 (rad): e0 sqrt((1 - exp(-2 lambda H)) / (2 lambda H))."""
    disc = max(kd * kd - 4 * kp, 0.0)
    lam = (kd - math.sqrt(disc)) / 2
    return abs(e0) * math.sqrt((1 - math.exp(-2 * lam * horizon_s)) / (2 * lam * horizon_s))


def reasons(report: dict, setup, results: dict) -> list[dict]:
    """Table II entry by entry (:func:`ism_robot.fit.entries`), each entry beyond
    :data:`BEYOND_FACTOR` of the paper's with a ``reason``: a sentence and the bound's value.

    Parameters
    ----------
    report
        The comparison's report (``run_comparison``).
    setup
        The scenario's setup.
    results
        Label -> :class:`~ism_robot.results.Result` of the same comparison.
    """
    table = entries({label: entry["joints"] for label, entry in report["strategies"].items()})
    s = setup.scenario
    amplitude = switching_amplitude(setup)
    along = None  # computed on first need
    e0 = np.asarray(s.initial.q) - np.asarray(s.reference.q_start)
    for e in table:
        ratio = e["ratio"]
        if ratio is None or max(ratio, 1 / ratio) <= BEYOND_FACTOR:
            continue
        j, label, column = e["joint"] - 1, e["label"], e["column"]
        entry, result = report["strategies"][label], results[label]
        N = result.n_samples
        if column == "tau_rms":
            floor = first_sample_floor(entry["peak_abs_tau"][j], N)
            if floor > e["paper"]:
                e["reason"] = {"bound": floor, "text": f"first-sample floor: max|tau| / sqrt(N) = {floor:.4g} N m "
                               f"> the paper's {e['paper']:.4g} (at t0 the PD meets the initial error)"}
            elif entry["mode1_share"] and amplitude[j] > e["paper"]:
                e["reason"] = {"bound": float(amplitude[j]), "text": f"Mode 1's sign law switches +-B_j K_j / Kr_j "
                               f"= {amplitude[j]:.4g} N m at every sample, above the paper's {e['paper']:.4g}"}
            else:
                along = along or along_reference(setup)
                needed = tracking_torque(setup, along)[j]
                e["reason"] = {"bound": float(needed), "text": f"tracking the reference takes RMS tau_ID = {needed:.4g} "
                               f"N m (plant's inverse dynamics); ours {e['ours']:.4g}"}
        elif column == "h_dec_rms":
            share = gravity_share(setup, result["q"])[j]
            e["reason"] = {"bound": float(share), "text": f"gravity alone: RMS of Kr B^-1 g(q) = {share:.4g} rad/s^2 "
                           f"(the paper's {e['paper']:.4g} cannot hold the identified arm)"}
        elif column == "h_cen_rms":
            along = along or along_reference(setup)
            h_cen_ref = h_cen_along_reference(along)
            e["reason"] = {"bound": float(h_cen_ref[j]), "text": f"the model mismatch: h_cen along perfect tracking "
                           f"has RMS {h_cen_ref[j]:.3g} rad/s^2 with this mismatch (the paper's is unpublished)"}
        elif column == "e_rms":
            cfg = s.mode1 if label == "Dec" else s.mode2
            decay = initial_error_rms(e0[j], cfg.kp, cfg.kd, s.horizon_s)
            if abs(e0[j]) > 0:
                e["reason"] = {"bound": decay, "text": f"the initial error decaying at the PD's slow pole: "
                               f"RMS {decay:.3g} rad"}
            else:
                noise = s.noise.q_std
                e["reason"] = {"bound": noise, "text": f"no initial error on this joint: it slides on the reference; "
                               f"the paper's value is about its (unpublished) noise level, ours sigma_q = {noise:.2g}"}
    return table
