"""Is a run what it claims? Sliding after the reaching phase, the existence condition K > |h|
along the run, a switching rule that toggles, and an estimator that follows h.

The band Sigma is judged against is a model bound (:func:`ism_robot.analysis.band.sliding_band`);
this module judges one run from its metrics (:func:`judge`, written once for ``compare``,
``sweep`` and the design's closed-loop check) and words the judgement (:func:`assess`,
:func:`inadmissible`).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .analysis.model import index_period_samples
from .metrics import MODES, Metrics, metric_rows, reaching_of

MODE_NAMES = {"mode1": "Mode 1", "mode2": "Mode 2"}
ESTIMATOR_LIMIT = 0.25  # relative error of h_hat against F[h] while sliding beyond which it is broken


def run_bounds(setup, limit: np.ndarray, band: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """What the streaming metrics need to judge one run of ``setup``
    (:func:`ism_robot.metrics.metric_rows`), from the torque limits and the sliding band of the
    laws the run's strategy runs (:func:`ism_robot.analysis.laws.strategy_band`)."""
    return metric_rows(setup.n_steps, setup.dt, setup.scenario.checks.reaching_s, limit, band, setup.robot.nv)


def toggles(switch_times: list[float], dwell_s: float, dt: float, index_period_s: float = 0.0) -> int:
    """Switches that come at the first decision the dwell allows, or earlier: a rule that decides
    as soon as it is allowed to, again and again.

    The block evaluates the index every ``index_period_s`` (rounded to whole samples, at least
    one), so its first decision after the dwell can come up to one period later; a gap of one
    dwell, one period and two samples or less is a toggle. (Without the period, a dwell of
    23.85 ms with the 1 ms period gave gaps of 24.05 ms that were not counted: 229 switches, 0
    toggles.)
    """
    gaps = np.diff(np.asarray(switch_times, dtype=float))
    return int(np.count_nonzero(gaps <= toggle_gap(dwell_s, dt, index_period_s)))


def toggle_gap(dwell_s: float, dt: float, index_period_s: float = 0.0) -> float:
    """The longest gap between two switches that :func:`toggles` counts: one dwell, one index
    period (whole samples, at least one; none for older files without a period) and two samples."""
    every = index_period_samples(index_period_s, dt) if index_period_s > 0 else 0
    return dwell_s + every * dt + 2 * dt


@dataclass(frozen=True)
class Finding:
    """One failed check of a run.

    Attributes
    ----------
    check
        ``"sliding"`` (max |Sigma| beyond the band after the reaching phase), ``"gain"``
        (K <= sup|F[h]| there), ``"toggling"``, ``"estimator"`` (more than
        :data:`ESTIMATOR_LIMIT` off the filtered h while sliding) or ``"no_data"`` (no sample
        after the reaching phase: nothing was judged, so the run cannot pass).
    mode
        ``"mode1"`` or ``"mode2"`` (``None`` for ``"toggling"``).
    joint
        From 1 (``None`` for ``"toggling"`` and ``"estimator"``).
    value
        What was measured: max |Sigma| / band, sup|F[h]|, the number of toggles, the
        estimator's relative error, or the horizon (s, ``"no_data"``).
    bound
        What it was measured against: 1 (the band), K, the dwell (s), :data:`ESTIMATOR_LIMIT`,
        or the reaching phase (s, ``"no_data"``).
    """

    check: str
    mode: str | None = None
    joint: int | None = None
    value: float = 0.0
    bound: float = 0.0

    def to_row(self) -> dict:
        """The finding as one flat, JSON-ready row (a table of findings has these columns)."""
        return {"check": self.check, "mode": self.mode, "joint": self.joint, "value": self.value, "bound": self.bound}


@dataclass(frozen=True)
class Judgement:
    """The checks of one run (:func:`judge`).

    Attributes
    ----------
    sliding_kept, gain_ok
        Per mode, per joint, or ``None`` for a mode not used after the reaching phase.
    toggles
        Switches at the first decision the dwell allowed (:func:`toggles`).
    findings
        What failed, in the order the warnings list it: per mode its sliding then its gain
        findings by joint, then the toggling, then the estimators.
    """

    sliding_kept: dict[str, list[bool] | None]
    gain_ok: dict[str, list[bool] | None]
    toggles: int
    findings: list[Finding] = field(default_factory=list)

    def of(self, *checks: str) -> list[Finding]:
        """The findings of the named checks, in order."""
        return [f for f in self.findings if f.check in checks]

    @property
    def failed(self) -> bool:
        """Whether a check failed (not only "not judged": a run too short to be judged failed nothing)."""
        return any(f.check != "no_data" for f in self.findings)

    def to_json(self, scenario: dict, *, label: str = "") -> dict:
        """The judgement as ``compare --json`` stores it under ``checks``: ``sliding_kept``,
        ``gain_ok``, ``toggles``, ``warnings`` (:func:`warning_lines`, prefixed by ``label``;
        ``scenario``: the run's, as a dict) and ``failed``, whether a check failed (not only
        "not judged")."""
        return {"sliding_kept": self.sliding_kept, "gain_ok": self.gain_ok, "toggles": self.toggles,
                "warnings": warning_lines(self, scenario, label=label), "failed": self.failed}


def judge(metrics: Metrics, scenario: dict) -> Judgement:
    """The checks of one run from its metrics and its scenario (as stored in the result).

    Parameters
    ----------
    metrics
        :func:`ism_robot.metrics.summarize` of the run (its ``sigma_band_ratio``,
        ``sup_abs_filtered_h``, ``switch_times_s`` and ``estimator_rel_error``).
    scenario
        The scenario as a dict (``Result.scenario``; an older file without
        ``switching.index_period_s`` counts no period).
    """
    sliding_kept, gain_ok, findings = {}, {}, []
    for mode in MODES:
        ratio, sup = metrics.sigma_band_ratio[mode], metrics.sup_abs_filtered_h[mode]
        if ratio is None:
            sliding_kept[mode] = gain_ok[mode] = None
            continue
        K = scenario[mode]["K"]
        sliding_kept[mode] = [r <= 1.0 for r in ratio]
        gain_ok[mode] = [k > h for k, h in zip(K, sup)]
        findings += [Finding("sliding", mode, j + 1, r, 1.0) for j, r in enumerate(ratio) if r > 1.0]
        findings += [Finding("gain", mode, j + 1, h, k) for j, (k, h) in enumerate(zip(K, sup)) if not k > h]
    if all(kept is None for kept in sliding_kept.values()):
        # A horizon within the reaching phase: no sample judged, so no check passed either.
        findings.append(Finding("no_data", value=float(scenario["horizon_s"]), bound=reaching_of(scenario)))
    switching = scenario["switching"]
    toggled = toggles(metrics.switch_times_s, switching["dwell_s"], scenario["sample_time_s"],
                      switching.get("index_period_s", 0.0))  # older files: no period
    if toggled:
        findings.append(Finding("toggling", value=toggled, bound=switching["dwell_s"]))
    findings += estimator_findings(metrics)
    return Judgement(sliding_kept, gain_ok, toggled, findings)


def assess(metrics: Metrics, scenario: dict, *, label: str = "") -> dict:
    """The checks of one run (:func:`judge`), with a warning line for each failed one but the
    estimators'.

    Returns
    -------
    dict
        ``sliding_kept`` (per mode, per joint, or ``None`` for a mode not used after the
        reaching phase), ``gain_ok`` (K > sup|F[h]| after the reaching phase, likewise),
        ``toggles`` (int), ``warnings`` (one line each, naming strategy, mode and joint) and
        ``failed`` (:meth:`Judgement.to_json`).
    """
    return judge(metrics, scenario).to_json(scenario, label=label)


def warning_lines(judged: Judgement, scenario: dict, *, label: str = "") -> list[str]:
    """One line per sliding, gain or toggling finding of ``judged``, prefixed by ``label``."""
    prefix = f"{label}: " if label else ""
    reaching = reaching_of(scenario)
    lines = []
    for f in judged.of("no_data", "sliding", "gain", "toggling"):
        if f.check == "no_data":
            lines.append(f"{prefix}{no_data_text(f)}")
        elif f.check == "sliding":
            lines.append(f"{prefix}sliding lost in {MODE_NAMES[f.mode]} on joint {f.joint} after the reaching phase "
                         f"(t > {reaching:g} s): max |Sigma| is {f.value:.3g} x the discrete band")
        elif f.check == "gain":
            lines.append(f"{prefix}K <= sup|h| in {MODE_NAMES[f.mode]} on joint {f.joint} after the reaching phase: "
                         f"K = {f.bound:.4g}, sup|F[h]| = {f.value:.4g}")
        else:
            lines.append(f"{prefix}the switching rule toggled: {f.value} switch(es) at the first "
                         f"decision the dwell ({f.bound * 1e3:.3g} ms) allowed after the previous one")
    return lines


def no_data_text(finding: Finding) -> str:
    """The words of a ``"no_data"`` finding: what was not judged and why."""
    return (f"not verified: no sample after the reaching phase (the horizon, {finding.value:g} s, is within "
            f"checks.reaching_s = {finding.bound:g} s), so sliding, K and the estimators were not judged")


INADMISSIBLE = ("no_data", "sliding", "toggling", "estimator")
"""The checks whose failure makes a run inadmissible (:func:`inadmissible`): a finding of the gain
check alone does not (K <= sup|F[h]| with sliding kept is a margin, not a loss)."""


def inadmissible(judged: Judgement) -> list[str]:
    """Why a run cannot stand for the paper's scheme (empty if it can): its findings of the
    :data:`INADMISSIBLE` checks (:func:`judge`), that is nothing judged (no sample after the
    reaching phase), sliding lost after it, the rule toggling, or an estimator more than
    :data:`ESTIMATOR_LIMIT` off the filtered true h while sliding."""
    reasons = []
    for check in INADMISSIBLE:
        found = judged.of(check)
        if check == "no_data" and found:
            reasons.append("not judged: no sample after the reaching phase")
        elif check == "sliding":
            for mode in dict.fromkeys(f.mode for f in found):
                reasons.append(f"sliding lost in {mode} on joint(s) {[f.joint for f in found if f.mode == mode]}")
        elif check == "toggling":
            reasons += [f"the rule toggled {f.value} time(s)" for f in found]
        elif check == "estimator":
            reasons += [f"{f.mode} estimator {100 * f.value:.0f} % off" for f in found]
    return reasons


def estimator_findings(metrics: Metrics) -> list[Finding]:
    """The modes whose estimator is more than :data:`ESTIMATOR_LIMIT` off the filtered true h."""
    return [Finding("estimator", mode, value=error, bound=ESTIMATOR_LIMIT)
            for mode, error in metrics.estimator_rel_error.items()
            if error is not None and error > ESTIMATOR_LIMIT]
