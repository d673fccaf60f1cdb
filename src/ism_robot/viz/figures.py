"""The paper's figures (and one it lacks) from results. Plot functions take results and return
``matplotlib.figure.Figure`` objects made outside pyplot: they never show anything.

Conventions, the same in every figure:

- one quantity per axis, its unit in brackets in the label (``[-]`` when dimensionless);
- the modes shaded on every time axis: orange Mode 1 (decentralized, motor side), blue Mode 2
  (centralized, joint side), with a legend entry for each shade;
- a chattering signal is drawn as its running mean over :data:`MEAN_WINDOW_S` (restarted at each
  switch) with the raw signal faint behind it as a min-max band per pixel column; the labels say so;
- a value far beyond the rest (the t = 0 sample meeting the initial error) is left off scale
  and written in the panel instead, so it does not flatten everything else.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from .._io import atomic_open
from ..errors import InputError
from ..metrics import filtered_true_h, segments
from ..results import Result

STRATEGY_COLOURS = {"sw": "black", "dec": "tab:orange", "cen": "tab:blue"}
MODE_COLOURS = {1: "tab:orange", -1: "tab:blue"}  # the replay colours the links the same way
MODE_NAMES = {1: "Mode 1 (decentralized, motor side)", -1: "Mode 2 (centralized, joint side)"}
JOINT_COLOURS = ("tab:purple", "tab:green", "tab:brown", "tab:pink", "tab:olive", "tab:cyan")
MEAN_WINDOW_S = 0.01  # running-mean window for the chattering signals
ACCEL_WINDOW_S = 0.05  # the accelerations chatter at 0.2-10 kHz; 10 ms leaves a visible ripple
RAW_ALPHA = 0.22


def _figure(**kwargs):
    """A matplotlib Figure outside pyplot: no global state, never shown, any backend."""
    from matplotlib.figure import Figure

    return Figure(layout="constrained", **kwargs)


def envelope(t: np.ndarray, y: np.ndarray, max_points: int = 3000) -> tuple[np.ndarray, np.ndarray]:
    """Decimate ``y(t)`` to at most ``max_points`` keeping each bucket's min and max.

    Parameters
    ----------
    t
        Shape (N,).
    y
        Shape (N,) or (N, k).

    Returns
    -------
    t_d, y_d
        The decimated series (NaN in y stays NaN), min and max of each bucket interleaved.
    """
    n = t.shape[0]
    buckets = max_points // 2
    if n <= max_points:
        return t, y
    edges = np.linspace(0, n, buckets + 1).astype(int)
    y2 = y.reshape(n, -1)
    t_out = np.repeat(t[edges[:-1]], 2)
    out = np.empty((2 * buckets, y2.shape[1]))
    low = np.fmin.reduceat(y2, edges[:-1], axis=0)  # fmin/fmax skip NaN unless all are NaN
    high = np.fmax.reduceat(y2, edges[:-1], axis=0)
    out[0::2], out[1::2] = low, high
    return t_out, out.reshape((2 * buckets,) + y.shape[1:])


def min_max(t: np.ndarray, y: np.ndarray, buckets: int = 1500) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Min and max of a 1-D ``y`` per bucket of samples: ``(t_bucket, low, high)``."""
    n = t.shape[0]
    if n <= buckets:
        return t, y, y
    edges = np.linspace(0, n, buckets + 1).astype(int)[:-1]
    with np.errstate(invalid="ignore"):
        return t[edges], np.fmin.reduceat(y, edges), np.fmax.reduceat(y, edges)


def running_mean(result: Result, y: np.ndarray, window_s: float = MEAN_WINDOW_S, passes: int = 1) -> np.ndarray:
    """Centred running mean of ``y`` (shape (N,) or (N, k)) over ``window_s``, restarted at each
    switch so that no mean mixes two modes (shorter windows at the ends of a segment).

    ``passes=2`` applies it twice (a triangular window): a boxcar lets through about 1/(pi f w)
    of a ripple at f, twice about the square of that.
    """
    w = max(1, int(round(window_s / result.sample_time)))
    out = np.asarray(y, dtype=float).reshape(y.shape[0], -1)
    for _ in range(passes):
        src, out = out, np.empty_like(out)
        for a, b, _ in segments(result["mode_flag"]):
            m = b - a
            csum = np.vstack([np.zeros((1, src.shape[1])), np.cumsum(src[a:b], axis=0)])
            i = np.arange(m)
            lo, hi = np.clip(i - w // 2, 0, m), np.clip(i + w - w // 2, 0, m)
            out[a:b] = (csum[hi] - csum[lo]) / (hi - lo)[:, None]
    return out.reshape(y.shape)


def _joint(j: int) -> str:
    return f"joint {j + 1}"


def _n(result: Result) -> int:
    return result["q"].shape[1]


def _mode_shading(ax, result: Result) -> None:
    """Shade each mode's stretch of the time axis in its colour."""
    t = result["t"]
    for a, b, flag in segments(result["mode_flag"]):
        end = t[b] if b < t.size else t[-1]
        ax.axvspan(t[a], end, color=MODE_COLOURS[flag], alpha=0.10, lw=0, zorder=0)


def _mode_handles(results) -> list:
    """Legend entries for the shades of the modes the runs used."""
    from matplotlib.patches import Patch

    used = set()
    for result in results:
        used |= set(np.unique(result["mode_flag"]).tolist())
    return [Patch(color=MODE_COLOURS[f], alpha=0.25, label=f"shaded: {MODE_NAMES[f]}") for f in (1, -1) if f in used]


def _raw_and_mean(ax, result: Result, y: np.ndarray, colour, *, label: str | None = None,
                  window_s: float = MEAN_WINDOW_S):
    """Draw a chattering 1-D series: faint min-max band of the raw signal, its running mean on top."""
    t = result["t"]
    tb, low, high = min_max(t, y)
    ax.fill_between(tb, low, high, color=colour, alpha=RAW_ALPHA, lw=0, step="post",
                    label=None if label is None else f"{label}: raw (min-max per pixel)")
    mean = running_mean(result, y, window_s, passes=2)
    ax.plot(*envelope(t, mean), color=colour, lw=1.1,
            label=None if label is None else f"{label}: mean (2 passes of a {window_s * 1e3:g}-ms running mean)")
    return mean


def _robust_limits(ax, values: list[np.ndarray], unit: str, *, q: float = 99.8, pad: float = 0.15,
                   symmetric: bool = False) -> None:
    """Y limits from the ``q``-th percentile range of the values; what lies beyond is noted in the panel."""
    data = np.concatenate([np.ravel(v) for v in values])
    data = data[np.isfinite(data)]
    if data.size == 0:
        return
    low, high = np.percentile(data, [100 - q, q])
    if symmetric:
        high = max(abs(low), abs(high))
        low = -high
    span = max(high - low, 1e-12)
    low, high = low - pad * span, high + pad * span
    ax.set_ylim(low, high)
    outside = (data < low) | (data > high)
    if outside.any():
        worst = data[np.argmax(np.abs(data))]
        ax.text(0.99, 0.97, f"off scale: {100 * outside.mean():.2g} % of samples, extreme {worst:.3g} {unit}",
                transform=ax.transAxes, ha="right", va="top", fontsize=7, color="0.25",
                bbox=dict(facecolor="white", edgecolor="none", alpha=0.8, pad=1.0))


def _outside_legend(ax, handles=None, **kwargs) -> None:
    """A legend to the right of the axes, off the data."""
    if handles is None:
        handles = ax.get_legend_handles_labels()[0]
    ax.legend(handles=handles, loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8, borderaxespad=0, **kwargs)


def _time_axis(ax, result: Result) -> None:
    t = result["t"]
    ax.set_xlim(t[0], t[-1])
    ax.set_xlabel("t [s]")


def fig2_overview(result: Result):
    """Fig. 2: tool path vs reference, the switching index of each mode with its threshold, the
    torques per joint and the mode flag."""
    from matplotlib.ticker import MaxNLocator

    from .replay import robot_of

    n = _n(result)
    t, flag = result["t"], result["mode_flag"]
    switched = bool(np.isfinite(result["p_sw"]).any())
    fig = _figure(figsize=(14, 1.9 * max(n, 3) + 3.8))
    gs = fig.add_gridspec(1, 2, width_ratios=(1, 1))
    if switched:
        # Left: the path on top, the torques below (one panel per joint). Right: each mode's index, the flag.
        left = gs[0, 0].subgridspec(n + 1, 1, height_ratios=(1.8,) + (1,) * n)
        ax_path = fig.add_subplot(left[0])
        tau_axes = [fig.add_subplot(left[1 + j]) for j in range(n)]
        right = gs[0, 1].subgridspec(3, 1, height_ratios=(1.3, 1.3, 0.8))
        top = right[0].subgridspec(1, 2, width_ratios=(3, 1))
        ax_i1, ax_zoom = fig.add_subplot(top[0]), fig.add_subplot(top[1])
        ax_i2, ax_flag = fig.add_subplot(right[1]), fig.add_subplot(right[2])
    else:
        # No switching block, so no index: the path on the left, the torques and the flag on the right.
        ax_path = fig.add_subplot(gs[0, 0])
        right = gs[0, 1].subgridspec(n + 1, 1, height_ratios=(1,) * n + (0.45,))
        tau_axes = [fig.add_subplot(right[j]) for j in range(n)]
        ax_flag = fig.add_subplot(right[n])

    robot = robot_of(result)
    step = max(1, result.n_samples // 2000)
    ref = robot.tool_position(result["q_ref"][::step])
    ax_path.plot(ref[:, 0], ref[:, 2], "--", color="tab:blue", lw=1.4, label="reference")
    ax_path.plot(result["tool_xz"][::step, 0], result["tool_xz"][::step, 1], color="tab:red", lw=1.2, label="actual")
    ax_path.plot(*result["tool_xz"][0], "o", color="tab:red", ms=6, label="actual at t = 0")
    ax_path.plot(*ref[0, [0, 2]], "s", color="tab:blue", ms=5, label="reference at t = 0")
    ax_path.plot(*result["tool_xz"][-1], "x", color="black", ms=7, label=f"actual at t = {t[-1]:.3g} s")
    ax_path.set(xlabel="x [m]", ylabel="z [m]", title="tool point in the plane of motion (x-z)")
    ax_path.set_aspect("equal", adjustable="datalim")  # fill the panel, widen the data range instead
    ax_path.xaxis.set_major_locator(MaxNLocator(5))
    ax_path.yaxis.set_major_locator(MaxNLocator(4))
    _outside_legend(ax_path)

    for j, ax in enumerate(tau_axes):
        _mode_shading(ax, result)
        tau = result["tau"][:, j]
        _raw_and_mean(ax, result, tau, "0.2", label=r"$\tau$")
        _robust_limits(ax, [tau], "N m", q=99.9)
        ax.set_ylabel(rf"$\tau_{j + 1}$ [N m]")
        ax.set_title(f"torque, {_joint(j)}", fontsize=9, loc="left")
        _time_axis(ax, result)
        ax.yaxis.set_major_locator(MaxNLocator(4))
    handles = tau_axes[0].get_legend_handles_labels()[0] + _mode_handles([result])

    if switched:
        p = result["p_sw"]
        t_max = result.scenario["switching"]["t_max"]
        a_min = result.scenario["switching"]["a_min"]
        for ax, mode, thr, thr_label, name, side, rule in (
            (ax_i1, 1, t_max, r"$T_{max}$", r"\hat h_{dec}", "motor side", "to Mode 2 above it"),
            (ax_i2, -1, a_min, r"$A_{min}$", r"\hat h_{cen}", "joint side", "to Mode 1 below it"),
        ):
            number = 1 if mode == 1 else 2
            _mode_shading(ax, result)
            values = np.where(flag == mode, p, np.nan)
            ax.plot(*envelope(t, values), color=MODE_COLOURS[mode], lw=1.2,
                    label=rf"$p_{{sw}}({name})$, {side}, drawn while in Mode {number}")
            ax.axhline(thr, ls="--", color="darkred", lw=1.0, label=f"{thr_label} = {thr:.3g}: switch {rule}")
            ax.set_ylabel(rf"Mode {number}: $p_{{sw}}({name})$ [rad/s$^2$]")
            positive = values[np.isfinite(values) & (values > 0)]
            if mode == -1 and positive.size:
                ax.set_yscale("log")
            _time_axis(ax, result)
            ax.legend(loc="lower left", bbox_to_anchor=(0.0, 1.0), fontsize=8, ncol=1, borderaxespad=0.2, frameon=False)
        _zoom_first_segment(ax_zoom, result, values=np.where(flag == int(flag[0]), p, np.nan),
                            threshold=t_max if flag[0] == 1 else a_min)
        dwell = result.scenario["switching"]["dwell_s"]
        switches = result.facts.get("switch_times_s", [])
        shown = ", ".join(f"{s:.3g}" for s in switches[:4]) + (" ..." if len(switches) > 4 else "")
        ax_flag.set_title(f"{len(switches)} switch(es) at {shown} s (dwell {dwell * 1e3:g} ms)", fontsize=9, loc="left")
    else:
        ax_flag.set_title(f"no switching block: {MODE_NAMES[int(flag[0])]} throughout", fontsize=10, loc="left")

    _mode_shading(ax_flag, result)
    ax_flag.step(t, flag, where="post", color="black")
    ax_flag.set(ylabel="mode flag [-]", ylim=(-1.5, 1.5))
    ax_flag.set_yticks([-1, 1], ["-1: Mode 2", "+1: Mode 1"])
    _time_axis(ax_flag, result)
    fig.legend(handles=handles, loc="outside lower center", ncol=4, fontsize=8, frameon=False)
    fig.suptitle(f"Fig. 2 — strategy {result.strategy}")
    return fig


def _zoom_first_segment(ax, result: Result, values: np.ndarray, threshold: float) -> None:
    """The index over the first mode segment and as long again, on an axis of its own: at the
    full time scale a first segment of one dwell is a few pixels wide."""
    t, flag = result["t"], result["mode_flag"]
    a, b, first = segments(flag)[0]
    end = min(t[-1], t[a] + 2.0 * (t[min(b, t.size - 1)] - t[a]))
    keep = t <= end
    _mode_shading(ax, result)
    ax.plot(t[keep], values[keep], color=MODE_COLOURS[first], lw=1.0)
    ax.axhline(threshold, ls="--", color="darkred", lw=0.8)
    ax.set_xlim(t[a], end)
    ax.set_xlabel("t [s]")
    ax.set_ylabel("[rad/s$^2$]", labelpad=1)
    ax.set_title(f"zoom: first {1e3 * (t[min(b, t.size - 1)] - t[a]):.3g} ms", fontsize=8, loc="left")
    ax.tick_params(labelsize=7)
    from matplotlib.ticker import MaxNLocator

    ax.xaxis.set_major_locator(MaxNLocator(3))


def sigma_over_band(result: Result) -> np.ndarray:
    """|Sigma_j| divided by the discrete sliding band of the active mode and joint, shape (N, n).

    Each mode's Sigma is in its own coordinates (Mode 1 motor side, Mode 2 joint side); the
    band (``result.facts["sliding_band"]``, (2, n)) is in the same units, so the ratio compares
    the modes: below 1 after the reaching phase means sliding is kept.
    """
    band = np.asarray(result.facts["sliding_band"], dtype=float)
    row = np.where(result["mode_flag"] == 1, 0, 1)
    return np.abs(result["Sigma"]) / band[row]


def fig3_sliding(result: Result):
    """Fig. 3: the integral sliding variable of the active mode per joint, as |Sigma_j| over its
    discrete sliding band (each mode in its own coordinates, made comparable by its band)."""
    n = _n(result)
    fig = _figure(figsize=(11, 2.5 * n + 0.8))
    axes = np.atleast_1d(fig.subplots(n, 1, sharex=True))
    t = result["t"]
    band = np.asarray(result.facts["sliding_band"], dtype=float)
    ratio = sigma_over_band(result)
    floor = 1e-2
    reaching_s = result.scenario.get("checks", {}).get("reaching_s")
    rms = np.sqrt(running_mean(result, ratio**2))
    after = t >= (reaching_s or 0.0)
    flag = result["mode_flag"]
    for j, ax in enumerate(axes):
        _mode_shading(ax, result)
        tb, _, high = min_max(t, ratio[:, j])
        ax.step(tb, np.maximum(high, floor), where="post", color="black", lw=0.8,
                label="max per pixel column (envelope)")
        ax.plot(*envelope(t, np.maximum(rms[:, j], floor)), color="0.55", lw=0.8,
                label=f"{MEAN_WINDOW_S * 1e3:g}-ms running RMS")
        ax.axhline(1.0, color="darkred", ls="--", lw=1.0, label="|Σ| = band")
        if reaching_s:
            ax.axvline(reaching_s, color="0.3", ls=":", lw=1.0, label=f"end of the reaching phase ({reaching_s:g} s)")
        ax.set_yscale("log")
        ax.set_ylim(floor, max(10.0, 2 * np.nanmax(high)))
        ax.set_ylabel(rf"$|\Sigma_{j + 1}|$ / band [-]")
        parts = []
        for f, row in ((1, 0), (-1, 1)):
            sel = after & (flag == f)
            if sel.any():
                parts.append(f"Mode {row + 1}: band {band[row, j]:.3g} rad/s ({'motor' if f == 1 else 'joint'} side), "
                             f"max after reaching {np.max(ratio[sel, j]):.2f}")
        ax.set_title(f"{_joint(j)} — " + "; ".join(parts), fontsize=9, loc="left")
        _time_axis(ax, result)
        if j == 0:
            _outside_legend(ax, ax.get_legend_handles_labels()[0] + _mode_handles([result]))
    fig.suptitle(f"Fig. 3 — |Σ| = |σ + φ| of the active mode over that mode's discrete sliding band, strategy "
                 f"{result.strategy}\n(each mode in its own coordinates; below 1 after the reaching phase: sliding kept)",
                 fontsize=11)
    return fig


def fig4_joints(result: Result):
    """Fig. 4: per joint, position, velocity and acceleration against the reference, each with its
    error on an axis of its own."""
    n = _n(result)
    rows = (
        ("q", "q_ref", r"$q$ [rad]", r"$|q_{ref} - q|$ [rad]", "rad"),
        ("dq", "dq_ref", r"$\dot q$ [rad/s]", r"$|\dot q_{ref} - \dot q|$ [rad/s]", "rad/s"),
        ("ddq", "ddq_ref", r"$\ddot q$ [rad/s$^2$]", r"$\ddot q_{ref} - \ddot q$ [rad/s$^2$]", "rad/s²"),
    )
    fig = _figure(figsize=(4.6 * n, 15))
    axes = fig.subplots(2 * len(rows), n, sharex=True, squeeze=False)
    t = result["t"]
    for r, (actual, reference, label, err_label, unit) in enumerate(rows):
        error = result[reference] - result[actual]
        for j in range(n):
            ax, ax_e = axes[2 * r, j], axes[2 * r + 1, j]
            for a in (ax, ax_e):
                _mode_shading(a, result)
                _time_axis(a, result)
            if r < 2:  # smooth: drawn as they are (min-max per pixel), the error on a log axis
                ax.plot(*envelope(t, result[actual][:, j]), color="black", lw=0.9, label="actual")
                ax.plot(t, result[reference][:, j], "--", color="tab:cyan", lw=1.0, label="reference")
                tb, low, high = min_max(t, np.abs(error[:, j]))
                ax_e.fill_between(tb, np.maximum(low, 1e-14), high, color="tab:red", alpha=0.25, lw=0, step="post",
                                  label="|error|: min-max per pixel")
                ax_e.step(tb, high, where="post", color="tab:red", lw=0.7, label="|error|: max per pixel")
                ax_e.set_yscale("log")
                ax_e.set_ylim(max(np.nanpercentile(high, 1) / 3, 1e-14), None)
            else:  # chattering at the sample rate: running mean on the faint raw band
                mean = _raw_and_mean(ax, result, result[actual][:, j], "black", label=r"$\ddot q$",
                                     window_s=ACCEL_WINDOW_S)
                ax.plot(t, result[reference][:, j], "--", color="tab:cyan", lw=1.0, label="reference")
                _robust_limits(ax, [mean, result[reference][:, j]], unit, q=99.5, pad=0.3)
                mean_e = _raw_and_mean(ax_e, result, error[:, j], "tab:red", label="error", window_s=ACCEL_WINDOW_S)
                _robust_limits(ax_e, [mean_e], unit, q=99.5, pad=0.3, symmetric=True)
            ax.set_ylabel(label)
            ax_e.set_ylabel(err_label)
            if r == 0:
                ax.set_title(_joint(j))
            if j == n - 1:
                _outside_legend(ax, ax.get_legend_handles_labels()[0] + (_mode_handles([result]) if r == 0 else []))
                _outside_legend(ax_e)
    fig.suptitle(f"Fig. 4 — joints against the reference, errors below each, strategy {result.strategy}")
    return fig


def comparison(results: dict[str, Result]):
    """Sw, Dec and Cen side by side per joint: position error, torque (running mean), torque
    ripple (running RMS about that mean) and perturbation estimate (joint side)."""
    first = next(iter(results.values()))
    n = _n(first)
    fig = _figure(figsize=(4.6 * n + 2.5, 11))
    axes = fig.subplots(4, n, sharex=True, squeeze=False)
    sw = next((r for r in results.values() if r.strategy == "sw"), None)
    order = sorted(results.items(), key=lambda item: item[1].strategy == "sw")  # Sw drawn last, on top
    for label, result in order:
        colour = STRATEGY_COLOURS.get(result.strategy)
        on_top = result.strategy == "sw"
        style = dict(lw=0.9, color=colour, zorder=3) if on_top else dict(lw=2.6, color=colour, alpha=0.55, zorder=2)
        t = result["t"]
        tau = result["tau"]
        mean = running_mean(result, tau, passes=2)
        ripple = np.sqrt(np.maximum(running_mean(result, (tau - mean) ** 2, passes=2), 0.0))
        gear = np.asarray(result.facts["gear_ratio"], dtype=float)
        h = result["h_hat"] / np.where(result["mode_flag"][:, None] == 1, gear[None, :], 1.0)
        for j in range(n):
            tb, _, high = min_max(t, np.abs(result["e"][:, j]))
            axes[0, j].step(tb, high, where="post", label=label, **style)
            axes[1, j].plot(*envelope(t, mean[:, j]), label=label, **style)
            axes[2, j].plot(*envelope(t, ripple[:, j]), label=label, **style)
            axes[3, j].plot(*envelope(t, h[:, j]), label=label, **style)
    labels = (r"$|e|$, max per pixel [rad]", r"$\tau$, mean [N m]", r"$\tau$ ripple, RMS about the mean [N m]",
              r"$\hat h$ (Mode 1: $\hat h_{dec}/K_r$) [rad/s$^2$]")
    for j in range(n):
        axes[0, j].set_title(_joint(j))
        axes[0, j].set_yscale("log")
        axes[2, j].set_yscale("log")
        for r in range(4):
            ax = axes[r, j]
            if sw is not None:
                _mode_shading(ax, sw)
            _time_axis(ax, first)
            ax.set_ylabel(labels[r])
        _robust_limits(axes[1, j], [l.get_ydata() for l in axes[1, j].get_lines()], "N m", q=99.5)
        _robust_limits(axes[3, j], [l.get_ydata() for l in axes[3, j].get_lines()], "rad/s²", q=99.5)
        ripples = np.concatenate([l.get_ydata() for l in axes[2, j].get_lines()])
        ripples = ripples[np.isfinite(ripples) & (ripples > 0)]
        if ripples.size:
            axes[2, j].set_ylim(np.percentile(ripples, 0.5) / 2, np.percentile(ripples, 99.5) * 3)
    handles = axes[0, -1].get_legend_handles_labels()[0]
    if sw is not None:
        from matplotlib.patches import Patch

        handles += [Patch(color=MODE_COLOURS[f], alpha=0.25, label=f"shaded: Sw in {MODE_NAMES[f].split(' (')[0]}")
                    for f in (1, -1) if f in set(np.unique(sw["mode_flag"]).tolist())]
    _outside_legend(axes[0, -1], handles)
    fig.suptitle(f"Strategies side by side. Torque: its mean (2 passes of a {MEAN_WINDOW_S * 1e3:g}-ms running mean) "
                 f"and the RMS of the rest about it (the chattering), over the same window")
    return fig


def estimator(result: Result):
    """The perturbation estimator at work: h_hat against the true h (raw faint, and through the
    estimator's filter), one column per mode used, each in that mode's coordinates."""
    n = _n(result)
    modes = [f for f in (1, -1) if np.any(result["mode_flag"] == f)]
    fig = _figure(figsize=(5.5 * len(modes) + 2.5, 2.6 * n + 0.8))
    axes = fig.subplots(n, len(modes), sharex=True, squeeze=False)
    t = result["t"]
    filtered = filtered_true_h(result)
    for c, mode in enumerate(modes):
        inside = result["mode_flag"] == mode
        side, sub = ("motor side", "dec") if mode == 1 else ("joint side", "cen")
        for j in range(n):
            ax = axes[j, c]
            _mode_shading(ax, result)
            raw = np.where(inside, result["h_true"][:, j], np.nan)
            tb, low, high = min_max(t, raw)
            ax.fill_between(tb, low, high, color="0.5", alpha=RAW_ALPHA, lw=0, step="post",
                            label="true h, raw from the plant (min-max per pixel)")
            f = np.where(inside, filtered[:, j], np.nan)
            h = np.where(inside, result["h_hat"][:, j], np.nan)
            tb, low, high = min_max(t, h)
            ax.fill_between(tb, low, high, color="tab:red", alpha=0.45, lw=0, step="post",
                            label="ĥ = −ũ, the estimate (min-max per pixel)")
            ax.plot(*envelope(t, f), color="black", lw=0.9, label="true h through the filter F (on top)")
            _robust_limits(ax, [f, h], "rad/s²", q=99.0, pad=0.25)
            ax.set_ylabel(rf"$h_{{{sub},{j + 1}}}$ [rad/s$^2$]")
            _time_axis(ax, result)
            if j == 0:
                ax.set_title(f"{MODE_NAMES[mode]}", fontsize=10)
    _outside_legend(axes[0, -1], axes[0, -1].get_legend_handles_labels()[0] + _mode_handles([result]))
    fig.suptitle(f"Perturbation estimator, strategy {result.strategy} (each mode's samples in its own coordinates)")
    return fig


FORMATS = ("png", "svg")


def check_formats(formats) -> None:
    """Raise ``InputError`` unless every format is png, svg or pdf (and there is one)."""
    unknown = sorted(set(formats) - {"png", "svg", "pdf"})
    if unknown or not formats:
        raise InputError(f"figure formats must be among png, svg, pdf; got {list(formats)}")


def _save(fig, stem: Path, formats) -> list[Path]:
    written = []
    for ext in formats:
        path = stem.with_suffix(f".{ext}")
        with atomic_open(path, "wb") as handle:
            fig.savefig(handle, format=ext, dpi=110)
        written.append(path)
    return written


def write_all(results: dict[str, Result], out_dir: str | os.PathLike, *, formats=FORMATS) -> list[Path]:
    """Write every figure into ``out_dir`` (PNG and SVG by default).

    Parameters
    ----------
    results
        Label -> result. The per-run figures (2, 3, 4, estimator) use the switched run if there
        is one, else the first.
    formats
        File formats, among ``"png"``, ``"svg"``, ``"pdf"``.
    """
    check_formats(formats)
    out = Path(out_dir)
    if not out.is_dir():
        raise InputError(f"figure folder does not exist: {out}")
    if not results:
        raise InputError("no results to plot")
    main = next((r for r in results.values() if r.strategy == "sw"), next(iter(results.values())))
    figures = {
        "fig2_overview": fig2_overview(main),
        "fig3_sliding": fig3_sliding(main),
        "fig4_joints": fig4_joints(main),
        "comparison": comparison(results),
        "estimator": estimator(main),
    }
    written = []
    for name, fig in figures.items():
        written += _save(fig, out / name, formats)
    return written
