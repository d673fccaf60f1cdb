"""Chunk by chunk over the horizon: noise and references in, outputs and metrics out.

:func:`advance` is what both engines run: :mod:`.fast` for one scenario (full log or metrics
only), :mod:`.batched` for B. Each chunk is one call of the compiled
:func:`~ism_robot.kernels.driver.run_chunk`, in which every worker advances its scenarios from
the chunk's first sample to its last without waiting for the others.
"""

from __future__ import annotations

import time
from concurrent.futures import ThreadPoolExecutor

import numba
import numpy as np

from ..kernels import accumulate
from ..kernels import layout as L
from ..kernels.driver import dynamics_workspace, run_chunk
from ..kernels.program import new_state
from ..setup import SimulationError

PARALLEL_CHUNKSIZE = 4
"""Scenarios a worker takes at a time (dynamic schedule): a worker slowed by a competing
process takes fewer, so the batch is not held back by it."""


def _fill_noise(executor, workers, sensors, count, out):
    """Each scenario's next ``count`` noise samples into ``out[b, :count]``, the scenarios split
    across the executor's ``workers`` threads (numpy draws the variates without the GIL)."""
    parts = [p for p in np.array_split(np.arange(len(sensors)), workers) if p.size]

    def fill(part):
        for b in part:
            sensors[b].noise(count, out=out[b, :count])

    if executor is None or len(parts) == 1:
        fill(parts[0])
    else:
        list(executor.map(fill, parts))


class SeriesLog:
    """The full time series of B scenarios (the keys of the Python loop's output), filled chunk
    by chunk from the driver's log: pass it as :func:`advance`'s ``on_chunk``."""

    def __init__(self, batch: int, n_steps: int, n: int) -> None:
        self.records = [{name: np.empty((n_steps, n)) for name in L.SERIES} for _ in range(batch)]
        for rec in self.records:
            rec["p_sw"], rec["threshold"] = np.empty(n_steps), np.empty(n_steps)
        self._modes = np.empty((batch, n_steps))

    def __call__(self, start, LOG, LOGS, count) -> None:
        stop = start + count
        for b, rec in enumerate(self.records):
            for name, row in L.SERIES.items():
                rec[name][start:stop] = LOG[b, :count, row]
            rec["p_sw"][start:stop] = LOGS[b, :count, L.L_P_SW]
            rec["threshold"][start:stop] = LOGS[b, :count, L.L_THRESHOLD]
            self._modes[b, start:stop] = LOGS[b, :count, L.L_MODE]

    def finish(self) -> list[dict]:
        """The records, each with its mode flag."""
        for b, rec in enumerate(self.records):
            rec["mode_flag"] = L.mode_flag(self._modes[b])
        return self.records


def summaries(setups, accumulators, wall_each: float) -> list[dict]:
    """Each scenario's metrics from the streaming accumulators (as
    :func:`ism_robot.metrics.summarize`, without controller timing)."""
    sums, counts, switches = accumulators
    out = []
    for b, setup in enumerate(setups):
        mu = (setup.scenario.mode1.mu_s, setup.scenario.mode2.mu_s)
        metrics = accumulate.summary(sums[b], counts[b], switches[b], dt=setup.dt, mu=mu)
        metrics["controller_us_per_step"] = {"mode1": None, "mode2": None}
        metrics["wall_s"] = wall_each
        out.append(metrics)
    return out


def advance(batch, setups, sensors, references, *, chunk: int, full: bool, fold_metrics: bool, threads: int,
            observers=(), label: str = "", progress_scale: int = 1, on_chunk=None):
    """Run ``batch`` (:class:`~.plan.Batch`) over the setups' common horizon.

    Parameters
    ----------
    setups, sensors
        The B setups (initial state, sample time, horizon) and their sensors (noise streams).
    references
        ``sample_distinct(t) -> ((q, dq, ddq), index)``: the distinct references at the times
        ``t`` and each scenario's column (:class:`~ism_robot.reference.ProfileBatch`).
    chunk
        Samples per driver call.
    full
        Keep every sample's outputs: ``on_chunk(start, LOG, LOGS, count)`` then sees the chunk's.
    fold_metrics
        Fold every sample into the streaming metrics.
    threads
        Workers of the driver (numba's threads) and of the noise draws.

    Returns
    -------
    dict
        ``"accumulators"`` (sums, counts, switches) and ``"wall_s"``.
    """
    B, n = len(setups), batch.n
    first = setups[0]
    N, dt = first.n_steps, first.dt
    state = new_state(B, n)
    S, X, WK = state["S"], state["X"], state["WK"]
    X[:, L.X_Q] = [s.scenario.initial.q for s in setups]
    X[:, L.X_DQ] = [s.scenario.initial.dq for s in setups]
    dynamics = dynamics_workspace(B, n)
    accumulators = accumulate.new_state(B, n) if fold_metrics else accumulate.new_state(B, n, max_switches=1)
    size = min(chunk, N)
    slots = size if full else 1
    LOG = np.empty((B, slots, L.NLOG, n))
    LOGS = np.empty((B, slots, L.NLOGS))
    NOISE = np.empty((B, size, 2, n))
    previous_threads = numba.get_num_threads()
    numba.set_num_threads(max(1, min(threads, numba.config.NUMBA_NUM_THREADS)))
    previous_chunksize = numba.get_parallel_chunksize()
    numba.set_parallel_chunksize(PARALLEL_CHUNKSIZE)
    for obs in observers:
        obs.on_start(label, N * progress_scale)
    wall0 = time.perf_counter()
    executor = ThreadPoolExecutor(max_workers=threads) if threads > 1 and B > 1 else None
    try:
        for start in range(0, N, size):
            stop = min(start + size, N)
            count = stop - start
            sampled, ridx = references.sample_distinct(np.arange(start, stop) * dt)
            REF = np.ascontiguousarray(np.stack(sampled))  # (3, count, U, n)
            _fill_noise(executor, threads if executor is not None else 1, sensors, count, NOISE)
            run_chunk(start, count, full, fold_metrics, batch.P, batch.PJ, batch.IP, S, X, NOISE, REF,
                      np.ascontiguousarray(ridx, dtype=np.int64), WK, dynamics, LOG, LOGS, accumulators, batch.plant,
                      batch.plant_before, batch.controller, batch.laws[0], batch.laws[1])
            finite = np.all(np.isfinite(X[:, L.X_Q:L.X_DQ + 1]), axis=(1, 2))
            if not finite.all():
                bad = int(np.flatnonzero(~finite)[0])
                where = f"scenario {bad} of the batch" if B > 1 else f"strategy '{label}'"
                raise SimulationError(f"{where}: the state is not finite at t = {(stop - 1) * dt:.6g} s")
            if on_chunk is not None:
                on_chunk(start, LOG, LOGS, count)
            for obs in observers:
                obs.on_progress(stop * progress_scale)
    finally:
        if executor is not None:
            executor.shutdown()
        numba.set_num_threads(previous_threads)
        numba.set_parallel_chunksize(previous_chunksize)
    wall = time.perf_counter() - wall0
    for obs in observers:
        obs.on_end()
    return {"accumulators": accumulators, "wall_s": wall}
