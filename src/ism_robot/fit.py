"""Our Table II against the paper's, entry by entry, and the distance a fit minimizes.

The distance is the mean over the paper's 30 entries (3 strategies x 3 joints x the columns it
reports) of |log10(ours / paper)|: 0 is the paper's table, 0.301 a factor 2 on average. An entry
we cannot compute (a mode the run never used) makes the distance infinite.
"""

from __future__ import annotations

import math

from . import paper

COLUMNS = ("e_rms", "tau_rms", "h_dec_rms", "h_cen_rms")
# Marks of one entry by its ratio ours / paper.
WITHIN_2X, WITHIN_3X, WITHIN_10X, BEYOND = "within 2x", "within 3x", "within 10x", "beyond 10x"


def mark(ratio: float | None) -> str:
    """How far one entry is from the paper's: within 2x, 3x, 10x, or beyond."""
    if ratio is None or not ratio > 0 or not math.isfinite(ratio):
        return BEYOND
    factor = max(ratio, 1 / ratio)
    if factor <= 2:
        return WITHIN_2X
    if factor <= 3:
        return WITHIN_3X
    return WITHIN_10X if factor <= 10 else BEYOND


def entries(joints_by_label: dict[str, list[dict]]) -> list[dict]:
    """Every entry of the paper's Table II beside ours.

    Parameters
    ----------
    joints_by_label
        Strategy label (Sw, Dec, Cen) -> our per-joint metrics (``summarize(...)["joints"]``).

    Returns
    -------
    list of dict
        ``label``, ``joint`` (1-based), ``column``, ``ours``, ``paper``, ``ratio`` (ours / paper,
        ``None`` where ours is missing) and ``mark``.
    """
    out = []
    for label, rows in paper.TABLE_II.items():
        ours_rows = joints_by_label.get(label)
        for j, row in enumerate(rows):
            for column in COLUMNS:
                theirs = row[column]
                if theirs is None:
                    continue
                ours = ours_rows[j][column] if ours_rows is not None and j < len(ours_rows) else None
                ratio = ours / theirs if ours is not None else None
                out.append({"label": label, "joint": j + 1, "column": column, "ours": ours, "paper": theirs,
                            "ratio": ratio, "mark": mark(ratio)})
    return out


def distance(table: list[dict]) -> float:
    """Mean |log10(ours / paper)| over the entries of :func:`entries` (inf if one is missing)."""
    logs = [abs(math.log10(e["ratio"])) if e["ratio"] and e["ratio"] > 0 else math.inf for e in table]
    return sum(logs) / len(logs) if logs else math.inf


def counts(table: list[dict]) -> dict[str, int]:
    """How many entries are within 2x, within 3x (2x included) and within 10x (3x included)."""
    factors = [max(e["ratio"], 1 / e["ratio"]) if e["ratio"] and e["ratio"] > 0 else math.inf for e in table]
    return {"entries": len(table), "within_2x": sum(f <= 2 for f in factors),
            "within_3x": sum(f <= 3 for f in factors), "within_10x": sum(f <= 10 for f in factors)}
