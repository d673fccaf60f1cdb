"""Gain checks from the model: how large is h along the reference, is K > sup|h|?

Along perfect tracking (q = q_ref, dq = dq_ref, ddq = ddq_ref) the perturbations of the two
modes have closed forms (:func:`ism_robot.analysis.model.perturbation_along_reference`). Their
suprema are the existence condition of sliding, K > sup|h| (Section IV). They leave out
the transient from the initial error and the noise, so a margin is added on top.

What :func:`gain_check` and :func:`design` compute is a proposal from the model along perfect
tracking; :func:`verified_design` runs it in closed loop (Sw, Dec, Cen, the checks of
``compare``), repairs what fails from what the runs measured, and says whether it passed. With
the paper's fitted noise and mismatch the proposal's Mode-2 K lost sliding on Cen's joint 2
(max |Sigma| 71x the band: the initial error's transient lifts sup|F[h]| to 0.58 against a
K of 0.18), which the check catches and the repair fixes.

When the controller model is the plant's (no mass error, and no friction to scale, as with the
UR5's URDF), h_cen along perfect tracking is ddq_ref itself; a move in which every joint goes
the same distance in the same time then gives the same sup|h_cen| (and, in closed loop, the same
h_cen,RMS) on every joint. Not a bug in h: a scenario with nothing for Mode 2 to reject beyond
the reference's acceleration.
"""

from __future__ import annotations

import copy
from dataclasses import asdict, dataclass, replace

import numpy as np

from . import checks, config, paper
from .analysis.laws import switching_indices_along_reference
from .analysis.model import mass_matrices_along_reference, mode1_coupling, perturbation_along_reference
from .errors import InputError, SimulationError
from .metrics import SETTLE_MU, summarize
from .setup import Setup, build
from .simulate import simulate


MAX_MARGIN = 100.0
"""The largest design margin taken: K at most 101 sup|h| (beyond, the switching term's chattering,
K T a sample, swamps what it rejects, and at 1e300 the torques overflow)."""


def check_margin(margin) -> float:
    """The design margin: a finite number from 0 to :data:`MAX_MARGIN` (K = (1 + margin) sup|h|)."""
    import math

    if (isinstance(margin, bool) or not isinstance(margin, (int, float)) or not math.isfinite(margin)
            or not 0 <= margin <= MAX_MARGIN):
        raise InputError(f"margin (--margin) must be a finite number from 0 to {MAX_MARGIN:g} "
                         f"(K = (1 + margin) sup|h|), got {margin!r}")
    return float(margin)


def with_margin(sup_abs_h, margin: float) -> np.ndarray:
    """(1 + margin) sup|h|: the existence condition K > sup|h| with the design's margin, per joint."""
    return (1 + margin) * np.asarray(sup_abs_h, dtype=float)


def gain_check(setup: Setup, *, margin: float = 0.3) -> dict[str, dict[str, list[float]]]:
    """sup|h| per joint and mode along the reference, the configured K, and (1 + margin) sup|h|.

    Returns
    -------
    dict
        For ``"mode1"`` and ``"mode2"``: ``sup_abs_h``, ``K``, ``K_suggested`` and ``ok``
        (K > sup|h|), one entry per joint.
    """
    margin = check_margin(margin)
    h = perturbation_along_reference(setup)
    out = {}
    for mode in ("mode1", "mode2"):
        sup = np.max(np.abs(h[mode]), axis=0)
        K = np.asarray(getattr(setup.scenario, mode).K)
        out[mode] = {
            "sup_abs_h": sup.tolist(),
            "K": K.tolist(),
            "K_suggested": with_margin(sup, margin).tolist(),
            "ok": (K > sup).tolist(),
        }
    return out


def _mode1_pd(setup: Setup, masses: list[np.ndarray]) -> tuple[float, float]:
    """Mode-1 PD gains: the scenario's, with KD lowered where the sampled loop would ring.

    With the constant nominal inertia B-bar the fast closed-loop rates of the decentralized loop
    are KD times the eigenvalues of B(q)^-1 B-bar; semi-implicit Euler at step T follows them
    without oscillation while T KD lambda_max <= 1. KP keeps the scenario's KP / KD (the slow
    pole, 5 rad/s in the paper). ``masses``: B(q) along the reference.
    """
    cfg = setup.scenario.mode1
    # The eigenvalues of B^-1 B-bar: those of the coupling Kr B^-1 B-bar Kr^-1, a similar matrix.
    lam = max(float(np.max(np.abs(np.linalg.eigvals(mode1_coupling(B, setup.robot.gear_ratio, setup.nominal_inertia)))))
              for B in masses)
    kd = min(cfg.kd, 1.0 / (setup.dt * lam))
    return cfg.kp * kd / cfg.kd, kd


def _mode1_gains(setup: Setup, masses: list[np.ndarray], needed: np.ndarray) -> tuple[np.ndarray, float]:
    """Mode-1 K with the joints' coupling through their own switching.

    In Mode 1 each joint's sign law enters every joint's Sigma through
    M(q) = Kr B(q)^-1 B-bar Kr^-1 (identity only if B = B-bar): dSigma/dt = M u_ISM + h. Sliding
    on every joint is guaranteed when K_j M_jj - sum_i |M_ji| K_i exceeds what the joint must
    reject, for all q along the reference: K = D^-1 (needed + O K), D = min diag M, O = max
    |off-diagonal M|, which has a positive solution when the spectral radius of D^-1 O is below
    1 (diagonal dominance; 0.58 on the geared SMART3-S2). Above 1, as on direct-drive arms, no
    constant K guarantees it: the needed K is returned unchanged with the radius, to report.
    ``masses``: B(q) along the reference.
    """
    n = setup.robot.nv
    D, O = np.full(n, np.inf), np.zeros((n, n))
    for B in masses:
        M = mode1_coupling(B, setup.robot.gear_ratio, setup.nominal_inertia)
        D = np.minimum(D, np.diag(M))
        O = np.maximum(O, np.abs(M - np.diag(np.diag(M))))
    R = O / D[:, None]
    rho = float(np.max(np.abs(np.linalg.eigvals(R)))) if n > 1 else 0.0
    if rho >= 1.0 or np.any(D <= 0):
        return needed, rho
    return np.linalg.solve(np.eye(n) - R, needed / D), rho


SETTLED = float(np.exp(-SETTLE_MU))  # share of a restart transient left when the rule may first decide
ARTEFACT_SHARE = 0.1  # Mode 1's restart artefact may be at most this share of T_max at that time


def restart_residual(t: float, mu: float, window: float) -> float:
    """Share of a restart transient still in the switching index ``t`` after a switch.

    At a switch the incoming loop's estimator restarts from h_hat = 0 and settles with time
    constant ``mu``; the index smoothed over ``window`` restarts at its first raw value and
    follows with that lag. A step through the two lags leaves
    (w e^(-t/w) - mu e^(-t/mu)) / (w - mu) of itself (e^(-t/mu) without a window, and
    (1 + t/mu) e^(-t/mu) when w = mu), decreasing in t.
    """
    if window <= 0:
        return float(np.exp(-t / mu))
    if abs(window - mu) <= 1e-9 * mu:
        return float((1 + t / mu) * np.exp(-t / mu))
    return float((window * np.exp(-t / window) - mu * np.exp(-t / mu)) / (window - mu))


def settling_dwell(mu: float, window: float, restart_index: float, t_max: float) -> float:
    """The dwell after which the rule decides on a settled index, not on the restart.

    Two things are left of a restart when the rule may first decide: the estimate is short of
    h by :func:`restart_residual` (at most :data:`SETTLED`, e^-5, as after 5 mu without a
    window), and Mode 1's gravity-corrected index reads, until h_hat has risen to the gravity
    load, up to ``restart_index`` (that index at h_hat = 0, along the reference) times the
    residual, which must stay within :data:`ARTEFACT_SHARE` of T_max. Without this, a 24-ms
    dwell under the paper's 50-ms index window switched on the restart itself (229 switches in
    10 s), and on the UR5 (no window) e^-5 of a gravity index of 12 is already T_max.
    """
    target = SETTLED if restart_index <= 0 else min(SETTLED, ARTEFACT_SHARE * t_max / restart_index)
    lo, hi = 0.0, 5.0 * (mu + max(window, 0.0))
    while restart_residual(hi, mu, window) > target:
        hi *= 2.0
    for _ in range(60):  # bisection: the residual decreases in t
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if restart_residual(mid, mu, window) > target else (lo, mid)
    return hi


@dataclass(frozen=True)
class Design:
    """Gains, filter constant and thresholds designed from the model (:func:`design`), or a
    design repaired from closed-loop runs (:func:`verified_design`).

    Attributes
    ----------
    mode1_kp, mode1_kd
        Mode 1's nominal PD gains KP (1/s^2) and KD (1/s).
    mode1_K, mode2_K
        Each mode's ISM gain K per joint, rad/s^2 (Mode 1's on the motor side).
    mu_s
        The equivalent-control filter's time constant mu of both modes, s.
    dwell_s
        The switching rule's dwell, s.
    t_max, a_min
        The thresholds T_max of the Mode-1 index and A_min of the Mode-2 index, rad/s^2.
    toggle_free_along_reference
        Wherever the Mode-2 index is below A_min along perfect tracking, the Mode-1 index is
        below T_max (a closed loop can still toggle, which :func:`verified_design` checks).
    mode1_restart_index
        The largest Mode-1 index along the reference with h_hat = 0 (a restart), rad/s^2.
    mode2_h_is_reference_acceleration
        The controller model is the plant's along the reference, so h_cen = ddq_ref.
    mode1_coupling
        Spectral radius of the coupling of the joints' switching in Mode 1 (:func:`_mode1_gains`).
    margin
        K = (1 + margin) sup|h|.
    sup_abs_h
        Per mode, sup|h| per joint along perfect tracking, rad/s^2.
    index_range
        Per mode, [min, max] of the switching index along perfect tracking, rad/s^2.
    """

    mode1_kp: float
    mode1_kd: float
    mode1_K: list[float]
    mode2_K: list[float]
    mu_s: float
    dwell_s: float
    t_max: float
    a_min: float
    toggle_free_along_reference: bool
    mode1_restart_index: float
    mode2_h_is_reference_acceleration: bool
    mode1_coupling: float
    margin: float
    sup_abs_h: dict[str, list[float]]
    index_range: dict[str, list[float]]

    @property
    def mode1_sliding_guaranteed(self) -> bool:
        """Whether the model guarantees Mode-1 sliding: the coupling's spectral radius below 1."""
        return bool(self.mode1_coupling < 1.0)

    def K(self, mode: str) -> list[float]:
        """The ISM gains of ``mode`` (``"mode1"`` or ``"mode2"``)."""
        return {"mode1": self.mode1_K, "mode2": self.mode2_K}[mode]

    def to_json(self) -> dict:
        """The design as a JSON-ready dict: a key per attribute, with ``toggle_free`` (the older
        name of ``toggle_free_along_reference``) and ``mode1_sliding_guaranteed`` after the keys
        they come from."""
        out = {}
        for key, value in asdict(self).items():
            out[key] = value
            if key == "toggle_free_along_reference":
                out["toggle_free"] = value
            elif key == "mode1_coupling":
                out["mode1_sliding_guaranteed"] = self.mode1_sliding_guaranteed
        return out


def design(setup: Setup, *, margin: float = 0.3) -> Design:
    """Gains, filter constant and thresholds designed from the model along the reference.

    - Mode-1 PD: see :func:`_mode1_pd` (the paper's gains where they are safe);
    - K per mode and joint: (1 + margin) sup|h| along perfect tracking (the existence
      condition K > sup|h| with a margin for noise and the tracking error), in Mode 1 raised for
      the joints' coupling (:func:`_mode1_gains`);
    - mu: the geometric mean of 20 T (enough samples to average the switching) and
      min blend time / 20 (fast enough not to distort the reference's accelerations);
    - T_max: half the largest Mode-1 index along the reference (the cruise of the slowest
      joints stays below it, the demanding phases above); A_min: a quarter of the largest
      Mode-2 index. The design then checks that the rule does not toggle along the reference:
      wherever the Mode-2 index is below A_min the Mode-1 index must be below T_max
      (``toggle_free_along_reference``; a closed loop can still toggle, which
      :func:`verified_design` checks);
    - the dwell: long enough for the index to have settled from a restart
      (:func:`settling_dwell`, with the scenario's index window), at least 5 mu.

    This is a proposal from the model along perfect tracking; :func:`verified_design` checks
    it in closed-loop runs and repairs what fails.

    Returns
    -------
    Design
        The proposal (:meth:`Design.to_json`: JSON-ready).
    """
    margin = check_margin(margin)
    h = perturbation_along_reference(setup)
    masses = mass_matrices_along_reference(setup, h["t"])
    kp1, kd1 = _mode1_pd(setup, masses)
    sup1, sup2 = np.max(np.abs(h["mode1"]), axis=0), np.max(np.abs(h["mode2"]), axis=0)
    floor = 1e-3  # a joint the motion never disturbs still needs a positive gain
    K2 = np.maximum(with_margin(sup2, margin), floor)
    K1, rho = _mode1_gains(setup, masses, np.maximum(with_margin(sup1, margin), floor))
    blends = setup.reference.blend_time
    min_blend = float(np.min(blends[blends > 0])) if np.any(blends > 0) else setup.scenario.horizon_s
    mu = float(np.sqrt(20 * setup.dt * min_blend / 20))
    mu = max(mu, 20 * setup.dt)
    index1, index2 = switching_indices_along_reference(setup, h)
    t_max, a_min = 0.5 * float(np.max(index1)), 0.25 * float(np.max(index2))
    toggle_free = bool(np.all(index1[index2 < a_min] < t_max))
    restarted = {"t": h["t"], "mode1": np.zeros_like(h["mode1"]), "mode2": h["mode2"]}
    restart_index = float(np.max(switching_indices_along_reference(setup, restarted)[0]))
    dwell = settling_dwell(mu, setup.scenario.switching.window_s, restart_index, t_max)
    # With the plant's model in the controller, h_cen is the reference's acceleration only.
    _, _, ddq_ref = setup.reference.sample(h["t"])
    scale = max(float(np.max(np.abs(h["mode2"]))), 1e-12)
    exact_model = bool(np.max(np.abs(h["mode2"] - ddq_ref)) <= 1e-9 * scale)
    return Design(
        mode1_kp=kp1, mode1_kd=kd1, mode1_K=K1.tolist(), mode2_K=K2.tolist(), mu_s=mu, dwell_s=dwell, t_max=t_max,
        a_min=a_min, toggle_free_along_reference=toggle_free, mode1_restart_index=restart_index,
        mode2_h_is_reference_acceleration=exact_model, mode1_coupling=rho, margin=margin,
        sup_abs_h={"mode1": sup1.tolist(), "mode2": sup2.tolist()},
        index_range={"mode1": [float(index1.min()), float(index1.max())],
                     "mode2": [float(index2.min()), float(index2.max())]},
    )


DESIGN_DIGITS = 6
"""Significant digits of a designed value: a designed TOML reads 0.3, not 0.30000000000000004,
and the closed-loop check runs the rounded values, which are what the file holds."""


def _rounded(value):
    if isinstance(value, (list, tuple, np.ndarray)):
        return [_rounded(x) for x in value]
    return float(f"{float(value):.{DESIGN_DIGITS}g}")


def apply_design(scenario, designed: Design):
    """The scenario with the designed gains, mu, dwell and thresholds, each rounded to
    :data:`DESIGN_DIGITS` significant digits."""
    d = designed
    return config.from_dict(
        {
            "mode1": {"K": _rounded(d.mode1_K), "mu_s": _rounded(d.mu_s), "kp": _rounded(d.mode1_kp),
                      "kd": _rounded(d.mode1_kd)},
            "mode2": {"K": _rounded(d.mode2_K), "mu_s": _rounded(d.mu_s)},
            "switching": {"t_max": _rounded(d.t_max), "a_min": _rounded(d.a_min), "dwell_s": _rounded(d.dwell_s)},
        },
        base=scenario,
    )


CHECKED_STRATEGIES = ("sw", "dec", "cen")
MAX_REPAIRS = 6  # closed-loop checks after the first: each repair is one more run of the three


def _toggle_decisions(result, limit_s: float) -> list[dict]:
    """The switches of a toggle: each that came at the first chance after the previous one, and
    that previous one (which started it); when, the mode left, and the index that made the rule
    fire (at the sample before the switch)."""
    times = result.facts["switch_times_s"]
    toggled = [i for i in range(1, len(times)) if times[i] - times[i - 1] <= limit_s]
    decisions = []
    for i in sorted(set(toggled) | {i - 1 for i in toggled}):
        k = int(np.rint(times[i] / result.sample_time))
        left = "mode1" if result["mode_flag"][k - 1] == 1 else "mode2"
        decisions.append({"t_s": float(times[i]), "left": left, "index": float(result["p_sw"][k - 1]),
                          "toggle": i in toggled})
    return decisions


def closed_loop_check(scenario, *, horizon_s: float | None = None,
                      strategies: tuple[str, ...] = CHECKED_STRATEGIES) -> dict:
    """Run a scenario with the compiled engine and judge it with the checks of ``compare``.

    Each strategy runs once (the scenario's seed) and is judged as ``compare`` and ``sweep``
    judge it, by :func:`ism_robot.checks.judge`: sliding kept after the reaching phase on every joint
    of every mode it uses, K > sup|F[h]| there (the existence condition on the run's own
    perturbation), no toggling, the estimators within :data:`~ism_robot.checks.ESTIMATOR_LIMIT`.
    A run that diverges is a failure too.

    Parameters
    ----------
    scenario
        The scenario to check (a :class:`~ism_robot.config.Scenario`).
    horizon_s
        A shorter horizon for the check (``None``: the scenario's own).
    strategies
        Registry names.

    Returns
    -------
    dict
        JSON-ready: ``passed``, ``horizon_s``, ``full_horizon``, ``reaching_s``, ``seed``,
        ``engine``, ``strategies`` (label -> the run's checks, switches, Mode 1 share,
        max |Sigma| / band, sup|F[h]|, estimator errors, and for a switched run the decisions
        that toggled) and ``failures`` (one dict per failed check: ``strategy``, ``check``
        (``"sliding"``, ``"gain"``, ``"toggling"``, ``"estimator"`` or ``"diverged"``),
        ``mode``, ``joint`` (from 1) where it applies, and ``text``).
    """
    full = horizon_s is None or horizon_s >= scenario.horizon_s
    if not full:
        scenario = scenario.replace(horizon_s=float(horizon_s))
    setup = build(scenario)
    names = checks.MODE_NAMES
    reaching = scenario.checks.reaching_s
    by_name = {v: k for k, v in paper.LABELS.items()}
    evidence = {"horizon_s": scenario.horizon_s, "full_horizon": full, "reaching_s": reaching,
                "seed": scenario.seed, "engine": "fast", "strategies": {}, "failures": []}
    failures = evidence["failures"]
    for name in strategies:
        label = by_name.get(name, name)
        try:
            result = simulate(setup, name, engine="fast")
        except SimulationError as exc:
            failures.append({"strategy": label, "check": "diverged", "text": f"{label}: {exc}"})
            evidence["strategies"][label] = {"diverged": str(exc)}
            continue
        metrics = summarize(result)
        judged = checks.judge(metrics, result.scenario)
        entry = {
            "switches": metrics.n_switches,
            "mode1_share": metrics.mode1_share,
            "toggles": judged.toggles,
            "sliding_kept": judged.sliding_kept,
            "gain_ok": judged.gain_ok,
            "sigma_band_ratio": metrics.sigma_band_ratio,
            "sup_abs_filtered_h": metrics.sup_abs_filtered_h,
            "estimator_rel_error": metrics.estimator_rel_error,
            "warnings": checks.warning_lines(judged, result.scenario, label=label),
        }
        for f in judged.findings:
            where = {"strategy": label, "check": f.check, "mode": f.mode, "joint": f.joint}
            if f.check == "sliding":
                shown = f"{f.value:.3g}" if f.value >= 1.005 else f"{f.value:.4f}"  # not "1 x" for a near miss
                failures.append({**where, "ratio": f.value,
                                 "text": f"{label}: sliding lost in {names[f.mode]} on joint {f.joint} after "
                                         f"{reaching:g} s (max |Sigma| {shown} x the band)"})
            elif f.check == "gain":
                failures.append({**where, "text": f"{label}: K <= sup|F[h]| in {names[f.mode]} on joint {f.joint} "
                                                  f"after {reaching:g} s (K = {f.bound:.4g}, sup|F[h]| = {f.value:.4g})"})
            elif f.check == "no_data":
                failures.append({**where, "text": f"{label}: {checks.no_data_text(f)}"})
            elif f.check == "toggling":
                sw = scenario.switching
                entry["toggle_decisions"] = _toggle_decisions(result, checks.toggle_gap(sw.dwell_s, setup.dt,
                                                                                        sw.index_period_s))
                failures.append({"strategy": label, "check": "toggling", "toggles": f.value,
                                 "text": f"{label}: the rule toggled {f.value} time(s) in "
                                         f"{metrics.n_switches} switches (dwell {sw.dwell_s:.4g} s)"})
            else:
                failures.append({"strategy": label, "check": "estimator", "mode": f.mode,
                                 "text": f"{label}: the {names[f.mode]} estimator is {100 * f.value:.0f} % off the "
                                         f"filtered h (limit {100 * f.bound:.0f} %)"})
        evidence["strategies"][label] = entry
    evidence["passed"] = not failures
    return evidence


def _arrow(old: float, new: float) -> str:
    """``"old -> new"`` with 4 significant digits, more where 4 would show a change as none."""
    for digits in (4, 6, 10, 17):
        a, b = f"{old:.{digits}g}", f"{new:.{digits}g}"
        if a != b or old == new:
            break
    return f"{a} -> {b}"


def _repair(setup: Setup, designed: Design, evidence: dict, margin: float, h: dict) -> tuple[Design, list[str]]:
    """One round of repairs from what the closed loop measured; returns the new design and
    what changed (one line each; none: no rule applies, so no repair can help).

    - Sliding lost or K <= sup|F[h]| in a mode on a joint: the existence condition with the
      run's own perturbation, K = (1 + margin) max(sup|h| along the reference, sup|F[h]| of
      the runs), in Mode 1 through the joints' coupling (:func:`_mode1_gains`) when it is
      diagonally dominant. A failing joint's K grows at least by its measured shortfall,
      max |Sigma| over the band, within [1 + margin, 2] per round: the filtered h
      underestimates brief peaks, and without diagonal dominance the joints' switching adds
      to them, so K > sup|F[h]| alone can still lose sliding.
    - The rule toggled: each switch of a toggle (the one at the first chance after the
      previous, and that previous one) is compared with the index along perfect tracking at
      that time. A switch to Mode 2 where the reference's Mode-1 index is below
      T_max was the closed loop's index alone (chattering, a transient): T_max goes to
      (1 + margin) times the largest such index. A switch to Mode 1 where the reference's
      Mode-2 index is above A_min: A_min goes to the smallest such index / (1 + margin).
      Both widen the hysteresis, which keeps the rule toggle-free along the reference. If the
      reference itself asks for every one of the decisions, the dwell doubles.
    - Estimator off or a run that diverged: no rule.
    """
    new = {}  # the attributes of the design that change
    changes = []
    failures = evidence["failures"]
    runs = evidence["strategies"].values()
    masses = None
    for mode in ("mode1", "mode2"):
        failing = sorted({f["joint"] - 1 for f in failures if f.get("mode") == mode and f["check"] in ("sliding", "gain")})
        if not failing:
            continue
        measured = np.zeros(setup.robot.nv)
        for run in runs:
            sup = run.get("sup_abs_filtered_h", {}).get(mode)
            if sup is not None:
                measured = np.maximum(measured, sup)
        needed = with_margin(np.maximum(np.max(np.abs(h[mode]), axis=0), measured), margin)
        K = np.asarray(designed.K(mode), dtype=float)
        if mode == "mode1":
            masses = masses or mass_matrices_along_reference(setup, h["t"])
            target, rho = _mode1_gains(setup, masses, needed)
        else:
            target = needed
        # A failing K grows by its measured shortfall, max |Sigma| / band (at least 1 + margin,
        # at most 2 per round: a larger K also shortens the excursion it is measured on).
        ratio = np.ones(len(K))
        for f in failures:
            if f.get("mode") == mode and f["check"] == "sliding":
                ratio[f["joint"] - 1] = max(ratio[f["joint"] - 1], f["ratio"])
        step = np.clip(ratio, 1 + margin, max(2.0, 1 + margin))
        K_new = np.maximum(K, target)
        K_new[failing] = np.maximum(K_new[failing], step[failing] * K[failing])
        new[f"{mode}_K"] = K_new.tolist()
        name = {"mode1": "Mode 1", "mode2": "Mode 2"}[mode]
        raised = [f"joint {j + 1} {_arrow(K[j], K_new[j])}" for j in range(len(K)) if K_new[j] != K[j]]
        changes.append(f"{name} K raised to (1 + {margin:g}) x the larger of sup|h| along the reference and sup|F[h]| "
                       f"of the runs{' through the coupling' if mode == 'mode1' and rho < 1 else ''}, failing "
                       f"joints by max |Sigma| / band at least (x {1 + margin:g} to x 2): " + ", ".join(raised))
    decisions = [d for run in runs for d in run.get("toggle_decisions", [])]
    if decisions:
        index1, index2 = switching_indices_along_reference(setup, h)
        spurious = {"mode1": [], "mode2": []}
        for d in decisions:
            k = int(np.clip(np.searchsorted(h["t"], d["t_s"]), 0, len(h["t"]) - 1))
            if d["left"] == "mode1" and not index1[k] > designed.t_max:
                spurious["mode1"].append(d["index"])
            elif d["left"] == "mode2" and not index2[k] < designed.a_min:
                spurious["mode2"].append(d["index"])
        if spurious["mode1"]:
            new["t_max"] = max(designed.t_max, (1 + margin) * max(spurious["mode1"]))
            changes.append(f"T_max {_arrow(designed.t_max, new['t_max'])}: {len(spurious['mode1'])} switch(es) "
                           "to Mode 2 on the closed loop's Mode-1 index alone (below T_max along the reference)")
        if spurious["mode2"]:
            new["a_min"] = min(designed.a_min, min(spurious["mode2"]) / (1 + margin))
            changes.append(f"A_min {_arrow(designed.a_min, new['a_min'])}: {len(spurious['mode2'])} switch(es) "
                           "to Mode 1 on the closed loop's Mode-2 index alone (above A_min along the reference)")
        if not spurious["mode1"] and not spurious["mode2"]:
            new["dwell_s"] = 2 * designed.dwell_s
            changes.append(f"dwell {_arrow(designed.dwell_s, new['dwell_s'])} s: the reference itself asks for "
                           "the toggling decisions")
    return replace(designed, **new), changes


@dataclass(frozen=True)
class VerifiedDesign:
    """A design checked by closed-loop runs (:func:`verified_design`).

    Attributes
    ----------
    verified
        Whether the last check passed.
    stopped
        ``"passed"``, ``"max_repairs"``, ``"no_rule"`` (a failure no repair rule covers) or
        ``"no_data"`` (no sample after the reaching phase).
    design
        The last design checked: a design only if ``verified``.
    proposed
        The first design checked.
    rounds
        Per check: its ``failures`` and the ``changes`` made after it.
    evidence
        The last check (:func:`closed_loop_check`).
    guarantee
        What the verified design rests on (:func:`guarantee`), ``None`` when not verified.
    """

    verified: bool
    stopped: str
    design: Design
    proposed: Design
    rounds: list[dict]
    evidence: dict
    guarantee: str | None = None

    def to_json(self) -> dict:
        """The verification as a JSON-ready dict: a key per attribute, the designs as
        :meth:`Design.to_json`."""
        return {"verified": self.verified, "stopped": self.stopped, "design": self.design.to_json(),
                "proposed": self.proposed.to_json(), "rounds": copy.deepcopy(self.rounds),
                "evidence": copy.deepcopy(self.evidence), "guarantee": self.guarantee}


def guarantee(verification: VerifiedDesign) -> str:
    """What a verified design rests on, in one paragraph."""
    ev, d = verification.evidence, verification.design
    repairs = len(verification.rounds) - 1
    horizon = (f"{ev['horizon_s']:g} s (the scenario's horizon)" if ev["full_horizon"] else
               f"{ev['horizon_s']:g} s (a check horizon shorter than the scenario's)")
    first = verification.proposed
    coupling = ("Mode 1 raised for the joints' coupling" if first.mode1_sliding_guaranteed else
                f"in Mode 1 without a guarantee from the model: the joints' switching couples more than it acts, "
                f"spectral radius {first.mode1_coupling:.3g} >= 1, so Mode-1 sliding rests on the closed-loop "
                "check alone")
    built = f"K = (1 + {d.margin:g}) sup|h| along perfect tracking of the reference ({coupling})"
    if repairs:
        built += f", then {repairs} repair round(s) from what the closed loop measured"
    return (f"{built}. Verified: sliding kept after {ev['reaching_s']:g} s on every joint and mode, "
            f"K > sup|F[h]| there, no toggling, estimators within {100 * checks.ESTIMATOR_LIMIT:.0f} %, in one "
            f"closed-loop run each of "
            f"{', '.join(ev['strategies'])} over {horizon}, compiled engine, seed {ev['seed']}. "
            "A check of these runs, not a proof: another seed, horizon or mismatch can still fail.")


def verified_design(setup: Setup, *, margin: float = 0.3, horizon_s: float | None = None,
                    max_repairs: int | None = None, start: Design | None = None) -> VerifiedDesign:
    """:func:`design`, checked by closed-loop runs and repaired until it passes, or refused.

    The proposal runs as Sw, Dec and Cen (:func:`closed_loop_check`); what fails is repaired
    from what the runs measured (:func:`_repair`) and checked again, at most ``max_repairs``
    times. Whatever is returned with ``verified`` False is not a design.

    Parameters
    ----------
    setup
        The scenario's setup (its gains are replaced; its motion, model and noise are kept).
    margin
        K = (1 + margin) sup|h|, and the step of every repair.
    horizon_s
        Horizon of the check runs (``None``: the scenario's).
    max_repairs
        Repair rounds allowed after the first check (``None``: :data:`MAX_REPAIRS`).
    start
        The design to check first (``None``: :func:`design`'s proposal), e.g. a proposal with
        gains changed by hand.

    Returns
    -------
    VerifiedDesign
        Whether it was verified, why it stopped, the last design and the first, the rounds, the
        last check and the guarantee (:meth:`VerifiedDesign.to_json`: JSON-ready).
    """
    margin = check_margin(margin)
    max_repairs = MAX_REPAIRS if max_repairs is None else max_repairs
    proposed = design(setup, margin=margin) if start is None else start
    h = perturbation_along_reference(setup)
    current, rounds = proposed, []
    while True:
        evidence = closed_loop_check(apply_design(setup.scenario, current), horizon_s=horizon_s)
        rounds.append({"failures": evidence["failures"], "changes": []})
        if evidence["passed"]:
            stopped = "passed"
            break
        if any(f["check"] == "no_data" for f in evidence["failures"]):
            stopped = "no_data"  # nothing was judged: no repair can make the check see
            break
        if len(rounds) > max_repairs:
            stopped = "max_repairs"
            break
        current, changes = _repair(setup, current, evidence, margin, h)
        rounds[-1]["changes"] = changes
        if not changes:
            stopped = "no_rule"
            break
    out = VerifiedDesign(verified=evidence["passed"], stopped=stopped, design=current, proposed=proposed,
                         rounds=rounds, evidence=evidence)
    return replace(out, guarantee=guarantee(out)) if out.verified else out
