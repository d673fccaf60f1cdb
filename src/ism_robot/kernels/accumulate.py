"""Streaming metrics: what :func:`ism_robot.metrics.summarize` reports, accumulated chunk by chunk.

One numba kernel updates running sums for a batch of B runs from a chunk of their time series
(shape (count, B, n)), so a metrics-only run needs memory independent of its number of steps, and
:func:`~ism_robot.metrics.summarize` of a full result is the same computation with B = 1 and
one chunk. A run's sums become its metrics in :func:`ism_robot.metrics.from_accumulators`.
"""

from __future__ import annotations

import numba
import numpy as np
from numba import types

from . import aot
from .declare import Blocks
from .layout import C_FILTER, F_COMPONENT, F_SAMPLE, FILTER_SLOTS, FILTER_STATES
from .pieces import call_filter, failed, record_filter_failure

# Per-joint running sums, axis 1 of ``sums`` (B, FIELDS, n).
SUMS_AXIS = Blocks(
    "sums",
    "e2", "tau2", "tau2_late", "f2_m1", "f2_m2", "raw2_m1", "raw2_m2", "hat2_m1", "hat2_m2",
    "err_m1", "err_m2", "ref_m1", "ref_m2", "errraw_m1", "errraw_m2", "refraw_m1", "refraw_m2",
    "peak_tau", "max_sigma", "tv_tau", "over_limit", "last_tau", ("filter", FILTER_STATES),
    "band_ratio_m1", "band_ratio_m2", "max_filtered_m1", "max_filtered_m2", "err_reaching", "ref_reaching",
    "band_ratio_t0_m1", "band_ratio_t0_m2", "reach_peak", "reach_end", "reach_open",
)
(E2, TAU2, TAU2_LATE, F2_M1, F2_M2, RAW2_M1, RAW2_M2, HAT2_M1, HAT2_M2,
 ERR_M1, ERR_M2, REF_M1, REF_M2, ERRRAW_M1, ERRRAW_M2, REFRAW_M1, REFRAW_M2,
 PEAK_TAU, MAX_SIGMA, TV_TAU, OVER_LIMIT, LAST_TAU, FILTER,
 BAND_RATIO_M1, BAND_RATIO_M2, MAX_FILTERED_M1, MAX_FILTERED_M2, ERR_REACHING, REF_REACHING,
 BAND_RATIO_T0_M1, BAND_RATIO_T0_M2, REACH_PEAK, REACH_END, REACH_OPEN) = SUMS_AXIS(
    "e2", "tau2", "tau2_late", "f2_m1", "f2_m2", "raw2_m1", "raw2_m2", "hat2_m1", "hat2_m2",
    "err_m1", "err_m2", "ref_m1", "ref_m2", "errraw_m1", "errraw_m2", "refraw_m1", "refraw_m2",
    "peak_tau", "max_sigma", "tv_tau", "over_limit", "last_tau", "filter",
    "band_ratio_m1", "band_ratio_m2", "max_filtered_m1", "max_filtered_m2", "err_reaching", "ref_reaching",
    "band_ratio_t0_m1", "band_ratio_t0_m2", "reach_peak", "reach_end", "reach_open")
# The reaching phase (:func:`ism_robot.metrics.from_accumulators`): max |Sigma| / band from t0 per
# mode, and over the reaching phase; the samples up to the end of the last excursion beyond the
# band that starts in it (``reach_end``), and whether that excursion is still going on (``reach_open``).
FIELDS = SUMS_AXIS.size
# Per-run counters, ``counts`` (B, COUNTERS).
COUNTS_AXIS = Blocks("counts", "total", "late", "m1", "m2", "settled_m1", "settled_m2", "segment", "mode",
                     "switches", "sliding_m1", "sliding_m2")
(C_TOTAL, C_LATE, C_M1, C_M2, C_SETTLED_M1, C_SETTLED_M2, C_SEGMENT, C_MODE, C_SWITCHES,
 C_SLIDING_M1, C_SLIDING_M2) = COUNTS_AXIS("total", "late", "m1", "m2", "settled_m1", "settled_m2", "segment", "mode",
                                           "switches", "sliding_m1", "sliding_m2")
COUNTERS = COUNTS_AXIS.size
# Per-joint bounds of a run, rows of ``bounds`` (3, n): the torque limit, and the discrete
# sliding band of each mode (:func:`ism_robot.analysis.band.sliding_band`); the driver passes
# the program's rows PJ[limit], PJ[band] (:mod:`.layout`), in this order.
BOUNDS_AXIS = Blocks("bounds", "limit", "band_m1", "band_m2")
B_LIMIT, B_BAND_M1, B_BAND_M2 = BOUNDS_AXIS("limit", "band_m1", "band_m2")
NBOUNDS = BOUNDS_AXIS.size
# First samples of a run's late windows, ``starts`` (2,): tau_rms_after_10ms, and the end of
# the reaching phase (:func:`ism_robot.analysis.model.reaching_samples`).
STARTS_AXIS = Blocks("starts", "late", "sliding")
S_LATE, S_SLIDING = STARTS_AXIS("late", "sliding")


def new_state(batch: int, n: int, max_switches: int = 256):
    """Zeroed accumulators for ``batch`` runs of ``n`` joints."""
    sums = np.zeros((batch, FIELDS, n))
    counts = np.zeros((batch, COUNTERS), dtype=np.int64)
    switches = np.full((batch, max_switches), np.nan)
    return sums, counts, switches


@numba.njit(cache=True, inline="always")
def filtered_sample(k, m, j, filters, parameters, h, state, dt, fail):
    """F[h] of joint ``j`` at sample ``k``: the true h through mode ``m + 1``'s equivalent-control
    filter (address ``filters[m]``, its ``parameters``; ``state`` its joint's state, zeroed by the
    caller at each segment start). Returns ``(ok, value)``; a filter that raises or returns a
    value that is not finite is recorded in ``fail`` with the sample, and ``ok`` is False. The
    streaming metrics (:func:`fold`) and a full result's F[h] (:func:`ism_robot.metrics.filtered_true_h`)
    both call it."""
    ok, value = call_filter(filters[m], h, parameters, state, dt)
    if failed(ok, value, fail):
        record_filter_failure(fail, C_FILTER + m, j, h, dt, parameters, state)
        fail[F_SAMPLE] = k
        return False, value
    return True, value


@numba.njit(cache=True, inline="always")
def fold(k, dt, starts, filters, filter_parameters, settle, bounds, mode, e, tau, h_true, h_hat, Sigma, sums, counts,
         switches, fail):
    """Fold sample ``k`` of one run into its accumulators (the batched engine calls this per
    sample and scenario, :func:`update` per chunk).

    Parameters
    ----------
    k, dt
        Global sample index and sample time.
    starts
        (2,) int: the first sample counted in ``tau_rms_after_10ms`` and the first after the
        reaching phase (rows :data:`S_LATE`, :data:`S_SLIDING`).
    filters, filter_parameters
        (2,) the addresses of the modes' equivalent-control filters and (2 FILTER_SLOTS,) their
        parameters: F[h] is the true h through the active mode's filter (:func:`~.pieces.call_filter`).
    settle
        (2,): the samples skipped after a segment start, per mode.
    bounds
        (3, n): torque limits and the two modes' sliding bands (rows :data:`B_LIMIT`, ...).
    mode
        1 or 2, the mode of the sample.
    e, tau, h_true, h_hat, Sigma
        (n,): the run's values at the sample.
    sums, counts, switches
        This run's accumulators: (FIELDS, n), (COUNTERS,), (cap,).
    fail
        The run's failure row (:data:`~.layout.NFAIL`): a filter that raises is recorded there,
        with the sample, and the sample is not folded.
    """
    n = e.shape[0]
    if k == 0 or mode != counts[C_MODE]:
        if k > 0:
            s = counts[C_SWITCHES]
            if s < switches.shape[0]:
                switches[s] = k * dt
            counts[C_SWITCHES] = s + 1
        counts[C_MODE] = mode
        counts[C_SEGMENT] = 0
        for i in range(FILTER_STATES):
            for j in range(n):
                sums[FILTER + i, j] = 0.0
    m = mode - 1
    parameters = filter_parameters[m * FILTER_SLOTS:(m + 1) * FILTER_SLOTS]
    settled = counts[C_SEGMENT] >= settle[m]
    counts[C_TOTAL] += 1
    counts[C_M1 + m] += 1
    late = k >= starts[S_LATE]
    if late:
        counts[C_LATE] += 1
    sliding = k >= starts[S_SLIDING]
    if sliding:
        counts[C_SLIDING_M1 + m] += 1
        if settled:
            counts[C_SETTLED_M1 + m] += 1
    for j in range(n):
        tj, hj, hh = tau[j], h_true[j], h_hat[j]
        # F[h]: the estimator's filter on the true h, restarted with each segment.
        ok, fj = filtered_sample(k, m, j, filters, parameters, hj, sums[FILTER:FILTER + FILTER_STATES, j], dt, fail)
        if not ok:
            return
        sums[E2, j] += e[j] * e[j]
        sums[TAU2, j] += tj * tj
        if late:
            sums[TAU2_LATE, j] += tj * tj
        sums[F2_M1 + m, j] += fj * fj
        sums[RAW2_M1 + m, j] += hj * hj
        sums[HAT2_M1 + m, j] += hh * hh
        if settled and sliding:
            sums[ERR_M1 + m, j] += (hh - fj) * (hh - fj)
            sums[REF_M1 + m, j] += fj * fj
            sums[ERRRAW_M1 + m, j] += (hh - hj) * (hh - hj)
            sums[REFRAW_M1 + m, j] += hj * hj
        elif settled:
            sums[ERR_REACHING, j] += (hh - fj) * (hh - fj)
            sums[REF_REACHING, j] += fj * fj
        a = abs(tj)
        if a > sums[PEAK_TAU, j]:
            sums[PEAK_TAU, j] = a
        if k > 0:
            s_ = abs(Sigma[j])
            if s_ > sums[MAX_SIGMA, j]:
                sums[MAX_SIGMA, j] = s_
            sums[TV_TAU, j] += abs(tj - sums[LAST_TAU, j])
        r = abs(Sigma[j]) / bounds[B_BAND_M1 + m, j]
        if r > sums[BAND_RATIO_T0_M1 + m, j]:
            sums[BAND_RATIO_T0_M1 + m, j] = r
        if sliding:
            if r > sums[BAND_RATIO_M1 + m, j]:
                sums[BAND_RATIO_M1 + m, j] = r
            if abs(fj) > sums[MAX_FILTERED_M1 + m, j]:
                sums[MAX_FILTERED_M1 + m, j] = abs(fj)
            if sums[REACH_OPEN, j] != 0.0:  # an excursion begun in the reaching phase, to its end
                if r > 1.0:
                    sums[REACH_END, j] = k + 1
                else:
                    sums[REACH_OPEN, j] = 0.0
        else:
            if r > sums[REACH_PEAK, j]:
                sums[REACH_PEAK, j] = r
            if r > 1.0:
                sums[REACH_END, j] = k + 1
                sums[REACH_OPEN, j] = 1.0
            else:
                sums[REACH_OPEN, j] = 0.0
        if a >= bounds[B_LIMIT, j] * (1 - 1e-12):
            sums[OVER_LIMIT, j] += 1.0
        sums[LAST_TAU, j] = tj
    counts[C_SEGMENT] += 1


@numba.njit(cache=True)
def update(k0, dt, starts, filters, filter_parameters, settle, bounds, e, tau, h_true, h_hat, Sigma, flag, sums, counts,
           switches, fail):
    """Fold samples k0 .. k0 + count - 1 of B runs into the accumulators.

    Parameters
    ----------
    k0
        Global index of the chunk's first sample.
    dt
        Sample time.
    starts
        (B, 2) int: per run, as in :func:`fold`.
    filters, filter_parameters
        (2,) the modes' filter addresses, shared; (B, 2 FILTER_SLOTS) their parameters per run.
    settle
        (B, 2): the samples skipped after a segment start, per mode.
    bounds
        (B, 3, n): per run, as in :func:`fold`.
    e, tau, h_true, h_hat, Sigma
        (count, B, n): time first, the runs side by side.
    flag
        (count, B) mode flag (+1 / -1).
    fail
        (B, NFAIL) failure rows: a run whose filter fails stops being folded.
    """
    count, B, n = e.shape
    for c in range(count):  # time outer: the chunk is read in memory order
        for b in range(B):
            if fail[b, F_COMPONENT] == 0.0:
                fold(k0 + c, dt, starts[b], filters, filter_parameters[b], settle[b], bounds[b],
                     1 if flag[c, b] == 1 else 2, e[c, b], tau[c, b], h_true[c, b], h_hat[c, b], Sigma[c, b], sums[b],
                     counts[b], switches[b], fail[b])


_F2, _F3 = types.Array(types.float64, 2, "C"), types.Array(types.float64, 3, "C")
_I2 = types.Array(types.int64, 2, "C")
UPDATE_SIGNATURE = types.void(types.int64, types.float64, _I2, types.Array(types.intp, 1, "C"), _F2, _I2, _F3, _F3, _F3,
                              _F3, _F3, _F3, types.Array(types.int8, 2, "C"), _F3, _I2, _F2, _F2)
"""The types :func:`ism_robot.metrics.summarize` calls :func:`update` with (one saved run), for
which it is compiled with the package (:mod:`.aot`)."""
update_run = aot.load("update")
""":func:`update` compiled with the package for :data:`UPDATE_SIGNATURE`, or ``None``."""
