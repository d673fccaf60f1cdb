"""The fixed-step sampled-data loop: scenario -> setup -> (plant, sensor, strategy) -> Result.

At each sample t_k = k T: the sensor measures the plant, the strategy computes the torque, the
plant integrates over [t_k, t_k + T) with that torque held (ZOH). The true perturbation of the
active mode follows from the plant's acceleration: scale * (ddq_ref - ddq) - v, the definition
of h in de2/dt = v + h, which only a simulator can know; it measures the estimator.

Progress and logging beyond the result go through observers, called once per chunk of samples,
so the hot loop carries nothing it does not need.
"""

from __future__ import annotations

import dataclasses
import functools
import os
import time
import warnings
from dataclasses import dataclass
from typing import Protocol, Sequence

import numpy as np
import pinocchio as pin

from . import config as config_mod
from .config import Scenario
from .control import MODE_DEC, Strategy, TorqueSaturation, make
from .checks import strategy_band
from .errors import InputError
from .plant import Plant, PlantState, Sensor, with_mass_scale
from .reference import SegmentedProfile, TrapezoidalProfile
from .results import Result, library_versions
from .robot import Robot, load_robot, mean_inertia_diagonal


class SimulationError(RuntimeError):
    """The simulation left the finite numbers (gains or step too large for the plant)."""


@dataclass(frozen=True, eq=False)
class Setup:
    """A scenario made concrete: robot, reference, controller model and sizes.

    Attributes
    ----------
    scenario
        The scenario it was built from.
    robot
        The robot as the plant simulates it, before the payload: the loaded robot, with its
        Coulomb friction zeroed unless the scenario's ``plant.coulomb_friction`` is on.
    reference
        The reference trajectory.
    controller_model
        The controllers' model (``pinocchio.Model``) with the scenario's mismatch.
    controller_viscous_friction, controller_coulomb_friction
        The controllers' friction model, shape (n,).
    nominal_inertia
        B-bar of the decentralized loop, shape (n,): the constant part of diag B of the
        controller model (what the controller knows, mismatch included).
    dt
        Sample time T, s.
    n_steps
        Number of samples N = round(horizon / T).
    """

    scenario: Scenario
    robot: Robot
    reference: TrapezoidalProfile
    controller_model: pin.Model
    controller_viscous_friction: np.ndarray
    controller_coulomb_friction: np.ndarray
    nominal_inertia: np.ndarray
    dt: float
    n_steps: int

    @functools.cached_property
    def sliding_band(self) -> np.ndarray:
        """The discrete sliding band per mode and joint, shape (2, n) (:func:`ism_robot.checks.sliding_band`)."""
        from .checks import sliding_band

        return sliding_band(self)

    def new_plant(self) -> Plant:
        """A fresh plant (the true robot, with the scenario's payload)."""
        s = self.scenario
        return Plant(
            self.robot,
            dt=self.dt,
            payload_kg=s.mismatch.payload_kg,
            coulomb_velocity=s.plant.coulomb_velocity,
            substeps=s.plant.substeps,
            payload_from_s=s.mismatch.payload_from_s,
        )

    def new_sensor(self, rng: np.random.Generator):
        """A sensor drawing its noise from ``rng`` (velocity differentiated if the scenario says so)."""
        sensor = Sensor(q_std=self.scenario.noise.q_std, dq_std=self.scenario.noise.dq_std, rng=rng, n=self.robot.nv)
        if self.scenario.sensor.velocity == "levant":
            from .plant import DifferentiatingSensor, LevantDifferentiator

            diff = LevantDifferentiator(lipschitz=self.scenario.sensor.levant_lipschitz, dt=self.dt, n=self.robot.nv)
            return DifferentiatingSensor(sensor, diff)
        return sensor

    def new_strategy(self, name: str) -> Strategy:
        """The registered strategy ``name``, wrapped in torque saturation if the scenario asks."""
        strategy = make(name, self)
        if self.scenario.saturation.enabled:
            strategy = TorqueSaturation(strategy, self.robot.torque_limit)
        return strategy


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


def _check_length(key: str, value: Sequence[float], n: int) -> None:
    if len(value) != n:
        raise InputError(f"scenario key '{key}' has {len(value)} entries; the robot has {n} joints")


def build(scenario: Scenario) -> Setup:
    """Make a scenario concrete (loads the robot, checks every per-joint size).

    Raises
    ------
    InputError
        On a missing or bad robot file or an array of the wrong size.
    """
    rc = scenario.robot
    if rc.urdf:
        robot = load_robot(rc.urdf, data=rc.data or None)
    elif rc.data:
        robot = load_robot(rc.data)
    else:
        robot = load_robot()
    n = robot.nv
    ref_cfg = scenario.reference
    for key in ("q_start", "q_end", "t_end", "cruise_speed"):
        _check_length(f"reference.{key}", getattr(ref_cfg, key), n)
    _check_length("initial.q", scenario.initial.q, n)
    _check_length("initial.dq", scenario.initial.dq, n)
    _check_length("mode1.K", scenario.mode1.K, n)
    _check_length("mode2.K", scenario.mode2.K, n)
    if ref_cfg.waypoints:
        for i, point in enumerate(ref_cfg.waypoints):
            _check_length(f"reference.waypoints[{i}]", point, n)
        reference = SegmentedProfile(ref_cfg.q_start, ref_cfg.waypoints, ref_cfg.durations, pause=ref_cfg.pause_s,
                                     repeat=ref_cfg.repeat, t_start=ref_cfg.t_start)
    else:
        reference = TrapezoidalProfile(
            q_start=ref_cfg.q_start,
            q_end=ref_cfg.q_end,
            t_end=ref_cfg.t_end,
            cruise_speed=ref_cfg.cruise_speed,
            t_start=ref_cfg.t_start,
        )
    total_mass = float(sum(inertia.mass for inertia in robot.model.inertias))
    payload_cap = MAX_PAYLOAD_RATIO * total_mass
    if scenario.mismatch.payload_kg > payload_cap:
        raise InputError(
            f"scenario key 'mismatch.payload_kg' = {scenario.mismatch.payload_kg:g} kg is more than "
            f"{MAX_PAYLOAD_RATIO:g} x the robot's total mass ({total_mass:.4g} kg), {payload_cap:.4g} kg: "
            "the plant's mass matrix would be dominated by the point mass and its dynamics lose precision"
        )
    if not scenario.plant.coulomb_friction:
        # The paper's model (eq. 2-3): viscous friction only; Fs stays in the robot data.
        robot = dataclasses.replace(robot, coulomb_friction=np.zeros(n))
    mismatch = scenario.mismatch
    dt = scenario.sample_time_s
    controller_model = with_mass_scale(robot.model, mismatch.mass_scale)
    return Setup(
        scenario=scenario,
        robot=robot,
        reference=reference,
        controller_model=controller_model,
        controller_viscous_friction=mismatch.friction_scale * robot.viscous_friction,
        controller_coulomb_friction=mismatch.friction_scale * robot.coulomb_friction,
        nominal_inertia=mean_inertia_diagonal(controller_model),
        dt=dt,
        n_steps=int(round(scenario.horizon_s / dt)),
    )


MAX_PAYLOAD_RATIO = 1e3  # payload_kg at most this times the robot's total mass


class Observer(Protocol):
    """Progress and logging hooks, called by :func:`simulate` once per chunk of samples."""

    def on_start(self, strategy: str, n_steps: int) -> None: ...

    def on_progress(self, steps_done: int) -> None: ...

    def on_end(self) -> None: ...


ENGINES = ("reference", "fast")


def simulate(
    setup: Setup | Scenario,
    strategy: str,
    *,
    observers: Sequence[Observer] = (),
    chunk: int = 2000,
    engine: str = "reference",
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
        ``"reference"``: the strategy objects and Pinocchio, step by step in Python (it also
        measures the controller's compute time per step). ``"fast"``: the same loop compiled
        with numba (:mod:`ism_robot.engine.fast`), tens of times faster; a strategy it does not
        implement falls back to the reference engine, and ``result.facts["engine"]`` says which
        ran.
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
    ctrl = setup.new_strategy(strategy)
    rng = np.random.default_rng(np.random.SeedSequence(scenario.seed))
    sensor = setup.new_sensor(rng)
    N = setup.n_steps
    t = np.arange(N) * setup.dt
    references = setup.reference.sample(t)
    note = None
    if engine == "fast":
        from .engine.fast import FastPathUnavailable, run

        try:
            out = run(setup, ctrl, sensor=sensor, observers=observers, chunk=max(chunk, 20_000),
                      references=references)
        except FastPathUnavailable as exc:
            note = f"fast engine unavailable ({exc}); ran the reference engine"
            warnings.warn(f"strategy '{ctrl.name}': {note}", stacklevel=2)
            engine = "reference"
        else:
            out["controller_ns"] = np.full(N, -1, dtype=np.int64)  # not measured in compiled code
            switch_times = t[1:][np.diff(out["mode_flag"]) != 0].tolist()
    if engine == "reference":
        out, switch_times = _reference_loop(setup, ctrl, sensor, t, references, observers, chunk)
    wall = out.pop("wall_s")
    q_ref, dq_ref, ddq_ref = references
    series = dict(out)
    series.update(
        t=t,
        q_ref=q_ref,
        dq_ref=dq_ref,
        ddq_ref=ddq_ref,
        e=q_ref - out["q"],
        de=dq_ref - out["dq"],
        tool_xz=_tool_positions(setup.robot, out["q"], engine)[:, [0, 2]],
    )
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


def _tool_positions(robot: Robot, q: np.ndarray, engine: str) -> np.ndarray:
    if engine == "fast":
        from .engine.chain import tool_positions

        try:
            return tool_positions(robot, q)
        except NotImplementedError:
            pass
    return robot.tool_position(q)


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
    for obs in observers:
        obs.on_start(ctrl.name, N)
    wall0 = time.perf_counter()
    clock = time.perf_counter_ns
    for k in range(N):
        q_meas, dq_meas = sensor.measure(state)
        if k == 0:
            ctrl.start(cstate, t[0], q_meas, dq_meas, q_ref[0], dq_ref[0])
        c0 = clock()
        tau = ctrl.compute(cstate, t[k], q_meas, dq_meas, q_ref[k], dq_ref[k])
        controller_ns[k] = clock() - c0
        out["q"][k], out["dq"][k], out["tau"][k] = state.q, state.dq, tau
        ddq = plant.step(state, tau, t[k])
        out["ddq"][k] = ddq
        out["h_true"][k] = info.scale * (ddq_ref[k] - ddq) - info.v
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
    switch_times = getattr(cstate, "switch_times", None) or []
    return out, switch_times
