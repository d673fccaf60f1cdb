"""Our Table II against the paper's, entry by entry, and the distance a fit minimizes.

The distance is the mean over the paper's 30 entries (3 strategies x 3 joints x the columns it
reports) of |log10(ours / paper)|: 0 is the paper's table, 0.301 a factor 2 on average. A
comparison of some of the paper's strategies is judged on their entries only; an entry of a
strategy that ran but that we cannot compute (a mode the run never used) leaves the distance
undetermined (``None``).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

from . import paper

if TYPE_CHECKING:
    from .metrics import JointMetrics

COLUMNS = ("e_rms", "tau_rms", "h_dec_rms", "h_cen_rms")
# Which metric of a run (a field of :class:`ism_robot.metrics.JointMetrics`) each Table II
# column is read from, by the scenario's ``table_ii`` reading (:class:`ism_robot.config.TableIIConfig`).
TAU_METRIC = {"from_t0": "tau_rms", "after_10ms": "tau_rms_after_10ms"}
H_METRICS = {"filtered_true": {"h_dec_rms": "h_dec_rms", "h_cen_rms": "h_cen_rms"},
             "estimate": {"h_dec_rms": "h_dec_hat_rms", "h_cen_rms": "h_cen_hat_rms"}}
# Marks of one entry by its ratio ours / paper.
WITHIN_2X, WITHIN_3X, WITHIN_10X, BEYOND = "within 2x", "within 3x", "within 10x", "beyond 10x"
NOT_COMPUTED = "not computed"  # the strategy ran but never used the mode the column is about


def mark(ratio: float | None) -> str:
    """How far one entry is from the paper's: within 2x, 3x, 10x, beyond, or not computed."""
    if ratio is None:
        return NOT_COMPUTED
    if not ratio > 0 or not math.isfinite(ratio):
        return BEYOND
    factor = max(ratio, 1 / ratio)
    if factor <= 2:
        return WITHIN_2X
    if factor <= 3:
        return WITHIN_3X
    return WITHIN_10X if factor <= 10 else BEYOND


def metric_keys(table_ii=None) -> dict[str, str]:
    """Table II column -> the per-joint metric it is read from, under a scenario's ``table_ii``
    reading (:class:`ism_robot.config.TableIIConfig`; ``None``: the default reading)."""
    from .config import TableIIConfig

    table_ii = TableIIConfig() if table_ii is None else table_ii
    return {"e_rms": "e_rms", "tau_rms": TAU_METRIC[table_ii.tau_rms], **H_METRICS[table_ii.h_columns]}


def entries(joints_by_label: dict[str, list[JointMetrics]], keys: dict[str, str] | None = None) -> list[dict]:
    """Every entry of the paper's Table II beside ours.

    Parameters
    ----------
    joints_by_label
        Strategy label (Sw, Dec, Cen) -> our per-joint metrics (``summarize(...).joints``); a
        label of the paper's that is missing (not run) contributes no entry.
    keys
        Table II column -> the metric it is read from (:func:`metric_keys`; default: the
        default reading).

    Returns
    -------
    list of dict
        ``label``, ``joint`` (1-based), ``column`` (Table II's), ``ours`` (its metric's value),
        ``paper``, ``ratio`` (ours / paper, ``None`` where ours is missing) and ``mark``.
    """
    keys = metric_keys() if keys is None else keys
    out = []
    for label, rows in paper.TABLE_II.items():
        ours_rows = joints_by_label.get(label)
        if ours_rows is None:
            continue
        for j, row in enumerate(rows):
            for column in COLUMNS:
                theirs = row[column]
                if theirs is None:
                    continue
                ours = getattr(ours_rows[j], keys[column]) if j < len(ours_rows) else None
                ratio = ours / theirs if ours is not None else None
                out.append({"label": label, "joint": j + 1, "column": column, "ours": ours, "paper": theirs,
                            "ratio": ratio, "mark": mark(ratio)})
    return out


def distance(table: list[dict]) -> float | None:
    """Mean |log10(ours / paper)| over the entries of :func:`entries`; ``None`` (undetermined)
    without entries or with one not computed, and inf with an entry of ours that is 0."""
    if not table or any(e["ratio"] is None for e in table):
        return None
    logs = [abs(math.log10(e["ratio"])) if e["ratio"] > 0 else math.inf for e in table]
    return sum(logs) / len(logs)


def labels_compared(table: list[dict]) -> list[str]:
    """The paper's strategy labels that have entries in ``table``, in the paper's order."""
    seen = {e["label"] for e in table}
    return [label for label in paper.TABLE_II if label in seen]


def counts(table: list[dict]) -> dict[str, int]:
    """How many entries there are, how many are not computed (``missing``), and how many are
    within 2x, within 3x (2x included) and within 10x (3x included)."""
    factors = [max(e["ratio"], 1 / e["ratio"]) if e["ratio"] and e["ratio"] > 0 else math.inf
               for e in table if e["ratio"] is not None]
    return {"entries": len(table), "missing": sum(e["ratio"] is None for e in table),
            "within_2x": sum(f <= 2 for f in factors), "within_3x": sum(f <= 3 for f in factors),
            "within_10x": sum(f <= 10 for f in factors)}


def counts_line(table: list[dict]) -> str:
    """The one-line summary ``compare``, ``reproduce`` and the report print of a table."""
    c, d = counts(table), distance(table)
    compared = labels_compared(table)
    of = f"{c['entries']}" + ("" if len(compared) == len(paper.TABLE_II) else f" (of {'/'.join(compared)} only)")
    line = f"{c['within_2x']} of {of} entries within 2x, {c['within_3x']} within 3x, {c['within_10x']} within 10x"
    if c["missing"]:
        line += f", {c['missing']} not computed (a mode the run never used)"
    if d is None:
        return line + "; distance undetermined" + (" (no entries)" if not table else "")
    return line + f"; distance mean |log10(ours / paper)| = {d:.3f}"
