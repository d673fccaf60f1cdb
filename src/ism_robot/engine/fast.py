"""The compiled single-run engine: one scenario through the compiled driver.

:func:`run` keeps the full time series (what :func:`ism_robot.simulate.simulate` returns);
:func:`run_metrics` keeps none and returns the metrics of
:func:`ism_robot.metrics.summarize`, so its memory does not grow with the horizon. A strategy
that does not compile (a Python ``compute``) raises :class:`FastPathUnavailable` and the caller
falls back to the Python loop, saying so.
"""

from __future__ import annotations

import numpy as np

from ..control.factory import make
from ..errors import ComponentError, SimulationError
from . import plan
from ..kernels import layout as L
from ..kernels.dynamics import tool_tracker
from ..metrics import Metrics
from .drive import advance, series, summaries
from .plan import FastPathUnavailable  # noqa: F401  (re-exported: what callers catch)

CHUNK = 20_000


class _Single:
    """One scenario's reference as :meth:`~ism_robot.reference.ProfileBatch.sample_distinct`
    gives it, sampled chunk by chunk; with ``keep=(N, n)`` also kept over the whole horizon
    (``q``, ``dq``, ``ddq``), the rows of each chunk written as it is sampled."""

    def __init__(self, reference, dt: float, keep: tuple | None = None) -> None:
        self.reference, self.dt = reference, dt
        self.kept = None if keep is None else tuple(np.empty(keep) for _ in range(3))

    def sample_distinct(self, t: np.ndarray):
        sampled = np.stack(self.reference.sample(t))[:, :, None]  # (3, N, 1, n)
        if self.kept is not None:
            start = int(round(t[0] / self.dt))
            for whole, part in zip(self.kept, sampled):
                whole[start:start + t.size] = part[:, 0]
        return sampled, np.zeros(1, dtype=np.int64)


def run(setup, strategy, *, sensor, observers=(), chunk: int = CHUNK) -> dict:
    """Run a built strategy over the setup's horizon with the full log.

    The loop runs on one core; meanwhile a helper thread draws the next chunk's reference and
    noise and computes the last chunk's tool positions (:func:`~.drive.advance`).

    Parameters
    ----------
    setup, strategy
        As for :func:`ism_robot.simulate.simulate` (a built strategy object).
    sensor
        The run's :class:`~ism_robot.plant.Sensor` (its noise sequence).
    chunk
        Samples per driver call.

    Returns
    -------
    dict
        The series of :class:`~ism_robot.results.Result` the loop produces (``q``, ``dq``,
        ``ddq``, ``tau``, ``sigma``, ``Sigma``, ``h_hat``, ``h_true``, ``p_sw``, ``threshold``,
        ``mode_flag``; with both loops running ``h_hat_dec`` and ``h_hat_cen``), the reference
        ``q_ref``, ``dq_ref``, ``ddq_ref``, the tool point's path ``tool`` (N, 3; ``None`` if
        the chain has no compiled tool frame) and ``"wall_s"``.
    """
    N, n = setup.n_steps, setup.robot.nv
    batch = plan.batch([setup], [strategy])
    both = bool(batch.P[0, L.P_BOTH_LOOPS])
    references = _Single(setup.reference, setup.dt, keep=(N, n))
    try:
        track = tool_tracker(setup.robot)
    except NotImplementedError:
        track = None
    tool = np.empty((N, 3)) if track is not None else None

    def tool_rows(log, start, count):
        q = log[0][0, L.O_Q]
        track(q[start:start + count], tool[start:start + count])

    try:
        done = advance(batch, [setup], [sensor], references, chunk=chunk, full=True, fold_metrics=False, threads=1,
                       observers=observers, label=strategy.name, on_chunk=tool_rows if track is not None else None)
    except (ComponentError, SimulationError) as exc:
        k = getattr(exc, "partial_samples", 0)
        if k > 0:  # the samples before the failed one, as a run of that horizon returns them
            partial = {name: value[:k] for name, value in series(*exc.partial_log, 0, both).items()}
            partial.update(zip(("q_ref", "dq_ref", "ddq_ref"), (x[:k] for x in references.kept)))
            exc.partial_series = {**partial, "tool": None, "wall_s": float("nan")}
        raise
    out = series(*done["log"], 0, both)
    out.update(zip(("q_ref", "dq_ref", "ddq_ref"), references.kept))
    out["tool"] = tool
    out["wall_s"] = done["wall_s"]
    return out


def run_metrics(setup, strategy_name: str, *, observers=(), chunk: int = CHUNK) -> Metrics:
    """A metrics-only compiled run: the metrics of :func:`ism_robot.metrics.summarize` without
    keeping any time series (without the controller timing and the band itself).

    Raises
    ------
    FastPathUnavailable
        For a strategy the driver does not compile.
    """
    scenario = setup.scenario
    strategy = make(strategy_name, setup)
    sensor = setup.new_sensor(np.random.default_rng(np.random.SeedSequence(scenario.seed)))
    batch = plan.batch([setup], [strategy])
    done = advance(batch, [setup], [sensor], _Single(setup.reference, setup.dt), chunk=chunk, full=False,
                   fold_metrics=True, threads=1, observers=observers, label=strategy.name)
    return summaries([setup], done["accumulators"], done["wall_s"], batch.time_constants)[0]
