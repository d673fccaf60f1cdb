"""The fast single-run engine: the loop of :func:`ism_robot.simulate.simulate` in numba.

:func:`plan` reads the parameters off the strategy objects the registry builds (so the gains are
exactly those of the reference engine) and the models off the setup; :func:`run` streams the
noise in and the outputs out chunk by chunk. Strategies it does not know (anything but the exact
classes ``DecentralizedISM``, ``CentralizedISM``, ``SwitchedISM``, optionally wrapped in
``TorqueSaturation``) raise :class:`FastPathUnavailable`, and the caller falls back to the
reference engine, saying so.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from ..control import CentralizedISM, DecentralizedISM, SwitchedISM, TorqueSaturation
from ..control.switched import RmsIndex, RmsMinusGravityIndex
from .chain import compile_model
from .kernel import KIND_CEN, KIND_DEC, KIND_SW, run_chunk

OUTPUTS = ("q", "dq", "ddq", "tau", "sigma", "Sigma", "h_hat", "h_true")


class FastPathUnavailable(NotImplementedError):
    """The strategy or the robot is outside what the fast kernel implements."""


@dataclass
class Plan:
    """Everything the kernel needs, as arrays, in its argument order."""

    kind: int
    params: tuple
    plant_chain: tuple
    ctrl_chain: tuple
    n: int


def plan(setup, strategy) -> Plan:
    """Translate a strategy built by the registry (and the setup's models) for the kernel."""
    n = setup.robot.nv
    if setup.scenario.sensor.velocity != "measured":
        raise FastPathUnavailable("a differentiated velocity is not in the fast kernels")
    if setup.scenario.mismatch.payload_kg > 0 and setup.scenario.mismatch.payload_from_s > 0:
        raise FastPathUnavailable("a payload picked up mid-run is not in the fast kernels")
    limit = np.full(n, np.inf)
    if isinstance(strategy, TorqueSaturation):
        limit = np.asarray(strategy.limit, dtype=float)
        strategy = strategy.inner
    kind = {DecentralizedISM: KIND_DEC, CentralizedISM: KIND_CEN, SwitchedISM: KIND_SW}.get(type(strategy))
    if kind is None:
        raise FastPathUnavailable(f"no fast kernel for {type(strategy).__name__}")
    # The kernel takes both loops' parameters; a single-mode strategy leaves the other unused.
    if kind == KIND_SW:
        dec, cen = strategy.dec, strategy.cen
    elif kind == KIND_DEC:
        dec, cen = strategy, CentralizedISM.from_setup(setup)
    else:
        dec, cen = DecentralizedISM.from_setup(setup), strategy
    loops = (dec.ism, cen.ism)
    from ..control.ism import SignLaw

    for loop in loops:
        if type(loop.law) is not SignLaw:
            raise FastPathUnavailable(f"the fast kernels implement the sign law, not {type(loop.law).__name__}")
        if np.ndim(loop.nominal.kp) or np.ndim(loop.nominal.kd):
            raise FastPathUnavailable("per-joint PD gains are not in the fast kernel")
    kp = np.array([float(loop.nominal.kp) for loop in loops])
    kd = np.array([float(loop.nominal.kd) for loop in loops])
    K = np.vstack([loop.law.K for loop in loops]).astype(float)
    mm = np.array([float(loop.manifold.m) for loop in loops])
    alpha = np.array([loop.estimator.gain for loop in loops])
    sw = np.zeros(7)
    g2h = np.zeros(n)
    if kind == KIND_SW:
        block = strategy.block
        index1 = block.mode1_index
        if type(block.mode2_index) is not RmsIndex or type(index1) not in (RmsIndex, RmsMinusGravityIndex):
            raise FastPathUnavailable("custom switching indices are not in the fast kernel")
        sw[:] = (block.t_max, block.a_min, block.dwell, block.smoothing, block.every, strategy.initial_mode,
                 1.0 if isinstance(index1, RmsMinusGravityIndex) else 0.0)
        g2h = dec.gear_ratio / dec.nominal_inertia
    try:
        plant_chain = compile_model(setup.new_plant().model).arrays()
        ctrl_chain = compile_model(cen.model).arrays()
    except NotImplementedError as exc:
        raise FastPathUnavailable(str(exc)) from exc
    plant_cfg = setup.scenario.plant
    params = (
        kp, kd, K, mm, alpha, dec.gear_ratio.astype(float), dec.torque_per_v.astype(float),
        cen.viscous_friction.astype(float), cen.coulomb_friction.astype(float), float(cen.coulomb_velocity),
        sw, g2h.astype(float), limit,
        setup.robot.viscous_friction.astype(float), setup.robot.coulomb_friction.astype(float),
        int(plant_cfg.substeps),
    )
    if cen.coulomb_velocity != plant_cfg.coulomb_velocity:
        raise FastPathUnavailable("the fast kernel uses one Coulomb smoothing velocity for plant and controller")
    return Plan(kind, params, plant_chain, ctrl_chain, n)


def run(setup, strategy, *, sensor, observers=(), chunk: int = 20_000, on_chunk=None, references=None):
    """Run the kernel over the setup's horizon.

    Parameters
    ----------
    setup, strategy
        As for :func:`ism_robot.simulate.simulate` (a built strategy object).
    sensor
        The run's :class:`~ism_robot.plant.Sensor` (its noise sequence).
    chunk
        Samples per kernel call.
    on_chunk
        ``on_chunk(start, arrays, q_ref)`` receives each chunk's outputs (a dict of arrays, valid
        until the next call) and the reference positions it tracked. Without it the outputs are
        kept whole and returned.
    references
        ``(q_ref, dq_ref, ddq_ref)`` over the whole horizon, if the caller has them already;
        otherwise they are sampled chunk by chunk.

    Returns
    -------
    dict or None
        Full outputs (without ``on_chunk``), plus ``"wall_s"``.
    """
    p = plan(setup, strategy)
    n, N, dt = p.n, setup.n_steps, setup.dt
    scenario = setup.scenario
    x = np.vstack([np.array(scenario.initial.q, dtype=float), np.array(scenario.initial.dq, dtype=float)])
    phi, ufilt, swstate = np.zeros((2, n)), np.zeros((2, n)), np.zeros(6)
    keep = on_chunk is None
    size = N if keep else min(chunk, N)
    out = {name: np.empty((size, n)) for name in OUTPUTS}
    out["p_sw"], out["threshold"] = np.empty(size), np.empty(size)
    out["mode_flag"] = np.empty(size, dtype=np.int8)
    for obs in observers:
        obs.on_start(strategy.name, N)
    wall0 = time.perf_counter()
    for start in range(0, N, chunk):
        stop = min(start + chunk, N)
        if references is None:
            q_ref, dq_ref, ddq_ref = setup.reference.sample(np.arange(start, stop) * dt)
        else:
            q_ref, dq_ref, ddq_ref = (r[start:stop] for r in references)
        noise = sensor.noise(stop - start)
        views = {k: (v[start:stop] if keep else v[: stop - start]) for k, v in out.items()}
        run_chunk(p.kind, start, dt, noise, q_ref, dq_ref, ddq_ref, *p.params, *p.plant_chain, *p.ctrl_chain,
                  x, phi, ufilt, swstate,
                  views["q"], views["dq"], views["ddq"], views["tau"], views["sigma"], views["Sigma"],
                  views["h_hat"], views["h_true"], views["p_sw"], views["threshold"], views["mode_flag"])
        if not (np.all(np.isfinite(x))):
            from ..simulate import SimulationError

            raise SimulationError(f"strategy '{strategy.name}': the state is not finite at t = {(stop - 1) * dt:.6g} s")
        if on_chunk is not None:
            on_chunk(start, views, q_ref)
        for obs in observers:
            obs.on_progress(stop)
    wall = time.perf_counter() - wall0
    for obs in observers:
        obs.on_end()
    if keep:
        out["wall_s"] = wall
        return out
    return {"wall_s": wall}


def run_metrics(setup, strategy_name: str, *, observers=(), chunk: int = 20_000) -> dict:
    """A metrics-only fast run: the metrics of :func:`ism_robot.metrics.summarize` without
    keeping any time series, so its memory does not grow with the horizon.

    Raises
    ------
    FastPathUnavailable
        For a strategy the kernel does not implement.
    """
    from ..checks import run_bounds
    from ..metrics import settle_samples
    from . import accumulate

    scenario = setup.scenario
    strategy = setup.new_strategy(strategy_name)
    sensor = setup.new_sensor(np.random.default_rng(np.random.SeedSequence(scenario.seed)))
    n, dt = setup.robot.nv, setup.dt
    mu = (scenario.mode1.mu_s, scenario.mode2.mu_s)
    p = plan(setup, strategy)
    alpha = p.params[4][None, :]
    settle = np.array([[settle_samples(mu[0], dt), settle_samples(mu[1], dt)]], dtype=np.int64)
    starts, bounds = run_bounds(setup, setup.robot.torque_limit.astype(float))
    starts, bounds = starts[None], bounds[None]
    sums, counts, switches = accumulate.new_state(1, n)

    def fold(start, views, q_ref):
        accumulate.update(start, dt, starts, alpha, settle, bounds, (q_ref - views["q"])[:, None],
                          views["tau"][:, None], views["h_true"][:, None], views["h_hat"][:, None],
                          views["Sigma"][:, None], views["mode_flag"][:, None], sums, counts, switches)

    out = run(setup, strategy, sensor=sensor, observers=observers, chunk=chunk, on_chunk=fold)
    metrics = accumulate.summary(sums[0], counts[0], switches[0], dt=dt, mu=mu)
    metrics["controller_us_per_step"] = {"mode1": None, "mode2": None}
    metrics["wall_s"] = out["wall_s"]
    return metrics
