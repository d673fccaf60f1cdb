"""Readings of the paper: named sets of scenario changes, each with its source, and the table of
how close each brings our Table II to the paper's.

The paper leaves open how some of its printed equations and numbers are meant (Mode 1's torque
with or without gravity, the index, whether the actuator saturates, over which samples and of
which signal Table II's RMS values are taken, ...). Each reading is declared once here
(:data:`READINGS`): its changes to the package's defaults (dotted scenario keys, applied over
the reading it builds on), what they change and where in the paper the question comes from.
:func:`readings_table` runs them (Sw, Dec and Cen, in-process) and reports, per reading, the
entries within 2x / 3x / 10x, the distance (:func:`ism_robot.fit.distance`) and whether the
reading is admissible (:func:`ism_robot.checks.inadmissible`: sliding kept after the reaching
phase, no toggling, every estimator within its limit, in every run). Readings that differ only
in how Table II is read (the ``table_ii`` section) share their runs.

``ism-robot readings`` prints the table; ``ism-robot reproduce`` puts it in the report.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from typing import Callable, Mapping, Sequence

from . import config as config_mod
from .config import Scenario
from .errors import InputError


@dataclass(frozen=True)
class Reading:
    """One reading of the paper.

    Attributes
    ----------
    name
        How it is named (``ism-robot readings --only NAME``).
    changes
        Dotted scenario key -> value, over the scenario of ``based_on`` (the package's defaults
        if empty).
    what
        What the changes do, in words.
    source
        Where in the paper the question comes from (section, equation, figure, table).
    based_on
        The name of the reading these changes are applied over ("": the defaults).
    example
        The shipped scenario file that holds this reading ("" if none), for ``compare --config``.
    """

    name: str
    changes: Mapping[str, object] = field(default_factory=dict)
    what: str = ""
    source: str = ""
    based_on: str = ""
    example: str = ""


_SATURATION = {"actuator.name": "saturation", "actuator.anti_windup": True}

READINGS: tuple[Reading, ...] = (
    Reading("today", {}, "the package's defaults, unchanged (every setting and its source: ism-robot reproduce)",
            "the settings table: the paper's values, the identified model, the fit to Table II"),
    Reading("saturated", _SATURATION,
            "the torque saturates at the robot's limits, the ISM integral fed the applied control (anti-windup)",
            "Sections I and V: 'beneficial effects in terms of chattering and actuator saturation'; the paper "
            "reports no saturation", example="examples/saturated.toml"),
    Reading("gravity_compensated", {"mode1.gravity_feedforward": True, "switching.mode1_index": "rms"},
            "Mode 1's torque adds the controller model's gravity (tau = -B-bar Kr^-1 v + g_hat(q)) and Mode 1's "
            "index is the plain RMS of h_dec-hat",
            "Section III-A, eq. (6)-(8): Mode 1's torque is printed without a gravity term; Section V: the index is "
            "'the RMS value of the uncertainty estimates in both modes'", based_on="saturated",
            example="examples/gravity_compensated.toml"),
    Reading("plain_rms_index", {"switching.mode1_index": "rms"},
            "Mode 1's index is the plain RMS of h_dec-hat (ours discounts the static load g_hat)",
            "Section V and eq. (13): 'the RMS value of the uncertainty estimates in both modes'",
            example="examples/paper_as_printed.toml"),
    Reading("tau_after_10ms", {"table_ii.tau_rms": "after_10ms"},
            "Table II's tau_RMS leaves out the first 10 ms (the PD's kick at the initial error): a reporting choice",
            "Section V, Table II: over which samples the RMS is taken is not stated"),
    Reading("h_from_estimate", {"table_ii.h_columns": "estimate"},
            "Table II's h columns from the estimate h-hat instead of the filtered true h: a reporting choice",
            "Section V, Table II ('the RMS values ... of the uncertainties') and Fig. 2, which draws h-hat"),
    Reading("initial_mode_2", {"switching.initial_mode": 2},
            "Sw starts in Mode 2 (the centralized loop)",
            "Section III-C and Fig. 2: the mode Sw starts in is not stated"),
    Reading("both_loops", {"switching.estimators": "both"},
            "both ISM loops run at every sample, the inactive one fed the control the applied torque realises, "
            "and Table II's h columns are each loop's estimate over the whole run (ours: the active loop only, "
            "the incoming one restarted at Sigma = 0)",
            "Fig. 1 (both ISM blocks feed the switching block) and Fig. 2 (h_dec-hat and h_cen-hat over the "
            "whole run)", example="examples/both_loops.toml"),
    Reading("coulomb_friction", {"plant.coulomb_friction": True, "plant.substeps": 4},
            "the identified Coulomb friction in the plant and (scaled by the mismatch) in n-hat, Table I's gains; "
            "4 integration substeps a sample (the friction is stiff near rest)",
            "Section II, eq. (2)-(3): 'the static friction ... is not considered'"),
    Reading("gravity_compensated_tau_after_10ms", {"table_ii.tau_rms": "after_10ms"},
            "gravity_compensated, with Table II's tau_RMS after the first 10 ms",
            "as gravity_compensated and tau_after_10ms", based_on="gravity_compensated"),
    Reading("gravity_compensated_h_from_estimate", {"table_ii.h_columns": "estimate"},
            "gravity_compensated, with Table II's h columns from h-hat",
            "as gravity_compensated and h_from_estimate", based_on="gravity_compensated"),
    Reading("gravity_compensated_fitted",
            {"noise.q_std": 4.888e-05, "noise.dq_std": 0.003901, "mismatch.friction_scale": 0.6215,
             "mode1.mu_s": 0.09091, "mode2.mu_s": 0.02771, "switching.dwell_s": 0.08193, "switching.window_s": 0.1013},
            "gravity_compensated with the unpublished settings (noise, friction mismatch, mu, dwell, index window) "
            "refitted to it: 'ism-robot fit --config examples/gravity_compensated.toml' (search seed 0, 245 "
            "evaluations, fitted on 20 entries, 2026-12-19), its values to 4 digits",
            "the settings the paper does not give (Section V: noise injected, n-hat 'a quite accurate replica')",
            based_on="gravity_compensated"),
    Reading("gravity_compensated_initial_mode_2", {"switching.initial_mode": 2},
            "gravity_compensated, Sw starting in Mode 2", "as gravity_compensated and initial_mode_2",
            based_on="gravity_compensated"),
)
"""Every reading, in the order the table lists them."""

BY_NAME = {r.name: r for r in READINGS}


def reading(name: str) -> Reading:
    """A reading by name (``InputError`` naming the known ones otherwise)."""
    if name not in BY_NAME:
        raise InputError(f"unknown reading '{name}'; known: {', '.join(BY_NAME)}")
    return BY_NAME[name]


def all_changes(r: Reading) -> dict:
    """Every change of a reading over the package's defaults: those of the readings it builds
    on, then its own."""
    base = all_changes(reading(r.based_on)) if r.based_on else {}
    return {**base, **r.changes}


def scenario_of(r: Reading, *, horizon_s: float | None = None, seed: int | None = None) -> Scenario:
    """The scenario of a reading: the package's defaults with :func:`all_changes`, and the
    horizon and seed if given."""
    changes = dict(all_changes(r))
    if horizon_s is not None:
        changes["horizon_s"] = horizon_s
    if seed is not None:
        changes["seed"] = seed
    return Scenario().with_changes(changes)


def run_key(scenario: Scenario) -> str:
    """What the runs of a scenario depend on: everything but how Table II is read."""
    table = config_mod.to_dict(scenario)
    table.pop("table_ii")
    return json.dumps(table, sort_keys=True)


def admissibility(report: dict) -> list[str]:
    """Why a comparison's runs cannot stand for the paper's scheme, one string per failing run
    prefixed by its label (empty: every run admissible): each run's metrics judged against the
    report's scenario (``config``), as ``compare`` judged them."""
    from .checks import inadmissible, judge
    from .comparison import metrics_of

    return [f"{label}: " + "; ".join(why) for label, metrics in metrics_of(report).items()
            if (why := inadmissible(judge(metrics, report["config"])))]


def select(names: Sequence[str] | None) -> list[Reading]:
    """The readings named (all of them for ``None``), in the table's order."""
    if names is None:
        return list(READINGS)
    wanted = [reading(n).name for n in names]
    return [r for r in READINGS if r.name in wanted]


def readings_table(names: Sequence[str] | None = None, *, horizon_s: float | None = None, seed: int | None = None,
                   engine: str = "fast", observers: Sequence = (),
                   echo: Callable[[str], None] | None = None) -> dict:
    """Run the readings and set each one's Table II beside the paper's.

    Parameters
    ----------
    names
        Readings to run (:data:`READINGS` names; ``None``: all).
    horizon_s, seed
        Override every reading's horizon and seed (the defaults: the paper's 10 s, seed 0).
    engine
        The engine of the runs (``"fast"``: compiled, in-process).
    observers
        Progress observers passed to each run.
    echo
        Called with one line as each reading's runs start.

    Returns
    -------
    dict
        ``horizon_s``, ``seed``, ``engine``, ``readings`` (one row per reading: ``name``,
        ``what``, ``source``, ``based_on``, ``example``, ``changes`` (all of them over the
        defaults), ``counts`` (:func:`ism_robot.fit.counts`), ``distance``, ``admissible``,
        ``inadmissible`` (why not, per run), ``sw_switches``) and ``best_admissible`` (the name
        of the admissible reading with the most entries within 2x, then the smallest distance;
        ``None`` if no reading is admissible).
    """
    from .comparison import metrics_of, run_comparison, table_ii
    from .setup import build

    chosen = select(names)
    scenarios = {r.name: scenario_of(r, horizon_s=horizon_s, seed=seed) for r in chosen}
    groups: dict[str, list[Reading]] = {}
    for r in chosen:
        groups.setdefault(run_key(scenarios[r.name]), []).append(r)
    rows: dict[str, dict] = {}
    for members in groups.values():
        first = scenarios[members[0].name]
        if echo is not None:
            echo(f"reading {', '.join(r.name for r in members)}: running Sw, Dec and Cen over {first.horizon_s:g} s")
        report = run_comparison(first, ("sw", "dec", "cen"), observers=observers, keep_results=True, engine=engine)
        results = report.pop("results")
        metrics = metrics_of(report)
        why = admissibility(report)
        for r in members:
            s = scenarios[r.name]
            table = report if s == first else table_ii(report, build(s), results)
            rows[r.name] = {
                "name": r.name, "what": r.what, "source": r.source, "based_on": r.based_on, "example": r.example,
                "changes": all_changes(r), "counts": table["table_ii_counts"],
                "distance": table["table_ii_distance"], "admissible": not why, "inadmissible": why,
                "sw_switches": metrics["Sw"].n_switches,
            }
        del results
    ordered = [rows[r.name] for r in chosen]
    return {"horizon_s": scenarios[chosen[0].name].horizon_s, "seed": scenarios[chosen[0].name].seed,
            "engine": engine, "readings": ordered, "best_admissible": best_admissible(ordered)}


def best_admissible(rows: Sequence[dict]) -> str | None:
    """The admissible reading with the most entries within 2x, then the smallest distance (an
    undetermined distance last); ``None`` if none is admissible."""
    fine = [r for r in rows if r["admissible"]]
    if not fine:
        return None
    return min(fine, key=lambda r: (-r["counts"]["within_2x"],
                                    r["distance"] if r["distance"] is not None else float("inf")))["name"]


def _distance(row: dict) -> str:
    return "undetermined" if row["distance"] is None else f"{row['distance']:.3f}"


def _admissible(row: dict) -> str:
    return "yes" if row["admissible"] else "no: " + " / ".join(row["inadmissible"])


def _changes(row: dict) -> str:
    return ", ".join(f"{k} = {json.dumps(v)}" for k, v in row["changes"].items()) or "none"


def table_rows(table: dict) -> list[list[str]]:
    """The readings table as rows of text: reading, within 2x / 3x / 10x, distance, admissible,
    Sw's switches, what it changes (and its keys), source."""
    out = []
    for row in table["readings"]:
        c = row["counts"]
        best = " (best admissible)" if row["name"] == table["best_admissible"] else ""
        example = f"; {row['example']}" if row["example"] else ""
        out.append([row["name"] + best, f"{c['within_2x']} / {c['within_3x']} / {c['within_10x']} of {c['entries']}",
                    _distance(row), _admissible(row), str(row["sw_switches"]),
                    f"{row['what']} ({_changes(row)}{example})", row["source"]])
    return out


HEADER = ["reading", "within 2x / 3x / 10x", "distance", "admissible", "Sw switches", "what it changes", "source"]


def title(table: dict) -> str:
    """The table's one-line title: what was run."""
    return (f"Readings of the paper: Table II under each (Sw, Dec, Cen over {table['horizon_s']:g} s, seed "
            f"{table['seed']}; ism-robot readings)")


def format_table(table: dict) -> str:
    """The readings table as ``ism-robot readings`` prints it."""
    lines = [title(table), ""]
    for row, text in zip(table["readings"], table_rows(table)):
        lines.append(f"{text[0]}: {text[1]} entries within 2x / 3x / 10x, distance {text[2]}; admissible: {text[3]}; "
                     f"Sw {text[4]} switch(es)")
        lines.append(f"    changes: {text[5]}")
        lines.append(f"    source: {text[6]}")
    best = table["best_admissible"]
    lines += ["", f"best admissible reading: {best}" if best else "no reading is admissible",
              "distance = mean |log10(ours / paper)| over Table II's entries; admissible = in every run sliding kept "
              "after the reaching phase, no toggling, every estimator within its limit"]
    return "\n".join(lines)
