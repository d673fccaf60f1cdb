"""Metrics of a run: the paper's Table II columns and what else a user needs to judge it.

All metrics are computed from a :class:`~ism_robot.results.Result` only.

- ``e_rms``, ``tau_rms``: RMS over the whole run, per joint (joint side).
  ``tau_rms_after_10ms`` leaves out the first 10 ms, where the nominal PD meets the initial error.
- ``h_dec_rms``, ``h_cen_rms``: RMS over the samples spent in that mode of the *true*
  perturbation (from the plant) as the estimator's filter sees it, F[h] (below); ``None`` for a
  mode the strategy never used. The raw true h carries, at the sample rate, the coupling of the
  switching control itself through B(q), so its RMS (``*_raw_rms``) measures the chattering more
  than the perturbation; ``*_hat_rms`` is the RMS of the estimate h_hat, the scheme's own view.
- ``estimator_rel_error``: RMS(h_hat - F[h]) / RMS(F[h]) per mode, where F is the estimator's
  own first-order filter (time constant mu, restarted at t0 and at each switch) applied to the
  true h: what the filter can see. The first 5 mu after t0 and after each switch are skipped.
  ``estimator_rel_error_raw`` compares with the raw true h instead (it carries the chattering at
  the sample rate, so it reads worse).
"""

from __future__ import annotations

import numpy as np
from scipy.signal import lfilter

from .control.ism import EquivalentControlFilter
from .results import Result

SETTLE_MU = 5.0  # filter time constants skipped after t0 and each switch


def _rms(x: np.ndarray, axis=0):
    return np.sqrt(np.mean(np.square(x), axis=axis))


def segments(mode_flag: np.ndarray) -> list[tuple[int, int, int]]:
    """Runs of constant mode: ``(start, stop, flag)`` with ``stop`` exclusive."""
    if mode_flag.size == 0:
        return []
    edges = np.flatnonzero(np.diff(mode_flag)) + 1
    starts = np.concatenate(([0], edges))
    stops = np.concatenate((edges, [mode_flag.size]))
    return [(int(a), int(b), int(mode_flag[a])) for a, b in zip(starts, stops)]


def filtered_true_h(result: Result) -> np.ndarray:
    """F[h_true]: the true perturbation through the estimator's filter, restarted per segment.

    Sample k holds the filter output before the update with h_true[k], as h_hat[k] does.
    """
    h = result["h_true"]
    out = np.zeros_like(h)
    dt = result.sample_time
    for start, stop, flag in segments(result["mode_flag"]):
        mu = result.scenario["mode1" if flag == 1 else "mode2"]["mu_s"]
        alpha = EquivalentControlFilter(mu, dt).gain
        # f[k+1] = (1 - alpha) f[k] + alpha h[k], f[start] = 0, as a linear filter.
        seg = h[start:stop]
        f_next = lfilter([alpha], [1.0, -(1.0 - alpha)], seg, axis=0)
        out[start + 1 : stop] = f_next[:-1]
    return out


def _mode_mask(result: Result, flag: int, *, settle: bool) -> np.ndarray:
    mask = np.zeros(result.n_samples, dtype=bool)
    dt = result.sample_time
    for start, stop, f in segments(result["mode_flag"]):
        if f != flag:
            continue
        skip = 0
        if settle:
            mu = result.scenario["mode1" if flag == 1 else "mode2"]["mu_s"]
            skip = int(np.ceil(SETTLE_MU * mu / dt))
        mask[min(start + skip, stop) : stop] = True
    return mask


def _relative_error(estimate: np.ndarray, truth: np.ndarray) -> float | None:
    if estimate.size == 0:
        return None
    denom = float(np.sqrt(np.sum(truth**2)))
    return float(np.sqrt(np.sum((estimate - truth) ** 2)) / denom) if denom > 0 else None


def summarize(result: Result) -> dict:
    """All metrics of one run as a JSON-ready dict (see the module docstring)."""
    mode_flag = result["mode_flag"]
    n = result["q"].shape[1]
    in_mode = {1: mode_flag == 1, 2: mode_flag == -1}
    h_true = result["h_true"]
    filtered = filtered_true_h(result)

    def per_mode_rms(values: np.ndarray) -> dict[int, list]:
        return {m: (_rms(values[mask]).tolist() if mask.any() else [None] * n) for m, mask in in_mode.items()}

    h_rms, h_raw, h_hat_rms = per_mode_rms(filtered), per_mode_rms(h_true), per_mode_rms(result["h_hat"])
    e_rms, tau_rms = _rms(result["e"]), _rms(result["tau"])
    tau_late = _rms(result["tau"][result["t"] >= result["t"][0] + 0.01])
    joints = [
        {
            "e_rms": float(e_rms[j]),
            "tau_rms": float(tau_rms[j]),
            "h_dec_rms": h_rms[1][j],
            "h_cen_rms": h_rms[2][j],
            "tau_rms_after_10ms": float(tau_late[j]),
            "h_dec_raw_rms": h_raw[1][j],
            "h_cen_raw_rms": h_raw[2][j],
            "h_dec_hat_rms": h_hat_rms[1][j],
            "h_cen_hat_rms": h_hat_rms[2][j],
        }
        for j in range(n)
    ]

    est, est_raw, est_joint = {}, {}, {}
    for m, label in ((1, "mode1"), (2, "mode2")):
        mask = _mode_mask(result, 1 if m == 1 else -1, settle=True)
        mu = result.scenario[label]["mu_s"]
        if mask.sum() * result.sample_time < mu:
            mask[:] = False  # less than one filter time constant of settled samples: no estimate
        h_hat = result["h_hat"][mask]
        est[label] = _relative_error(h_hat, filtered[mask])
        est_raw[label] = _relative_error(h_hat, h_true[mask])
        est_joint[label] = (
            [_relative_error(h_hat[:, j], filtered[mask][:, j]) for j in range(n)] if mask.any() else None
        )

    ns = result["controller_ns"]
    measured = ns >= 0  # the fast engine does not time the controller (-1)
    controller_us = {
        label: (float(np.median(ns[in_mode[m] & measured])) / 1e3 if (in_mode[m] & measured).any() else None)
        for m, label in ((1, "mode1"), (2, "mode2"))
    }
    after_t0 = slice(1, None)
    horizon = result.n_samples * result.sample_time
    tau = result["tau"]
    limit = np.asarray(result.facts.get("torque_limit", [np.inf] * n))
    return {
        "joints": joints,
        "switch_times_s": list(result.facts.get("switch_times_s", [])),
        "n_switches": len(result.facts.get("switch_times_s", [])),
        "mode1_share": float(np.mean(in_mode[1])),
        "peak_abs_tau": np.max(np.abs(tau), axis=0).tolist(),
        "max_abs_sigma_int": np.max(np.abs(result["Sigma"][after_t0]), axis=0).tolist(),
        "estimator_rel_error": est,
        "estimator_rel_error_raw": est_raw,
        "estimator_rel_error_per_joint": est_joint,
        "controller_us_per_step": controller_us,
        "tau_total_variation_per_s": (np.sum(np.abs(np.diff(tau, axis=0)), axis=0) / horizon).tolist(),
        "share_over_torque_limit": np.mean(np.abs(tau) >= limit * (1 - 1e-12), axis=0).tolist(),
        "wall_s": float(result.facts.get("wall_s", float("nan"))),
    }
