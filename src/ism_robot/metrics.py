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
  itself, per joint (:class:`ReachingPhase`): its duration (the end of the last excursion beyond
  the band that starts before ``checks.reaching_s``) and its peak |Sigma| / band, both
  accumulated sample by sample as the rest, so a metrics-only (batched) run and a campaign's
  row (``reaching_duration_s_j<joint>``, ``reaching_peak_band_ratio_j<joint>``) have them too;
  ``band_noise`` is the part of each mode's band that allows for the measurement noise
  (:func:`ism_robot.analysis.band.noise_allowance`), and ``sliding_band`` the band itself (a
  full result's only).
  ``sup_abs_filtered_h``: per mode, max |F[h_j]| after the reaching phase (against K).
- :func:`whole_run_estimates` (not in :func:`summarize`): the RMS over the whole run of each
  loop's estimate, the h columns of Table II read from a run with both ISM loops running
  (``switching.estimators = "both"``; ``ism-robot compare`` uses it under that option).

:func:`summarize` returns them as a typed record, :class:`Metrics` (one :class:`JointMetrics`
per joint), as the batched engine does for each of its runs (:func:`from_accumulators`);
:meth:`Metrics.to_json` is the dict ``compare --json`` stores, :meth:`Metrics.to_row` the row a
campaign's table stores.
"""

from __future__ import annotations

import copy
import json
import math
from dataclasses import asdict, dataclass, fields

import numba
import numpy as np

from .analysis.model import reaching_samples
from .config import ChecksConfig
from .config import from_dict as scenario_from_dict
from .control.ism import filter_from_config
from .kernels import accumulate, failures
from .kernels import layout as L
from .kernels.pieces import FILTER_SIGNATURE, compiled_address
from .kernels.program import slot_values
from .results import Result

SETTLE_MU = 5.0  # filter time constants skipped after t0 and each switch

MODES = ("mode1", "mode2")
"""The keys of every per-mode metric, Mode 1 (decentralized) then Mode 2 (centralized)."""


@dataclass(frozen=True)
class JointMetrics:
    """One joint's RMS metrics of a run (``None`` where the run has no sample to take it over).

    Attributes
    ----------
    e_rms
        RMS of the position error over the run, rad (joint side).
    tau_rms
        RMS of the joint torque over the run, N m.
    h_dec_rms, h_cen_rms
        RMS over the samples of Mode 1 (Mode 2) of the true perturbation through the
        estimator's filter, F[h]: rad/s^2, Mode 1's on the motor side; ``None`` for a mode the
        run never used.
    tau_rms_after_10ms
        RMS of the joint torque from 10 ms after t0 on, N m.
    h_dec_raw_rms, h_cen_raw_rms
        The same as ``h_dec_rms``, ``h_cen_rms`` for the raw true h (its sample-rate
        chattering included), rad/s^2.
    h_dec_hat_rms, h_cen_hat_rms
        The same for the estimate h_hat, the scheme's own view, rad/s^2.
    """

    e_rms: float | None
    tau_rms: float | None
    h_dec_rms: float | None
    h_cen_rms: float | None
    tau_rms_after_10ms: float | None
    h_dec_raw_rms: float | None
    h_cen_raw_rms: float | None
    h_dec_hat_rms: float | None
    h_cen_hat_rms: float | None


JOINT_METRICS = tuple(f.name for f in fields(JointMetrics))
"""The names of the per-joint metrics, in their order (the columns ``<name>_j<joint>`` of a
campaign's table)."""


@dataclass(frozen=True)
class ReachingPhase:
    """The reaching phase of a run, per joint (accumulated sample by sample: :func:`from_accumulators`).

    Attributes
    ----------
    duration_s
        When the last excursion of |Sigma_j| beyond the band that starts before
        ``checks.reaching_s`` ends, s (0: sliding from t0).
    peak_band_ratio
        max |Sigma_j| / band over ``[t0, reaching_s)`` (``None`` for a run without a sample
        there).
    """

    duration_s: list[float]
    peak_band_ratio: list[float | None]


@dataclass(frozen=True)
class Metrics:
    """All metrics of one run (see the module docstring); per mode a dict keyed by
    :data:`MODES`, ``None`` for a mode the run never used (after the reaching phase, for the
    ones judged there).

    Attributes
    ----------
    joints
        One :class:`JointMetrics` per joint.
    switch_times_s
        The switch instants, s (a metrics-only run keeps the first 256).
    n_switches
        How many switches the run made.
    mode1_share
        The share of the samples spent in Mode 1, 0 to 1.
    peak_abs_tau
        max |tau_j| over the run, per joint, N m.
    max_abs_sigma_int
        max |Sigma_j| after t0, per joint (in each mode's units: motor side in Mode 1).
    estimator_rel_error
        Per mode, RMS(h_hat - F[h]) / RMS(F[h]) after the reaching phase, skipping 5 mu after
        each (re)start (``None`` with less than one mu of such samples).
    estimator_rel_error_raw
        The same against the raw true h.
    estimator_rel_error_per_joint
        Per mode, ``estimator_rel_error`` joint by joint.
    estimator_rel_error_reaching
        The same ratio over the reaching phase (after its first 5 mu), both modes together.
    tau_total_variation_per_s
        sum |tau_j[k] - tau_j[k-1]| over the run's duration, per joint, N m/s (the chattering).
    share_over_torque_limit
        The share of the samples at the torque limit, per joint, 0 to 1.
    sigma_band_ratio
        Per mode, max |Sigma_j| after the reaching phase over the discrete sliding band, per
        joint (above 1: sliding lost).
    sup_abs_filtered_h
        Per mode, max |F[h_j]| after the reaching phase, per joint, rad/s^2 (against K).
    controller_us_per_step
        Per mode, the median compute time of the controller per step, microseconds (``None``
        where not measured: the compiled engines do not time it).
    wall_s
        Wall-clock time of the run, s (a batched run's: its share of the batch's; NaN for an
        older file that does not have it).
    sigma_band_ratio_from_t0
        Per mode, ``sigma_band_ratio`` over all of the mode's samples from t0; ``None`` for an
        older file without its band.
    reaching_phase
        The reaching phase (:class:`ReachingPhase`); ``None`` likewise.
    sliding_band
        Per mode, the discrete sliding band per joint; ``None`` for a metrics-only run or an
        older file.
    band_noise
        Per mode, the part of the band that allows for the measurement noise; ``None`` for an
        older file.
    """

    joints: list[JointMetrics]
    switch_times_s: list[float]
    n_switches: int
    mode1_share: float | None
    peak_abs_tau: list[float]
    max_abs_sigma_int: list[float]
    estimator_rel_error: dict[str, float | None]
    estimator_rel_error_raw: dict[str, float | None]
    estimator_rel_error_per_joint: dict[str, list[float | None] | None]
    estimator_rel_error_reaching: float | None
    tau_total_variation_per_s: list[float]
    share_over_torque_limit: list[float]
    sigma_band_ratio: dict[str, list[float] | None]
    sup_abs_filtered_h: dict[str, list[float] | None]
    controller_us_per_step: dict[str, float | None]
    wall_s: float
    sigma_band_ratio_from_t0: dict[str, list[float] | None] | None = None
    reaching_phase: ReachingPhase | None = None
    sliding_band: dict[str, list[float]] | None = None
    band_noise: dict[str, list[float]] | None = None

    def to_json(self) -> dict:
        """The metrics as a JSON-ready dict, a key per attribute (``joints``: a dict per joint,
        ``reaching_phase``: a dict or ``None``): what ``compare --json`` stores per strategy
        (beside its ``checks``). A copy: changing it does not change the record."""
        return asdict(self)

    @classmethod
    def from_json(cls, data: dict) -> Metrics:
        """The record of :meth:`to_json`'s dict (a copy of its values). Keys that are not the
        metrics' (a comparison entry's ``checks``) are left out.

        Raises
        ------
        KeyError
            If a metric is missing from ``data``.
        """
        values = {f.name: copy.deepcopy(data[f.name]) for f in fields(cls)}
        values["joints"] = [JointMetrics(**row) for row in values["joints"]]
        if values["reaching_phase"] is not None:
            values["reaching_phase"] = ReachingPhase(**values["reaching_phase"])
        return cls(**values)

    def to_row(self) -> dict:
        """The metrics as one flat row of scalars, what a campaign's table stores of a run:
        ``<joint metric>_j<joint>`` (joints from 1), ``n_switches``, ``mode1_share``, ``wall_s``,
        ``<per-joint metric>_j<joint>``, ``estimator_rel_error[_raw]_<mode>``,
        ``estimator_rel_error_reaching``, ``sigma_band_ratio_<mode>_j<joint>`` and
        ``sup_abs_filtered_h_<mode>_j<joint>`` (``None`` for a mode not used),
        ``reaching_duration_s_j<joint>`` and ``reaching_peak_band_ratio_j<joint>`` (the reaching
        phase; ``None`` without a band) and ``switch_times_s`` (as JSON text). The per-joint
        estimator errors, the controller timing and the band ratios from t0 are not in it."""
        row = {}
        for j, joint in enumerate(self.joints, start=1):
            for key, value in asdict(joint).items():
                row[f"{key}_j{j}"] = value
        row.update(n_switches=self.n_switches, mode1_share=self.mode1_share, wall_s=self.wall_s)
        for key, values in (("peak_abs_tau", self.peak_abs_tau), ("max_abs_sigma_int", self.max_abs_sigma_int),
                            ("tau_total_variation_per_s", self.tau_total_variation_per_s),
                            ("share_over_torque_limit", self.share_over_torque_limit)):
            for j, value in enumerate(values, start=1):
                row[f"{key}_j{j}"] = value
        for key, per_mode in (("estimator_rel_error", self.estimator_rel_error),
                              ("estimator_rel_error_raw", self.estimator_rel_error_raw)):
            for mode, value in per_mode.items():
                row[f"{key}_{mode}"] = value
        row["estimator_rel_error_reaching"] = self.estimator_rel_error_reaching
        for key, per_mode in (("sigma_band_ratio", self.sigma_band_ratio),
                              ("sup_abs_filtered_h", self.sup_abs_filtered_h)):
            for mode, values in per_mode.items():
                for j, value in enumerate(values or [None] * len(self.joints), start=1):
                    row[f"{key}_{mode}_j{j}"] = value
        for key in ("duration_s", "peak_band_ratio"):  # the reaching phase, its own figure
            values = getattr(self.reaching_phase, key) if self.reaching_phase is not None else [None] * len(self.joints)
            for j, value in enumerate(values, start=1):
                row[f"reaching_{key}_j{j}"] = value
        row["switch_times_s"] = json.dumps(self.switch_times_s)
        return row


def _ratio(num, den):
    return float(math.sqrt(num / den)) if den > 0 else None


def from_accumulators(sums: np.ndarray, counts: np.ndarray, switches: np.ndarray, *, dt: float,
                      mu: tuple[float, float], controller_us_per_step: dict[str, float | None], wall_s: float,
                      switch_times_s: list[float] | None = None, band_known: bool = True,
                      sliding_band: dict[str, list[float]] | None = None,
                      band_noise: dict[str, list[float]] | None = None) -> Metrics:
    """The metrics of one run from its streaming accumulators (:mod:`ism_robot.kernels.accumulate`).

    Parameters
    ----------
    sums, counts, switches
        The run's accumulators: (FIELDS, n), (COUNTERS,) and (cap,).
    dt, mu
        The sample time and the two modes' filter time constants, s.
    controller_us_per_step, wall_s
        As :class:`Metrics` has them (not accumulated).
    switch_times_s
        The switch instants as the strategy recorded them (``None``: the accumulated ones, at
        most ``cap``, with the accumulated count).
    band_known
        Whether the accumulators were given the run's sliding band (an older file has none):
        if not, ``sigma_band_ratio_from_t0`` and ``reaching_phase`` are ``None``.
    sliding_band, band_noise
        As :class:`Metrics` has them (not accumulated).
    """
    A = accumulate
    n = sums.shape[1]
    total = counts[A.C_TOTAL]

    def rms(field, count):
        return [math.sqrt(sums[field, j] / count) if count else None for j in range(n)]

    e, tau, tau_late = rms(A.E2, total), rms(A.TAU2, total), rms(A.TAU2_LATE, counts[A.C_LATE])
    # Per mode (Mode 1: dec, Mode 2: cen): F[h], the raw h and h_hat over the mode's samples.
    (dec, dec_raw, dec_hat), (cen, cen_raw, cen_hat) = (
        (rms(A.F2_M1 + m, counts[A.C_M1 + m]), rms(A.RAW2_M1 + m, counts[A.C_M1 + m]),
         rms(A.HAT2_M1 + m, counts[A.C_M1 + m])) for m in (0, 1))
    joints = [JointMetrics(e_rms=e[j], tau_rms=tau[j], h_dec_rms=dec[j], h_cen_rms=cen[j],
                           tau_rms_after_10ms=tau_late[j], h_dec_raw_rms=dec_raw[j], h_cen_raw_rms=cen_raw[j],
                           h_dec_hat_rms=dec_hat[j], h_cen_hat_rms=cen_hat[j])
              for j in range(n)]
    est, est_raw, est_joint = {}, {}, {}
    for m, label in enumerate(MODES):
        enough = counts[A.C_SETTLED_M1 + m] * dt >= mu[m]  # at least one filter time constant
        if not enough:
            est[label] = est_raw[label] = est_joint[label] = None
            continue
        est[label] = _ratio(sums[A.ERR_M1 + m].sum(), sums[A.REF_M1 + m].sum())
        est_raw[label] = _ratio(sums[A.ERRRAW_M1 + m].sum(), sums[A.REFRAW_M1 + m].sum())
        est_joint[label] = [_ratio(sums[A.ERR_M1 + m, j], sums[A.REF_M1 + m, j]) for j in range(n)]
    band_ratio, sup_filtered = {}, {}
    for m, label in enumerate(MODES):
        seen = counts[A.C_SLIDING_M1 + m] > 0
        band_ratio[label] = sums[A.BAND_RATIO_M1 + m].tolist() if seen else None
        sup_filtered[label] = sums[A.MAX_FILTERED_M1 + m].tolist() if seen else None
    if switch_times_s is None:
        n_switches = int(counts[A.C_SWITCHES])
        switch_times_s = [float(x) for x in switches[: min(n_switches, switches.shape[0])]]
    else:
        switch_times_s = list(switch_times_s)
        n_switches = len(switch_times_s)
    return Metrics(
        joints=joints,
        switch_times_s=switch_times_s,
        n_switches=n_switches,
        mode1_share=float(counts[A.C_M1] / total) if total else None,
        peak_abs_tau=sums[A.PEAK_TAU].tolist(),
        max_abs_sigma_int=sums[A.MAX_SIGMA].tolist(),
        estimator_rel_error=est,
        estimator_rel_error_raw=est_raw,
        estimator_rel_error_per_joint=est_joint,
        estimator_rel_error_reaching=_ratio(sums[A.ERR_REACHING].sum(), sums[A.REF_REACHING].sum()),
        tau_total_variation_per_s=(sums[A.TV_TAU] / (total * dt)).tolist(),
        share_over_torque_limit=(sums[A.OVER_LIMIT] / total).tolist(),
        sigma_band_ratio=band_ratio,
        sup_abs_filtered_h=sup_filtered,
        controller_us_per_step=controller_us_per_step,
        wall_s=wall_s,
        sigma_band_ratio_from_t0={label: (sums[A.BAND_RATIO_T0_M1 + m].tolist() if counts[A.C_M1 + m] else None)
                                  for m, label in enumerate(MODES)} if band_known else None,
        reaching_phase=_reaching_phase(sums, counts, dt) if band_known else None,
        sliding_band=sliding_band,
        band_noise=band_noise,
    )


def _reaching_phase(sums: np.ndarray, counts: np.ndarray, dt: float) -> ReachingPhase:
    """The reaching phase from the accumulators: per joint, the end of the last excursion of
    |Sigma_j| beyond the band that starts before ``checks.reaching_s`` (0: sliding from t0), and
    max |Sigma_j| / band over the phase (``None`` for a run with no sample in it)."""
    A = accumulate
    head = counts[A.C_TOTAL] - counts[A.C_SLIDING_M1] - counts[A.C_SLIDING_M2]
    return ReachingPhase(duration_s=[float(k * dt) for k in sums[A.REACH_END]],
                         peak_band_ratio=[float(r) if head else None for r in sums[A.REACH_PEAK]])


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
    """F[h] of a whole run into ``out`` (T, n): each sample through the filter of its mode
    (:func:`~ism_robot.kernels.accumulate.filtered_sample`), restarted at each segment start as
    the streaming metrics restart it; stops at a failure (recorded in ``fail``)."""
    state = np.zeros((L.FILTER_STATES, h.shape[1]))
    for k in range(h.shape[0]):
        if k == 0 or flag[k] != flag[k - 1]:
            state[:] = 0.0
        m = 0 if flag[k] == 1 else 1
        block = parameters[m * L.FILTER_SLOTS:(m + 1) * L.FILTER_SLOTS]
        for j in range(h.shape[1]):
            ok, out[k, j] = accumulate.filtered_sample(k, m, j, filters, block, h[k, j], state[:, j], dt, fail)
            if not ok:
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


LATE_FROM_S = 0.01
"""``tau_rms_after_10ms`` counts the samples from this long after t0 on, s."""


def late_from(n_samples: int, dt: float) -> int:
    """First sample of ``tau_rms_after_10ms`` in a run of ``n_samples`` at ``dt`` (t_k = k dt):
    the first at or after t0 + :data:`LATE_FROM_S` (``n_samples`` if none is), counted as the
    first after the reaching phase is (:func:`~ism_robot.analysis.model.reaching_samples`)."""
    return min(n_samples, reaching_samples(LATE_FROM_S, dt))


def reaching_of(scenario: dict) -> float:
    """``checks.reaching_s`` of a scenario dict (an older file without it: the default)."""
    return float(scenario.get("checks", {}).get("reaching_s", ChecksConfig().reaching_s))


def metric_rows(n_samples: int, dt: float, reaching_s: float, limit, band, n: int) -> tuple[np.ndarray, np.ndarray]:
    """What the streaming metrics (:func:`ism_robot.kernels.accumulate.fold`) need to judge a run
    of ``n_samples``: ``starts`` (2,), the first sample of ``tau_rms_after_10ms`` and the first
    after the reaching phase (``reaching_s``), and ``bounds`` (3, n), the torque ``limit`` and each
    mode's sliding ``band`` (broadcast; inf: none), in :mod:`~ism_robot.kernels.accumulate`'s layouts."""
    starts = np.empty(2, dtype=np.int64)
    starts[accumulate.S_LATE] = late_from(n_samples, dt)
    starts[accumulate.S_SLIDING] = reaching_samples(reaching_s, dt)
    bounds = np.empty((accumulate.NBOUNDS, n))
    bounds[accumulate.B_LIMIT] = limit
    bounds[accumulate.B_BAND_M1:accumulate.B_BAND_M2 + 1] = band
    return starts, bounds


def per_mode(rows) -> dict | None:
    """Rows (2, n), one per mode (a result's ``sliding_band``, ``sliding_band_noise``), as
    ``{"mode1": [...], "mode2": [...]}``; ``None`` for ``None``."""
    return None if rows is None else {mode: [float(x) for x in rows[m]] for m, mode in enumerate(MODES)}


def summarize(result: Result) -> Metrics:
    """All metrics of one run (see the module docstring)."""
    dt = result.sample_time
    filters = RunFilters(result)
    mu = filters.time_constants
    n = result["q"].shape[1]
    sums, counts, switches = accumulate.new_state(1, n, max_switches=max(1, result.n_samples))
    starts, bounds = metric_rows(result.n_samples, dt, reaching_of(result.scenario),
                                 result.facts.get("torque_limit", np.inf), result.facts.get("sliding_band", np.inf), n)
    fail = np.zeros((1, L.NFAIL))
    (accumulate.update_run or accumulate.update)(
        0, dt, starts[None], filters.addresses, filters.parameters[None],
        np.array([[settle_samples(mu[0], dt), settle_samples(mu[1], dt)]]),
        bounds[None],
        *(np.ascontiguousarray(result[k][:, None], dtype=np.int8 if k == "mode_flag" else float)
          for k in ("e", "tau", "h_true", "h_hat", "Sigma", "mode_flag")),
        sums, counts, switches, fail,
    )
    failures.check(fail, dt=dt, functions=filters.components, where="F[h] of the run")
    ns = result["controller_ns"]
    flag = result["mode_flag"]
    measured = ns >= 0  # the fast engine does not time the controller (-1)
    timing = {
        label: (float(np.median(ns[(flag == f) & measured])) / 1e3 if ((flag == f) & measured).any() else None)
        for f, label in ((1, "mode1"), (-1, "mode2"))
    }
    band = result.facts.get("sliding_band")
    return from_accumulators(
        sums[0], counts[0], switches[0], dt=dt, mu=mu, controller_us_per_step=timing,
        wall_s=float(result.facts.get("wall_s", float("nan"))),
        # The switch instants as the strategy recorded them (the same as the flag's changes).
        switch_times_s=result.facts.get("switch_times_s"),
        band_known=band is not None, sliding_band=per_mode(band),  # (older files: no band)
        band_noise=per_mode(result.facts.get("sliding_band_noise")))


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
