"""A scenario made concrete: the robot, the reference, the controller model and the sizes.

:func:`build` turns a :class:`~ism_robot.config.Scenario` into a :class:`Setup`; strategies
(:mod:`ism_robot.control`), engines and tools read it. It sits below them: it imports none (its
sliding band comes from :mod:`ism_robot.analysis.band`, a model bound).
"""

from __future__ import annotations

import dataclasses
import functools
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

import numpy as np
import pinocchio as pin

from . import config
from .analysis.band import sliding_band
from .config import Scenario, sample_count
from .errors import InputError, counted
from .plant import Plant, Sensor, with_mass_scale
from .reference import SegmentedProfile, TrapezoidalProfile
from .robot import Robot, available_robots, load_robot, mean_inertia_diagonal


_BANDS: dict[str, np.ndarray] = {}  # sliding bands by scenario without its seed
_MAX_BANDS = 512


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
        """The discrete sliding band of a sampled discontinuous law per mode and joint, shape (2, n)
        (:func:`ism_robot.analysis.band.sliding_band`; a run's band is its laws' own over it,
        :func:`ism_robot.analysis.laws.strategy_band`).

        It does not depend on the seed, so setups that differ only by it (a seed sweep) share
        one evaluation (sup|h| along the reference costs about 0.1 s)."""
        values = config.to_dict(self.scenario)
        values.pop("seed", None)
        key = json.dumps(values, sort_keys=True, default=str)
        band = _BANDS.get(key)
        if band is None:
            band = _BANDS[key] = sliding_band(self)
            while len(_BANDS) > _MAX_BANDS:
                _BANDS.pop(next(iter(_BANDS)))
        band = band.copy()
        band.setflags(write=False)  # shared by every run of this setup: nothing may write into it
        return band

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


def _check_length(key: str, value: Sequence[float], n: int) -> None:
    if len(value) != n:
        error = InputError(f"scenario key '{key}' has {counted(len(value), 'entry', 'entries')}; "
                           f"the robot has {counted(n, 'joint')}")
        error.scenario_key = key  # the scenario's own value: the CLI names the file it came from
        raise error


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
    # The files as absolute paths: a result's scenario must name the same robot read elsewhere
    # (a replay from another folder); a named robot stays its name.
    scenario = dataclasses.replace(scenario, robot=config.RobotConfig(
        urdf=_absolute(rc.urdf) if rc.urdf not in available_robots() else rc.urdf, data=_absolute(rc.data)))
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
        n_steps=sample_count(scenario.horizon_s, dt),
    )


def _absolute(path: str) -> str:
    """``path`` made absolute (empty stays empty)."""
    return str(Path(path).resolve()) if path else path


MAX_PAYLOAD_RATIO = 1e3  # payload_kg at most this times the robot's total mass
