"""Why an entry of our Table II is far from the paper's: bounds evaluated on our own run.

Each function computes one quantity from the setup and the run that bounds, or makes up part
of, one Table II column; :func:`reasons` evaluates them for the entries beyond 2x of the
paper's and prints one only where its direction is the entry's: a lower bound of ours explains
an entry only where the bound itself is above the paper's number, and a part of ours (gravity's
share of h_dec, the sign law's torque, ...) only where it is on the same side of the paper's
number as ours, an upper bound only where ours and the bound are both below it. Where no bound qualifies the entry says so (:data:`UNEXPLAINED`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .analysis.band import sigma_noise_std
from .analysis.model import mode1_gravity, mode1_torque_gain, perturbation_along_reference, reaching_samples
from .control.actuators import actuator_from_config
from .fit import entries, metric_keys
from .metrics import Metrics

BEYOND_FACTOR = 2.0  # entries further than this from the paper's get a reason
LOWER, UPPER, PART = "lower bound", "upper bound", "part"  # how a bound relates to our entry (:class:`Reason`)
UNEXPLAINED = "no computed bound explains it"


@dataclass(frozen=True)
class Reason:
    """One computed quantity set beside a Table II entry.

    Attributes
    ----------
    kind
        Which function computed it (``"first_sample_floor"``, ``"gravity_share"``, ...).
    bound
        Its value, in the column's unit.
    relation
        :data:`LOWER` (ours >= bound by construction), :data:`UPPER` (ours <= bound) or
        :data:`PART` (a part of ours).
    what
        What it is, in words, for the printed line (without the comparison).
    """

    kind: str
    bound: float
    relation: str
    what: str

    def explains(self, ours: float, theirs: float) -> bool:
        """Whether this quantity accounts for ours being on its side of the paper's ``theirs``:
        a lower bound only for ours above the paper's with the bound above it too (ours >= bound
        > paper), an upper bound only for ours below it with the bound below it too (ours <=
        bound < paper), a part only on the same side of the paper's number as ours."""
        if not (math.isfinite(self.bound) and ours > 0 and theirs > 0):
            return False
        if self.relation == LOWER:
            return ours > theirs and self.bound > theirs and ours >= self.bound * (1 - 1e-9)
        if self.relation == UPPER:
            return ours < theirs and self.bound < theirs and ours <= self.bound * (1 + 1e-9)
        return (self.bound > theirs) == (ours > theirs) and self.bound != theirs

    def text(self, theirs: float, unit: str) -> str:
        """The printed reason: what it is, its value and its side of the paper's number."""
        side = ">" if self.bound > theirs else "<"
        return f"{self.what} = {self.bound:.4g} {unit} {side} the paper's {theirs:.4g}"

    def to_json(self, theirs: float, unit: str) -> dict:
        """The reason as ``compare --json`` stores it under an entry's ``reason``."""
        return {"kind": self.kind, "bound": float(self.bound), "relation": self.relation,
                "text": self.text(theirs, unit)}

    def to_row(self) -> dict:
        """The candidate as one flat row (``kind``, ``bound``, ``relation``)."""
        return {"kind": self.kind, "bound": float(self.bound), "relation": self.relation}


UNITS = {"e_rms": "rad", "tau_rms": "N m", "h_dec_rms": "rad/s^2", "h_cen_rms": "rad/s^2"}


def first_sample_floor(peak_abs_tau: float, n_samples: int) -> float:
    """tau_RMS >= max|tau| / sqrt(N): one sample of the peak torque alone (at t0 the nominal PD
    meets the initial error) keeps the RMS over N samples above this."""
    return peak_abs_tau / math.sqrt(n_samples)


def switching_amplitude(setup) -> np.ndarray:
    """B-bar_j K_j / Kr_j, shape (n,): the torque Mode 1's sign law switches by, at every sample,
    while it slides (N m); its RMS cannot fall far below it in Mode 1."""
    return np.asarray(setup.scenario.mode1.K) / mode1_torque_gain(setup.robot.gear_ratio, setup.nominal_inertia)


def gravity_share(setup, q: np.ndarray) -> np.ndarray:
    """RMS over the samples ``q`` of Kr B-bar^-1 g(q), shape (n,): the static part of h_dec that
    holding the arm against the controller model's gravity takes (motor side, rad/s^2). Pass the
    samples the h_dec column is taken over (a switched run's Mode-1 samples)."""
    return np.sqrt(np.mean(mode1_gravity(setup, q[:: max(1, len(q) // 2000)]) ** 2, axis=0))


def along_reference(setup) -> dict:
    """Both modes' h along perfect tracking (:func:`ism_robot.analysis.model.perturbation_along_reference`),
    the input of :func:`tracking_torque` and :func:`h_cen_along_reference`."""
    return perturbation_along_reference(setup, samples=2000)


def tracking_torque(setup, along: dict) -> np.ndarray:
    """RMS of the plant's inverse dynamics along the reference, shape (n,): the torque any
    controller that tracks must supply, on average (N m). ``along``: :func:`along_reference`."""
    return np.sqrt(np.mean(along["tau_id"] ** 2, axis=0))


def h_dec_along_reference(setup, along: dict, mode1: np.ndarray | None = None) -> np.ndarray:
    """RMS of h_dec along perfect tracking of the reference, shape (n,): Kr B-bar^-1 tau_ID, less
    Kr B-bar^-1 g_hat(q_ref) where Mode 1 feeds the controller model's gravity forward (rad/s^2),
    over the instants of ``along`` where ``mode1`` (bool, one per instant) holds: the samples
    the h_dec column is taken over (all if ``None``). ``along``: :func:`along_reference`."""
    h = along["mode1"]  # with the gravity feed-forward, less Kr B-bar^-1 g_hat already
    if mode1 is not None:
        h = h[mode1]
    return np.sqrt(np.mean(h ** 2, axis=0)) if len(h) else np.full(h.shape[1], np.nan)


def pd_noise_torque(setup) -> np.ndarray:
    """RMS of the torque Mode 1's nominal PD commands from the measurement noise alone, shape
    (n,) (N m): motor side u = -KP Kr a - KD Kr b with tau = -B-bar Kr^-1 u, so
    tau = (B-bar / Kr) Kr (KP a + KD b), independent noises adding in quadrature."""
    s = setup.scenario
    pd = math.hypot(s.mode1.kp * s.noise.q_std, s.mode1.kd * s.noise.dq_std)
    return pd * setup.robot.gear_ratio / mode1_torque_gain(setup.robot.gear_ratio, setup.nominal_inertia)


def h_cen_along_reference(along: dict) -> np.ndarray:
    """RMS of h_cen along perfect tracking of the reference, shape (n,): what the scenario's
    model mismatch n-hat - n alone makes of it (rad/s^2). ``along``: :func:`along_reference`."""
    return np.sqrt(np.mean(along["mode2"] ** 2, axis=0))


def initial_error_rms(e0: float, kp: float, kd: float, horizon_s: float) -> float:
    """RMS over the horizon of an initial error e0 decaying at the nominal PD's slow pole
    lambda = (KD - sqrt(KD^2 - 4 KP)) / 2 (rad): e0 sqrt((1 - exp(-2 lambda H)) / (2 lambda H))."""
    disc = max(kd * kd - 4 * kp, 0.0)
    lam = (kd - math.sqrt(disc)) / 2
    return abs(e0) * math.sqrt((1 - math.exp(-2 * lam * horizon_s)) / (2 * lam * horizon_s))


def reaching_share(e: np.ndarray, reaching_samples: int) -> np.ndarray:
    """sqrt(sum over the first ``reaching_samples`` of e^2 / N), shape (n,): the RMS over the run
    that the reaching phase alone contributes (joint 1's transient coupled into the others), a
    lower bound of the run's e_RMS."""
    head = e[:reaching_samples]
    return np.sqrt(np.sum(head ** 2, axis=0) / max(1, e.shape[0]))


NOISE_IC_SIGMAS = 4.0  # the measurement noise at a loop's (re)start, bounded by this many standard deviations


def pd_free_response(x0: np.ndarray, v0: np.ndarray, kp: float, kd: float, t: np.ndarray) -> np.ndarray:
    """x(t) of x'' + KD x' + KP x = 0 from x(0) = x0, x'(0) = v0, shape (len(t), len(x0)): the
    nominal PD loop left to itself (roots of s^2 + KD s + KP, complex if underdamped)."""
    disc = complex(kd * kd - 4 * kp)
    r1, r2 = (-kd + np.sqrt(disc)) / 2, (-kd - np.sqrt(disc)) / 2
    x0, v0, t = np.asarray(x0, float), np.asarray(v0, float), np.asarray(t, float)[:, None]
    if abs(r1 - r2) < 1e-12 * max(1.0, abs(r1)):  # critically damped
        r = r1.real
        return (x0 + (v0 - r * x0) * t) * np.exp(r * t)
    c1 = (v0 - r2 * x0) / (r1 - r2)
    return np.real(c1 * np.exp(r1 * t) + (x0 - c1) * np.exp(r2 * t))


def pd_noise_gains(kp: float, kd: float, m: float) -> tuple[float, float]:
    """H2 norms (sqrt(s)) from the position and the velocity measurement noise to the true error
    in the nominal PD loop with the ISM integral: E = [s Sigma - (m s + KP) A + (m - KD - s) B] / D,
    D = s^2 + KD s + KP. For (b1 s + b0) / (s^2 + a1 s + a0) the H2 norm squared is
    (b1^2 a0 + b0^2) / (2 a0 a1)."""
    position = (m * m * kp + kp * kp) / (2 * kp * kd)
    velocity = (kp + (kd - m) ** 2) / (2 * kp * kd)
    return math.sqrt(position), math.sqrt(velocity)


def closed_loop_error_bound(setup, result) -> tuple[np.ndarray, np.ndarray] | None:
    """An upper bound of e_RMS per joint from the ISM's nominal loop, and the part of it that is
    the run's own error while a torque was limited (both shape (n,), rad).

    While the ISM runs, the true error obeys the nominal PD loop driven by Sigma and the
    measurement noise (A on q, B on q-dot; from Sigma = sigma + phi, eq. (18)-(19), and
    u = -KP e1 - KD e2): E = [s Sigma - (m s + KP) A + (m - KD - s) B] / D with
    D = s^2 + KD s + KP, in either mode's coordinates (Mode 1's motor-side Sigma / Kr on the
    joint side). On each segment of one mode from its (re)start, by the triangle inequality,
    ||e||_2 <= ||free response from the run's (e, e-dot) at the start||_2
    + ||free response of the noise at the start (NOISE_IC_SIGMAS standard deviations)||_2
    + ||s / D||_inf ||Sigma||_2 (= ||Sigma||_2 / KD) + the noise's expected ||.||_2 (H2 norms,
    :func:`pd_noise_gains`: sqrt(L T (sigma_q^2 Ha^2 + sigma_dq^2 Hb^2))).
    Where the actuator limited a torque the anti-windup feeds the integral the applied control,
    an input the identity does not hold (Mode 1: that joint's; Mode 2: every joint's, through
    B^-1): the samples of a segment up to its last limited one count with the run's own error,
    and the bound starts after it. ``None`` where the loop is not that: a nominal law other than
    the PD, a velocity other than the measured one, an actuator that cannot tell where it changed
    the controller's torque (its ``changed`` hook, :mod:`ism_robot.control.actuators`), or
    one that changed it without the anti-windup.
    """
    s = setup.scenario
    if (s.mode1.nominal, s.mode2.nominal) != ("pd", "pd") or s.sensor.velocity != "measured":
        return None
    dt = result.sample_time
    e, de, Sigma, flag, tau = result["e"], result["de"], result["Sigma"], result["mode_flag"], result["tau"]
    changed = getattr(actuator_from_config(s.actuator, setup.robot.torque_limit, dt), "changed", None)
    limited = None if changed is None else changed(tau, dt)
    if limited is None or (limited.any() and not s.actuator.anti_windup):
        return None  # (without the anti-windup the lost torque winds the integral up: not this bound)
    from .metrics import segments

    n = e.shape[1]
    energy, own = np.zeros(n), np.zeros(n)
    for a, b, f in segments(flag):
        cfg, scale = (s.mode1, setup.robot.gear_ratio) if f == 1 else (s.mode2, np.ones(n))
        hits = limited[a:b] if f == 1 else np.repeat(limited[a:b].any(axis=1, keepdims=True), n, axis=1)
        ha, hb = pd_noise_gains(cfg.kp, cfg.kd, cfg.m)
        noise0 = NOISE_IC_SIGMAS * float(sigma_noise_std(cfg.m, s.noise))
        for j in range(n):
            hit = np.flatnonzero(hits[:, j])
            start = a if hit.size == 0 else a + int(hit[-1]) + 1
            head = float(np.sum(e[a:start, j] ** 2))
            energy[j] += head
            own[j] += head
            if start >= b:
                continue
            t = np.arange(b - start) * dt
            free = pd_free_response(e[start, j:j + 1], de[start, j:j + 1], cfg.kp, cfg.kd, t)[:, 0]
            kick = pd_free_response(np.zeros(1), np.ones(1), cfg.kp, cfg.kd, t)[:, 0] * noise0
            noise = math.sqrt((b - start) * dt * ((s.noise.q_std * ha) ** 2 + (s.noise.dq_std * hb) ** 2))
            sigma = math.sqrt(float(np.sum((Sigma[start:b, j] / scale[j]) ** 2))) / cfg.kd
            energy[j] += (math.sqrt(float(np.sum(free ** 2))) + math.sqrt(float(np.sum(kick ** 2))) + sigma
                          + noise) ** 2
    return np.sqrt(energy / e.shape[0]), np.sqrt(own / e.shape[0])


class _Bounds:
    """The bounds of one comparison, each computed on first need."""

    def __init__(self, setup, report: dict, results: dict) -> None:
        self.setup, self.report, self.results = setup, report, results
        self._along = None
        self._error_bounds: dict = {}

    @property
    def along(self) -> dict:
        if self._along is None:
            self._along = along_reference(self.setup)
        return self._along

    def error_bound(self, label: str):
        """:func:`closed_loop_error_bound` of one strategy's run (computed once)."""
        if label not in self._error_bounds:
            self._error_bounds[label] = closed_loop_error_bound(self.setup, self.results[label])
        return self._error_bounds[label]

    def candidates(self, label: str, column: str, j: int) -> list[Reason]:
        """Every computed quantity that bears on one entry, in the order they are tried."""
        s, result = self.setup.scenario, self.results[label]
        entry = Metrics.from_json(self.report["strategies"][label])
        if column == "tau_rms":
            out = []
            if s.table_ii.tau_rms == "from_t0":  # (the floor is of the RMS that counts the sample at t0)
                out.append(Reason("first_sample_floor", first_sample_floor(entry.peak_abs_tau[j], result.n_samples),
                                  LOWER, "first-sample floor (the PD meets the initial error at t0): max|tau| / sqrt(N)"))
            share = entry.mode1_share or 0.0
            if share > 0:
                out.append(Reason("switching_amplitude", float(switching_amplitude(self.setup)[j] * math.sqrt(share)),
                                  PART, "Mode 1's sign law alone, +-B_j K_j / Kr_j at every Mode-1 sample: RMS"))
            if share > 0 and s.sensor.velocity == "measured":
                out.append(Reason("pd_noise_torque", float(pd_noise_torque(self.setup)[j] * math.sqrt(share)), PART,
                                  "Mode 1's PD on the measurement noise alone, B_j (KP sigma_q, KD sigma_dq) at every "
                                  "Mode-1 sample: RMS"))
            out.append(Reason("tracking_torque", float(tracking_torque(self.setup, self.along)[j]), PART,
                              "tracking the reference takes RMS tau_ID (the plant's inverse dynamics)"))
            return out
        if column == "h_dec_rms":
            # The samples the column is over: Mode 1's, or every one when it is read from both loops' estimates.
            whole_run = bool(self.report.get("h_columns"))
            mode1 = np.ones_like(result["mode_flag"], dtype=bool) if whole_run else result["mode_flag"] == 1
            if not mode1.any():
                return []
            over = "the whole run" if whole_run else "the Mode-1 samples"
            out = []
            if not s.mode1.gravity_feedforward:  # (with it, Mode 1's torque holds g_hat: no part of h)
                out.append(Reason("gravity_share", float(gravity_share(self.setup, result["q"][mode1])[j]), PART,
                                  f"gravity alone over {over}: RMS of Kr B^-1 g(q)"))
            at = np.clip(np.round(self.along["t"] / result.sample_time).astype(int), 0, len(mode1) - 1)
            out.append(Reason("h_dec_along_reference", float(h_dec_along_reference(self.setup, self.along,
                                                                                    mode1[at])[j]), PART,
                              f"h_dec along perfect tracking over {over}: RMS of Kr B^-1 (tau_ID"
                              + (" - g_hat)" if s.mode1.gravity_feedforward else ")")))
            return out
        if column == "h_cen_rms":
            return [Reason("mismatch_along_reference", float(h_cen_along_reference(self.along)[j]), PART,
                           "the model mismatch alone: h_cen along perfect tracking has RMS")]
        e0 = float(np.asarray(s.initial.q)[j] - np.asarray(s.reference.q_start)[j])
        cfg = s.mode1 if label == "Dec" else s.mode2
        out = []
        loop = self.error_bound(label)
        ours = float(np.sqrt(np.mean(result["e"][:, j] ** 2)))
        # Its noise term is the noise's expected norm, not a worst case: where a run's noise-level
        # error exceeds it (the "fast" scenario's joint 3 by 54 %), it is no bound and is not offered.
        if loop is not None and loop[0][j] >= ours * (1 - 1e-12):
            bound, own = loop
            out.append(Reason("closed_loop_error_bound", float(bound[j]), UPPER,
                              "upper bound: the nominal PD loop driven by the run's Sigma and the noise"
                              + (f" (of it {own[j]:.3g} rad the run's own error while a torque was limited)"
                                 if own[j] > 0 else "")))
        if e0 != 0:
            out.append(Reason("initial_error_decay", initial_error_rms(e0, cfg.kp, cfg.kd, s.horizon_s), PART,
                              "the initial error decaying at the PD's slow pole: RMS"))
        head = reaching_share(result["e"], reaching_samples(s.checks.reaching_s, result.sample_time))[j]
        out.append(Reason("reaching_share", float(head), LOWER,
                          f"joint 1's transient through the coupling: the RMS the first {s.checks.reaching_s:g} s alone "
                          "contribute"))
        return out


def reason_text(entry: dict) -> str:
    """The printed reason of one entry of :func:`reasons`: its reason, its note that none
    explains it, or nothing (an entry within :data:`BEYOND_FACTOR`)."""
    return (entry.get("reason") or entry.get("unexplained") or {}).get("text", "")


def reasons(report: dict, setup, results: dict) -> list[dict]:
    """Table II entry by entry (:func:`ism_robot.fit.entries`), each entry beyond
    :data:`BEYOND_FACTOR` of the paper's with a ``reason`` (:meth:`Reason.to_json`: the first
    candidate that :meth:`Reason.explains` it) or, where none does, an ``unexplained`` note
    with the candidates' values (:meth:`Reason.to_row`).

    Parameters
    ----------
    report
        The comparison's report (``run_comparison``).
    setup
        The scenario's setup.
    results
        Label -> :class:`~ism_robot.results.Result` of the same comparison.
    """
    table = entries({label: Metrics.from_json(entry).joints for label, entry in report["strategies"].items()},
                    metric_keys(setup.scenario.table_ii))
    bounds = _Bounds(setup, report, results)
    for e in table:
        ratio = e["ratio"]
        if ratio is None or max(ratio, 1 / ratio) <= BEYOND_FACTOR:
            continue
        candidates = bounds.candidates(e["label"], e["column"], e["joint"] - 1)
        unit = UNITS[e["column"]]
        chosen = next((c for c in candidates if c.explains(e["ours"], e["paper"])), None)
        if chosen is not None:
            e["reason"] = chosen.to_json(e["paper"], unit)
        else:
            shown = "; ".join(c.text(e["paper"], unit) for c in candidates)
            e["unexplained"] = {"text": f"{UNEXPLAINED}" + (f" ({shown})" if shown else ""),
                                "candidates": [c.to_row() for c in candidates]}
    return table
