"""One run, the public entry point: scenario -> setup -> (plant, sensor, strategy) -> Result.

:func:`simulate` builds the strategy and the sensor, runs one of the engines (the compiled
:mod:`ism_robot.engine.fast`, or the step-by-step Python loop :mod:`ism_robot.engine.reference`)
and packs the series and the run's facts into a :class:`~ism_robot.results.Result`; it also
guards the memory the full logs take.

Progress and logging beyond the result go through observers, called once per chunk of samples,
so the hot loop carries nothing it does not need.
"""

from __future__ import annotations

import os
import warnings
from typing import Protocol, Sequence

import numpy as np

from . import config as config_mod
from .analysis.band import noise_allowance
from .analysis.laws import strategy_band
from .config import Scenario
from .control.factory import make
from .engine import reference as reference_engine
from .errors import InputError, SimulationError
from .results import Result, library_versions
from .setup import Setup, build


DEFAULT_MEMORY_LIMIT = 4 * 2**30  # bytes of full logs a command may hold (lifted by --max-memory)
_memory_limit_override: int | None = None


def set_memory_limit(limit_bytes: int | None) -> None:
    """Set the limit :func:`simulate` applies when it is given none (``None``: back to the default)."""
    global _memory_limit_override
    _memory_limit_override = limit_bytes


def memory_limit() -> int:
    """The memory the full logs may take: the set limit, else 4 GiB or half the available memory if less."""
    if _memory_limit_override is not None:
        return _memory_limit_override
    available = available_memory()
    return DEFAULT_MEMORY_LIMIT if available is None else min(DEFAULT_MEMORY_LIMIT, available // 2)


def available_memory() -> int | None:
    """The memory this machine can give a new allocation now, bytes: Linux's MemAvailable (free
    memory plus what the page cache would give back), else the free pages; ``None`` where the
    system reports neither."""
    try:
        with open("/proc/meminfo", encoding="ascii") as info:
            for line in info:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    try:
        free = os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (ValueError, OSError, AttributeError):  # not every system reports it
        return None
    return free if free > 0 else None


PEAK_PER_RESULT = 1.25
"""A full-log run's peak over :func:`result_bytes` (its arrays while the result is assembled;
1.16 measured for the 10-s paper run by ``python -m benchmarks``), with room."""


def result_bytes(setup: "Setup") -> int:
    """Memory of one full-log result of ``setup``: what :func:`simulate` allocates and returns.

    Per sample: 8 loop series of n (q, dq, ddq, tau, sigma, Sigma, h_hat, h_true), the reference
    (3 n), the errors (2 n), the tool point (2), t, p_sw, threshold, the controller time (float64
    each) and the mode flag (1 byte); with both ISM loops running, each loop's estimate (2 n).
    """
    n = setup.robot.nv
    both = 2 * n if setup.scenario.switching.estimators == "both" else 0
    return setup.n_steps * ((13 * n + 6 + both) * 8 + 1)


def run_facts(setup: "Setup", ctrl, *, engine: str, mode_flag: np.ndarray, band: np.ndarray | None = None) -> dict:
    """The facts of a run of ``ctrl`` on ``setup`` that are not time series (every result has
    them, :data:`~ism_robot.results.REQUIRED_FACTS`): the engine that ran, the switch instants
    (from ``mode_flag``), the robot, its joints, the model quantities the metrics and figures read
    (``band``: the run's sliding band, :func:`~ism_robot.analysis.laws.strategy_band`, if known)."""
    t = np.arange(len(mode_flag)) * setup.dt
    return {
        "engine": engine,
        "switch_times_s": [float(x) for x in t[1:][np.diff(mode_flag) != 0]],
        "joint_names": list(setup.robot.model.names[1:]),
        "robot": setup.robot.name,
        "urdf": str(setup.robot.urdf_path),
        "nominal_inertia": setup.nominal_inertia.tolist(),
        "gear_ratio": setup.robot.gear_ratio.tolist(),
        "torque_limit": setup.robot.torque_limit.tolist(),
        "sliding_band": (strategy_band(setup, ctrl) if band is None else band).tolist(),
        "sliding_band_noise": noise_allowance(setup).tolist(),
    }


def _partial_result(setup: "Setup", ctrl, out: dict, *, note: str, engine: str) -> Result | None:
    """The samples a failed run logged before the failure (``out``: its series, cut there), as the
    result of a run whose horizon ends there on ``engine``; ``None`` if not one sample was logged.
    A controller time the engine did not measure is -1; the facts say where and why it stopped."""
    k = out["q"].shape[0]
    if k < 1:
        return None
    scenario = config_mod.to_dict(setup.scenario)
    scenario["horizon_s"] = k * setup.dt  # the run's own horizon, so that the file is a valid result
    t = np.arange(k) * setup.dt
    series = {name: value for name, value in out.items() if name not in ("tool", "wall_s")}
    series.update(t=t, e=out["q_ref"] - out["q"], de=out["dq_ref"] - out["dq"],
                  tool_xz=setup.robot.tool_position(out["q"])[:, [0, 2]],
                  controller_ns=out.get("controller_ns", np.full(k, -1, dtype=np.int64)))
    facts = {**run_facts(setup, ctrl, engine=engine, mode_flag=out["mode_flag"]), "stopped_at_s": k * setup.dt,
             "stopped_because": note[:2000]}
    return Result(strategy=ctrl.name, series=series, scenario=scenario, seed=setup.scenario.seed,
                  versions=library_versions(), facts=facts)


def check_memory(setup: "Setup", runs: int = 1, limit_bytes: int | None = None) -> None:
    """Refuse, before anything runs, ``runs`` full logs that would take more than the limit."""
    limit = memory_limit() if limit_bytes is None else limit_bytes
    need = runs * result_bytes(setup)
    what = f"{runs} runs of" if runs > 1 else "the run of"
    logs = (f"the full logs of {what} {setup.n_steps} samples (horizon_s {setup.scenario.horizon_s:g} / "
            f"sample_time_s {setup.dt:g}) would take about {need / 2**30:.3g} GB")
    available = available_memory()
    if available is not None and need * PEAK_PER_RESULT > available:  # no limit gives what the machine has not
        raise InputError(
            f"{logs} ({need * PEAK_PER_RESULT / 2**30:.3g} GB at its peak), more than this machine has available "
            f"({available / 2**30:.3g} GB), whatever --max-memory says (the kernel would kill the run): shorten the "
            "horizon or lengthen the sample time (a sweep keeps summaries only)"
        )
    if need > limit:
        raise InputError(
            f"{logs}, over the limit of {limit / 2**30:.3g} GB: shorten the horizon, lengthen the sample time, or "
            "raise the limit with --max-memory GB (a sweep keeps summaries only)"
        )


def check_savable(setup: "Setup") -> None:
    """Refuse, before it runs, a full-log run whose result file could not be read back
    (:data:`ism_robot.results.MAX_LOAD_BYTES`): it would run, then fail at the save."""
    from .results import MAX_LOAD_BYTES

    need = result_bytes(setup)
    if need > MAX_LOAD_BYTES:
        raise InputError(
            f"the result of {setup.n_steps} samples (horizon_s {setup.scenario.horizon_s:g} / sample_time_s "
            f"{setup.dt:g}) would take about {need / 2**30:.3g} GiB; a result file holds at most "
            f"{MAX_LOAD_BYTES / 2**30:.3g} GiB: shorten the horizon or lengthen the sample time")


class Observer(Protocol):
    """Progress and logging hooks, called by :func:`simulate` once per chunk of samples."""

    def on_start(self, strategy: str, n_steps: int) -> None: ...

    def on_progress(self, steps_done: int) -> None: ...

    def on_end(self) -> None: ...


ENGINES = ("reference", "fast")


class EngineFallbackWarning(UserWarning):
    """The fast engine cannot run a strategy (a Python ``compute``, say): it ran on the reference
    engine. The message names the strategy and why; ``result.facts["engine_note"]`` says the same."""


def simulate(
    setup: Setup | Scenario,
    strategy: str,
    *,
    observers: Sequence[Observer] = (),
    chunk: int = 2000,
    engine: str = "fast",
    max_memory: int | None = None,
) -> Result:
    """Run one strategy on one scenario and return the full result.

    Parameters
    ----------
    setup
        A :class:`Setup`, or a :class:`~ism_robot.config.Scenario` to build one from.
    strategy
        Registry name (``"sw"``, ``"dec"``, ``"cen"``, ...).
    observers
        Progress/logging observers.
    chunk
        Samples between observer calls and finiteness checks.
    engine
        ``"fast"`` (default): the compiled driver (:mod:`ism_robot.engine.fast`); a strategy it
        does not compile (its own Python ``compute``) or a scenario it does not implement falls
        back to the Python loop, with a warning, and ``result.facts["engine"]`` says which ran.
        ``"reference"``: the Python loop, the strategy objects stepped one sample at a time
        with Pinocchio's ``aba`` as the plant (it also measures the controller's compute time
        per step from Python).
    max_memory
        Bytes the result may take (:func:`result_bytes`); ``None``: :func:`memory_limit`. A
        longer run is refused before it starts.

    Returns
    -------
    Result

    Raises
    ------
    SimulationError
        If the state stops being finite.
    InputError
        If the result would take more memory than the limit.
    """
    if engine not in ENGINES:
        raise InputError(f"unknown engine '{engine}'; available: {', '.join(ENGINES)}")
    if isinstance(setup, Scenario):
        setup = build(setup)
    scenario = setup.scenario
    check_memory(setup, 1, max_memory)
    ctrl = make(strategy, setup)
    band = strategy_band(setup, ctrl)  # its laws' own hooks, checked before the run on either engine
    rng = np.random.default_rng(np.random.SeedSequence(scenario.seed))
    sensor = setup.new_sensor(rng)
    N = setup.n_steps
    t = np.arange(N) * setup.dt
    note = None
    if engine == "fast":
        from .engine.fast import run
        from .engine.plan import FastPathUnavailable

        try:
            out = run(setup, ctrl, sensor=sensor, observers=observers, chunk=max(chunk, 20_000))
        except SimulationError as exc:  # diverged: what it logged before is kept (a component's failure keeps nothing)
            if getattr(exc, "partial_series", None) is not None:
                exc.partial = _partial_result(setup, ctrl, exc.partial_series, note=str(exc), engine=engine)
            raise
        except FastPathUnavailable as exc:
            note = f"fast engine unavailable ({exc}); ran the reference engine"
            warnings.warn(f"strategy '{ctrl.name}': {note}", EngineFallbackWarning, stacklevel=2)
            engine = "reference"
        else:
            out["controller_ns"] = np.full(N, -1, dtype=np.int64)  # not measured in compiled code
    if engine == "reference":
        references = setup.reference.sample(t)
        try:
            out = reference_engine.run(setup, ctrl, sensor, t, references, observers, chunk)
        except SimulationError as exc:  # diverged: the samples before it are kept, as on the compiled engine
            if getattr(exc, "partial_series", None) is not None:
                exc.partial = _partial_result(setup, ctrl, exc.partial_series, note=str(exc), engine=engine)
                if exc.partial is not None and note:
                    exc.partial.facts["engine_note"] = note
            raise
        out.update(zip(("q_ref", "dq_ref", "ddq_ref"), references), tool=None)
    wall = out.pop("wall_s")
    tool = out.pop("tool")
    if tool is None:
        tool = setup.robot.tool_position(out["q"])
    series = dict(out)
    series.update(t=t, e=out["q_ref"] - out["q"], de=out["dq_ref"] - out["dq"], tool_xz=tool[:, [0, 2]])
    facts = {"wall_s": wall, **run_facts(setup, ctrl, engine=engine, mode_flag=out["mode_flag"], band=band)}
    if note:
        facts["engine_note"] = note
    return Result(
        strategy=ctrl.name,
        series=series,
        scenario=config_mod.to_dict(scenario),
        seed=scenario.seed,
        versions=library_versions(),
        facts=facts,
    )
