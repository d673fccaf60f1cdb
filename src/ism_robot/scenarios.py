"""Named scenarios (``ism-robot compare --scenario NAME``) and scenarios for any robot.

- ``paper``: Section V of the paper on the SMART3-S2 (the default scenario), its model as
  printed (viscous friction only) and Table I's gains.
- ``paper_coulomb``: the same with the identified Coulomb friction, a robustness case.

The other three keep the paper's PD gains, mu and thresholds, with the ISM gains K designed for
their motion (:func:`with_designed_gains`: K > sup|h| along the reference, 30 % margin), since
the paper's K fail the existence condition there.
- ``fast``: the paper's motion ``speed_factor`` times faster (default 3): the same paths in a
  third of the time, nine times the accelerations.
- ``payload_step``: the paper's motion with a payload the controller model does not know,
  picked up at the tool mid-run (default 2 kg at 3 s).
- ``pick_and_place``: a repeated cycle, slow approach, fast transfer, slow place.

:func:`for_robot` makes a scenario for any robot :func:`~ism_robot.robot.load_robot` accepts:
a move of every joint from a home pose, with gains and thresholds designed from the model;
:func:`for_robot_with_gains` takes, for a bundled robot, its shipped tuned scenario instead
(``ism-robot tune``'s output, checked in closed loop), and says which.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from . import config
from .config import Scenario
from .errors import InputError, shown


SPEED_FACTORS = (1e-3, 1e3)
"""The speed factors a scenario may take: beyond them the move lasts less than a sample or more
than any horizon (and 1e300 overflows the reference's arithmetic)."""


def with_speed_factor(scenario: Scenario, factor: float) -> Scenario:
    """The same reference paths ``factor`` times faster (durations / k, speeds * k).

    Raises
    ------
    InputError
        If ``factor`` is outside :data:`SPEED_FACTORS` (or not a number).
    """
    low, high = SPEED_FACTORS
    if isinstance(factor, bool) or not isinstance(factor, (int, float)) or not low <= factor <= high:
        raise InputError(f"speed factor must be a number from {low:g} to {high:g}, got {factor!r}")
    ref = scenario.reference
    t_end = [ref.t_start + (t - ref.t_start) / factor for t in ref.t_end]
    cruise = [factor * v for v in ref.cruise_speed]
    return config.from_dict({"reference": {"t_end": t_end, "cruise_speed": cruise}}, base=scenario)


def with_designed_gains(scenario: Scenario, *, margin: float = 0.3) -> Scenario:
    """The scenario with both modes' ISM gains K from :func:`ism_robot.design.design` (the
    existence condition K > sup|h| along the reference, with the margin); everything else kept."""
    from .design import design
    from .setup import build

    d = design(build(scenario), margin=margin)
    return config.from_dict({"mode1": {"K": d.mode1_K}, "mode2": {"K": d.mode2_K}}, base=scenario)


def paper() -> Scenario:
    """Section V of the paper."""
    return Scenario()


def paper_coulomb(substeps: int = 16) -> Scenario:
    """The paper's scenario with the identified Coulomb friction in the plant and in n-hat (a
    robustness case: the paper leaves static friction out). Joint 3's motor-side Coulomb
    perturbation Kr3 Fs3 / B-bar3 ~ 1000 rad/s^2 exceeds Table I's K3 = 500, so the ISM gains
    are raised to K > sup|h| (1000, 650, 1000 in Mode 1; 2, 2, 3 in Mode 2), and the plant is
    integrated in ``substeps`` per sample: the friction is stiff near rest
    (T Fs3 / v_s (B^-1)33 ~ 1.5 at one step). Measured on Sw's Mode-1 estimator error: 1.2 %
    at 1 substep (a numerical artefact), 6.9 % at 4, 5.7 % at 8, 5.2 % at 16 (Dec: 1.0, 4.4,
    3.6, 3.3 %); 16 is the default. The other settings are the ones this case was
    first run with (before the fit to Table II): 5 % friction mismatch, sigma_q = 1e-6 rad,
    sigma_dq = 1e-5 rad/s, mu = 10 ms, a 50 ms dwell and no index window."""
    return config.from_dict({
        **GENERIC_SETTINGS,
        "name": "paper_coulomb",
        "plant": {"coulomb_friction": True, "substeps": substeps},
        "mode1": {"K": [1000.0, 650.0, 1000.0], "mu_s": 0.01},
        "mode2": {"K": [2.0, 2.0, 3.0], "mu_s": 0.01},
        "switching": {"dwell_s": 0.05, "window_s": 0.0},
    })


def fast(speed_factor: float = 3.0) -> Scenario:
    """The paper's motion ``speed_factor`` times faster; horizon shortened to match."""
    base = with_speed_factor(Scenario(), speed_factor)
    horizon = max(2.0, max(base.reference.t_end) + 3.3 / speed_factor)
    # Faster, joint 3's stop and the deceleration of joints 1-2 come within a few dwell times of
    # each other; the instantaneous index then toggles there (10 switches at 3x, 8 of them one
    # dwell apart). A 20 ms exponential window over the index keeps the decisions apart.
    base = config.from_dict({"switching": {"window_s": 0.02}}, base=base)
    return with_designed_gains(base.replace(name=f"fast_x{speed_factor:g}", horizon_s=horizon))


def payload_step(payload_kg: float = 2.0, at_s: float = 3.0) -> Scenario:
    """The paper's motion; at ``at_s`` the plant picks up ``payload_kg`` at the tool, unknown to
    the controller."""
    return with_designed_gains(config.from_dict({"name": "payload_step",
                                                 "mismatch": {"payload_kg": payload_kg, "payload_from_s": at_s}}))


def pick_and_place(cycles: int = 2) -> Scenario:
    """A repeated pick-and-place cycle of the SMART3-S2: above the pick point quickly, slow
    approach, fast transfer above the place point, slow place; 0.3 s pauses.

    The points are in the paper's range of motion; the fast moves reach about 1 rad/s and
    3 rad/s^2, ten to thirty times the paper's demand, the slow ones about the paper's.
    """
    home = [0.0, 0.0, math.pi / 2]
    pick_above, pick = [math.pi / 8, math.pi / 8, math.pi / 4], [math.pi / 8, math.pi / 8 + 0.08, math.pi / 4 - 0.08]
    place_above, place = [-math.pi / 8, math.pi / 6, math.pi / 3], [-math.pi / 8, math.pi / 6 + 0.08, math.pi / 3 - 0.08]
    durations = [1.0, 1.5, 1.0, 1.5]
    horizon = cycles * (sum(durations) + 0.3 * len(durations)) + 0.5
    return with_designed_gains(config.from_dict({
        "name": "pick_and_place",
        "horizon_s": horizon,
        "initial": {"q": home},
        "reference": {"q_start": home, "waypoints": [pick_above, pick, place_above, place],
                      "durations": durations, "pause_s": 0.3, "repeat": cycles},
    }))


# What a scenario of another robot gets where the paper scenario has values fitted to Table II.
GENERIC_SETTINGS = {
    "noise": {"q_std": 1e-6, "dq_std": 1e-5},
    "mismatch": {"friction_scale": 0.95},
    "switching": {"window_s": 0.0},
}

LIBRARY = {"paper": paper, "paper_coulomb": paper_coulomb, "fast": fast, "payload_step": payload_step, "pick_and_place": pick_and_place}


def named(name: str) -> Scenario:
    """A scenario of the library by name (``fast`` may carry its factor: ``fast:5``)."""
    key, _, arg = str(name).partition(":")
    if key not in LIBRARY:
        raise InputError(f"unknown scenario '{name}'; available: {', '.join(LIBRARY)} (fast:K for a factor K)")
    if arg:
        if key != "fast":
            raise InputError(f"scenario '{key}' takes no argument")
        try:
            factor = float(arg)
        except ValueError as exc:
            raise InputError(f"scenario 'fast:{shown(arg)}': the factor must be a number") from exc
        try:
            return fast(factor)
        except InputError as exc:
            raise InputError(f"scenario 'fast:{shown(arg)}': {exc}") from exc
    return LIBRARY[key]()


TUNED_FOLDER = Path(__file__).parent / "tuned"
"""Shipped tuned scenarios of bundled robots, ``NAME.toml``: what ``ism-robot tune --robot NAME``
wrote, its header saying the command, seed, date and closed-loop evidence."""


def tuned_file(robot_name: str) -> Path | None:
    """The shipped tuned scenario of a bundled robot (``None`` if there is none)."""
    path = TUNED_FOLDER / f"{robot_name}.toml"
    return path if robot_name and "/" not in robot_name and path.is_file() else None


def provenance(path: Path) -> str:
    """The ``# provenance:`` line of a tuned scenario's header (without the marker)."""
    for line in path.read_text().splitlines():
        if line.startswith("# provenance:"):
            return line.removeprefix("# provenance:").strip()
    raise InputError(f"{path}: no '# provenance:' line in its header")


def for_robot_with_gains(robot_name: str) -> tuple[Scenario, str]:
    """The scenario ``--robot NAME`` runs, and where its gains come from: the shipped tuned
    scenario of a bundled robot (:func:`tuned_file`), whose gains passed the closed-loop checks,
    else :func:`for_robot` (the model's proposal, not checked in closed loop)."""
    path = tuned_file(robot_name)
    if path is not None:
        return config.load(path), f"tuned, checked in closed loop: {provenance(path)}"
    return for_robot(robot_name), (f"the model's proposal (ism-robot design), not checked in closed loop: 'ism-robot "
                                   f"design --robot {robot_name}' checks it, 'ism-robot tune --robot {robot_name}' "
                                   "searches gains that pass")


def for_robot(robot_name: str, *, move_rad: float = 0.4, duration_s: float = 2.0, margin: float = 0.3) -> Scenario:
    """A scenario for any loadable robot, gains and thresholds designed from its model.

    Every joint moves by ``move_rad`` (alternating signs; metres for a prismatic joint) from a
    home pose (:func:`~ism_robot.robot.home_configuration`: zero, or the middle of its limits if
    zero is outside them) in ``duration_s`` with a trapezoidal profile; the first joint starts
    0.02 rad (or m) off the reference, like the paper's initial error.
    """
    from .design import apply_design, design
    from .robot import home_configuration, load_robot
    from .setup import build

    robot = load_robot(robot_name)
    n = robot.nv
    home = home_configuration(robot.model)
    signs = np.where(np.arange(n) % 2 == 0, 1.0, -1.0)
    end = home + signs * move_rad
    initial = home.copy()
    initial[0] += 0.02
    base = config.from_dict({
        "name": f"{robot.name}_move",  # the robot's, not a file path's
        # Generic settings, not the paper scenario's fit to its Table II: encoder-like noise,
        # a 5 % friction error in the controller model, an instantaneous index.
        **GENERIC_SETTINGS,
        "horizon_s": duration_s + 1.0,
        "robot": {"urdf": robot_name},
        "initial": {"q": initial.tolist(), "dq": [0.0] * n},
        "reference": {"q_start": home.tolist(), "q_end": end.tolist(), "t_end": [duration_s] * n,
                      "cruise_speed": [1.5 * move_rad / duration_s] * n},
        # Placeholders of the right size; the design below replaces them.
        "mode1": {"K": [1.0] * n},
        "mode2": {"K": [1.0] * n},
    })
    return apply_design(base, design(build(base), margin=margin))
