"""From strategy objects and setups to the compiled driver's arrays.

The strategy fills its part of a :class:`~ism_robot.kernels.program.Program`
(:meth:`~ism_robot.control.compiled.CompiledStrategy.compile_into`); this module adds the
plant's rows (true friction, substeps) and the metrics' (torque limits, sliding bands, late
windows), checks what the driver does not implement, and stacks B scenarios.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..analysis.laws import strategy_band
from ..checks import run_bounds
from ..control.compiled import runs_compiled
from ..kernels import layout as L
from ..kernels.dynamics import for_model
from ..kernels.program import NotCompiled, Program
from ..metrics import settle_samples

FastPathUnavailable = NotCompiled  # the name the engines' callers catch


@dataclass
class Batch:
    """B scenarios' parameters for :func:`ism_robot.kernels.driver.run_chunk_single` (batch first)."""

    P: np.ndarray
    PJ: np.ndarray
    IP: np.ndarray
    addresses: np.ndarray
    plant: tuple
    plant_before: tuple
    controller: tuple
    n: int
    components: dict = field(default_factory=dict)
    """The compiled components by code (:data:`~ism_robot.kernels.layout.COMPONENTS`), kept
    alive while their ``addresses`` are in use."""
    time_constants: np.ndarray | None = None
    """(B, 2): each scenario's filters' time constants, s (the metrics' settling windows)."""


def program(setup, strategy) -> Program:
    """The program of one built strategy on ``setup``, plant and metrics rows included.

    Raises
    ------
    NotCompiled
        For a strategy with a Python ``compute`` or a scenario the driver does not implement
        (a differentiated velocity).
    """
    why = runs_compiled(strategy)
    if why:
        raise NotCompiled(why)
    scenario = setup.scenario
    if scenario.sensor.velocity != "measured":
        raise NotCompiled("a differentiated velocity is not in the compiled driver")
    prog = strategy.program(setup.robot.nv)
    if not np.isnan(prog.P[L.P_VS]) and prog.P[L.P_VS] != scenario.plant.coulomb_velocity:
        raise NotCompiled("the compiled driver uses one Coulomb smoothing velocity for plant and controller")
    prog.P[L.P_VS] = scenario.plant.coulomb_velocity
    prog.P[L.P_SUBSTEPS] = scenario.plant.substeps
    prog.P[L.P_DT] = setup.dt
    prog.P[L.P_PAYLOAD_FROM] = scenario.mismatch.payload_from_s if scenario.mismatch.payload_kg > 0 else 0.0
    prog.PJ[L.J_FV] = setup.robot.viscous_friction
    prog.PJ[L.J_FS] = setup.robot.coulomb_friction
    return prog


def metrics_rows(setup, strategy, prog: Program) -> np.ndarray:
    """Fill the program's bounds rows for the streaming metrics (the band of the laws the
    strategy runs, as a single run's summary uses); return its integer row IP."""
    starts, bounds = run_bounds(setup, prog.PJ[L.J_LIMIT].copy(), strategy_band(setup, strategy))
    prog.PJ[L.J_LIMIT:L.J_BAND + 2] = bounds
    mu = prog.time_constants
    ip = np.zeros(L.NIP, dtype=np.int64)
    ip[L.I_STARTS:L.I_STARTS + 2] = starts
    ip[L.I_SETTLE:L.I_SETTLE + 2] = [settle_samples(mu[0], setup.dt), settle_samples(mu[1], setup.dt)]
    return ip


def batch(setups, strategies) -> Batch:
    """Stack the programs of ``strategies[b]`` on ``setups[b]`` (one robot, one strategy class).

    Raises
    ------
    NotCompiled
        As :func:`program`, or when the scenarios' compiled components differ (one law and one
        filter per mode, one rule per batch).
    """
    n = setups[0].robot.nv
    B = len(setups)
    P, PJ, IP = np.zeros((B, L.NP)), np.zeros((B, L.NPJ, n)), np.zeros((B, L.NIP), dtype=np.int64)
    components = None
    controller = None
    time_constants = np.zeros((B, 2))
    for b, (setup, strategy) in enumerate(zip(setups, strategies)):
        prog = program(setup, strategy)
        IP[b] = metrics_rows(setup, strategy, prog)
        P[b], PJ[b] = prog.P, prog.PJ
        time_constants[b] = prog.time_constants
        if components is None:
            components, controller, addresses = prog.components, prog.controller, prog.addresses()
        elif prog.components != components:
            raise NotCompiled("the scenarios of one batch must share each mode's reaching law and filter and the "
                              "switching rule")
    true_plant = setups[0].new_plant()
    plant = for_model(true_plant.model).arguments()
    # Before a payload picked up mid-run: the robot without it (Plant keeps that model).
    plant_before = for_model(true_plant.model_before).arguments() if true_plant.payload_from_s > 0 else plant
    return Batch(P, PJ, IP, addresses, plant, plant_before, controller, n, components, time_constants)
