"""The batched engine: B scenarios of one robot through the compiled driver.

The same driver and pieces as a single run (:mod:`.fast`), B scenarios at a time: each worker
advances its scenarios over a whole chunk of samples, so there is no barrier per sample, and the
plant's dynamics are the compiled chain's (no call out to Pinocchio inside the loop). A
metrics-only run (the default) folds each sample into its scenario's metrics and keeps one
sample of output, so its memory does not depend on the horizon; ``full=True`` also returns
every run's time series. The scenarios may differ in anything but the models (robot, payload,
mass scale), the sample time, the horizon, the substeps and the strategy: seeds, noise, gains,
filter constants, thresholds, dwell, friction mismatch, initial state and reference.
"""

from __future__ import annotations

import os

import numpy as np

from ..control.factory import make
from ..errors import InputError, shown
from ..kernels import layout as L
from ..reference import ProfileBatch
from . import plan
from .drive import advance, series, summaries
from .plan import FastPathUnavailable  # noqa: F401  (re-exported: what callers catch)


def _model_key(setup):
    s = setup.scenario
    return (str(setup.robot.urdf_path), str(setup.robot.data_path), s.mismatch.payload_kg, s.mismatch.payload_from_s,
            s.mismatch.mass_scale,
            s.sample_time_s, setup.n_steps, s.plant.substeps)


CHUNK_BYTES = 32 * 2**20


def chunk_for(batch: int, distinct_references: int, n: int) -> int:
    """Samples per chunk that keep its buffers near :data:`CHUNK_BYTES` (250 to 4096).

    Long chunks amortize the per-chunk work (noise draws, the one parallel region per chunk).
    """
    per_sample = batch * 2 * n * 8 + 3 * distinct_references * n * 8  # noise, reference
    return int(np.clip(CHUNK_BYTES // per_sample, 250, 4096))


BYTES_PER_SCENARIO = 64 * 2**10  # memory of a batch per scenario of 3 joints: 56 KB measured at B = 10,000


def check_batch_memory(scenarios: int, joints: int, *, what: str = "a batch of") -> None:
    """Refuse a batch the engine could not hold in memory, from its estimate (:data:`BYTES_PER_SCENARIO`
    a scenario, in proportion to the joints beyond 3), before any work.

    Raises
    ------
    InputError
        With the estimate and the limit (:func:`ism_robot.simulate.memory_limit`); ``what``
        leads the message.
    """
    from ..simulate import memory_limit

    each = BYTES_PER_SCENARIO * max(1.0, joints / 3)
    limit = memory_limit()
    if scenarios * each > limit:
        raise InputError(f"{what} {scenarios:,} runs would take about {scenarios * each / 2**30:.3g} GB in the batched "
                         f"engine (~{each / 2**10:.0f} KB a run), over the limit of {limit / 2**30:.3g} GB; at most "
                         f"{int(limit // each):,} runs at a time")


MAX_THREADS = 1024
"""Workers a caller may ask for: far above any machine's cores (numba runs at most the cores)."""


def check_threads(threads, option: str = "threads") -> int | None:
    """``threads`` (``None``: every core) as a count of workers from 1 to :data:`MAX_THREADS`.

    Raises
    ------
    InputError
        Naming ``option`` (``"--threads"``), for anything else.
    """
    if threads is not None and (isinstance(threads, bool) or not isinstance(threads, int)
                                or not 1 <= threads <= MAX_THREADS):
        raise InputError(f"{option} must be an integer from 1 to {MAX_THREADS}, got {shown(threads)}")
    return threads


def run_batch(setups, strategy: str, *, threads: int | None = None, chunk: int | None = None, full: bool = False,
              observers=()):
    """Run one strategy on B scenarios.

    Parameters
    ----------
    setups
        B setups of one robot and model mismatch, one sample time, horizon and substeps.
    strategy
        Registry name of a strategy the driver compiles (every built-in one and any plug-in
        composed of compiled pieces); otherwise
        :class:`~ism_robot.engine.plan.FastPathUnavailable` is raised.
    threads
        Workers (default: the machine's cores).
    chunk
        Samples of noise and reference drawn at a time. Default: as many as fit in about 32 MB,
        at most 4096 (:func:`chunk_for`).
    full
        Also return each scenario's full time series.

    Returns
    -------
    dict
        ``"metrics"``: one :class:`~ism_robot.metrics.Metrics` per scenario (as
        :func:`ism_robot.metrics.summarize`, without controller timing and the band itself);
        ``"wall_s"``; with ``full``, ``"series"``: one dict of arrays per scenario (the keys
        of the reference engine's output).
    """
    setups = list(setups)
    if not setups:
        raise InputError("run_batch needs at least one scenario")
    if len({_model_key(s) for s in setups}) != 1:
        raise InputError("a batch must share robot, payload, mass scale, sample time, horizon and substeps")
    check_batch_memory(len(setups), setups[0].robot.nv)
    batch = plan.batch(setups, [make(strategy, s) for s in setups])
    first = setups[0]
    B, n = len(setups), first.robot.nv
    threads = threads or os.cpu_count() or 1
    references = ProfileBatch(s.reference for s in setups)
    sensors = [s.new_sensor(np.random.default_rng(np.random.SeedSequence(s.scenario.seed))) for s in setups]
    size = chunk or chunk_for(B, references.distinct, n)
    done = advance(batch, setups, sensors, references, chunk=size, full=full, fold_metrics=True, threads=threads,
                   observers=observers, label=strategy, progress_scale=B)
    wall = done["wall_s"]
    out = {"metrics": summaries(setups, done["accumulators"], wall / B, batch.time_constants), "wall_s": wall}
    if full:
        out["series"] = [series(*done["log"], b, bool(batch.P[b, L.P_BOTH_LOOPS])) for b in range(B)]
    return out
