"""Typed scenario configuration, mirrored one to one in TOML.

A :class:`Scenario` is a tree of frozen dataclasses. :func:`from_dict` builds one from a parsed
TOML table and rejects unknown keys and wrong types, naming the key; :func:`to_dict` is its
inverse. :meth:`Scenario.replace` and :meth:`Scenario.with_changes` change keys of a scenario
(top-level, section tables, dotted keys) through :func:`from_dict`, held to the same checks as a
file. Sizes that depend on the robot (one entry per joint) are checked when the scenario is
built into a simulation (:func:`ism_robot.setup.build`).
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import sys
import typing
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path

from ._io import read_toml
from .errors import InputError, shown

Vector = tuple[float, ...]


@dataclass(frozen=True)
class RobotConfig:
    """Which robot. Empty strings mean the bundled SMART3-S2."""

    urdf: str = ""
    data: str = ""


@dataclass(frozen=True)
class InitialConfig:
    """Initial plant state (Section V of the paper)."""

    q: Vector = (math.pi / 15, 0.0, math.pi / 2)
    dq: Vector = (0.0, 0.0, 0.0)


@dataclass(frozen=True)
class ReferenceConfig:
    """Per-joint trapezoidal velocity profile (Section V), or a sequence of moves.

    With ``waypoints`` empty: one TVP from ``q_start`` to ``q_end`` (arrival ``t_end``, cruise
    ``cruise_speed``). With ``waypoints``: from ``q_start`` through each waypoint in turn, move
    k taking ``durations[k]`` s (all joints arrive together, blends of a third of the move),
    ``pause_s`` still at each waypoint, the whole sequence ``repeat`` times.
    """

    q_start: Vector = (0.0, 0.0, math.pi / 2)
    q_end: Vector = (math.pi / 8, math.pi / 8, math.pi / 4)
    t_end: Vector = (6.7, 6.7, 5.0)
    cruise_speed: Vector = (0.0648, 0.0648, 0.1728)
    t_start: float = 0.0
    waypoints: tuple[Vector, ...] = ()
    durations: Vector = ()
    pause_s: float = 0.0
    repeat: int = 1


@dataclass(frozen=True)
class NoiseConfig:
    """White Gaussian measurement noise (standard deviations). The paper gives no figures."""

    # Fitted to Table II (examples/fit_table_ii.toml; the paper injects noise but gives no figures).
    q_std: float = 8.7e-6
    dq_std: float = 6.0e-4


@dataclass(frozen=True)
class SensorConfig:
    """Where the controllers' joint velocity comes from.

    ``velocity = "measured"``: the velocity sensor (with its noise). ``"levant"``: Levant's
    robust exact differentiator of the measured position (the paper's suggestion when q-dot is
    not measured), tuned by ``levant_lipschitz``, a bound on |q-ddot| (rad/s^2).
    """

    velocity: str = "measured"
    levant_lipschitz: float = 50.0


@dataclass(frozen=True)
class PlantConfig:
    """Simulated plant.

    ``coulomb_friction``: whether the plant (and the controller model, scaled by the mismatch)
    carries the robot data's Coulomb friction Fs tanh(dq / coulomb_velocity). Off in the paper's
    model: its Section II leaves static friction out and eq. (2)-(3) carry viscous friction only.
    ``substeps``: integration substeps per sample (Coulomb friction is stiff near rest).
    """

    coulomb_friction: bool = False
    coulomb_velocity: float = 1e-3
    substeps: int = 1


@dataclass(frozen=True)
class MismatchConfig:
    """What the controller model gets wrong about the plant.

    ``friction_scale`` multiplies the plant's friction in the controller model; ``mass_scale``
    multiplies every link's mass and inertia in it; ``payload_kg`` is a point mass at the tool
    that the plant carries and the controller model does not, from ``payload_from_s`` on (0: from
    the start; later: picked up mid-run).
    """

    friction_scale: float = 0.53  # fitted to Table II (examples/fit_table_ii.toml)
    mass_scale: float = 1.0
    payload_kg: float = 0.0
    payload_from_s: float = 0.0


@dataclass(frozen=True)
class IsmConfig:
    """One integral sliding mode loop: nominal PD, manifold, sliding law, estimator filter.

    ``law``: a registered law (:data:`ism_robot.control.ism.LAWS`): ``"sign"`` (the paper's),
    ``"boundary_layer"`` (saturated sign, layer ``boundary_width`` in Sigma's units),
    ``"super_twisting"`` (second order, gains from K) or a plug-in.
    ``filter``: the equivalent-control filter (:data:`ism_robot.control.ism.FILTERS`):
    ``"first_order"``, the paper's eq. (21) with time constant ``mu_s``, or a registered plug-in.
    ``nominal``: the nominal law (:data:`ism_robot.control.ism.NOMINALS`): ``"pd"``, the paper's
    u = -KP e1 - KD e2, ``"pid"`` (with ``ki`` on the integral of e1 since the loop's (re)start)
    or a registered plug-in.
    ``gravity_feedforward`` (Mode 1 only): tau = -B-bar Kr^-1 v + g_hat(q), the controller
    model's gravity added to the decentralized torque, so that h_dec no longer holds the static
    load (a reading of the paper, which does not print Mode 1's torque with it; off by default).
    """

    kp: float
    kd: float
    K: Vector
    m: float = 1.0
    mu_s: float = 0.01
    law: str = "sign"
    boundary_width: float = 0.05
    filter: str = "first_order"
    nominal: str = "pd"
    ki: float = 0.0
    gravity_feedforward: bool = False


@dataclass(frozen=True)
class SwitchingConfig:
    """Switching block (Section III-C): index, thresholds, hysteresis by mode, dwell.

    ``mode1_index`` and ``mode2_index`` name each mode's index
    (:data:`ism_robot.control.switched.INDICES`): ``"rms"`` (the paper's), ``"rms_minus_gravity"``
    (Mode 1's: the RMS of h_dec minus the static load that the nominal gravity explains) or a
    registered plug-in. The block evaluates the index
    every ``index_period_s`` (a supervisory rate, rounded to whole samples, at least one);
    ``window_s`` > 0 smooths it with an exponential window. ``rule`` names the rule the index goes
    through (:data:`ism_robot.control.switched.RULES`): ``"hysteresis"``, the paper's (13)-(15)
    with ``t_max``, ``a_min`` and the dwell, or a registered plug-in.

    ``estimators``: which ISM loops run (:data:`ESTIMATORS`). ``"active"`` (ours, the default):
    only the active mode's loop runs, and the incoming loop restarts at Sigma = 0 at a switch.
    ``"both"`` (the paper's Fig. 1, both ISM blocks feeding the switching block; Fig. 2 draws
    h_dec-hat and h_cen-hat over the whole run): both loops run at every sample from t0 and are
    never restarted, the inactive one fed the control the applied torque realises in its own
    coordinates; the rule sees, as eq. (14) says, p_sw(h_dec-hat) in Mode 1 and
    p_sw(h_cen-hat) in Mode 2 (:class:`ism_robot.control.switched.SwitchedISM`).
    """

    t_max: float = 150.0
    a_min: float = 0.08
    dwell_s: float = 0.06  # fitted, with the window and both mu (examples/fit_table_ii.toml)
    index_period_s: float = 1e-3
    window_s: float = 0.05
    initial_mode: int = 1
    mode1_index: str = "rms_minus_gravity"
    mode2_index: str = "rms"
    rule: str = "hysteresis"
    estimators: str = "active"


ESTIMATORS = ("active", "both")
"""The values of ``switching.estimators`` (:class:`SwitchingConfig`)."""


@dataclass(frozen=True)
class ActuatorConfig:
    """The actuator between the controller's torque and the plant
    (:data:`ism_robot.control.actuators.ACTUATORS`).

    ``name``: ``"none"`` (the joint receives the controller's torque: the paper's simulation),
    ``"saturation"`` (clipped at the robot's torque limits, after a rate limit of
    ``rate_limit_nm_per_s`` N m/s if it is positive) or a registered plug-in. ``anti_windup``:
    the ISM loop's integral is fed the control the applied torque realises, so that sliding is
    kept while the torque is limited (off: the lost torque winds the integral up).
    ``parameters``: a plug-in actuator's own numbers, in the order its factory reads them.
    """

    name: str = "none"
    anti_windup: bool = True
    rate_limit_nm_per_s: float = 0.0
    parameters: Vector = ()


@dataclass(frozen=True)
class ChecksConfig:
    """How a run is judged (not how it runs): sliding is checked after ``reaching_s``.

    At t0 the nominal PD meets the initial error and the perturbation exceeds K for the first
    ~0.15 s of the paper's scenario (the reaching phase); after it, |Sigma| must stay in the
    discrete sliding band (:func:`ism_robot.analysis.band.sliding_band`).
    """

    reaching_s: float = 0.3


TAU_RMS_READINGS = ("from_t0", "after_10ms")
H_COLUMNS_READINGS = ("filtered_true", "estimate")


@dataclass(frozen=True)
class TableIIConfig:
    """How the paper's Table II is read off the runs (not how they run): a reading of the paper,
    which does not say over which samples or of which signal its RMS values are taken.

    ``tau_rms``: ``"from_t0"`` (the RMS over the whole run) or ``"after_10ms"`` (leaving out the
    first 10 ms, where the nominal PD meets the initial error). ``h_columns``: the h columns
    from ``"filtered_true"`` (the true perturbation through the estimator's filter, F[h]) or from
    ``"estimate"`` (h-hat, the switching block's input, as Fig. 2 draws it).
    """

    tau_rms: str = "from_t0"
    h_columns: str = "filtered_true"


@dataclass(frozen=True)
class Scenario:
    """Everything that defines one run. Travels with its result."""

    name: str = "paper"
    horizon_s: float = 10.0
    sample_time_s: float = 5e-5
    seed: int = 0
    robot: RobotConfig = field(default_factory=RobotConfig)
    initial: InitialConfig = field(default_factory=InitialConfig)
    reference: ReferenceConfig = field(default_factory=ReferenceConfig)
    noise: NoiseConfig = field(default_factory=NoiseConfig)
    sensor: SensorConfig = field(default_factory=SensorConfig)
    plant: PlantConfig = field(default_factory=PlantConfig)
    mismatch: MismatchConfig = field(default_factory=MismatchConfig)
    # Section V's PD gains and Table I's ISM gains, as printed; mu fitted to Table II. The
    # boundary layers (law = "boundary_layer") are wider than the measurement noise in sigma
    # (6 std devs: 0.75 motor side on joint 1, 3.6e-3 joint side) over 1 - sup|h| / K: inside the
    # layer |Sigma| settles at width |h| / K, and noise adds to it directly.
    mode1: IsmConfig = field(
        default_factory=lambda: IsmConfig(kp=2.5e4, kd=5e3, K=(1000.0, 500.0, 500.0), mu_s=0.022, boundary_width=1.0)
    )
    mode2: IsmConfig = field(
        default_factory=lambda: IsmConfig(kp=200.0, kd=100.0, K=(2.0, 2.0, 2.0), mu_s=0.0075, boundary_width=0.02)
    )
    switching: SwitchingConfig = field(default_factory=SwitchingConfig)
    actuator: ActuatorConfig = field(default_factory=ActuatorConfig)
    checks: ChecksConfig = field(default_factory=ChecksConfig)
    table_ii: TableIIConfig = field(default_factory=TableIIConfig)

    def __post_init__(self) -> None:
        _validate(self)

    def replace(self, **changes) -> Scenario:
        """A copy with some keys changed, checked as a scenario file's keys are.

        Parameters
        ----------
        **changes
            Top-level keys (``horizon_s=1.0``, ``seed=3``); sections as a table of the keys to
            change (``robot={"urdf": "ur5"}``: the section's other keys are kept) or as a whole
            section object (``noise=NoiseConfig(q_std=0.0)``); dotted keys through a mapping
            (``**{"mode1.K": [900.0, 500.0, 500.0]}``). See :meth:`with_changes`.

        Returns
        -------
        Scenario

        Raises
        ------
        InputError
            On an unknown key, a wrong type or an out-of-range value, naming the key.
        """
        return self.with_changes(changes)

    def with_changes(self, changes: Mapping[str, object]) -> Scenario:
        """A copy with the keys of ``changes`` changed, each checked as in a scenario file.

        Parameters
        ----------
        changes
            Key -> value. A key is a top-level key (``"seed"``), a section (``"noise"``, with a
            table of the keys to change or a section object) or a dotted key
            (``"noise.q_std"``, ``"mode1.K"``). Values are what TOML holds (numbers, strings,
            booleans, arrays, tables), or their Python forms (tuples, numpy arrays and scalars,
            paths for the robot files).

        Returns
        -------
        Scenario

        Raises
        ------
        InputError
            On an unknown key, a wrong type or an out-of-range value, or a key given twice,
            naming the key.

        Examples
        --------
        >>> Scenario().with_changes({"mode1.K": [900.0, 500.0, 500.0], "noise.q_std": 0.0}).noise.q_std
        0.0
        """
        # Through from_dict, so that a change is held to exactly what a TOML file is held to.
        return from_dict(_changes_table(changes), base=self)


_POSITIVE = {
    "horizon_s",
    "sample_time_s",
    "mu_s",
    "coulomb_velocity",
    "substeps",
    "kp",
    "kd",
    "m",
    "index_period_s",
    "boundary_width",
    "levant_lipschitz",
    "repeat",
}
_MAY_BE_EMPTY = {"parameters", "durations"}
_NON_NEGATIVE = {"seed", "reaching_s", "pause_s", "q_std", "dq_std", "payload_kg", "payload_from_s", "dwell_s",
                 "window_s", "t_max", "a_min", "ki", "rate_limit_nm_per_s"}


MAX_MODEL_SCALE = 1e3  # friction_scale, mass_scale: at most this
MAX_MU_HORIZONS = 100  # mu_s at most this many horizons (short test runs keep the paper's mu)
MAX_REFERENCE_MOVES = 10_000  # reference.repeat x waypoints
MAX_REFERENCE_HORIZONS = 10  # a sequence at most this many horizons long (plus one cycle)
MAX_SUBSTEPS = 1000  # plant.substeps: integration steps per sample
MAX_STEPS = 2**31  # samples x substeps of one run: ~2.4 h at the compiled engine's ~0.25 M a second
MAX_SEED = 2**64 - 1  # numpy's seed sequences take any integer, our results' files this range
MAX_MAGNITUDE = 1e12
"""The largest magnitude of a value the loop multiplies (:data:`_IN_PRODUCTS`: gains, noise, the
initial state and the reference's positions and speeds): beyond it products in the loop overflow
to inf, and a built-in component was blamed for a value that is the scenario's (the review:
kp = kd = 1e300, q_std = 1e308). (Times and the payload have bounds of their own, with reasons.)"""
_IN_PRODUCTS = {"kp", "kd", "ki", "K", "m", "q_std", "dq_std", "q", "dq", "q_start", "q_end", "waypoints",
                "cruise_speed", "t_max", "a_min", "boundary_width", "rate_limit_nm_per_s"}


def sample_count(horizon_s: float, sample_time_s: float) -> int:
    """The number of samples N = round(horizon / T) of a run (t_k = k T, k = 0 .. N - 1)."""
    return int(round(horizon_s / sample_time_s))


def _check_value(name: str, key: str, value) -> None:
    """Raise ``InputError`` if the value of one scenario key is out of its range."""
    numbers = value if isinstance(value, tuple) else (value,)
    if numbers and isinstance(numbers[0], tuple):
        numbers = tuple(x for row in numbers for x in row)
    if any(isinstance(x, float) and not math.isfinite(x) for x in numbers):
        raise InputError(f"scenario key '{key}' must be finite, got {value!r}")
    if name in _IN_PRODUCTS and any(isinstance(x, float) and abs(x) > MAX_MAGNITUDE for x in numbers):
        raise InputError(f"scenario key '{key}' must be at most {MAX_MAGNITUDE:g} in magnitude, got {value!r}")
    if name in _POSITIVE and not value > 0:
        raise InputError(f"scenario key '{key}' must be positive, got {value!r}")
    if name in _NON_NEGATIVE and not value >= 0:
        raise InputError(f"scenario key '{key}' must be non-negative, got {value!r}")
    if name == "K" and not all(x > 0 for x in value):
        raise InputError(f"scenario key '{key}' must be positive, got {value!r}")
    if name in ("friction_scale", "mass_scale") and not value > 0:
        raise InputError(f"scenario key '{key}' must be positive, got {value!r}")
    if name in ("friction_scale", "mass_scale") and value > MAX_MODEL_SCALE:
        raise InputError(f"scenario key '{key}' must be at most {MAX_MODEL_SCALE:g} (a controller model "
                         f"that far from the plant is no model of it), got {value!r}")


def _validate(scenario: Scenario) -> None:
    # The checks of one key are collected over every key and raised at once; the checks across
    # keys below need the single keys valid, so they come after.
    problems: list[str] = []

    def walk(node, prefix: str) -> None:
        for f in dataclasses.fields(node):
            value = getattr(node, f.name)
            key = f"{prefix}{f.name}"
            if dataclasses.is_dataclass(value):
                walk(value, key + ".")
                continue
            try:
                _check_value(f.name, key, value)
            except InputError as exc:
                problems.append(str(exc))

    walk(scenario, "")
    raise_all(problems)
    if scenario.switching.initial_mode not in (1, 2):
        raise InputError(f"scenario key 'switching.initial_mode' must be 1 or 2, got {scenario.switching.initial_mode}")
    if scenario.switching.estimators not in ESTIMATORS:
        raise InputError(f"scenario key 'switching.estimators' must be one of {', '.join(ESTIMATORS)}, got "
                         f"{scenario.switching.estimators!r}")
    # switching.mode1_index / mode2_index, .rule and modeN.filter name registered components: checked
    # against their registries when a strategy is built (ism_robot.control.factory.make).
    if scenario.sample_time_s > scenario.horizon_s:
        raise InputError("scenario key 'sample_time_s' must not exceed 'horizon_s'")
    if scenario.seed > MAX_SEED:
        raise InputError(f"scenario key 'seed' must be at most 2**64 - 1, got {shown(scenario.seed)}")
    substeps = scenario.plant.substeps
    if substeps > MAX_SUBSTEPS:
        raise InputError(f"scenario key 'plant.substeps' must be at most {MAX_SUBSTEPS}, got {substeps}")
    steps = scenario.horizon_s / scenario.sample_time_s * substeps
    if steps > MAX_STEPS:
        raise InputError(f"the run would take {steps:.3g} integration steps (horizon_s {scenario.horizon_s:g} / "
                         f"sample_time_s {scenario.sample_time_s:g} x plant.substeps {substeps}), about "
                         f"{steps / 2.5e5 / 3600:.3g} h; at most {MAX_STEPS:.3g}: shorten the horizon or lengthen "
                         "the sample time")
    ref = scenario.reference
    if ref.waypoints and len(ref.durations) != len(ref.waypoints):
        raise InputError(f"scenario key 'reference.durations' needs one entry per waypoint ({len(ref.waypoints)})")
    if any(d <= 0 for d in ref.durations):
        raise InputError("scenario key 'reference.durations' must be positive")
    if scenario.sensor.velocity not in ("measured", "levant"):
        raise InputError(f"scenario key 'sensor.velocity' must be 'measured' or 'levant', got {scenario.sensor.velocity!r}")
    for key, value, allowed in (("tau_rms", scenario.table_ii.tau_rms, TAU_RMS_READINGS),
                                ("h_columns", scenario.table_ii.h_columns, H_COLUMNS_READINGS)):
        if value not in allowed:
            raise InputError(f"scenario key 'table_ii.{key}' must be {' or '.join(map(repr, allowed))}, got {value!r}")
    if scenario.mode2.gravity_feedforward:
        raise InputError("scenario key 'mode2.gravity_feedforward' must be false: Mode 2's inverse dynamics holds "
                         "g_hat(q) already (it is Mode 1's option)")
    for mode in ("mode1", "mode2"):  # (modeN.law names a registered law: checked when a strategy is built)
        if getattr(scenario, mode).mu_s < scenario.sample_time_s:
            raise InputError(f"scenario key '{mode}.mu_s' must be at least the sample time")
        if getattr(scenario, mode).mu_s > MAX_MU_HORIZONS * scenario.horizon_s:
            raise InputError(f"scenario key '{mode}.mu_s' (the estimator's filter time constant) must be at most "
                             f"{MAX_MU_HORIZONS} x 'horizon_s' ({MAX_MU_HORIZONS * scenario.horizon_s:g} s): a filter "
                             f"that slow estimates nothing; got {getattr(scenario, mode).mu_s!r}")
    if ref.waypoints:
        cycle = sum(ref.durations) + len(ref.durations) * ref.pause_s
        moves = ref.repeat * len(ref.waypoints)
        if moves > MAX_REFERENCE_MOVES:
            raise InputError(f"scenario key 'reference.repeat' = {ref.repeat} makes {moves} moves; at most "
                             f"{MAX_REFERENCE_MOVES} (each costs time on every sample)")
        longest = MAX_REFERENCE_HORIZONS * scenario.horizon_s + cycle
        if ref.repeat * cycle > longest:
            raise InputError(
                f"scenario key 'reference.repeat' = {ref.repeat} makes the sequence {ref.repeat * cycle:.6g} s long, "
                f"more than {MAX_REFERENCE_HORIZONS} x horizon_s plus one cycle ({longest:.6g} s): the run never "
                "reaches the rest of it"
            )


def _coerce(value, hint, key: str, problems: list[str]):
    origin = typing.get_origin(hint)
    if dataclasses.is_dataclass(hint):
        if not isinstance(value, dict):
            raise InputError(f"scenario key '{key}' must be a table, got {type(value).__name__}")
        return _build(hint, value, key + ".", problems)
    if origin is tuple:
        inner = typing.get_args(hint)[0]
        if typing.get_origin(inner) is tuple:  # an array of vectors (may be empty)
            if not isinstance(value, list):
                raise InputError(f"scenario key '{key}' must be an array of arrays of numbers, got {value!r}")
            return tuple(_coerce(x, inner, f"{key}[{i}]", problems) for i, x in enumerate(value))
        if not isinstance(value, list) or (not value and key.split(".")[-1] not in _MAY_BE_EMPTY):
            raise InputError(f"scenario key '{key}' must be a non-empty array of numbers, got {value!r}")
        return tuple(_coerce(x, float, f"{key}[{i}]", problems) for i, x in enumerate(value))
    if hint is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise InputError(f"scenario key '{key}' must be a number, got {value!r}")
        return float(value)
    if hint is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise InputError(f"scenario key '{key}' must be an integer, got {value!r}")
        return value
    if hint is bool:
        if not isinstance(value, bool):
            raise InputError(f"scenario key '{key}' must be true or false, got {value!r}")
        return value
    if hint is str:
        if not isinstance(value, str):
            raise InputError(f"scenario key '{key}' must be a string, got {value!r}")
        return value
    raise TypeError(f"unsupported config type {hint} for {key}")  # a bug here, not user input


_REPLACED = {"saturation": 'the [saturation] table is replaced by [actuator] (name = "saturation")'}
"""Keys of earlier versions -> what replaces them, told beside an unknown key."""


def _build(cls, table: dict, prefix: str, problems: list[str] | None = None):
    """``cls`` from ``table``; every unknown key, wrong type and missing key is collected, and the
    top-level call raises them all in one ``InputError`` (a user fixes a file in one pass)."""
    top = problems is None
    problems = [] if top else problems
    hints = typing.get_type_hints(cls)
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(set(table) - names)
    if unknown:
        replaced = "".join(f"; {_REPLACED[prefix + k]}" for k in unknown if prefix + k in _REPLACED)
        problems.append(f"unknown scenario key(s) {[prefix + k for k in unknown]}; known in this table: "
                        f"{sorted(names)}{replaced}")
    kwargs = {}
    for f in dataclasses.fields(cls):
        if f.name in table:
            try:
                kwargs[f.name] = _coerce(table[f.name], hints[f.name], prefix + f.name, problems)
            except InputError as exc:  # reported with the others; the field keeps its default meanwhile
                problems.append(str(exc))
        elif f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
            problems.append(f"scenario key '{prefix}{f.name}' is required")
    if top:
        # The range checks of each key that did parse, reported with the rest (a section that
        # could not be built stands in as its default; the checks across keys wait for a clean file).
        if problems:
            try:
                cls(**{name: value for name, value in kwargs.items() if value is not None})
            except InputError as exc:
                problems.extend(getattr(exc, "problems", []))
        raise_all(problems)
        return cls(**kwargs)
    if any(f.name not in kwargs and f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING
           for f in dataclasses.fields(cls)):
        return None  # a required key is missing: reported above, nothing to build
    return cls(**kwargs)


def raise_all(problems: list[str]) -> None:
    """Raise one ``InputError`` for every problem found, on one line (none: nothing)."""
    if not problems:
        return
    error = InputError(problems[0] if len(problems) == 1 else
                       f"{len(problems)} problems: " + "; ".join(f"({i}) {p}" for i, p in enumerate(problems, 1)))
    error.problems = list(problems)  # each, for a caller that gathers more
    raise error


def _plain(value, key: str):
    """A Python value as TOML would hold it: section objects as tables, sequences as lists."""
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return to_dict(value)
    if isinstance(value, Mapping):
        if not all(isinstance(k, str) for k in value):
            raise InputError(f"scenario key '{key}' must be a table with string keys, got {value!r}")
        return {k: _plain(v, f"{key}.{k}") for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(x, f"{key}[{i}]") for i, x in enumerate(value)]
    if isinstance(value, os.PathLike):
        return os.fspath(value)
    # numpy arrays and scalars (np.int64 is no int); imported only if the caller has them.
    numpy = sys.modules.get("numpy")
    if numpy is not None and isinstance(value, (numpy.ndarray, numpy.generic)):
        return _plain(value.tolist(), key)
    return value


def _changes_table(changes: Mapping[str, object]) -> dict:
    """``{"mode1.K": v, "seed": 3}`` -> ``{"mode1": {"K": v}, "seed": 3}``; a key given twice is refused."""

    def leaves(parts: list[str], value):
        # Tables down to their keys, so that "mode1.K" and mode1={"kp": ...} both land in mode1.
        if isinstance(value, dict) and value:
            for sub, item in value.items():
                yield from leaves(parts + sub.split("."), item)
        else:
            yield parts, value

    table: dict = {}
    for key, value in changes.items():
        if not isinstance(key, str):
            raise InputError(f"scenario keys are strings, got {key!r}")
        for parts, leaf in leaves(key.split("."), _plain(value, key)):
            name = ".".join(parts)
            if not all(parts):
                raise InputError(f"scenario key '{name}' has an empty part")
            # An empty table changes nothing, but its key is still checked (it must name a section).
            inner = parts if leaf == {} else parts[:-1]
            node = table
            for i, part in enumerate(inner):
                node = node.setdefault(part, {})
                if not isinstance(node, dict):
                    raise InputError(f"scenario key '{'.'.join(parts[:i + 1])}' is given twice")
            if leaf == {}:
                continue
            if parts[-1] in node:
                raise InputError(f"scenario key '{name}' is given twice")
            node[parts[-1]] = leaf
    return table


def _merge(base: dict, override: dict) -> dict:
    merged = dict(base)
    for key, value in override.items():
        if isinstance(value, dict) and isinstance(merged.get(key), dict):
            merged[key] = _merge(merged[key], value)
        else:
            merged[key] = value
    return merged


def from_dict(table: dict, *, base: Scenario | None = None) -> Scenario:
    """Build a scenario from a TOML-like table; missing keys keep the values of ``base``.

    Raises
    ------
    InputError
        On an unknown key, a wrong type or an out-of-range value, naming the key.
    """
    start = to_dict(base if base is not None else Scenario())
    return _build(Scenario, _merge(start, table), "")


def to_dict(scenario: Scenario) -> dict:
    """The scenario as a plain, TOML-ready table (tuples become lists)."""

    def convert(value):
        if dataclasses.is_dataclass(value):
            return {f.name: convert(getattr(value, f.name)) for f in dataclasses.fields(value)}
        if isinstance(value, tuple):
            return [convert(x) for x in value]
        return value

    return convert(scenario)


def load(path: str | Path, *, base: Scenario | None = None) -> Scenario:
    """Read a scenario TOML file (keys it omits keep the values of ``base``, the paper's by default).

    Relative robot paths (``robot.urdf``, ``robot.data``) are taken relative to the file.
    """
    path = Path(path)
    table = read_toml(path, "scenario file")
    robot = table.get("robot")
    if isinstance(robot, dict):
        # Robot files named in a scenario file are relative to that file.
        for key in ("urdf", "data"):
            value = robot.get(key)
            # A file name (not a robot name such as "ur5") relative to the scenario file.
            is_file = isinstance(value, str) and (value.endswith((".urdf", ".toml")) or "/" in value)
            if is_file and not Path(value).is_absolute():
                robot[key] = str((path.parent / value).resolve())
    try:
        return from_dict(table, base=base)
    except InputError as exc:
        raise InputError(f"{path}: {exc}") from exc


def _toml_value(value) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (int, float)):
        return repr(value)
    if isinstance(value, str):
        return json.dumps(value)  # a JSON string is a valid TOML basic string
    if isinstance(value, list):
        return "[" + ", ".join(_toml_value(x) for x in value) + "]"
    raise TypeError(f"cannot write {value!r} as TOML")


KEY_HELP = {
    "name": "the scenario's name (the paper's Table II is set beside the 'paper' scenarios only)",
    "horizon_s": "simulated time [s]",
    "sample_time_s": "sample time T of the controller and the plant [s]",
    "seed": "seed of the measurement noise",
    "robot.urdf": "a bundled robot (ur5, panda, double_pendulum) or a URDF path; empty: the SMART3-S2",
    "robot.data": "robot data file (gear ratios, armature, tool frame, friction, limits) [TOML path]",
    "initial.q": "initial joint positions [rad, or m for a prismatic joint]",
    "initial.dq": "initial joint velocities [rad/s]",
    "reference.q_start": "start of each joint's trapezoidal move [rad]",
    "reference.q_end": "end of each joint's move [rad]",
    "reference.t_end": "arrival time of each joint [s]",
    "reference.cruise_speed": "cruise speed of each joint [rad/s]",
    "reference.t_start": "start time of the moves [s]",
    "reference.waypoints": "a sequence of moves instead: joint positions of each waypoint [rad]",
    "reference.durations": "duration of each move of the sequence [s]",
    "reference.pause_s": "pause at each waypoint [s]",
    "reference.repeat": "times the sequence is run",
    "noise.q_std": "standard deviation of the position noise [rad]",
    "noise.dq_std": "standard deviation of the velocity noise [rad/s]",
    "sensor.velocity": "the controllers' velocity: 'measured' or 'levant' (differentiated position)",
    "sensor.levant_lipschitz": "Levant differentiator's bound on |ddq| [rad/s^2]",
    "plant.coulomb_friction": "the plant carries the robot data's Coulomb friction (off in the paper's model)",
    "plant.coulomb_velocity": "smoothing velocity of the Coulomb friction's sign [rad/s]",
    "plant.substeps": "integration substeps per sample",
    "mismatch.friction_scale": "controller model's friction / the plant's [-]",
    "mismatch.mass_scale": "controller model's masses and inertias / the plant's [-]",
    "mismatch.payload_kg": "point mass at the tool, unknown to the controller model [kg]",
    "mismatch.payload_from_s": "time the payload is picked up [s]",
    "mode1.kp": "Mode 1 (decentralized, motor side) PD proportional gain [1/s^2]",
    "mode1.kd": "Mode 1 PD derivative gain [1/s]",
    "mode1.K": "Mode 1 sliding gain per joint, motor side [rad/s^2]",
    "mode1.m": "Mode 1 sliding-surface slope m of sigma = m e1 + e2 [1/s]",
    "mode1.mu_s": "Mode 1 estimator filter time constant mu [s]",
    "mode1.law": "Mode 1 reaching law: sign, boundary_layer, super_twisting or a plug-in",
    "mode1.boundary_width": "Mode 1 boundary layer width (law = boundary_layer) [rad/s, motor side]",
    "mode1.filter": "Mode 1 equivalent-control filter: first_order or a plug-in",
    "mode1.nominal": "Mode 1 nominal law: pd (the paper's), pid or a plug-in",
    "mode1.ki": "Mode 1 integral gain of the pid nominal law [1/s^3]",
    "mode1.gravity_feedforward": "Mode 1 torque adds the controller model's gravity g_hat(q) (off in the paper)",
    "mode2.kp": "Mode 2 (centralized, joint side) PD proportional gain [1/s^2]",
    "mode2.kd": "Mode 2 PD derivative gain [1/s]",
    "mode2.K": "Mode 2 sliding gain per joint, joint side [rad/s^2]",
    "mode2.m": "Mode 2 sliding-surface slope m [1/s]",
    "mode2.mu_s": "Mode 2 estimator filter time constant mu [s]",
    "mode2.law": "Mode 2 reaching law: sign, boundary_layer, super_twisting or a plug-in",
    "mode2.boundary_width": "Mode 2 boundary layer width (law = boundary_layer) [rad/s]",
    "mode2.filter": "Mode 2 equivalent-control filter: first_order or a plug-in",
    "mode2.nominal": "Mode 2 nominal law: pd (the paper's), pid or a plug-in",
    "mode2.ki": "Mode 2 integral gain of the pid nominal law [1/s^3]",
    "mode2.gravity_feedforward": "must be false: Mode 2's inverse dynamics holds g_hat(q)",
    "switching.t_max": "switch to Mode 2 when Mode 1's index exceeds it [rad/s^2]",
    "switching.a_min": "switch to Mode 1 when Mode 2's index falls below it [rad/s^2]",
    "switching.dwell_s": "least time in a mode before the next switch [s]",
    "switching.index_period_s": "the index is evaluated this often [s]",
    "switching.window_s": "exponential window smoothing the index; 0: none [s]",
    "switching.initial_mode": "the mode the switched scheme starts in (1 or 2)",
    "switching.mode1_index": "Mode 1's switching index: rms, rms_minus_gravity or a plug-in",
    "switching.mode2_index": "Mode 2's switching index: rms or a plug-in",
    "switching.rule": "the switching rule: hysteresis (the paper's) or a plug-in",
    "switching.estimators": "ISM loops running: active (only the active mode's) or both (every sample, Fig. 1)",
    "actuator.name": "the actuator: none (the paper's), saturation at the robot's limits or a plug-in",
    "actuator.anti_windup": "the ISM integral is fed the control the applied torque realises",
    "actuator.rate_limit_nm_per_s": "saturation's rate limit; 0: none [N m/s]",
    "actuator.parameters": "a plug-in actuator's own numbers, in the order it reads them",
    "checks.reaching_s": "sliding is judged after this time (the reaching phase) [s]",
    "table_ii.tau_rms": "Table II's tau_RMS: from_t0 (the whole run) or after_10ms",
    "table_ii.h_columns": "Table II's h columns: filtered_true (F[h]) or estimate (h-hat)",
}
"""What each scenario key is, with its unit in brackets: the comments of :func:`dumps`."""


def dumps(scenario: Scenario, *, comments: bool = True) -> str:
    """The scenario as TOML text (one table per section, arrays on one line), each key with a
    comment saying what it is and its unit (:data:`KEY_HELP`) unless ``comments=False``."""
    table = to_dict(scenario)

    def line(key: str, value, dotted: str) -> str:
        text = f"{key} = {_toml_value(value)}"
        note = KEY_HELP.get(dotted) if comments else None
        return f"{text}  # {note}" if note else text

    lines = ["# An ism_robot scenario (ism-robot scenario --dump); keys left out keep the paper's values."] if comments \
        else []
    lines += [line(k, v, k) for k, v in table.items() if not isinstance(v, dict)]
    for section, body in table.items():
        if isinstance(body, dict):
            lines += ["", f"[{section}]"] + [line(k, v, f"{section}.{k}") for k, v in body.items()]
    return "\n".join(lines) + "\n"
