"""Is a run what it claims? The discrete sliding band, sliding after the reaching phase, the
existence condition K > |h| along the run, and a switching rule that toggles.

A sampled sign law cannot keep Sigma at zero: one sample moves it by T (M u_ISM + h)_j, where
M(q) maps the mode's own switching control into Sigma-dot (Mode 1: M = Kr B(q)^-1 B-bar Kr^-1,
Mode 2: M = B(q)^-1 B-hat(q), with the plant's B). While sliding, Sigma turns back at every
crossing, so |Sigma_j| stays within a sample or two's reach (:func:`sliding_band`); beyond it
after the reaching phase, sliding was lost.
"""

from __future__ import annotations

import numpy as np

from .kernels import accumulate

NOISE_SIGMAS = 6.0  # noise allowed in sigma: a Gaussian exceeds 6 std devs once in ~5e8 samples


def sliding_band(setup) -> np.ndarray:
    """The discrete sliding band of each mode, per joint, in that mode's Sigma units.

    One sample moves Sigma_j by T (sum_i M_ji u_ISM,i + h_j) with |u_ISM,i| = K_i: at most
    r_j = T (max_q sum_i |M_ji(q)| K_i + sup|h_j|), with M the map of the mode's switching
    control into Sigma-dot and sup|h| along perfect tracking of the reference
    (:func:`ism_robot.design.perturbation_along_reference`). While the sign law holds Sigma it
    turns back after each crossing: within one step where the joint's own term dominates the
    others' and h, within two where it does so only barely (Table I's K_2, K_3 = 500 against
    sup|h| of about 400). The band is those two steps, 2 r_j, plus the measurement noise of
    sigma (:data:`NOISE_SIGMAS` standard deviations); a Sigma beyond it is drifting, not
    sliding.

    Parameters
    ----------
    setup
        A :class:`~ism_robot.simulate.Setup`.

    Returns
    -------
    numpy.ndarray
        Shape (2, n): row 0 Mode 1 (motor side), row 1 Mode 2 (joint side).
    """
    from .design import mass_matrix, perturbation_along_reference

    s = setup.scenario
    plant, ctrl = setup.new_plant().model, setup.controller_model
    pdata, cdata = plant.createData(), ctrl.createData()
    h = perturbation_along_reference(setup, samples=400)
    q, _, _ = setup.reference.sample(h["t"])
    gear, nominal = setup.robot.gear_ratio, setup.nominal_inertia
    K1, K2 = np.asarray(s.mode1.K), np.asarray(s.mode2.K)
    reach1, reach2 = np.zeros(setup.robot.nv), np.zeros(setup.robot.nv)
    for qk in q:
        B_inv = np.linalg.inv(mass_matrix(plant, pdata, qk))
        M1 = gear[:, None] * B_inv * nominal[None, :] / gear[None, :]  # Kr B^-1 B-bar Kr^-1
        M2 = B_inv @ mass_matrix(ctrl, cdata, qk)
        reach1 = np.maximum(reach1, np.abs(M1) @ K1)
        reach2 = np.maximum(reach2, np.abs(M2) @ K2)
    band = np.empty((2, setup.robot.nv))
    rows = ((s.mode1, reach1, h["mode1"], gear), (s.mode2, reach2, h["mode2"], 1.0))
    for row, (cfg, reach, h_mode, scale) in enumerate(rows):
        noise = NOISE_SIGMAS * scale * np.hypot(cfg.m * s.noise.q_std, s.noise.dq_std)
        band[row] = 2 * setup.dt * (reach + np.max(np.abs(h_mode), axis=0)) + noise
        if cfg.law == "boundary_layer":  # a continuous law inside the layer: |Sigma| settles in it
            band[row] = np.maximum(band[row], cfg.boundary_width + noise)
    return band


def _mode_loops(strategy) -> dict[int, object]:
    """Row of the band (0: Mode 1, 1: Mode 2) -> the IntegralSlidingMode a strategy runs there."""
    from .control import MODE_DEC

    strategy = getattr(strategy, "inner", strategy)  # a wrapper such as TorqueSaturation
    loops = {}
    for part in (getattr(strategy, "dec", None), getattr(strategy, "cen", None), strategy):
        ism = getattr(part, "ism", None)
        if ism is not None:
            loops.setdefault(0 if part.mode == MODE_DEC else 1, ism)
    return loops


def strategy_band(setup, strategy) -> np.ndarray:
    """:func:`sliding_band` for the laws the strategy actually runs (a registry variant swaps the
    scenario's sign law for its own): inside a boundary layer |Sigma| settles within the layer
    plus the noise, whatever the sign law's reach."""
    from .control.ism import BoundaryLayerLaw

    band = setup.sliding_band.copy()
    s = setup.scenario
    for row, ism in _mode_loops(strategy).items():
        if isinstance(ism.law, BoundaryLayerLaw):
            cfg, scale = (s.mode1, setup.robot.gear_ratio) if row == 0 else (s.mode2, 1.0)
            noise = NOISE_SIGMAS * scale * np.hypot(cfg.m * s.noise.q_std, s.noise.dq_std)
            band[row] = np.maximum(band[row], ism.law.width + noise)
    return band


def reaching_samples(reaching_s: float, dt: float) -> int:
    """First sample after the reaching phase (``checks.reaching_s``, s)."""
    return int(np.ceil(reaching_s / dt - 1e-9))


def run_bounds(setup, limit: np.ndarray, band: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """What the streaming metrics need to judge one run: ``starts`` (2,) and ``bounds`` (3, n)
    (layouts in :mod:`ism_robot.kernels.accumulate`), from the torque limits and the sliding band
    of the laws the run's strategy runs (:func:`strategy_band`)."""
    from .metrics import late_from

    starts = np.empty(2, dtype=np.int64)
    starts[accumulate.S_LATE] = late_from(np.arange(min(setup.n_steps, int(np.ceil(0.02 / setup.dt)) + 2)) * setup.dt)
    starts[accumulate.S_SLIDING] = reaching_samples(setup.scenario.checks.reaching_s, setup.dt)
    bounds = np.empty((accumulate.NBOUNDS, setup.robot.nv))
    bounds[accumulate.B_LIMIT] = limit
    bounds[accumulate.B_BAND_M1:accumulate.B_BAND_M2 + 1] = band
    return starts, bounds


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
    every = max(1, int(round(index_period_s / dt))) if index_period_s > 0 else 0
    return dwell_s + every * dt + 2 * dt


def assess(metrics: dict, scenario: dict, *, label: str = "") -> dict:
    """The checks of one run from its metrics and its scenario (as stored in the result).

    Returns
    -------
    dict
        ``sliding_kept`` (per mode, per joint, or ``None`` for a mode not used after the
        reaching phase), ``gain_ok`` (K > sup|F[h]| after the reaching phase, likewise),
        ``toggles`` (int) and ``warnings`` (one line each, naming strategy, mode and joint).
    """
    prefix = f"{label}: " if label else ""
    out = {"sliding_kept": {}, "gain_ok": {}, "toggles": 0, "warnings": []}
    reaching = scenario["checks"]["reaching_s"]
    for mode in ("mode1", "mode2"):
        ratio, sup = metrics["sigma_band_ratio"][mode], metrics["sup_abs_filtered_h"][mode]
        if ratio is None:
            out["sliding_kept"][mode] = out["gain_ok"][mode] = None
            continue
        K = scenario[mode]["K"]
        out["sliding_kept"][mode] = [r <= 1.0 for r in ratio]
        out["gain_ok"][mode] = [k > h for k, h in zip(K, sup)]
        name = {"mode1": "Mode 1", "mode2": "Mode 2"}[mode]
        for j, r in enumerate(ratio):
            if r > 1.0:
                out["warnings"].append(f"{prefix}sliding lost in {name} on joint {j + 1} after the reaching phase "
                                       f"(t > {reaching:g} s): max |Sigma| is {r:.3g} x the discrete band")
        for j, (k, h) in enumerate(zip(K, sup)):
            if not k > h:
                out["warnings"].append(f"{prefix}K <= sup|h| in {name} on joint {j + 1} after the reaching phase: "
                                       f"K = {k:.4g}, sup|F[h]| = {h:.4g}")
    out["toggles"] = toggles(metrics["switch_times_s"], scenario["switching"]["dwell_s"], scenario["sample_time_s"],
                             scenario["switching"].get("index_period_s", 0.0))  # older files: no period
    if out["toggles"]:
        out["warnings"].append(f"{prefix}the switching rule toggled: {out['toggles']} switch(es) at the first "
                               f"decision the dwell ({scenario['switching']['dwell_s']:g} s) allowed after the "
                               "previous one")
    return out


ESTIMATOR_LIMIT = 0.25  # relative error of h_hat against F[h] while sliding beyond which it is broken


def inadmissible(metrics: dict, assessment: dict) -> list[str]:
    """Why a run cannot stand for the paper's scheme (empty if it can): sliding lost after the
    reaching phase, the rule toggling, or an estimator more than :data:`ESTIMATOR_LIMIT` off
    the filtered true h while sliding."""
    reasons = []
    for mode, kept in assessment["sliding_kept"].items():
        if kept is not None and not all(kept):
            reasons.append(f"sliding lost in {mode} on joint(s) {[j + 1 for j, k in enumerate(kept) if not k]}")
    if assessment["toggles"]:
        reasons.append(f"the rule toggled {assessment['toggles']} time(s)")
    for mode, error in metrics["estimator_rel_error"].items():
        if error is not None and error > ESTIMATOR_LIMIT:
            reasons.append(f"{mode} estimator {100 * error:.0f} % off")
    return reasons
