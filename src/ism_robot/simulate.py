"""The fixed-step sampled-data loop: scenario -> setup -> (plant, sensor, strategy) -> Result.

At each sample t_k = k T: the sensor measures the plant, the strategy computes the torque, the
plant integrates over [t_k, t_k + T) with that torque held (ZOH). The true perturbation of the
active mode follows from the plant's acceleration: scale * (ddq_ref - ddq) - v, the definition
of h in de2/dt = v + h, which only a simulator can know; it measures the estimator.

Progress and logging beyond the result go through observers, called once per chunk of samples,
so the hot loop carries nothing it does not need.
"""

from __future__ import annotations

import os
import time
import warnings
from typing import Protocol, Sequence

import numpy as np

from . import config as config_mod
from .analysis.laws import strategy_band
from .config import Scenario
from .control import MODE_DEC, Strategy, make
from .control.base import takes_ddq_ref
from .errors import InputError
from .kernels import pieces
from .plant import PlantState, Sensor
from .results import Result, library_versions
from .setup import MAX_PAYLOAD_RATIO, Setup, SimulationError, build  # noqa: F401  (re-exported)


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
    try:
        available = os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (ValueError, OSError, AttributeError):  # not every system reports it
        return DEFAULT_MEMORY_LIMIT
    return min(DEFAULT_MEMORY_LIMIT, available // 2) if available > 0 else DEFAULT_MEMORY_LIMIT


def result_bytes(setup: "Setup") -> int:
    """Memory of one full-log result of ``setup``: what :func:`simulate` allocates and returns.

    Per sample: 8 loop series of n (q, dq, ddq, tau, sigma, Sigma, h_hat, h_true), the reference
    (3 n), the errors (2 n), the tool point (2), t, p_sw, threshold, the controller time (float64
    each) and the mode flag (1 byte).
    """
    n = setup.robot.nv
    return setup.n_steps * ((13 * n + 6) * 8 + 1)


def check_memory(setup: "Setup", runs: int = 1, limit_bytes: int | None = None) -> None:
    """Refuse, before anything runs, ``runs`` full logs that would take more than the limit."""
    limit = memory_limit() if limit_bytes is None else limit_bytes
    need = runs * result_bytes(setup)
    if need > limit:
        what = f"{runs} runs of" if runs > 1 else "the run of"
        raise InputError(
            f"the full logs of {what} {setup.n_steps} samples (horizon_s {setup.scenario.horizon_s:g} / "
            f"sample_time_s {setup.dt:g}) would take about {need / 2**30:.3g} GB, over the limit of "
            f"{limit / 2**30:.3g} GB: shorten the horizon, lengthen the sample time, or raise the limit with "
            "--max-memory GB (a sweep keeps summaries only)"
        )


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
    rng = np.random.default_rng(np.random.SeedSequence(scenario.seed))
    sensor = setup.new_sensor(rng)
    N = setup.n_steps
    t = np.arange(N) * setup.dt
    note = None
    if engine == "fast":
        from .engine.fast import FastPathUnavailable, run

        try:
            out = run(setup, ctrl, sensor=sensor, observers=observers, chunk=max(chunk, 20_000))
        except FastPathUnavailable as exc:
            note = f"fast engine unavailable ({exc}); ran the reference engine"
            warnings.warn(f"strategy '{ctrl.name}': {note}", EngineFallbackWarning, stacklevel=2)
            engine = "reference"
        else:
            out["controller_ns"] = np.full(N, -1, dtype=np.int64)  # not measured in compiled code
    if engine == "reference":
        references = setup.reference.sample(t)
        out = _reference_loop(setup, ctrl, sensor, t, references, observers, chunk)
        out.update(zip(("q_ref", "dq_ref", "ddq_ref"), references), tool=None)
    switch_times = t[1:][np.diff(out["mode_flag"]) != 0].tolist()
    wall = out.pop("wall_s")
    tool = out.pop("tool")
    if tool is None:
        tool = setup.robot.tool_position(out["q"])
    series = dict(out)
    series.update(t=t, e=out["q_ref"] - out["q"], de=out["dq_ref"] - out["dq"], tool_xz=tool[:, [0, 2]])
    facts = {
        "wall_s": wall,
        "engine": engine,
        "switch_times_s": [float(x) for x in switch_times],
        "joint_names": list(setup.robot.model.names[1:]),
        "robot": setup.robot.name,
        "urdf": str(setup.robot.urdf_path),
        "nominal_inertia": setup.nominal_inertia.tolist(),
        "gear_ratio": setup.robot.gear_ratio.tolist(),
        "torque_limit": setup.robot.torque_limit.tolist(),
        "sliding_band": strategy_band(setup, ctrl).tolist(),
    }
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


def _reference_loop(setup: Setup, ctrl: Strategy, sensor: Sensor, t: np.ndarray, references, observers, chunk: int):
    """The plain loop: strategy objects and Pinocchio, one sample at a time."""
    scenario = setup.scenario
    plant = setup.new_plant()
    n, N = setup.robot.nv, setup.n_steps
    q_ref, dq_ref, ddq_ref = references
    out = {name: np.empty((N, n)) for name in ("q", "dq", "ddq", "tau", "sigma", "Sigma", "h_hat", "h_true")}
    p_sw, threshold = np.empty(N), np.empty(N)
    mode_flag = np.empty(N, dtype=np.int8)
    controller_ns = np.empty(N, dtype=np.int64)

    state = PlantState(q=np.array(scenario.initial.q, dtype=float), dq=np.array(scenario.initial.dq, dtype=float))
    cstate = ctrl.new_state()
    info = cstate.info
    with_ddq_ref = takes_ddq_ref(ctrl)  # a strategy written before ddq_ref is called without it
    for obs in observers:
        obs.on_start(ctrl.name, N)
    wall0 = time.perf_counter()
    clock = time.perf_counter_ns
    for k in range(N):
        q_meas, dq_meas = sensor.measure(state)
        if k == 0:
            ctrl.start(cstate, t[0], q_meas, dq_meas, q_ref[0], dq_ref[0])
        c0 = clock()
        if with_ddq_ref:
            tau = ctrl.compute(cstate, t[k], q_meas, dq_meas, q_ref[k], dq_ref[k], ddq_ref=ddq_ref[k])
        else:
            tau = ctrl.compute(cstate, t[k], q_meas, dq_meas, q_ref[k], dq_ref[k])
        controller_ns[k] = clock() - c0
        out["q"][k], out["dq"][k], out["tau"][k] = state.q, state.dq, tau
        ddq = plant.step(state, tau, t[k])
        out["ddq"][k] = ddq
        pieces.true_perturbation(np.ascontiguousarray(info.scale, dtype=float), ddq_ref[k], ddq,
                                 np.ascontiguousarray(info.v, dtype=float), out["h_true"][k])
        out["sigma"][k], out["Sigma"][k], out["h_hat"][k] = info.sigma, info.Sigma, info.h_hat
        p_sw[k], threshold[k] = info.p_sw, info.threshold
        mode_flag[k] = 1 if info.mode == MODE_DEC else -1
        if (k + 1) % chunk == 0 or k + 1 == N:
            if not (np.all(np.isfinite(state.q)) and np.all(np.isfinite(state.dq))):
                raise SimulationError(f"strategy '{ctrl.name}': the state is not finite at t = {t[k]:.6g} s")
            for obs in observers:
                obs.on_progress(k + 1)
    wall = time.perf_counter() - wall0
    for obs in observers:
        obs.on_end()
    out.update(p_sw=p_sw, threshold=threshold, mode_flag=mode_flag, controller_ns=controller_ns, wall_s=wall)
    return out
