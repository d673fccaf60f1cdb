"""Chunk by chunk over the horizon: noise and references in, outputs and metrics out.

:func:`advance` is what both engines run: :mod:`.fast` for one scenario (full log or metrics
only), :mod:`.batched` for B. Each chunk is one call of the compiled driver
:func:`~ism_robot.kernels.driver.run_chunk_single` per block of scenarios, the blocks taken in
turn by the run's worker threads (the driver releases the GIL): every scenario goes from the
chunk's first sample to its last without waiting for the others.
"""

from __future__ import annotations

import time
from concurrent.futures import ThreadPoolExecutor

import numpy as np

from ..analysis.band import noise_allowance
from ..errors import ComponentError, SimulationError
from ..kernels import accumulate, failures
from ..kernels import layout as L
from ..kernels.driver import run_chunk_single
from ..kernels.program import new_state
from ..metrics import Metrics, from_accumulators, per_mode

BLOCKS_PER_WORKER = 8
"""A batch's chunk is cut into about this many blocks of scenarios per worker, taken in turn (a
dynamic schedule): a worker slowed by a competing process takes fewer, so the batch is not
held back by it, and each call still runs milliseconds (its Python overhead is microseconds)."""


def blocks(B: int, workers: int) -> list[slice]:
    """The blocks of a batch of ``B`` scenarios for ``workers`` threads (:data:`BLOCKS_PER_WORKER`)."""
    size = max(1, -(-B // (workers * BLOCKS_PER_WORKER)))
    return [slice(lo, min(lo + size, B)) for lo in range(0, B, size)]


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


def series(LOG, LOGS, b: int, both_loops: bool = False) -> dict:
    """Scenario ``b``'s full time series (the keys of the Python loop's output) as views of a
    full run's log: the driver wrote each series contiguously, so nothing is copied. With
    ``both_loops`` (the scenario's ``P_BOTH_LOOPS``) also each loop's estimate."""
    rows = {**L.SERIES, **L.BOTH_LOOPS_SERIES} if both_loops else L.SERIES
    out = {name: LOG[b, row] for name, row in rows.items()}
    out["p_sw"], out["threshold"] = LOGS[b, L.L_P_SW], LOGS[b, L.L_THRESHOLD]
    out["mode_flag"] = L.mode_flag(LOGS[b, L.L_MODE])
    return out


def summaries(setups, accumulators, wall_each: float, time_constants: np.ndarray) -> list[Metrics]:
    """Each scenario's metrics from the streaming accumulators (as
    :func:`ism_robot.metrics.summarize`, without controller timing); ``time_constants`` (B, 2)
    are the filters' (:attr:`~.plan.Batch.time_constants`)."""
    sums, counts, switches = accumulators
    # The band itself is a full result's fact: None here (what is judged against it is accumulated).
    return [from_accumulators(sums[b], counts[b], switches[b], dt=setup.dt, mu=tuple(time_constants[b]),
                              controller_us_per_step={"mode1": None, "mode2": None}, wall_s=wall_each,
                              band_noise=per_mode(noise_allowance(setup)))
            for b, setup in enumerate(setups)]


def advance(batch, setups, sensors, references, *, chunk: int, full: bool, fold_metrics: bool, threads: int,
            observers=(), label: str = "", progress_scale: int = 1, on_chunk=None):
    """Run ``batch`` (:class:`~.plan.Batch`) over the setups' common horizon.

    Parameters
    ----------
    setups, sensors
        The B setups (initial state, sample time, horizon) and their sensors (noise streams).
    references
        ``sample_distinct(t) -> (reference, index)``: the distinct references' q, dq, ddq at the
        times ``t``, stacked (3, N, U, n), and each scenario's column
        (:class:`~ism_robot.reference.ProfileBatch`).
    chunk
        Samples per driver call.
    full
        Keep every sample's outputs: the returned ``"log"`` spans the horizon.
    fold_metrics
        Fold every sample into the streaming metrics.
    threads
        Worker threads of the driver (a batch's blocks, :func:`blocks`). Over several chunks,
        while the driver runs a chunk, a helper thread draws the next chunk's reference and noise
        (in order, so the numbers do not change) and runs ``on_chunk``: with one worker on the
        other core, with more beside them (the draws are a sixth of the work or less, and the
        dynamic schedule gives the helper's share back). A single chunk draws its noise on
        ``threads`` threads.
    on_chunk
        ``on_chunk(log, start, count)``, after each chunk's samples are in ``log``, the
        driver's ``(LOG, LOGS)``.

    Returns
    -------
    dict
        ``"accumulators"`` (sums, counts, switches), ``"wall_s"``, and ``"log"``, the driver's
        ``(LOG, LOGS)`` (:func:`series` reads a full run's).
    """
    B, n = len(setups), batch.n
    first = setups[0]
    N, dt = first.n_steps, first.dt
    state = new_state(B, n)
    S, X, WK = state["S"], state["X"], state["WK"]
    X[:, L.X_Q] = [s.scenario.initial.q for s in setups]
    X[:, L.X_DQ] = [s.scenario.initial.dq for s in setups]
    accumulators = accumulate.new_state(B, n) if fold_metrics else accumulate.new_state(B, n, max_switches=1)
    size = min(chunk, N)
    slots = N if full else 1
    LOG = np.empty((B, L.NLOG, slots, n))
    LOGS = np.empty((B, L.NLOGS, slots))
    starts = list(range(0, N, size))
    pipelined = len(starts) > 1
    noise_buffers = [np.empty((B, size, 2, n)) for _ in range(2 if pipelined else 1)]
    FAIL = np.zeros((B, L.NFAIL))
    workers = max(1, min(threads, B))
    parts = blocks(B, workers)
    pool = ThreadPoolExecutor(max_workers=workers) if len(parts) > 1 else None
    for obs in observers:
        obs.on_start(label, N * progress_scale)
    wall0 = time.perf_counter()
    noise_pool = ThreadPoolExecutor(max_workers=threads) if threads > 1 and B > 1 and not pipelined else None
    helper = ThreadPoolExecutor(max_workers=1) if pipelined else None

    def inputs(i):
        """Chunk ``i``'s references (3, count, U, n), their index (B,) and noise."""
        start = starts[i]
        count = min(size, N - start)
        sampled, ridx = references.sample_distinct(np.arange(start, start + count) * dt)
        noise = noise_buffers[i % len(noise_buffers)]
        _fill_noise(noise_pool, threads if noise_pool is not None else 1, sensors, count, noise)
        return np.ascontiguousarray(sampled), np.ascontiguousarray(ridx, dtype=np.int64), noise

    sums, counts, switches = accumulators

    def run_block(part, start, count, NOISE, REF, RIDX):
        """The chunk from ``start`` for the scenarios ``part`` (a slice of the batch)."""
        run_chunk_single(start, count, full, fold_metrics, batch.P[part], batch.PJ[part], batch.IP[part], S[part],
                         X[part], NOISE[part], REF, RIDX[part], WK[part], LOG[part], LOGS[part],
                         (sums[part], counts[part], switches[part]), batch.plant, batch.plant_before,
                         batch.controller, batch.addresses, FAIL[part])

    pending = []
    try:
        ready = inputs(0)
        for i, start in enumerate(starts):
            REF, RIDX, NOISE = ready
            count = REF.shape[1]
            upcoming = helper.submit(inputs, i + 1) if pipelined and i + 1 < len(starts) else None
            if pool is None:
                run_block(slice(None), start, count, NOISE, REF, RIDX)
            else:  # the blocks in turn on the workers; the driver releases the GIL
                for future in [pool.submit(run_block, part, start, count, NOISE, REF, RIDX) for part in parts]:
                    future.result()
            # A component's failure, or the state's leaving the finite numbers, stopped its scenario.
            try:
                failures.check(FAIL, dt=dt, functions=batch.components, where=f"strategy '{label}'" if label else "",
                               n=n, PJ=batch.PJ)
            except (ComponentError, SimulationError) as exc:
                if full and B == 1:  # the log holds every sample before the failed one: the caller may keep it
                    exc.partial_log, exc.partial_samples = (LOG, LOGS), int(FAIL[0, L.F_SAMPLE])
                raise
            stop = start + count
            if upcoming is not None:
                ready = upcoming.result()
            elif i + 1 < len(starts):
                ready = inputs(i + 1)
            if on_chunk is not None and pipelined:
                pending.append(helper.submit(on_chunk, (LOG, LOGS), start, count))
            elif on_chunk is not None:
                on_chunk((LOG, LOGS), start, count)
            for obs in observers:
                obs.on_progress(stop * progress_scale)
        for future in pending:
            future.result()
    finally:
        for executor in (noise_pool, helper, pool):
            if executor is not None:
                executor.shutdown(cancel_futures=True)
    wall = time.perf_counter() - wall0
    for obs in observers:
        obs.on_end()
    return {"accumulators": accumulators, "wall_s": wall, "log": (LOG, LOGS)}
