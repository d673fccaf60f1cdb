"""One optimizer for the package's two searches: ``fit`` and ``tune``.

Both minimize a stated cost of whole closed-loop runs with
:func:`scipy.optimize.differential_evolution` (``vectorized=True``): each generation's
candidates are scenarios, run together on the batched engine (one
:func:`~ism_robot.engine.batched.run_batch` per strategy), and judged by the checks of
``compare`` (:func:`ism_robot.checks.inadmissible`). A candidate pays at least
:data:`FAILED_CHECK_PENALTY` per failed check (a joint and mode that loses sliding, a toggling
rule, an estimator off, a run not judged; more the further it is beyond its bound,
:func:`failed_checks`), above the admissible candidates' costs, which are squashed into [0, 1)
(:func:`squash`), so admissibility acts as a constraint and the failures still guide the search
towards it; a candidate whose run diverges costs :data:`DIVERGED_COST` (and is never the
outcome), while a component that fails (a plug-in that raises) stops the search by name, as it
stops a run.

- :func:`fit_table_ii`: the paper's unpublished settings (noise, friction mismatch, mu, dwell,
  index window) on any reading of the paper (a base scenario), fitted to 20 of Table II's 30
  entries and scored on the other 10 (:func:`held_out`).
- :func:`tune`: gains and thresholds for any robot and scenario against
  :func:`tuning_cost` (tracking, torque RMS and chattering) with sliding kept and no toggling.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field
from typing import Callable, Sequence

import numpy as np

from . import config as config_mod
from . import fit
from .config import Scenario
from .errors import InputError, SimulationError, counted, shown

FAILED_CHECK_PENALTY = 1.0  # per failed check: above any admissible candidate's (squashed) cost
MAX_GENERATIONS = 10_000  # a search's budget beyond these would run for days: never a plausible request
MAX_POPULATION = 1_000
DIVERGED_COST = 1e3  # a candidate whose run left the finite numbers


def excess(finding) -> float:
    """How far a failed check is beyond its bound (>= 0): max |Sigma| / band - 1, the toggles,
    the estimator's error over its limit - 1; 1 for a run not judged."""
    if finding.check == "sliding":
        return max(finding.value - 1.0, 0.0)
    if finding.check == "estimator":
        return max(finding.value / finding.bound - 1.0, 0.0)
    return float(finding.value) if finding.check == "toggling" else 1.0


def squash(cost: float) -> float:
    """cost / (1 + cost): an admissible candidate's cost (>= 0) mapped into [0, 1), below
    :data:`FAILED_CHECK_PENALTY`, in the same order."""
    return cost / (1.0 + cost) if math.isfinite(cost) else 1.0


@dataclass(frozen=True)
class Parameter:
    """One searched scenario key and its range.

    Attributes
    ----------
    key
        A dotted scenario key (``noise.q_std``) or a campaign's derived key (``mode1.K_scale``,
        :func:`ism_robot.campaign._apply`).
    low, high
        The range (``low < high``; both > 0 for a log range).
    log
        Searched in log10 (for scales spanning decades).
    """

    key: str
    low: float
    high: float
    log: bool = False

    def __post_init__(self) -> None:
        if not (math.isfinite(self.low) and math.isfinite(self.high) and self.low < self.high):
            raise InputError(f"search parameter '{self.key}': empty or infinite range [{self.low}, {self.high}]")
        if self.log and self.low <= 0:
            raise InputError(f"search parameter '{self.key}': a log range needs low > 0, got {self.low}")

    @property
    def bounds(self) -> tuple[float, float]:
        """The range in the optimizer's coordinate."""
        return (math.log10(self.low), math.log10(self.high)) if self.log else (self.low, self.high)

    def value(self, x: float) -> float:
        """The scenario value at the optimizer's coordinate ``x``."""
        return float(10.0 ** x) if self.log else float(x)

    def coordinate(self, value: float) -> float:
        """The optimizer's coordinate of a scenario value (clipped into the range)."""
        value = min(max(float(value), self.low), self.high)
        return math.log10(value) if self.log else value

    def base_value(self, base: Scenario) -> float:
        """The base scenario's own value of this key (1 for a scale)."""
        if self.key.endswith("K_scale") or PER_JOINT_SCALE.fullmatch(self.key):
            return 1.0
        node = config_mod.to_dict(base)
        for part in self.key.split("."):
            node = node[part]
        return float(node)


def check_budget(generations, population, seed, threads) -> None:
    """Refuse a search budget out of range: generations 0 to :data:`MAX_GENERATIONS`, population
    2 to :data:`MAX_POPULATION`, seed 0 to 2**32 - 1 (the optimizer's), threads as
    :func:`~ism_robot.engine.batched.check_threads` takes them; each named by its option."""
    from .engine.batched import check_threads

    for name, value, least, most in (("generations", generations, 0, MAX_GENERATIONS),
                                     ("population", population, 2, MAX_POPULATION),
                                     ("seed", seed, 0, 2**32 - 1)):
        if isinstance(value, bool) or not isinstance(value, int) or not least <= value <= most:
            raise InputError(f"search {name} (--{'search-seed' if name == 'seed' else name}) must be an integer "
                             f"from {least} to {most:,}, got {shown(value)}")
    check_threads(threads, "search threads (--threads)")


def check_weights(weights: dict) -> dict:
    """The tuning cost's weights (``{"tracking": 1.0, ...}``), each a finite number >= 0."""
    for name, value in weights.items():
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not (math.isfinite(value) and value >= 0):
            raise InputError(f"--{name}-weight must be a finite number >= 0, got {shown(value)}")
    return dict(weights)


@dataclass(frozen=True)
class Search:
    """What is searched and with what budget.

    Attributes
    ----------
    parameters
        The searched keys.
    strategies
        Registry names run for each candidate.
    generations
        Differential evolution's ``maxiter``: generations after the initial population.
    population
        Its ``popsize``: candidates per searched parameter in each generation.
    seed
        The optimizer's seed (the runs keep their scenario's seed).
    threads
        Workers of the batched engine (``None``: every core).
    """

    parameters: tuple[Parameter, ...]
    strategies: tuple[str, ...] = ("sw", "dec", "cen")
    generations: int = 6
    population: int = 5
    seed: int = 0
    threads: int | None = None

    def __post_init__(self) -> None:
        if not self.parameters:
            raise InputError("a search needs at least one parameter")
        check_budget(self.generations, self.population, self.seed, self.threads)

    @property
    def evaluations(self) -> int:
        """Candidates the search runs at most: the initial population and every generation
        (scipy's population has ``population`` members per parameter, at least 5)."""
        return max(5, self.population * len(self.parameters)) * (self.generations + 1)


@dataclass
class Outcome:
    """The best candidate a search found.

    Attributes
    ----------
    values
        Searched key -> its value.
    scenario
        The base scenario with those values.
    cost
        Its cost.
    evaluations
        Candidates run (each one run of every strategy).
    generations
        Generations the optimizer ran.
    message
        The optimizer's own stopping message.
    metrics
        Label -> the best candidate's metrics (:class:`~ism_robot.metrics.Metrics`).
    detail
        What the cost function reported for the best candidate.
    """

    values: dict
    scenario: Scenario
    cost: float
    evaluations: int
    generations: int
    message: str
    metrics: dict = field(default_factory=dict)
    detail: dict = field(default_factory=dict)

    def to_json(self) -> dict:
        """JSON-ready: values, cost, evaluations, generations, message and the cost's detail."""
        return {"values": self.values, "cost": self.cost, "evaluations": self.evaluations,
                "generations": self.generations, "message": self.message, "detail": self.detail}


PER_JOINT_SCALE = re.compile(r"(mode[12])\.K_scale\[(\d+)\]")  # one joint's K scale: mode1.K_scale[0]


def candidate_scenario(base: Scenario, values: dict) -> Scenario:
    """The base scenario with the searched values applied: as a campaign applies its own
    (:func:`ism_robot.campaign._apply`), and ``modeN.K_scale[j]`` multiplying joint j's K."""
    from .campaign import _apply

    plain = {k: v for k, v in values.items() if not PER_JOINT_SCALE.fullmatch(k)}
    scenario = _apply(base, plain)
    gains = {}
    for key, value in values.items():
        found = PER_JOINT_SCALE.fullmatch(key)
        if found:
            mode, j = found[1], int(found[2])
            K = gains.setdefault(mode, list(getattr(scenario, mode).K))
            if j >= len(K):
                raise InputError(f"search parameter '{key}': the robot has {counted(len(K), 'joint')}")
            K[j] *= value
    return config_mod.from_dict({mode: {"K": K} for mode, K in gains.items()}, base=scenario) if gains else scenario


def run_candidates(scenarios: Sequence[Scenario], strategies: Sequence[str], *,
                   threads: int | None = None) -> list[dict | None]:
    """Each scenario's metrics per strategy label, all of one strategy in one batch; ``None``
    for a scenario whose run diverged or whose component failed (the others are rerun
    without it)."""
    from .comparison import labels
    from .engine.batched import _model_key, run_batch
    from .setup import build

    setups = [build(s) for s in scenarios]
    out: list[dict | None] = [{} for _ in scenarios]
    for name, label in labels(strategies).items():
        groups: dict = {}
        for i, setup in enumerate(setups):
            if out[i] is not None:
                groups.setdefault(_model_key(setup), []).append(i)
        for members in groups.values():
            while members:
                try:
                    metrics = run_batch([setups[i] for i in members], name, threads=threads)["metrics"]
                except SimulationError as exc:  # that candidate diverged; a failing component stops the search
                    b = getattr(exc, "scenario", None)
                    failed = members if b is None or b >= len(members) else [members[b]]
                    for i in failed:
                        out[i] = None
                    members = [i for i in members if i not in failed]
                    continue
                for i, m in zip(members, metrics):
                    out[i][label] = m
                break
    return out


def failed_checks(metrics_by_label: dict, scenario: Scenario) -> tuple[list[str], float]:
    """Why each run of a candidate cannot stand (:func:`ism_robot.checks.inadmissible`), one
    string per failing run, prefixed by its label, and their penalty: per finding of the checks
    :data:`ism_robot.checks.INADMISSIBLE` (each joint and mode that loses sliding counts)
    :data:`FAILED_CHECK_PENALTY` times 1 + squash(its :func:`excess`), so that fewer and smaller
    failures cost less."""
    from .checks import INADMISSIBLE, inadmissible, judge

    table = config_mod.to_dict(scenario)
    out, penalty = [], 0.0
    for label, m in metrics_by_label.items():
        judged = judge(m, table)
        reasons = inadmissible(judged)
        if reasons:
            out.append(f"{label}: " + "; ".join(reasons))
        penalty += sum(FAILED_CHECK_PENALTY * (1.0 + squash(excess(f))) for f in judged.of(*INADMISSIBLE))
    return out, penalty


class _Carried(Exception):
    """An error of the cost's runs carried through scipy, which turns a TypeError or ValueError
    (an InputError is one) into a RuntimeError of its own about the map-like callable."""

    def __init__(self, error: Exception) -> None:
        super().__init__(str(error))
        self.error = error


def minimize(base: Scenario, search: Search, cost: Callable[[dict, Scenario], tuple[float, dict]], *,
             echo: Callable[[str], None] | None = None) -> Outcome:
    """Minimize ``cost`` over the search's parameters with differential evolution.

    Parameters
    ----------
    base
        The scenario every candidate starts from.
    search
        Parameters, strategies and budget.
    cost
        ``(metrics by label, scenario) -> (cost, detail)``; it is given only candidates whose
        runs all finished.
    echo
        Called with one line per generation (the best cost so far and the evaluations).
    """
    from scipy.optimize import differential_evolution

    params = search.parameters
    best: dict = {"cost": math.inf}
    evaluations = 0
    generation = 0

    def evaluate(X: np.ndarray) -> np.ndarray:
        try:
            return evaluate_candidates(X)
        except (TypeError, ValueError) as exc:  # an InputError too: scipy would bury it in its own RuntimeError
            raise _Carried(exc) from exc

    def evaluate_candidates(X: np.ndarray) -> np.ndarray:
        nonlocal evaluations, generation
        X = np.atleast_2d(np.asarray(X, dtype=float).T)  # scipy passes (D, S)
        values = [{p.key: p.value(x) for p, x in zip(params, row)} for row in X]
        scenarios = [candidate_scenario(base, v) for v in values]
        metrics = run_candidates(scenarios, search.strategies, threads=search.threads)
        costs = np.empty(len(values))
        for i, (v, s, m) in enumerate(zip(values, scenarios, metrics)):
            if m is None:  # (never the best: the outcome is a candidate that ran)
                costs[i] = DIVERGED_COST
                continue
            costs[i], detail = cost(m, s)
            if costs[i] < best["cost"]:
                best.update(cost=float(costs[i]), values=v, scenario=s, metrics=m, detail=detail)
        evaluations += len(values)
        if echo is not None:
            echo(f"generation {generation}: {len(values)} candidates, best cost {best['cost']:.4g} "
                 f"({evaluations} evaluations)")
        generation += 1
        return costs

    # The base scenario is one of the first candidates: the search never returns worse than it.
    # Nudged off a bound by 1e-9 of the range: scipy checks x0 after scaling it into [0, 1], where
    # a start on a bound (the tuner's dwell starts at its lower bound) can round to just outside.
    start = [min(max(p.coordinate(p.base_value(base)), lo + 1e-9 * (hi - lo)), hi - 1e-9 * (hi - lo))
             for p, (lo, hi) in zip(params, (p.bounds for p in params))]
    try:
        result = differential_evolution(
            evaluate, [p.bounds for p in params], vectorized=True, updating="deferred", maxiter=search.generations,
            popsize=search.population, seed=search.seed, polish=False, tol=0.0, init="latinhypercube", x0=start)
    except _Carried as carried:  # a plug-in refused, a bad value: the error itself, as a run gives it
        raise carried.error from carried.error.__cause__
    if "values" not in best:
        raise SimulationError("every candidate of the search diverged")
    return Outcome(values=best["values"], scenario=best["scenario"], cost=best["cost"], evaluations=evaluations,
                   generations=int(result.nit), message=str(result.message), metrics=best["metrics"],
                   detail=best["detail"])


# --- fit: the paper's unpublished settings against Table II --------------------------------------

# Wider than the sampled campaign's ranges (examples/fit_table_ii.toml): a decade or more each way.
FIT_PARAMETERS = (
    Parameter("noise.q_std", 1e-8, 1e-3, log=True),
    Parameter("noise.dq_std", 1e-7, 1e-2, log=True),
    Parameter("mismatch.friction_scale", 0.2, 1.5),
    Parameter("mode1.mu_s", 1e-3, 0.1, log=True),
    Parameter("mode2.mu_s", 1e-3, 0.1, log=True),
    Parameter("switching.dwell_s", 0.01, 0.5),
    Parameter("switching.window_s", 0.0, 0.2),
)
HELD_OUT_EVERY = 3  # every third entry of Table II (in its printed order) is held out


def held_out(table: list[dict]) -> tuple[list[dict], list[dict]]:
    """Table II's entries split for cross-validation: (fitted on, scored on), every
    :data:`HELD_OUT_EVERY`-th entry in the printed order (label, joint, column) held out: 20
    and 10 of the 30."""
    fitted = [e for i, e in enumerate(table) if i % HELD_OUT_EVERY != HELD_OUT_EVERY - 1]
    scored = [e for i, e in enumerate(table) if i % HELD_OUT_EVERY == HELD_OUT_EVERY - 1]
    return fitted, scored


def table_ii_cost(metrics_by_label: dict, scenario: Scenario) -> tuple[float, dict]:
    """The fit's cost: the distance d to the fitted entries of Table II (:func:`held_out`) as
    d / (1 + d) (:func:`squash`), plus :data:`FAILED_CHECK_PENALTY` per failed check; the detail
    carries the distances over the fitted, held-out and all entries and the failed checks."""
    table = fit.entries({label: m.joints for label, m in metrics_by_label.items()},
                        fit.metric_keys(scenario.table_ii))
    fitted, scored = held_out(table)
    failed, penalty = failed_checks(metrics_by_label, scenario)
    d_fit, d_held, d_all = fit.distance(fitted), fit.distance(scored), fit.distance(table)
    return squash(math.inf if d_fit is None else d_fit) + penalty, {
        "distance_fitted": d_fit, "distance_held_out": d_held, "distance_all": d_all,
        "counts_fitted": fit.counts(fitted), "counts_held_out": fit.counts(scored), "counts_all": fit.counts(table),
        "failed_checks": failed, "penalty": penalty}


def fit_table_ii(base: Scenario, *, generations: int = 6, population: int = 5, seed: int = 0,
                 threads: int | None = None, parameters: tuple[Parameter, ...] = FIT_PARAMETERS,
                 echo: Callable[[str], None] | None = None) -> Outcome:
    """The paper's unpublished settings on the reading ``base``, fitted to 20 entries of its
    Table II and scored on the other 10 (:func:`table_ii_cost`)."""
    search = Search(parameters, ("sw", "dec", "cen"), generations, population, seed, threads)
    return minimize(base, search, table_ii_cost, echo=echo)


# --- tune: gains and thresholds for any robot -------------------------------------------------------

CHATTER_RATE_HZ = 100.0  # the chattering term: TV(tau) per s against the limit swung this often a second


def tuning_cost(metrics_by_label: dict, scenario: Scenario, *, torque_limit: Sequence[float], tracking: float = 1.0,
                torque: float = 1.0, chattering: float = 1.0, strategy_label: str = "Sw") -> tuple[float, dict]:
    """The tuner's stated cost of a candidate, from the run of ``strategy_label``:

    J = tracking * mean_j e_RMS,j / move_j + torque * mean_j tau_RMS,j / tau_max,j
        + chattering * mean_j TV(tau_j) per s / (CHATTER_RATE_HZ tau_max,j)

    and the cost J / (1 + J) (:func:`squash`) plus the penalty of every strategy's failed checks
    (:func:`failed_checks`: a joint and mode losing sliding after the reaching phase, the rule
    toggling, an estimator off, a run not judged),

    with move_j the reference's travel of joint j (the largest travel where a joint does not
    move) and tau_max the robot's torque limits (``torque_limit``; 1 where a limit is missing).
    """
    m = metrics_by_label[strategy_label]
    ref = scenario.reference
    travel = np.abs(np.asarray(ref.q_end) - np.asarray(ref.q_start))
    travel = np.where(travel > 0, travel, travel.max() if travel.max() > 0 else 1.0)
    limit = np.asarray(torque_limit, dtype=float)
    limit = np.where(np.isfinite(limit) & (limit > 0), limit, 1.0)
    e = np.array([j.e_rms for j in m.joints])
    tau = np.array([j.tau_rms for j in m.joints])
    tv = np.asarray(m.tau_total_variation_per_s)
    terms = {"tracking": float(np.mean(e / travel)), "torque": float(np.mean(tau / limit)),
             "chattering": float(np.mean(tv / (CHATTER_RATE_HZ * limit)))}
    failed, penalty = failed_checks(metrics_by_label, scenario)
    total = tracking * terms["tracking"] + torque * terms["torque"] + chattering * terms["chattering"]
    return squash(total) + penalty, {
        "J": total, "terms": terms, "penalty": penalty, "weights": {"tracking": tracking, "torque": torque, "chattering": chattering},
        "failed_checks": failed, "switches": m.n_switches}


def tune_parameters(base: Scenario) -> tuple[Parameter, ...]:
    """The tuner's searched keys around the base scenario: Mode 1's K joint by joint (its
    joints are decoupled loops, each with its own perturbation) and Mode 2's by a common scale,
    0.25x to 8x, T_max (0.5x to 4x), A_min (0.25x to 2x) and the dwell (1x to 6x)."""
    sw = base.switching
    return (
        *(Parameter(f"mode1.K_scale[{j}]", 0.25, 8.0, log=True) for j in range(len(base.mode1.K))),
        Parameter("mode2.K_scale", 0.25, 8.0, log=True),
        Parameter("switching.t_max", 0.5 * sw.t_max, 4.0 * sw.t_max, log=True),
        Parameter("switching.a_min", 0.25 * sw.a_min, 2.0 * sw.a_min, log=True),
        Parameter("switching.dwell_s", sw.dwell_s, 6.0 * sw.dwell_s, log=True),
    )


def tune(base: Scenario, *, strategies: Sequence[str] = ("sw", "dec", "cen"), generations: int = 6,
         population: int = 5, seed: int = 0, threads: int | None = None,
         weights: dict | None = None, echo: Callable[[str], None] | None = None) -> Outcome:
    """Gains and thresholds for ``base`` (any robot) minimizing :func:`tuning_cost` of its
    switched run, every strategy's checks kept (:func:`tune_parameters`)."""
    if "sw" not in strategies:
        raise InputError("tune judges the switched strategy: its strategies must include 'sw'")
    from .setup import build

    weights = check_weights(weights or {})
    limit = build(base).robot.torque_limit

    def cost(metrics_by_label, scenario):
        return tuning_cost(metrics_by_label, scenario, torque_limit=limit, **weights)

    search = Search(tune_parameters(base), tuple(strategies), generations, population, seed, threads)
    return minimize(base, search, cost, echo=echo)
