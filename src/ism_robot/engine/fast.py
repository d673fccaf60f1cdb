"""The compiled single-run engine: one scenario through the compiled driver.

:func:`run` keeps the full time series (what :func:`ism_robot.simulate.simulate` returns);
:func:`run_metrics` keeps none and returns the metrics of
:func:`ism_robot.metrics.summarize`, so its memory does not grow with the horizon. A strategy
that does not compile (a Python ``compute``) raises :class:`FastPathUnavailable` and the caller
falls back to the Python loop, saying so.
"""

from __future__ import annotations

import numpy as np

from ..control import make
from . import plan
from .drive import SeriesLog, advance, summaries
from .plan import FastPathUnavailable  # noqa: F401  (re-exported: what callers catch)

CHUNK = 20_000


class _Single:
    """One scenario's references as :meth:`~ism_robot.reference.ProfileBatch.sample_distinct` gives them."""

    def __init__(self, reference, dt: float, sampled=None) -> None:
        self.reference, self.dt, self.sampled = reference, dt, sampled

    def sample_distinct(self, t: np.ndarray):
        if self.sampled is None:
            q, dq, ddq = self.reference.sample(t)
        else:
            start = int(round(t[0] / self.dt))
            q, dq, ddq = (r[start:start + t.size] for r in self.sampled)
        return (q[:, None], dq[:, None], ddq[:, None]), np.zeros(1, dtype=np.int64)


def run(setup, strategy, *, sensor, observers=(), chunk: int = CHUNK, references=None) -> dict:
    """Run a built strategy over the setup's horizon with the full log.

    Parameters
    ----------
    setup, strategy
        As for :func:`ism_robot.simulate.simulate` (a built strategy object).
    sensor
        The run's :class:`~ism_robot.plant.Sensor` (its noise sequence).
    chunk
        Samples per driver call.
    references
        ``(q_ref, dq_ref, ddq_ref)`` over the whole horizon, if the caller has them already.

    Returns
    -------
    dict
        The series of :class:`~ism_robot.results.Result` the loop produces (``q``, ``dq``,
        ``ddq``, ``tau``, ``sigma``, ``Sigma``, ``h_hat``, ``h_true``, ``p_sw``, ``threshold``,
        ``mode_flag``) and ``"wall_s"``.
    """
    batch = plan.batch([setup], [strategy])
    log = SeriesLog(1, setup.n_steps, setup.robot.nv)
    done = advance(batch, [setup], [sensor], _Single(setup.reference, setup.dt, references), chunk=chunk, full=True,
                   fold_metrics=False, threads=1, observers=observers, label=strategy.name, on_chunk=log)
    out = log.finish()[0]
    out["wall_s"] = done["wall_s"]
    return out


def run_metrics(setup, strategy_name: str, *, observers=(), chunk: int = CHUNK) -> dict:
    """A metrics-only compiled run: the metrics of :func:`ism_robot.metrics.summarize` without
    keeping any time series.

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
    return summaries([setup], done["accumulators"], done["wall_s"])[0]
