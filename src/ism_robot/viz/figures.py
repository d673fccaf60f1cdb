"""The paper's figures (and one it lacks) from results, made to be reused.

Every figure function takes results and returns a ``matplotlib.figure.Figure`` made outside
pyplot (it never shows anything), and takes the same options:

- ``fig=``: draw into this figure or subfigure (``Figure.subfigures``) instead of a new one, so a
  figure can be a panel of yours; the one-axis functions (:func:`tool_path`) take ``ax=``;
- ``window=(t0, t1)``: only that stretch of simulated time, in seconds;
- ``joints=[1, 3]``: only those joints, numbered from 1 as the figures label them;
- ``style="screen"`` (the default) or ``"paper"``, a column of a two-column paper with fonts
  readable in print (:data:`STYLES`), or a dict of matplotlib rcParams of your own.

Conventions, the same in every figure:

- one quantity per axis, its unit in brackets in the label (``[-]`` when dimensionless);
- the modes as a strip along the bottom of every time axis: orange Mode 1 (decentralized, motor
  side), blue Mode 2 (centralized, joint side), with a legend entry for each;
- a chattering signal is drawn as its running mean over :data:`MEAN_WINDOW_S` (restarted at each
  switch) with the raw signal's envelope (min and max per pixel column) as two thin lines;
- a value far beyond the rest (the t = 0 sample meeting the initial error) is left off scale
  and written in the panel instead, so it does not flatten everything else;
- panels of many joints wrap: at most :data:`JOINTS_PER_ROW` joints side by side;
- each strategy has its own colour (:func:`strategy_colours`), the paper's three always the same.

Computing stays apart from drawing: the numbers come from :mod:`ism_robot.metrics` and the
helpers here (:func:`running_mean`, :func:`sigma_over_band`, :func:`envelope`).
"""

from __future__ import annotations

import contextlib
import os
from pathlib import Path
from typing import Mapping, Sequence

import numpy as np

from .._io import atomic_open
from ..errors import InputError
from ..metrics import filtered_true_h, segments
from ..results import BOTH_LOOPS_SERIES, Result

PAPER_COLOURS = {"Sw": "black", "Dec": "tab:orange", "Cen": "tab:blue"}
"""The paper's strategies, by label, always in these colours."""
OTHER_COLOURS = ("tab:green", "tab:red", "tab:purple", "tab:brown", "tab:pink", "tab:olive", "tab:cyan", "tab:gray")
"""Then any other strategy (a law variant, a plug-in), in order; beyond these, hues evenly spread."""
MODE_COLOURS = {1: "tab:orange", -1: "tab:blue"}  # the replay colours the links the same way
MODE_NAMES = {1: "Mode 1 (decentralized, motor side)", -1: "Mode 2 (centralized, joint side)"}
MEAN_WINDOW_S = 0.01  # running-mean window for the chattering signals
ACCEL_WINDOW_S = 0.05  # the accelerations chatter at 0.2-10 kHz; 10 ms leaves a visible ripple
JOINTS_PER_ROW = 3
"""Joints side by side before the panels wrap to a new row of joints."""

_BASE_RC = {"axes.grid": True, "grid.alpha": 0.25, "grid.linewidth": 0.5, "axes.formatter.useoffset": False,
            "axes.formatter.limits": (-3, 4), "legend.frameon": False}
STYLES: dict[str, dict] = {
    # A screen: about 1500 px wide at the saved 110 dpi.
    "screen": {**_BASE_RC, "font.size": 10, "axes.titlesize": 10, "axes.labelsize": 10, "xtick.labelsize": 9,
               "ytick.labelsize": 9, "legend.fontsize": 9, "figure.titlesize": 11},
    # A paper: the figure is the text width of a two-column paper (7 in), fonts 7-8 pt as printed.
    "paper": {**_BASE_RC, "font.size": 8, "axes.titlesize": 8, "axes.labelsize": 8, "xtick.labelsize": 7,
              "ytick.labelsize": 7, "legend.fontsize": 7, "figure.titlesize": 9, "lines.linewidth": 0.9,
              "font.family": "serif", "mathtext.fontset": "dejavuserif"},
}
"""Named styles: matplotlib rcParams, used while a figure is made."""
PANEL_INCHES = {"screen": (4.6, 2.3), "paper": (2.3, 1.35)}
"""Width and height of one panel per style (a figure of a custom style uses the screen's)."""
SAVE_DPI = {"screen": 110, "paper": 300}
PAPER_WIDTH_IN = 7.0
"""The text width of a two-column paper (IEEE: 7.16 in), the width of every paper-style figure."""


def _style_name(style) -> str:
    return style if isinstance(style, str) else "screen"


def style_rc(style) -> dict:
    """The rcParams of ``style``: a name of :data:`STYLES` or a dict of rcParams (over the screen style).

    Raises
    ------
    InputError
        For an unknown style name.
    """
    if style is None:
        style = "screen"
    if isinstance(style, Mapping):
        return {**STYLES["screen"], **style}
    if style not in STYLES:
        raise InputError(f"figure style must be one of {', '.join(STYLES)} or a dict of rcParams, got {style!r}")
    return STYLES[style]


@contextlib.contextmanager
def styled(style):
    """A context in which figures are made in ``style`` (see :func:`style_rc`)."""
    import matplotlib

    with matplotlib.rc_context(style_rc(style)):
        yield


def strategy_colours(labels: Sequence[str]) -> dict[str, str]:
    """A distinct colour for each label: the paper's Sw, Dec, Cen in :data:`PAPER_COLOURS`, any
    other in :data:`OTHER_COLOURS` order, then evenly spread hues, so no two share one."""
    import matplotlib.colors as mcolors

    colours, others = {}, iter(OTHER_COLOURS)
    extra = [lab for lab in labels if lab not in PAPER_COLOURS][len(OTHER_COLOURS):]
    spread = iter(mcolors.hsv_to_rgb((i / max(len(extra), 1), 0.75, 0.7)) for i in range(len(extra)))
    for lab in dict.fromkeys(labels):
        if lab in PAPER_COLOURS:
            colours[lab] = PAPER_COLOURS[lab]
        else:
            colours[lab] = next(others, None) or mcolors.to_hex(next(spread))
    return colours


def check_window(window, start: float, end: float) -> tuple[float, float] | None:
    """``window`` as two times ``(t0, t1)`` that overlap a run from ``start`` to ``end`` s.

    Raises
    ------
    InputError
        If the window is not two increasing times, or lies outside the run.
    """
    if window is None:
        return None
    try:
        t0, t1 = (float(x) for x in window)
    except (TypeError, ValueError):
        raise InputError(f"figure window must be two times (t0, t1) in s, got {window!r}") from None
    if not (t1 > t0 and t0 < end and t1 > start):
        raise InputError(f"figure window ({t0:g}, {t1:g}) s holds no stretch of the run ({start:g} to {end:g} s)")
    return t0, t1


def windowed(result: Result, window: tuple[float, float] | None) -> Result:
    """The part of ``result`` with ``window[0] <= t <= window[1]`` (the whole run for ``None``).

    What depends on the past (the true h through the estimator's filter) is computed on the whole
    run before it is cut: see :func:`estimator`.

    Raises
    ------
    InputError
        If the window is not two increasing times that hold samples of the run.
    """
    t = result["t"]
    window = check_window(window, float(t[0]), float(t[-1]))
    if window is None:
        return result
    t0, t1 = window
    keep = (t >= t0) & (t <= t1)
    if keep.sum() < 2:
        raise InputError(f"figure window ({t0:g}, {t1:g}) s holds no stretch of the run ({t[0]:g} to {t[-1]:g} s)")
    sl = slice(int(np.argmax(keep)), int(len(keep) - np.argmax(keep[::-1])))
    facts = dict(result.facts)
    if "switch_times_s" in facts:
        facts["switch_times_s"] = [s for s in facts["switch_times_s"] if t0 <= s <= t1]
    return Result(result.strategy, {k: v[sl] for k, v in result.series.items()}, result.scenario, result.seed,
                  result.versions, facts)


def joint_indices(n_joints: int, joints: Sequence[int] | None) -> list[int]:
    """0-based indices of the joints numbered ``joints`` (from 1; every joint for ``None``) of a
    robot of ``n_joints``.

    Raises
    ------
    InputError
        For a joint the robot does not have, or an empty selection.
    """
    if joints is None:
        return list(range(n_joints))
    chosen = [int(j) for j in joints]
    bad = [j for j in chosen if not 1 <= j <= n_joints]
    if bad or not chosen:
        raise InputError(f"figure joints must be among 1..{n_joints} (numbered from 1), got {list(joints)!r}")
    return [j - 1 for j in dict.fromkeys(chosen)]


def _n(result: Result) -> int:
    return result["q"].shape[1]


def _view(result: Result, window, joints) -> tuple[Result, list[int]]:
    """The run cut to ``window`` and the 0-based indices of ``joints``: what a figure draws."""
    result = windowed(result, window)
    return result, joint_indices(_n(result), joints)


def _figure(fig, style, width: float, height: float):
    """``fig`` (a Figure or SubFigure to draw into) or a new Figure of about width x height
    panels of the style, outside pyplot: no global state, never shown, any backend."""
    if fig is not None:
        return fig
    from matplotlib.figure import Figure

    name = _style_name(style)
    w, h = PANEL_INCHES.get(name, PANEL_INCHES["screen"])
    # A paper's figure spans its text width, whatever the panels; a screen's grows with them.
    return Figure(figsize=(PAPER_WIDTH_IN if name == "paper" else w * width, h * height), layout="constrained")


def _blocks(columns: list[int]) -> list[list[int]]:
    """The joints in rows of at most :data:`JOINTS_PER_ROW`."""
    return [columns[i:i + JOINTS_PER_ROW] for i in range(0, len(columns), JOINTS_PER_ROW)]


def _joint_grid(fig, rows_per_joint: int, joints: list[int], **subplot_kw) -> dict[int, list]:
    """Axes for ``rows_per_joint`` panels of each joint, joints side by side, wrapped into blocks:
    ``{joint: [axis of each row]}``."""
    blocks = _blocks(joints)
    width = min(len(joints), JOINTS_PER_ROW)
    grid = fig.add_gridspec(rows_per_joint * len(blocks), width)
    axes = {}
    first = None
    for b, block in enumerate(blocks):
        for c, j in enumerate(block):
            column = []
            for r in range(rows_per_joint):
                ax = fig.add_subplot(grid[b * rows_per_joint + r, c], sharex=first, **subplot_kw)
                first = first or ax
                column.append(ax)
            axes[j] = column
    return axes


def _legend(fig, handles, ncol: int = 3) -> None:
    """One legend for the figure, below its panels (never over a title or the data)."""
    seen, unique = set(), []
    for h in handles:
        if h.get_label() not in seen and not h.get_label().startswith("_"):
            seen.add(h.get_label())
            unique.append(h)
    fig.legend(handles=unique, loc="outside lower center", ncol=ncol)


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


def _mode_strip(ax, result: Result) -> None:
    """The active mode as a strip along the bottom of a time axis (opaque, so nothing drawn over
    the data mixes with it)."""
    t = result["t"]
    for a, b, flag in segments(result["mode_flag"]):
        end = t[b] if b < t.size else t[-1]
        ax.axvspan(t[a], end, ymin=0.0, ymax=0.035, color=MODE_COLOURS[flag], alpha=0.9, lw=0, zorder=1)


def _mode_handles(results, who: str = "") -> list:
    """Legend entries for the strips of the modes the runs used."""
    from matplotlib.patches import Patch

    used = set()
    for result in results:
        used |= set(np.unique(result["mode_flag"]).tolist())
    return [Patch(color=MODE_COLOURS[f], label=f"bottom strip: {who}{MODE_NAMES[f]}") for f in (1, -1) if f in used]


def _raw_and_mean(ax, result: Result, y: np.ndarray, colour, *, label: str | None = None,
                  window_s: float = MEAN_WINDOW_S):
    """Draw a chattering 1-D series: its running mean, with the raw signal's min and max per
    pixel column as two thin lines (an envelope, not a fill: what lies under it stays visible)."""
    t = result["t"]
    tb, low, high = min_max(t, y)
    ax.plot(tb, high, color=colour, lw=0.4, alpha=0.45, drawstyle="steps-post",
            label=None if label is None else f"{label}: raw, min and max per pixel column")
    ax.plot(tb, low, color=colour, lw=0.4, alpha=0.45, drawstyle="steps-post")
    mean = running_mean(result, y, window_s, passes=2)
    ax.plot(*envelope(t, mean), color=colour, lw=1.3,
            label=None if label is None else f"{label}: mean (2 passes of a {window_s * 1e3:g}-ms running mean)")
    return mean


def _robust_limits(ax, values: list[np.ndarray], unit: str, *, q: float = 99.8, pad: float = 0.15,
                   symmetric: bool = False) -> None:
    """Y limits from the ``q``-th percentile range of the values; what lies beyond is noted in the panel."""
    data = np.concatenate([np.ravel(v) for v in values]) if values else np.array([])
    data = data[np.isfinite(data)]
    if data.size == 0:
        return
    low, high = np.percentile(data, [100 - q, q])
    if symmetric:
        high = max(abs(low), abs(high))
        low = -high
    span = max(high - low, 1e-12 * max(1.0, abs(low), abs(high)))  # relative: 1e209 +- 1e-12 is 1e209
    low, high = low - pad * span, high + pad * span
    ax.set_ylim(low, high)
    outside = (data < low) | (data > high)
    if outside.any():
        worst = data[np.argmax(np.abs(data))]
        ax.text(0.99, 0.97, f"off scale: {100 * outside.mean():.2g} % of samples, extreme {worst:.3g} {unit}",
                transform=ax.transAxes, ha="right", va="top", fontsize="x-small", color="0.25",
                bbox=dict(facecolor="white", edgecolor="none", alpha=0.8, pad=1.0))


def _time_axis(ax, result: Result) -> None:
    t = result["t"]
    ax.set_xlim(t[0], t[-1])
    ax.set_xlabel("t [s]")


def _title(name: str, result: Result) -> str:
    from ..comparison import label

    return f"{name} — {label(result.strategy)}"


def tool_path(result: Result, *, ax=None, window=None, style=None):
    """The tool point in the plane of motion against the reference (Fig. 2, left).

    Parameters
    ----------
    result
        A run.
    ax
        The axis to draw on (a new figure of one panel if ``None``).
    window, style
        As in every figure of this module.

    Returns
    -------
    matplotlib.figure.Figure
        The figure of ``ax``.
    """
    from matplotlib.ticker import MaxNLocator

    from .replay import robot_of

    with styled(style):
        result = windowed(result, window)
        if ax is None:
            ax = _figure(None, style, 1.4, 1.6).add_subplot()
        t = result["t"]
        robot = robot_of(result)
        step = max(1, result.n_samples // 2000)
        ref = robot.tool_position(result["q_ref"][::step])
        ax.plot(ref[:, 0], ref[:, 2], "--", color="tab:green", lw=1.6, label="tool path: reference")
        ax.plot(result["tool_xz"][::step, 0], result["tool_xz"][::step, 1], color="tab:purple", lw=1.1,
                label="tool path: actual")
        ax.plot(*result["tool_xz"][0], "o", color="tab:purple", ms=5, label=f"actual at t = {t[0]:.3g} s")
        ax.plot(*ref[0, [0, 2]], "s", color="tab:green", ms=4, label=f"reference at t = {t[0]:.3g} s")
        ax.plot(*result["tool_xz"][-1], "x", color="black", ms=6, label=f"actual at t = {t[-1]:.3g} s")
        ax.set(xlabel="x [m]", ylabel="z [m]", title="tool point in the plane of motion (x-z)")
        ax.set_aspect("equal", adjustable="datalim")  # fill the panel, widen the data range instead
        ax.xaxis.set_major_locator(MaxNLocator(5))
        ax.yaxis.set_major_locator(MaxNLocator(4))
        ax.legend(loc="best", fontsize="x-small")
        return ax.figure


def fig2_overview(result: Result, *, fig=None, window=None, joints=None, style=None):
    """Fig. 2: tool path vs reference, the switching index of each mode with its threshold, the
    torques per joint and the mode flag.

    Parameters
    ----------
    result
        A run (a strategy without a switching block gets no index panels).
    fig
        A Figure or SubFigure to draw into (a new Figure if ``None``).
    window
        ``(t0, t1)`` in s: only that stretch of the run.
    joints
        The joints whose torque to draw, numbered from 1 (all if ``None``).
    style
        ``"screen"``, ``"paper"`` or a dict of rcParams (:data:`STYLES`).

    Returns
    -------
    matplotlib.figure.Figure
    """
    from matplotlib.ticker import MaxNLocator

    with styled(style):
        result, chosen = _view(result, window, joints)
        n = len(chosen)
        t, flag = result["t"], result["mode_flag"]
        switched = bool(np.isfinite(result["p_sw"]).any())
        fig = _figure(fig, style, 3.0, 0.85 * max(n, 3) + 1.8)
        gs = fig.add_gridspec(1, 2, width_ratios=(1, 1))
        if switched:
            # Left: the path on top, the torques below (one panel per joint). Right: each mode's index, the flag.
            left = gs[0, 0].subgridspec(n + 1, 1, height_ratios=(1.8,) + (1,) * n)
            ax_path = fig.add_subplot(left[0])
            tau_axes = [fig.add_subplot(left[1 + i]) for i in range(n)]
            right = gs[0, 1].subgridspec(3, 1, height_ratios=(1.3, 1.3, 0.8))
            top = right[0].subgridspec(1, 2, width_ratios=(3, 1))
            ax_i1, ax_zoom = fig.add_subplot(top[0]), fig.add_subplot(top[1])
            ax_i2, ax_flag = fig.add_subplot(right[1]), fig.add_subplot(right[2])
        else:
            # No switching block, so no index: the path on the left, the torques and the flag on the right.
            ax_path = fig.add_subplot(gs[0, 0])
            right = gs[0, 1].subgridspec(n + 1, 1, height_ratios=(1,) * n + (0.45,))
            tau_axes = [fig.add_subplot(right[i]) for i in range(n)]
            ax_flag = fig.add_subplot(right[n])

        tool_path(result, ax=ax_path, style=style)
        for j, ax in zip(chosen, tau_axes):
            _mode_strip(ax, result)
            tau = result["tau"][:, j]
            _raw_and_mean(ax, result, tau, "0.2", label=r"$\tau$")
            _robust_limits(ax, [tau], "N m", q=99.9)
            ax.set_ylabel(rf"$\tau_{j + 1}$ [N m]")
            ax.set_title(f"torque, {_joint(j)}", loc="left")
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
                _mode_strip(ax, result)
                values = np.where(flag == mode, p, np.nan)
                ax.plot(*envelope(t, values), color=MODE_COLOURS[mode], lw=1.2,
                        label=rf"$p_{{sw}}({name})$, {side}, drawn while in Mode {number}")
                ax.axhline(thr, ls="--", color="darkred", lw=1.0, label=f"{thr_label} = {thr:.3g}: switch {rule}")
                ax.set_ylabel(rf"Mode {number}: $p_{{sw}}$ [rad/s$^2$]")
                positive = values[np.isfinite(values) & (values > 0)]
                if mode == -1 and positive.size:
                    ax.set_yscale("log")
                _time_axis(ax, result)
                ax.legend(loc="lower left", bbox_to_anchor=(0.0, 1.0), fontsize="x-small", ncol=1, borderaxespad=0.2)
            _zoom_first_segment(ax_zoom, result, values=np.where(flag == int(flag[0]), p, np.nan),
                                threshold=t_max if flag[0] == 1 else a_min)
            dwell = result.scenario["switching"]["dwell_s"]
            switches = fact(result, "switch_times_s")
            shown = ", ".join(f"{s:.3g}" for s in switches[:4]) + (" ..." if len(switches) > 4 else "")
            ax_flag.set_title(f"{len(switches)} switch(es) at {shown or 'none'} s (dwell {dwell * 1e3:.3g} ms)",
                              loc="left")
        else:
            ax_flag.set_title(f"no switching block: {MODE_NAMES[int(flag[0])]} throughout", loc="left")

        ax_flag.step(t, flag, where="post", color="black")
        ax_flag.set(ylabel="mode flag [-]", ylim=(-1.5, 1.5))
        ax_flag.set_yticks([-1, 1], ["-1: Mode 2", "+1: Mode 1"])
        _time_axis(ax_flag, result)
        _legend(fig, handles, ncol=4)
        fig.suptitle(_title("Fig. 2", result))
        return fig


def _zoom_first_segment(ax, result: Result, values: np.ndarray, threshold: float) -> None:
    """The index over the first mode segment and as long again, on an axis of its own: at the
    full time scale a first segment of one dwell is a few pixels wide."""
    from matplotlib.ticker import MaxNLocator

    t, flag = result["t"], result["mode_flag"]
    a, b, first = segments(flag)[0]
    end = min(t[-1], t[a] + 2.0 * (t[min(b, t.size - 1)] - t[a]))
    keep = t <= end
    _mode_strip(ax, result)
    ax.plot(t[keep], values[keep], color=MODE_COLOURS[first], lw=1.0)
    ax.axhline(threshold, ls="--", color="darkred", lw=0.8)
    ax.set_xlim(t[a], max(end, t[a] + result.sample_time))
    ax.set_xlabel("t [s]")
    ax.set_ylabel("[rad/s$^2$]", labelpad=1)
    ax.set_title(f"zoom: first {1e3 * (t[min(b, t.size - 1)] - t[a]):.3g} ms", fontsize="small", loc="left")
    ax.tick_params(labelsize="x-small")
    ax.xaxis.set_major_locator(MaxNLocator(3))


def fact(result: Result, name: str):
    """``result.facts[name]``, or an error naming the run and the fact (a result built by hand
    may lack it; one of :func:`~ism_robot.simulate.simulate` or :meth:`Result.load` has it).

    Raises
    ------
    InputError
        If the result has no such fact.
    """
    if name not in result.facts:
        raise InputError(f"the run of strategy '{result.strategy}' has no fact '{name}', which the figures need "
                         "(a result of simulate() or Result.load() has it)")
    return result.facts[name]


def sigma_over_band(result: Result) -> np.ndarray:
    """|Sigma_j| divided by the discrete sliding band of the active mode and joint, shape (N, n).

    Each mode's Sigma is in its own coordinates (Mode 1 motor side, Mode 2 joint side); the
    band (``result.facts["sliding_band"]``, (2, n)) is in the same units, so the ratio compares
    the modes: below 1 after the reaching phase means sliding is kept.
    """
    band = np.asarray(fact(result, "sliding_band"), dtype=float)
    row = np.where(result["mode_flag"] == 1, 0, 1)
    return np.abs(result["Sigma"]) / band[row]


def fig3_sliding(result: Result, *, fig=None, window=None, joints=None, style=None):
    """Fig. 3: the integral sliding variable of the active mode per joint, as |Sigma_j| over its
    discrete sliding band (each mode in its own coordinates, made comparable by its band).

    Parameters
    ----------
    result, fig, window, joints, style
        As in :func:`fig2_overview`.

    Returns
    -------
    matplotlib.figure.Figure
    """
    with styled(style):
        result, chosen = _view(result, window, joints)
        fig = _figure(fig, style, 2.4, 1.1 * len(chosen) + 0.9)
        stacked = np.atleast_1d(fig.subplots(len(chosen), 1, sharex=True, squeeze=False)[:, 0])
        grid = {j: [ax] for j, ax in zip(chosen, stacked)}  # one above the other: long time axes
        t = result["t"]
        band = np.asarray(fact(result, "sliding_band"), dtype=float)
        ratio = sigma_over_band(result)
        floor = 1e-2
        reaching_s = result.scenario.get("checks", {}).get("reaching_s")
        rms = np.sqrt(running_mean(result, ratio**2))
        after = t >= (reaching_s or 0.0)
        flag = result["mode_flag"]
        for j in chosen:
            ax = grid[j][0]
            _mode_strip(ax, result)
            tb, _, high = min_max(t, ratio[:, j])
            ax.step(tb, np.maximum(high, floor), where="post", color="black", lw=0.8,
                    label="max per pixel column (envelope)")
            ax.plot(*envelope(t, np.maximum(rms[:, j], floor)), color="0.55", lw=0.8,
                    label=f"{MEAN_WINDOW_S * 1e3:g}-ms running RMS")
            ax.axhline(1.0, color="darkred", ls="--", lw=1.0, label="|Σ| = band")
            if reaching_s and t[0] <= reaching_s <= t[-1]:
                ax.axvline(reaching_s, color="0.3", ls=":", lw=1.0,
                           label=f"end of the reaching phase ({reaching_s:g} s)")
            ax.set_yscale("log")
            ax.set_ylim(floor, max(10.0, 2 * np.nanmax(high)))
            ax.set_ylabel(rf"$|\Sigma_{j + 1}|$ / band [-]")
            parts = []
            for f, row in ((1, 0), (-1, 1)):
                sel = after & (flag == f)
                if sel.any():
                    parts.append(f"Mode {row + 1}: band {band[row, j]:.3g} rad/s ({'motor' if f == 1 else 'joint'} side), "
                                 f"max after reaching {np.max(ratio[sel, j]):.2f}")
            ax.set_title(f"{_joint(j)} — " + "; ".join(parts), fontsize="small", loc="left")
            _time_axis(ax, result)
        first = grid[chosen[0]][0]
        _legend(fig, first.get_legend_handles_labels()[0] + _mode_handles([result]), ncol=3)
        fig.suptitle(_title("Fig. 3: |Σ| of the active mode over that mode's discrete sliding band (below 1 after "
                            "the reaching phase: sliding kept)", result))
        return fig


FIG4_ROWS = (
    ("q", "q_ref", r"$q$ [rad]", r"$|q_{ref} - q|$ [rad]", "rad"),
    ("dq", "dq_ref", r"$\dot q$ [rad/s]", r"$|\dot q_{ref} - \dot q|$ [rad/s]", "rad/s"),
    ("ddq", "ddq_ref", r"$\ddot q$ [rad/s$^2$]", r"$\ddot q_{ref} - \ddot q$ [rad/s$^2$]", "rad/s²"),
)
"""Fig. 4's quantities: actual, reference, axis label, error label, unit."""


def fig4_joints(result: Result, *, fig=None, window=None, joints=None, style=None):
    """Fig. 4: per joint, position, velocity and acceleration against the reference, each with its
    error on an axis of its own; joints side by side, wrapped after :data:`JOINTS_PER_ROW`.

    Parameters
    ----------
    result, fig, window, joints, style
        As in :func:`fig2_overview`.

    Returns
    -------
    matplotlib.figure.Figure
    """
    with styled(style):
        result, chosen = _view(result, window, joints)
        blocks = len(_blocks(chosen))
        fig = _figure(fig, style, min(len(chosen), JOINTS_PER_ROW) + 0.2, 6 * blocks * 0.95 + 0.8)
        grid = _joint_grid(fig, 2 * len(FIG4_ROWS), chosen)
        t = result["t"]
        handles = []
        for r, (actual, reference, label, err_label, unit) in enumerate(FIG4_ROWS):
            error = result[reference] - result[actual]
            for j in chosen:
                ax, ax_e = grid[j][2 * r], grid[j][2 * r + 1]
                for a in (ax, ax_e):
                    _mode_strip(a, result)
                    _time_axis(a, result)
                if r < 2:  # smooth: drawn as they are (min-max per pixel), the error on a log axis
                    ax.plot(*envelope(t, result[actual][:, j]), color="black", lw=0.9, label="actual")
                    ax.plot(t, result[reference][:, j], "--", color="tab:cyan", lw=1.0, label="reference")
                    tb, _, high = min_max(t, np.abs(error[:, j]))
                    ax_e.step(tb, np.maximum(high, 1e-14), where="post", color="tab:red", lw=0.7,
                              label="|error|: max per pixel column")
                    ax_e.set_yscale("log")
                    ax_e.set_ylim(max(np.nanpercentile(high, 1) / 3, 1e-14), None)
                else:  # chattering at the sample rate: the running mean on the raw envelope's two lines
                    mean = _raw_and_mean(ax, result, result[actual][:, j], "black", label=r"$\ddot q$",
                                         window_s=ACCEL_WINDOW_S)
                    ax.plot(t, result[reference][:, j], "--", color="tab:cyan", lw=1.0, label="reference")
                    _robust_limits(ax, [mean, result[reference][:, j]], unit, q=99.5, pad=0.3)
                    mean_e = _raw_and_mean(ax_e, result, error[:, j], "tab:red", label="error",
                                           window_s=ACCEL_WINDOW_S)
                    _robust_limits(ax_e, [mean_e], unit, q=99.5, pad=0.3, symmetric=True)
                ax.set_ylabel(label)
                ax_e.set_ylabel(err_label)
                if r == 0:
                    ax.set_title(_joint(j))
                if j == chosen[0]:
                    handles += ax.get_legend_handles_labels()[0] + ax_e.get_legend_handles_labels()[0]
        _legend(fig, handles + _mode_handles([result]), ncol=3)
        fig.suptitle(_title("Fig. 4: joints against the reference, errors below each", result))
        return fig


def comparison(results: Mapping[str, Result], *, fig=None, window=None, joints=None, style=None):
    """The strategies side by side per joint: position error, torque (running mean), torque
    ripple (running RMS about that mean) and perturbation estimate (joint side).

    Parameters
    ----------
    results
        Label -> run, on the same scenario; each label gets its colour (:func:`strategy_colours`).
    fig, window, joints, style
        As in :func:`fig2_overview`.

    Returns
    -------
    matplotlib.figure.Figure
    """
    from matplotlib.patches import Patch

    with styled(style):
        results = {label: windowed(r, window) for label, r in results.items()}
        if not results:
            raise InputError("no results to compare")
        first = next(iter(results.values()))
        chosen = joint_indices(_n(first), joints)
        blocks = len(_blocks(chosen))
        fig = _figure(fig, style, min(len(chosen), JOINTS_PER_ROW) + 0.2, 4 * blocks * 1.05 + 0.8)
        grid = _joint_grid(fig, 4, chosen)
        colours = strategy_colours(list(results))
        sw_label = next((label for label, r in results.items() if r.strategy == "sw"), None)
        order = sorted(results.items(), key=lambda item: item[0] == sw_label)  # Sw drawn last, on top
        for label, result in order:
            on_top = label == sw_label
            style_kw = dict(lw=0.9, color=colours[label], zorder=3) if on_top else dict(
                lw=2.2, color=colours[label], alpha=0.6, zorder=2)
            t = result["t"]
            tau = result["tau"]
            mean = running_mean(result, tau, passes=2)
            ripple = np.sqrt(np.maximum(running_mean(result, (tau - mean) ** 2, passes=2), 0.0))
            gear = np.asarray(fact(result, "gear_ratio"), dtype=float)
            h = result["h_hat"] / np.where(result["mode_flag"][:, None] == 1, gear[None, :], 1.0)
            for j in chosen:
                axes = grid[j]
                tb, _, high = min_max(t, np.abs(result["e"][:, j]))
                axes[0].step(tb, high, where="post", label=label, **style_kw)
                axes[1].plot(*envelope(t, mean[:, j]), label=label, **style_kw)
                axes[2].plot(*envelope(t, ripple[:, j]), label=label, **style_kw)
                axes[3].plot(*envelope(t, h[:, j]), label=label, **style_kw)
        ylabels = (r"$|e|$, max per pixel [rad]", r"$\tau$, mean [N m]", r"$\tau$ ripple, RMS about the mean [N m]",
                   r"$\hat h$ (Mode 1: $\hat h_{dec}/K_r$) [rad/s$^2$]")
        for j in chosen:
            axes = grid[j]
            axes[0].set_title(_joint(j))
            axes[0].set_yscale("log")
            axes[2].set_yscale("log")
            for r, ax in enumerate(axes):
                if sw_label is not None:
                    _mode_strip(ax, results[sw_label])
                _time_axis(ax, first)
                ax.set_ylabel(ylabels[r])
            _robust_limits(axes[1], [line.get_ydata() for line in axes[1].get_lines()], "N m", q=99.5)
            _robust_limits(axes[3], [line.get_ydata() for line in axes[3].get_lines()], "rad/s²", q=99.5)
            ripples = np.concatenate([line.get_ydata() for line in axes[2].get_lines()])
            ripples = ripples[np.isfinite(ripples) & (ripples > 0)]
            if ripples.size:
                axes[2].set_ylim(np.percentile(ripples, 0.5) / 2, np.percentile(ripples, 99.5) * 3)
        handles = grid[chosen[0]][0].get_legend_handles_labels()[0]
        if sw_label is not None:
            handles += [Patch(color=MODE_COLOURS[f], label=f"bottom strip: {sw_label} in {MODE_NAMES[f].split(' (')[0]}")
                        for f in (1, -1) if f in set(np.unique(results[sw_label]["mode_flag"]).tolist())]
        _legend(fig, handles, ncol=min(len(handles), 6))
        fig.suptitle(f"Strategies side by side. Torque: its mean (2 passes of a {MEAN_WINDOW_S * 1e3:g}-ms running "
                     "mean) and the RMS of the rest about it (the chattering), over the same window")
        return fig


def estimator(result: Result, *, fig=None, window=None, joints=None, style=None):
    """The perturbation estimator at work: h_hat against the true h (raw, and through the
    estimator's filter), one column per mode used, each in that mode's coordinates. A run with
    both ISM loops running (``switching.estimators = "both"``) has a column for each mode, and
    each draws its loop's estimate over the whole run, as the paper's Fig. 2 does: beside the
    true h where the mode is active, alone where its loop runs inactive (the true h is the
    active mode's only).

    The filtered true h is computed over the whole run before the window cuts it, as the
    estimator saw it.

    Parameters
    ----------
    result, fig, window, joints, style
        As in :func:`fig2_overview`.

    Returns
    -------
    matplotlib.figure.Figure
    """
    with styled(style):
        filtered_all = filtered_true_h(result)
        if window is not None:
            keep = windowed(result, window)
            start = int(np.searchsorted(result["t"], keep["t"][0]))
            filtered = filtered_all[start:start + keep.n_samples]
            result = keep
        else:
            filtered = filtered_all
        chosen = joint_indices(_n(result), joints)
        both = all(name in result.series for name in BOTH_LOOPS_SERIES)
        modes = [f for f in (1, -1) if both or np.any(result["mode_flag"] == f)]
        fig = _figure(fig, style, 1.3 * len(modes) + 0.3, 1.15 * len(chosen) + 0.9)
        axes = fig.subplots(len(chosen), len(modes), sharex=True, squeeze=False)
        t = result["t"]
        for c, mode in enumerate(modes):
            inside = result["mode_flag"] == mode
            sub = "dec" if mode == 1 else "cen"
            for i, j in enumerate(chosen):
                ax = axes[i, c]
                _mode_strip(ax, result)
                raw = np.where(inside, result["h_true"][:, j], np.nan)
                tb, low, high = min_max(t, raw)
                ax.fill_between(tb, low, high, color="0.6", alpha=0.3, lw=0, step="post",
                                label="true h, raw from the plant (min-max per pixel)")
                f = np.where(inside, filtered[:, j], np.nan)
                h = np.where(inside, result["h_hat"][:, j], np.nan)
                tb, low, high = min_max(t, h)
                ax.plot(tb, high, color="tab:red", lw=0.6, drawstyle="steps-post",
                        label="ĥ = −ũ, the estimate (min and max per pixel)")
                ax.plot(tb, low, color="tab:red", lw=0.6, drawstyle="steps-post")
                drawn = [f, h]
                if both:
                    idle = np.where(inside, np.nan, result["h_hat_dec" if mode == 1 else "h_hat_cen"][:, j])
                    tb, low, high = min_max(t, idle)
                    ax.plot(tb, high, color="tab:orange", lw=0.6, drawstyle="steps-post",
                            label="ĥ while its loop runs inactive (both loops running)")
                    ax.plot(tb, low, color="tab:orange", lw=0.6, drawstyle="steps-post")
                    drawn.append(idle)
                ax.plot(*envelope(t, f), color="black", lw=0.9, label="true h through the filter F (on top)")
                _robust_limits(ax, drawn, "rad/s²", q=99.0, pad=0.25)
                ax.set_ylabel(rf"$h_{{{sub},{j + 1}}}$ [rad/s$^2$]")
                _time_axis(ax, result)
                if i == 0:
                    ax.set_title(f"{MODE_NAMES[mode]}")
        _legend(fig, axes[0, 0].get_legend_handles_labels()[0] + _mode_handles([result]), ncol=3)
        fig.suptitle(_title("Perturbation estimator (each mode's samples in its own coordinates)", result))
        return fig


def campaign_summary(measured: Mapping, parameters: Mapping[str, Sequence], strategies: Sequence[str], *,
                     title: str = "", fig=None, style=None):
    """A campaign at a glance: a column per swept parameter, a row per chosen metric.

    Each dot is a run (colour: strategy); each line is the strategy's mean over the runs that
    passed their checks at that value (the other parameters vary among them); a run that failed
    (not admissible: sliding lost after the reaching phase, the rule toggled, an estimator off
    or nothing judged; or diverged) is a red x of its own, in every column, and is in no mean.

    Parameters
    ----------
    measured
        :func:`ism_robot.campaign.summary_metrics` of the table: ``rows`` (name, axis label,
        values per run, ``"log"`` or ``"linear"``, reference line or ``None``), ``failed``.
    parameters
        Axis label -> the swept values per run (numbers, or anything else as categories).
    strategies
        The strategy label of each run.
    title, fig, style
        The figure's title; as in :func:`fig2_overview`.

    Returns
    -------
    matplotlib.figure.Figure
    """
    from matplotlib.lines import Line2D
    from matplotlib.ticker import FuncFormatter, MaxNLocator

    readable = FuncFormatter(lambda v, _: f"{v:.3g}")  # no 0.00002000001 ticks
    with styled(style):
        rows, failed = measured["rows"], np.asarray(measured["failed"], dtype=bool)
        runs = np.asarray(strategies, dtype=object)
        names = list(dict.fromkeys(runs.tolist()))
        colours = strategy_colours(names)
        fig = _figure(fig, style, 0.75 * len(parameters) + 0.4, 1.0 * len(rows) + 0.9)
        axes = fig.subplots(len(rows), len(parameters), sharex="col", sharey="row", squeeze=False)
        for c, (key, raw) in enumerate(parameters.items()):
            raw = np.asarray(raw, dtype=object)
            try:
                x = raw.astype(float)
                ticks = None
                if raw.size and all(isinstance(v, (bool, np.bool_)) for v in raw):
                    raise ValueError
            except (TypeError, ValueError):  # lists, names, booleans: categories in order
                ticks = sorted({str(v) for v in raw})
                x = np.array([ticks.index(str(v)) for v in raw], dtype=float)
            integer = ticks is None and raw.size and all(float(v).is_integer() for v in x)
            for r, (name, label, values, scale, line) in enumerate(rows):
                ax = axes[r, c]
                y = np.asarray(values, dtype=float)
                usable = np.isfinite(y) & ((y > 0) if scale == "log" else True)
                for strategy in names:
                    mine = (runs == strategy) & usable
                    if not mine.any():
                        continue
                    ax.scatter(x[mine], y[mine], s=12, color=colours[strategy], alpha=0.55, linewidths=0)
                    passed = mine & ~failed
                    if passed.any():
                        xs, means = _binned_means(x[passed], y[passed])
                        ax.plot(xs, means, "-", color=colours[strategy], lw=1.4, gid=f"mean:{strategy}")
                bad = failed & usable
                if bad.any():
                    ax.scatter(x[bad], y[bad], s=40, marker="x", color="red", linewidths=1.4, zorder=3, gid="failed")
                if not usable.any():  # e.g. no sample after the reaching phase in a short run
                    ax.text(0.5, 0.5, "no run has this metric", transform=ax.transAxes, ha="center", va="center",
                            color="0.5")
                else:
                    if line is not None:
                        ax.axhline(line[0], color="0.35", ls="--", lw=1)
                    spread = y[usable].max() / y[usable].min() if scale == "log" else 1.0
                    if spread > 10 or (line is not None and scale == "log"):  # log where it spans decades
                        ax.set_yscale("log")
                    else:
                        ax.yaxis.set_major_formatter(readable)
                if c == 0:
                    ax.set_ylabel(label)
                if r == len(rows) - 1:
                    ax.set_xlabel(key)
                    if ticks is not None:
                        ax.set_xticks(range(len(ticks)), ticks, rotation=30, ha="right")
                    else:
                        if integer:  # seeds, counts: no 0.2 ticks
                            ax.xaxis.set_major_locator(MaxNLocator(integer=True))
                        ax.xaxis.set_major_formatter(readable)
                        ax.xaxis.set_major_locator(MaxNLocator(4, integer=bool(integer)))
        handles = [Line2D([], [], color=colours[s], marker="o", lw=1.4, label=s) for s in names]
        handles.append(Line2D([], [], color="0.4", lw=1.4, label="line: mean of the runs that passed"))
        handles.append(Line2D([], [], color="red", marker="x", lw=0, markersize=7,
                              label=f"failed: sliding lost, rule toggled, estimator off, not judged or diverged "
                                    f"({int(failed.sum())} run(s))"))
        handles.append(Line2D([], [], color="0.35", ls="--", lw=1, label="sliding band (1) / estimator limit"))
        fig.legend(handles=handles, loc="outside lower center", ncol=min(len(handles), max(2, len(parameters) + 1)))
        if title:
            import textwrap

            fig.suptitle(textwrap.fill(title, max(40, int(45 * fig.get_size_inches()[0] / 4.6))))
        return fig


MEAN_BINS = 8
"""A parameter with more distinct values than this (a random sample) is averaged in this many bins."""


def _binned_means(x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Mean of ``y`` at each distinct ``x``, or over :data:`MEAN_BINS` quantile bins of ``x``
    (at the mean ``x`` of each) when there are more distinct values than that."""
    values = np.unique(x)
    if values.size <= MEAN_BINS:
        return values, np.array([y[x == v].mean() for v in values])
    edges = np.quantile(x, np.linspace(0, 1, MEAN_BINS + 1))
    which = np.clip(np.searchsorted(edges, x, side="right") - 1, 0, MEAN_BINS - 1)
    used = [b for b in range(MEAN_BINS) if np.any(which == b)]
    return (np.array([x[which == b].mean() for b in used]), np.array([y[which == b].mean() for b in used]))


FORMATS = ("png", "svg")
FIGURES = ("fig2_overview", "fig3_sliding", "fig4_joints", "comparison", "estimator")
"""The figures :func:`write_all` writes, by file stem."""


def check_formats(formats) -> None:
    """Raise ``InputError`` unless every format is png, svg or pdf (and there is one)."""
    unknown = sorted(set(formats) - {"png", "svg", "pdf"})
    if unknown or not formats:
        raise InputError(f"figure formats must be among png, svg, pdf; got {list(formats)}")


def save(fig, stem: Path, formats=FORMATS, *, style=None) -> list[Path]:
    """Write ``fig`` as ``stem.png`` (and the other formats), each atomically.

    Parameters
    ----------
    fig
        A figure of this module.
    stem
        The path without its suffix.
    formats
        Among ``"png"``, ``"svg"``, ``"pdf"``.
    style
        The figure's style: a paper figure is saved at 300 dpi, a screen one at 110.

    Returns
    -------
    list of pathlib.Path
    """
    written = []
    for ext in formats:
        path = Path(stem).with_suffix(f".{ext}")
        with atomic_open(path, "wb") as handle:
            fig.savefig(handle, format=ext, dpi=SAVE_DPI.get(_style_name(style), SAVE_DPI["screen"]))
        written.append(path)
    return written


def write_all(results: Mapping[str, Result], out_dir: str | os.PathLike, *, formats=FORMATS, window=None,
              joints=None, style=None, echo=None) -> list[Path]:
    """Write every figure into ``out_dir`` (PNG and SVG by default).

    Parameters
    ----------
    results
        Label -> result. The per-run figures (2, 3, 4, estimator) use the switched run if there
        is one, else the first.
    formats
        File formats, among ``"png"``, ``"svg"``, ``"pdf"``.
    window, joints, style
        As in :func:`fig2_overview`, for every figure.
    echo
        Called with a line of text before each figure is drawn (progress), or ``None``.

    Returns
    -------
    list of pathlib.Path
    """
    check_formats(formats)
    style_rc(style)
    out = Path(out_dir)
    if not out.is_dir():
        raise InputError(f"figure folder does not exist: {out}")
    if not results:
        raise InputError("no results to plot")
    main = next((r for r in results.values() if r.strategy == "sw"), next(iter(results.values())))
    for result in results.values():  # a bad window or joint is refused before anything is drawn
        joint_indices(_n(windowed(result, window)), joints)
    draw = {
        "fig2_overview": lambda: fig2_overview(main, window=window, joints=joints, style=style),
        "fig3_sliding": lambda: fig3_sliding(main, window=window, joints=joints, style=style),
        "fig4_joints": lambda: fig4_joints(main, window=window, joints=joints, style=style),
        "comparison": lambda: comparison(results, window=window, joints=joints, style=style),
        "estimator": lambda: estimator(main, window=window, joints=joints, style=style),
    }
    written = []
    for i, name in enumerate(FIGURES, 1):
        if echo is not None:
            echo(f"drawing {name} ({i} of {len(FIGURES)})")
        written += save(draw[name](), out / name, formats, style=style)
    return written
