"""The paper's figures (and one it lacks) from results. Plot functions return
``matplotlib.figure.Figure`` objects made outside pyplot: they never show anything. Long series are drawn as min/max envelopes per pixel column, so the chattering stays
visible and the files stay small.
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
        The decimated series (NaN in y stays NaN).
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


def _joint(j: int) -> str:
    return f"joint {j + 1}"


def _n(result: Result) -> int:
    return result["q"].shape[1]


def _mode_shading(ax, result: Result) -> None:
    """Shade the samples spent in Mode 2."""
    t = result["t"]
    for a, b, flag in segments(result["mode_flag"]):
        if flag == -1:
            ax.axvspan(t[a], t[b - 1], color="tab:blue", alpha=0.08, lw=0)


def fig2_overview(result: Result):
    """Fig. 2: tool path vs reference, the switching index with thresholds, torques, mode flag."""
    fig = _figure(figsize=(11, 7.5))
    axes = fig.subplots(2, 2)
    ax_path, ax_index, ax_tau, ax_flag = axes[0, 0], axes[0, 1], axes[1, 0], axes[1, 1]
    from .replay import robot_of

    robot = robot_of(result)
    step = max(1, result.n_samples // 2000)
    ref = robot.tool_position(result["q_ref"][::step])
    ax_path.plot(ref[:, 0], ref[:, 2], "--", color="tab:blue", label="reference")
    ax_path.plot(result["tool_xz"][::step, 0], result["tool_xz"][::step, 1], color="tab:red", label="actual")
    ax_path.plot(*result["tool_xz"][0], "o", color="tab:red", ms=4)
    ax_path.set(xlabel="x [m]", ylabel="z [m]", title="tool point in the plane of motion", aspect="equal")
    ax_path.legend()

    t, p = result["t"], result["p_sw"]
    flag = result["mode_flag"]
    p1, p2 = np.where(flag == 1, p, np.nan), np.where(flag == -1, p, np.nan)
    ax_index.plot(*envelope(t, p1), color="black", lw=0.8, label="p_sw(ĥ_dec), Mode 1")
    t_max = result.scenario["switching"]["t_max"]
    a_min = result.scenario["switching"]["a_min"]
    ax_index.axhline(t_max, ls="--", color="darkred", label="T_max")
    ax_index.set(xlabel="t [s]", ylabel="Mode-1 index", title="switching index and thresholds")
    right = ax_index.twinx()
    right.plot(*envelope(t, p2), color="tab:blue", lw=0.8, label="p_sw(ĥ_cen), Mode 2")
    right.axhline(a_min, ls="--", color="lightcoral", label="A_min")
    right.set_ylabel("Mode-2 index", color="tab:blue")
    if np.isfinite(p2).any():
        right.set_yscale("log")
    handles = ax_index.get_legend_handles_labels()[0] + right.get_legend_handles_labels()[0]
    ax_index.legend(handles=handles, loc="upper right", fontsize=8)

    td, tau = envelope(t, result["tau"])
    for j in range(tau.shape[1]):
        ax_tau.plot(td, tau[:, j], lw=0.6, label=_joint(j))
    ax_tau.set_yscale("symlog", linthresh=100)
    ax_tau.set(xlabel="t [s]", ylabel="τ [N m] (symlog)", title="control torques")
    ax_tau.legend(fontsize=8)

    ax_flag.step(t, flag, where="post", color="black")
    ax_flag.set(xlabel="t [s]", ylabel="flag", title="mode: +1 decentralized, -1 centralized", ylim=(-1.4, 1.4))
    ax_flag.set_yticks([-1, 1])
    fig.suptitle(f"Fig. 2 — strategy {result.strategy}")
    return fig


def fig3_sliding(result: Result):
    """Fig. 3: the sliding variables sigma_j of the active mode (Mode 1 motor side)."""
    n = _n(result)
    fig = _figure(figsize=(9, 2.4 * n))
    axes = np.atleast_1d(fig.subplots(n, 1, sharex=True))
    t = result["t"]
    for j, ax in enumerate(axes):
        _mode_shading(ax, result)
        ax.plot(*envelope(t, result["sigma"][:, j]), lw=0.6, color="black", label="σ")
        ax.plot(*envelope(t, result["Sigma"][:, j]), lw=0.6, color="tab:red", label="Σ = σ + φ")
        ax.set_yscale("symlog", linthresh=1e-2)
        ax.set_ylabel(_joint(j))
        ax.legend(fontsize=8, loc="upper right")
    axes[-1].set_xlabel("t [s] (shaded: Mode 2)")
    fig.suptitle(f"Fig. 3 — sliding variables, strategy {result.strategy}")
    return fig


def fig4_joints(result: Result):
    """Fig. 4: q, dq, ddq per joint (left axes) with their errors (right axes)."""
    n = _n(result)
    fig = _figure(figsize=(4.3 * n, 8))
    axes = fig.subplots(3, n, sharex=True, squeeze=False)
    t = result["t"]
    rows = (
        ("q", "q_ref", "q [rad]"),
        ("dq", "dq_ref", "q̇ [rad/s]"),
        ("ddq", "ddq_ref", "q̈ [rad/s²]"),
    )
    for r, (actual, reference, label) in enumerate(rows):
        error = result[reference] - result[actual]
        for j in range(n):
            ax = axes[r, j]
            ax.plot(*envelope(t, result[actual][:, j]), color="black", lw=0.7)
            ax.plot(t, result[reference][:, j], "--", color="tab:blue", lw=0.7)
            if r == 2:
                ax.set_yscale("symlog", linthresh=1.0)
            right = ax.twinx()
            right.plot(*envelope(t, error[:, j]), color="tab:red", lw=0.5, alpha=0.8)
            right.set_yscale("symlog", linthresh={0: 1e-5, 1: 1e-4, 2: 1.0}[r])
            right.tick_params(axis="y", colors="tab:red", labelsize=7)
            if j == 0:
                ax.set_ylabel(label)
            if r == 0:
                ax.set_title(_joint(j))
    for ax in axes[-1]:
        ax.set_xlabel("t [s]")
    fig.suptitle(f"Fig. 4 — joints (black), reference (dashed), error (red, right), strategy {result.strategy}")
    return fig


def comparison(results: dict[str, Result]):
    """Sw, Dec and Cen side by side: position error, torque and perturbation estimate per joint."""
    n = _n(next(iter(results.values())))
    fig = _figure(figsize=(4.3 * n, 8))
    axes = fig.subplots(3, n, sharex=True, squeeze=False)
    for label, result in results.items():
        colour = STRATEGY_COLOURS.get(result.strategy)
        t = result["t"]
        for j in range(n):
            axes[0, j].plot(*envelope(t, np.abs(result["e"][:, j])), lw=0.7, color=colour, label=label)
            axes[1, j].plot(*envelope(t, result["tau"][:, j]), lw=0.5, color=colour, label=label)
            h = result["h_hat"][:, j] / np.where(result["mode_flag"] == 1, result.facts["gear_ratio"][j], 1.0)
            axes[2, j].plot(*envelope(t, h), lw=0.7, color=colour, label=label)
    for j in range(n):
        axes[0, j].set_title(_joint(j))
        axes[0, j].set_yscale("log")
        axes[1, j].set_yscale("symlog", linthresh=10)
        axes[2, j].set_yscale("symlog", linthresh=0.1)
        axes[2, j].set_xlabel("t [s]")
    axes[0, 0].set_ylabel("|e| [rad]")
    axes[1, 0].set_ylabel("τ [N m]")
    axes[2, 0].set_ylabel("ĥ, joint side [rad/s²]")
    axes[0, 0].legend(fontsize=8)
    fig.suptitle("Strategies side by side (ĥ of Mode 1 divided by Kr to share the joint-side axis)")
    return fig


def estimator(result: Result):
    """The perturbation estimator at work: h_hat against the true h (raw and filtered)."""
    n = _n(result)
    fig = _figure(figsize=(10, 2.7 * n))
    axes = np.atleast_1d(fig.subplots(n, 1, sharex=True))
    t = result["t"]
    filtered = filtered_true_h(result)
    for j, ax in enumerate(axes):
        _mode_shading(ax, result)
        ax.plot(*envelope(t, result["h_true"][:, j]), color="0.75", lw=0.5, label="true h (raw, from the plant)")
        ax.plot(*envelope(t, filtered[:, j]), color="tab:blue", lw=1.2, label="true h through the filter F")
        ax.plot(*envelope(t, result["h_hat"][:, j]), "--", color="tab:red", lw=1.0, label="ĥ = −ũ (estimate)")
        ax.set_yscale("symlog", linthresh=1.0)
        ax.set_ylabel(_joint(j))
    axes[0].legend(fontsize=8, loc="upper right")
    axes[-1].set_xlabel("t [s] (shaded: Mode 2; Mode-1 values are motor side)")
    fig.suptitle(f"Perturbation estimator, strategy {result.strategy}")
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
