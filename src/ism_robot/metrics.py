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
  true h: what the filter can see. It is judged where the theory says h_hat = -u~ tracks h:
  after the reaching phase (``checks.reaching_s``), skipping the first 5 mu after each switch;
  ``estimator_rel_error_reaching`` is the same ratio over the reaching phase (after its first
  5 mu), where |h| > K saturates the estimate. ``estimator_rel_error_raw`` compares with the
  raw true h instead (it carries the chattering at the sample rate, so it reads worse).
- ``sigma_band_ratio``: per mode, max |Sigma_j| after the reaching phase over the discrete
  sliding band (:func:`ism_robot.analysis.band.sliding_band`); above 1, sliding was lost.
  ``sigma_band_ratio_from_t0`` is the same from t0, and ``reaching_phase`` reports the phase
  itself, per joint (:func:`reaching_phase`): its duration (the end of the last excursion beyond
  the band before ``checks.reaching_s``) and its peak |Sigma| / band; ``band_noise`` is the part
  of each mode's band that allows for the measurement noise
  (:func:`ism_robot.analysis.band.noise_allowance`). These three need the run's full series:
  a metrics-only (batched) run reports them as ``None``.
  ``sup_abs_filtered_h``: per mode, max |F[h_j]| after the reaching phase (against K).
- :func:`whole_run_estimates` (not in :func:`summarize`): the RMS over the whole run of each
  loop's estimate, the h columns of Table II read from a run with both ISM loops running
  (``switching.estimators = "both"``; ``ism-robot compare`` uses it under that option).
"""

from __future__ import annotations

import numba
import numpy as np

from .analysis.model import reaching_samples
from .config import ChecksConfig
from .config import from_dict as scenario_from_dict
from .control.ism import filter_from_config
from .kernels import accumulate, failures
from .kernels import layout as L
from .kernels.pieces import FILTER_SIGNATURE, call_filter, compiled_address, record_filter_failure
from .kernels.program import slot_values
from .results import Result

SETTLE_MU = 5.0  # filter time constants skipped after t0 and each switch


def segments(mode_flag: np.ndarray) -> list[tuple[int, int, int]]:
    """Runs of constant mode: ``(start, stop, flag)`` with ``stop`` exclusive."""
    if mode_flag.size == 0:
        return []
    edges = np.flatnonzero(np.diff(mode_flag)) + 1
    starts = np.concatenate(([0], edges))
    stops = np.concatenate((edges, [mode_flag.size]))
    return [(int(a), int(b), int(mode_flag[a])) for a, b in zip(starts, stops)]


@numba.njit(cache=True)
def _filter_segments(h, flag, filters, parameters, dt, out, fail):
    state = np.zeros((L.FILTER_STATES, h.shape[1]))
    for k in range(h.shape[0]):
        if k == 0 or flag[k] != flag[k - 1]:
            state[:] = 0.0
        m = 0 if flag[k] == 1 else 1
        block = parameters[m * L.FILTER_SLOTS:(m + 1) * L.FILTER_SLOTS]
        for j in range(h.shape[1]):
            ok, out[k, j] = call_filter(filters[m], h[k, j], block, state[:, j], dt)
            if not ok:
                record_filter_failure(fail, L.C_FILTER + m, j, h[k, j], dt, block, state[:, j])
                fail[L.F_SAMPLE] = k
                return out
    return out


class RunFilters:
    """The equivalent-control filters of a result's run, as its scenario configures them
    (``modeN.filter``, :func:`~ism_robot.control.ism.filter_from_config`): F[h] and the
    estimator metrics use the filter the loop estimated with."""

    def __init__(self, result: Result) -> None:
        scenario = scenario_from_dict(result.scenario)
        dt = result.sample_time
        self.filters = tuple(filter_from_config(getattr(scenario, mode), dt, key=f"{mode}.filter")
                             for mode in ("mode1", "mode2"))
        self.addresses = np.array([compiled_address(f.function, FILTER_SIGNATURE, what=L.COMPONENTS[L.C_FILTER + m])
                                   for m, f in enumerate(self.filters)], dtype=np.intp)
        self.parameters = np.concatenate([slot_values(f.parameters(), L.FILTER_SLOTS, L.COMPONENTS[L.C_FILTER + m])
                                          for m, f in enumerate(self.filters)])
        self.time_constants = tuple(float(f.time_constant_s) for f in self.filters)
        self.components = {L.C_FILTER + m: f.function for m, f in enumerate(self.filters)}


def filtered_true_h(result: Result) -> np.ndarray:
    """F[h_true]: the true perturbation through the estimator's filter, restarted per segment.

    Sample k holds the filter's output for h_true[k], as h_hat[k] holds it for u_ISM (the
    filter of :mod:`ism_robot.kernels.accumulate`'s streaming metrics, called the same way).

    Raises
    ------
    ism_robot.errors.ComponentError
        If the filter raises on the true h.
    """
    filters = RunFilters(result)
    fail = np.zeros(L.NFAIL)
    out = _filter_segments(result["h_true"], result["mode_flag"], filters.addresses, filters.parameters,
                           result.sample_time, np.empty_like(result["h_true"]), fail)
    failures.check(fail, dt=result.sample_time, functions=filters.components, where="F[h] of the run")
    return out


def settle_samples(time_constant_s: float, dt: float) -> int:
    """Samples skipped after t0 and each switch before the estimator is judged: five of the
    filter's time constants (mu for the paper's filter)."""
    return int(np.ceil(SETTLE_MU * time_constant_s / dt))


def late_from(t: np.ndarray) -> int:
    """First sample of ``tau_rms_after_10ms``: 10 ms after t0."""
    return int(np.searchsorted(t, t[0] + 0.01 - 1e-12))


def band_ratio_series(result: Result) -> np.ndarray:
    """|Sigma_j| over the band of the sample's mode, per sample and joint (shape (N, n))."""
    band = np.asarray(result.facts["sliding_band"], dtype=float)
    active = np.where(result["mode_flag"][:, None] == 1, band[0], band[1])
    return np.abs(result["Sigma"]) / active


def reaching_phase(result: Result, reaching_s: float) -> dict:
    """The reaching phase of a run as its own figure, per joint, and sliding judged from t0.

    Returns
    -------
    dict
        ``duration_s``: per joint, the time at which the last excursion of |Sigma_j| beyond the
        band that starts before ``reaching_s`` ends (0 if there is none: sliding from t0);
        ``peak_band_ratio``: per joint, max |Sigma_j| / band over ``[t0, reaching_s)``;
        ``from_t0``: per mode, max |Sigma_j| / band over all of its samples (``None`` for a mode
        never used). The band is the active mode's at each sample.
    """
    ratio = band_ratio_series(result)
    dt, flag = result.sample_time, result["mode_flag"]
    k_reach = min(reaching_samples(reaching_s, dt), ratio.shape[0])
    head = ratio[:k_reach]
    out = {"duration_s": [], "peak_band_ratio": []}
    for j in range(ratio.shape[1]):
        outside = np.flatnonzero(ratio[:, j] > 1.0)
        before = outside[outside < k_reach]
        if before.size == 0:
            out["duration_s"].append(0.0)
        else:
            # The excursion that contains the last outside sample before reaching_s, to its end.
            k = int(before[-1])
            while k + 1 < ratio.shape[0] and ratio[k + 1, j] > 1.0:
                k += 1
            out["duration_s"].append(float((k + 1) * dt))
        out["peak_band_ratio"].append(float(head[:, j].max()) if head.shape[0] else None)
    out["from_t0"] = {mode: (ratio[flag == f].max(axis=0).tolist() if (flag == f).any() else None)
                      for f, mode in ((1, "mode1"), (-1, "mode2"))}
    return out


def summarize(result: Result) -> dict:
    """All metrics of one run as a JSON-ready dict (see the module docstring)."""
    dt = result.sample_time
    filters = RunFilters(result)
    mu = filters.time_constants
    n = result["q"].shape[1]
    sums, counts, switches = accumulate.new_state(1, n, max_switches=max(1, result.n_samples))
    bounds = np.full((1, accumulate.NBOUNDS, n), np.inf)
    bounds[0, accumulate.B_LIMIT] = result.facts.get("torque_limit", [np.inf] * n)
    bounds[0, accumulate.B_BAND_M1:accumulate.B_BAND_M2 + 1] = result.facts.get("sliding_band", np.inf)
    starts = np.empty((1, 2), dtype=np.int64)
    starts[0, accumulate.S_LATE] = late_from(result["t"])
    reaching_s = result.scenario.get("checks", {}).get("reaching_s", ChecksConfig().reaching_s)  # older files
    starts[0, accumulate.S_SLIDING] = reaching_samples(reaching_s, dt)
    fail = np.zeros((1, L.NFAIL))
    (accumulate.update_run or accumulate.update)(
        0, dt, starts, filters.addresses, filters.parameters[None],
        np.array([[settle_samples(mu[0], dt), settle_samples(mu[1], dt)]]),
        bounds,
        *(np.ascontiguousarray(result[k][:, None], dtype=np.int8 if k == "mode_flag" else float)
          for k in ("e", "tau", "h_true", "h_hat", "Sigma", "mode_flag")),
        sums, counts, switches, fail,
    )
    failures.check(fail, dt=dt, functions=filters.components, where="F[h] of the run")
    out = accumulate.summary(sums[0], counts[0], switches[0], dt=dt, mu=mu)
    # The switch instants as the strategy recorded them (the same as the flag's changes).
    out["switch_times_s"] = list(result.facts.get("switch_times_s", out["switch_times_s"]))
    out["n_switches"] = len(out["switch_times_s"])
    ns = result["controller_ns"]
    flag = result["mode_flag"]
    measured = ns >= 0  # the fast engine does not time the controller (-1)
    out["controller_us_per_step"] = {
        label: (float(np.median(ns[(flag == f) & measured])) / 1e3 if ((flag == f) & measured).any() else None)
        for f, label in ((1, "mode1"), (-1, "mode2"))
    }
    out["wall_s"] = float(result.facts.get("wall_s", float("nan")))
    if "sliding_band" in result.facts:
        phase = reaching_phase(result, reaching_s)
        out["sigma_band_ratio_from_t0"] = phase.pop("from_t0")
        out["reaching_phase"] = phase
    else:  # an older file without its band
        out["sigma_band_ratio_from_t0"] = out["reaching_phase"] = None
    band = result.facts.get("sliding_band")
    out["sliding_band"] = {"mode1": list(band[0]), "mode2": list(band[1])} if band is not None else None
    noise = result.facts.get("sliding_band_noise")
    out["band_noise"] = {"mode1": list(noise[0]), "mode2": list(noise[1])} if noise is not None else None
    return out


WHOLE_RUN_ESTIMATES = "the ISM estimates over the whole run (both loops running)"
"""How the h columns are read under ``switching.estimators = "both"`` (:func:`whole_run_estimates`)."""


def whole_run_estimates(result: Result) -> dict:
    """RMS per joint over the whole run of each mode's estimate, ``{"h_dec_rms": [...],
    "h_cen_rms": [...]}`` (``None`` for a mode whose loop did not run the whole run).

    With both ISM loops running (the series ``h_hat_dec`` and ``h_hat_cen``), both; a run that
    stayed in one mode (a single-mode strategy) ran that mode's loop throughout, and its
    ``h_hat`` is that loop's estimate; a switched run with only the active loop running has no
    whole-run estimate of either mode.
    """
    flag = result["mode_flag"]
    out = {}
    for column, series, mode_flag in (("h_dec_rms", "h_hat_dec", 1), ("h_cen_rms", "h_hat_cen", -1)):
        if series in result.series:
            h = result[series]
        elif np.all(flag == mode_flag):
            h = result["h_hat"]
        else:
            out[column] = None
            continue
        out[column] = np.sqrt(np.mean(h * h, axis=0)).tolist()
    return out
