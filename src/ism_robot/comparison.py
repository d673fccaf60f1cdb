"""The paper's comparison: run strategies on one scenario, report Table II beside the paper's.

Computing apart from presenting: :func:`run_comparison` returns a JSON-ready report,
:func:`format_comparison` turns it into the text ``ism-robot compare`` prints. Each strategy's
entry in it is its metrics' JSON (:meth:`ism_robot.metrics.Metrics.to_json`) with its ``checks``;
what reads an entry's metrics reads them through :func:`metrics_of`.
"""

from __future__ import annotations

from dataclasses import replace
from typing import Sequence

from . import config as config_mod
from . import fit, paper
from .checks import assess
from .config import Scenario
from .metrics import WHOLE_RUN_ESTIMATES, Metrics, summarize, whole_run_estimates
from .results import Result, library_versions
from .robot import prismatic_joints
from .setup import build
from .simulate import Observer, simulate


def _fmt(value, spec: str) -> str:
    return "-" if value is None else format(value, spec)


def _pair(ours, theirs, spec: str) -> str:
    return f"{_fmt(ours, spec):>10} | {_fmt(theirs, spec):<9}"


# Scenarios whose runs are set beside the paper's Table II (the paper's and its robustness case).
PAPER_SCENARIOS = ("paper", "paper_coulomb")
PAPER_HORIZON_S = 10.0  # our reading of the paper's horizon (SPEC: not stated; 10 s covers the motion)


def format_entries(report: dict) -> list[str]:
    """Table II entry by entry: ours | paper, the ratio, its mark, and the reason of an entry beyond
    :data:`ism_robot.explain.BEYOND_FACTOR`."""
    names = {"e_rms": "e_RMS", "tau_rms": "tau_RMS", "h_dec_rms": "h_dec,RMS", "h_cen_rms": "h_cen,RMS"}
    from .explain import BEYOND_FACTOR, reason_text

    lines = ["", "Table II entry by entry (ratio = ours / paper; reasons computed from our run for entries beyond "
                 f"{BEYOND_FACTOR:g}x)"]
    for e in report["table_ii_entries"]:
        ratio = "-" if e["ratio"] is None else f"{e['ratio']:.3g}"
        lines.append(f"  {e['label']:4}{e['joint']:>2}  {names[e['column']]:10}{_pair(e['ours'], e['paper'], '.4g')}"
                     f"{ratio:>8}  {e['mark']:12} {reason_text(e)}".rstrip())
    lines.append("  " + fit.counts_line(report["table_ii_entries"]))
    return lines


def format_comparison(report: dict) -> str:
    """Table II side by side with the paper, entry by entry, then the per-strategy facts and checks."""
    with_paper = report["scenario"] in PAPER_SCENARIOS
    lines = [
        f"Scenario '{report['scenario']}': horizon {report['horizon_s']:g} s, T = {report['sample_time_s']} s, "
        f"seed {report['seed']}",
        "",
        "Table II: RMS per joint over the run, ours | paper" if with_paper else
        "RMS per joint over the run (the paper's Table II is for the 'paper' scenarios only)",
        f"{'':8}{'joint':>5}  {'e_RMS [rad]':^22} {'tau_RMS [N m]':^22} {'h_dec,RMS':^22} {'h_cen,RMS':^22}",
    ]
    specs = {"e_rms": ".3g", "tau_rms": ".5g", "h_dec_rms": ".5g", "h_cen_rms": ".3g"}
    keys = table_ii_keys(report)
    metrics = metrics_of(report)
    for label, m in metrics.items():
        theirs = paper.TABLE_II.get(label) if with_paper else None
        for j, row in enumerate(m.joints):
            ref = theirs[j] if theirs and j < len(theirs) else {}
            cells = " ".join(_pair(getattr(row, keys[k]), ref.get(k), spec) for k, spec in specs.items())
            lines.append(f"{label if j == 0 else '':8}{j + 1:>5}  {cells}")
    if report.get("prismatic_joints"):
        lines.append(f"joint(s) {', '.join(map(str, report['prismatic_joints']))} prismatic: e in m, tau in N, "
                     "h_cen in m/s^2 (the headers' units are the revolute joints')")
    if report.get("h_columns"):
        lines.append(f"h columns: {report['h_columns']} (switching.estimators = \"both\"); the paper's Table II does "
                     "not say which samples its h columns are over")
    read = reading_note(keys)
    if read:
        lines.append(f"note: Table II read as {read} (scenario section [table_ii])")
    if with_paper and report["horizon_s"] != PAPER_HORIZON_S:
        lines.append(f"note: the paper's values are over its run ({PAPER_HORIZON_S:g} s in our reading), ours over "
                     f"{report['horizon_s']:g} s: RMS values over different horizons")
    if with_paper:
        lines += format_entries(report)
    lines.append("")
    for label, entry in report["strategies"].items():
        m = metrics[label]
        switches = m.switch_times_s
        shown = switches if len(switches) <= 10 else switches[:8]
        when = ", ".join(f"{t:.3f}" for t in shown) if switches else "none"
        if len(shown) < len(switches):
            when += f", ... ({len(switches)} in all, see --json)"
        est, us = m.estimator_rel_error, m.controller_us_per_step
        lines += [
            f"{label}: {len(switches)} switch(es) at [{when}] s; Mode 1 share {100 * m.mode1_share:.1f} %; "
            f"wall {m.wall_s:.2f} s",
            "    peak |tau| per joint [N m]:      " + ", ".join(f"{x:.4g}" for x in m.peak_abs_tau),
            "    max |Sigma| after t0 per joint:  " + ", ".join(f"{x:.3g}" for x in m.max_abs_sigma_int),
            "    estimator error vs filtered h:   "
            + ", ".join(f"{mode} {_fmt(None if v is None else 100 * v, '.2f')} %" for mode, v in est.items())
            + "; vs the raw h (its sample-rate chattering included): "
            + ", ".join(f"{mode} {_fmt(None if v is None else 100 * v, '.0f')} %"
                        for mode, v in m.estimator_rel_error_raw.items()),
            "    controller time per step [us]:   " + (", ".join(f"{mode} {_fmt(v, '.2f')}" for mode, v in us.items())
                                                  if any(v is not None for v in us.values())
                                                  else "not measured by the fast engine (--engine reference)"),
            "    chattering, TV(tau) per s [N m/s]: " + ", ".join(f"{x:.3g}" for x in m.tau_total_variation_per_s),
            "    max |Sigma| / sliding band after the reaching phase: "
            + ", ".join(f"{mode} " + ("-" if r is None else "[" + ", ".join(f"{x:.2g}" for x in r) + "]")
                        for mode, r in m.sigma_band_ratio.items()),
        ]
        lines += sliding_lines(m)
        lines += [f"    warning: {w}" for w in entry["checks"]["warnings"]]
    return "\n".join(lines)


def table_ii_keys(report: dict) -> dict[str, str]:
    """Table II column -> the metric of ours it is read from, by the report's scenario
    (:func:`ism_robot.fit.metric_keys`)."""
    return fit.metric_keys(config_mod.from_dict(report["config"]).table_ii)


def metrics_of(report: dict) -> dict[str, Metrics]:
    """Label -> the metrics of each strategy of a report (its entries read back,
    :meth:`~ism_robot.metrics.Metrics.from_json`)."""
    return {label: Metrics.from_json(entry) for label, entry in report["strategies"].items()}


def reading_note(keys: dict[str, str]) -> str:
    """What a Table II reading other than the default reads each changed column from ("" for the
    default reading)."""
    default = fit.metric_keys()
    return ", ".join(f"{column} from {key}" for column, key in keys.items() if key != default[column])


def table_ii(report: dict, setup, results: dict) -> dict:
    """Table II entry by entry for a comparison's runs, read as ``setup``'s scenario says
    (its ``table_ii`` section), with the reasons of the far entries
    (:func:`ism_robot.explain.reasons`), their counts and the distance: the keys
    ``table_ii_entries``, ``table_ii_counts`` and ``table_ii_distance`` of the report."""
    from .explain import reasons

    table = reasons(report, setup, results)
    return {"table_ii_entries": table, "table_ii_counts": fit.counts(table), "table_ii_distance": fit.distance(table)}


def _joints(values, spec: str = ".2g") -> str:
    return "-" if values is None else "[" + ", ".join(_fmt(x, spec) for x in values) + "]"


def sliding_lines(metrics: Metrics) -> list[str]:
    """Sliding judged from t0: the reaching phase as its own figure, the band from t0 per mode,
    and the band beside its noise allowance (the band only for a full result's metrics)."""
    phase, band, noise = metrics.reaching_phase, metrics.sliding_band, metrics.band_noise
    lines = []
    if phase is not None:
        lines.append("    reaching phase per joint: ends at " + _joints(phase.duration_s, ".3g")
                     + " s, peak |Sigma| / band " + _joints(phase.peak_band_ratio, ".3g"))
        lines.append("    max |Sigma| / sliding band from t0: " + ", ".join(
            f"{m} {_joints(r)}" for m, r in metrics.sigma_band_ratio_from_t0.items()))
    if band is not None and noise is not None:
        lines.append("    sliding band (of it, the noise allowance): " + "; ".join(
            f"{m} {_joints(band[m], '.3g')} ({_joints(noise[m], '.3g')})" for m in ("mode1", "mode2")))
    return lines


# Registry-name suffix of a law variant -> the suffix of its label (sw_bl -> Sw-BL).
VARIANT_LABELS = {"_bl": "-BL", "_st": "-ST"}


def label(name: str) -> str:
    """The label a strategy is reported under, in text, tables and figure legends.

    The paper's strategies by its labels (``sw`` -> Sw, ``dec`` -> Dec, ``cen`` -> Cen), their
    law variants by the same with the law's initials (``sw_bl`` -> Sw-BL, ``cen_st`` -> Cen-ST),
    any other strategy (a plug-in) by its registry name.
    """
    by_name = {v: k for k, v in paper.LABELS.items()}
    if name in by_name:
        return by_name[name]
    for suffix, shown in VARIANT_LABELS.items():
        stem = name.removesuffix(suffix)
        if stem != name and stem in by_name:
            return by_name[stem] + shown
    return name


def labels(names: Sequence[str]) -> dict[str, str]:
    """Registry name -> the label it is reported under (:func:`label`)."""
    return {name: label(name) for name in names}


def run_comparison(
    scenario: Scenario,
    strategies: Sequence[str] = ("sw", "dec", "cen"),
    *,
    observers: Sequence[Observer] = (),
    keep_results: bool = False,
    engine: str = "reference",
) -> dict:
    """Run each strategy on the scenario; the report that ``ism-robot compare`` prints and writes.

    Parameters
    ----------
    scenario
        The scenario (the paper's by default in the CLI).
    strategies
        Registry names; the paper's are labelled Sw, Dec, Cen.
    observers
        Progress observers passed to each run.
    keep_results
        Also return the results, under the key ``"results"`` (label -> Result; not JSON).
    engine
        ``"reference"`` (measures the controller's compute time) or ``"fast"``.
    """
    setup = build(scenario)
    report = {
        "scenario": scenario.name,
        "horizon_s": scenario.horizon_s,
        "sample_time_s": scenario.sample_time_s,
        "seed": scenario.seed,
        "versions": library_versions(),
        "engine": engine,
        "config": config_mod.to_dict(scenario),
        "strategies": {},
        "paper": {"source": paper.SOURCE, "table_ii": paper.TABLE_II},
    }
    results: dict[str, Result] = {}
    whole_run = scenario.switching.estimators == "both"
    if whole_run:
        report["h_columns"] = WHOLE_RUN_ESTIMATES
    sliding = prismatic_joints(setup.robot.model)
    if sliding:
        report["prismatic_joints"] = sliding
    for name, label in labels(strategies).items():
        results[label] = simulate(setup, name, observers=observers, engine=engine)
        metrics = summarize(results[label])
        if whole_run:  # Table II's h columns from each loop's estimate over the run (Fig. 2's signals)
            estimates = whole_run_estimates(results[label])
            metrics = replace(metrics, joints=[
                replace(row, **{column: None if values is None else values[j] for column, values in estimates.items()})
                for j, row in enumerate(metrics.joints)])
        report["strategies"][label] = {**metrics.to_json(),
                                       "checks": assess(metrics, results[label].scenario, label=label)}
    if scenario.name in PAPER_SCENARIOS:
        report.update(table_ii(report, setup, results))
    if keep_results:
        report["results"] = results
    return report


