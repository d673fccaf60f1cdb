"""Table II entry by entry: marks, the distance, and the ranking of a campaign."""


import pytest

from ism_robot import fit, paper
from ism_robot.metrics import JOINT_METRICS, JointMetrics


def as_joints(rows_by_label: dict) -> dict:
    """Label -> per-joint metrics with the values of the given dicts (Table II's columns, ...), the
    other metrics None."""
    return {label: [JointMetrics(**{key: row.get(key) for key in JOINT_METRICS}) for row in rows]
            for label, rows in rows_by_label.items()}


def test_marks_by_factor_either_way():
    assert fit.mark(1.9) == fit.mark(1 / 1.9) == fit.WITHIN_2X
    assert fit.mark(2.5) == fit.WITHIN_3X and fit.mark(0.2) == fit.WITHIN_10X
    assert fit.mark(11) == fit.BEYOND and fit.mark(None) == fit.NOT_COMPUTED


def test_the_papers_own_table_is_at_distance_zero_and_a_factor_ten_at_one():
    own = {label: rows for label, rows in paper.TABLE_II.items()}
    table = fit.entries(as_joints(own))
    assert len(table) == 30
    assert fit.distance(table) == pytest.approx(0.0)
    assert fit.counts(table)["within_2x"] == 30
    tenfold = {label: [{k: (None if v is None else 10 * v) for k, v in row.items()} for row in rows]
               for label, rows in paper.TABLE_II.items()}
    assert fit.distance(fit.entries(as_joints(tenfold))) == pytest.approx(1.0)


def test_a_strategy_not_run_contributes_no_entries():
    rows = {label: rows for label, rows in paper.TABLE_II.items() if label != "Cen"}
    table = fit.entries(as_joints(rows))
    assert len(table) == 21 and {e["label"] for e in table} == {"Sw", "Dec"}
    assert fit.distance(table) == pytest.approx(0.0)
    assert "of Sw/Dec only" in fit.counts_line(table)


def test_an_entry_not_computed_leaves_the_distance_undetermined():
    rows = {label: [dict(row) for row in rows] for label, rows in paper.TABLE_II.items()}
    rows["Sw"][2]["h_cen_rms"] = None  # Sw never used Mode 2
    table = fit.entries(as_joints(rows))
    assert fit.distance(table) is None
    counts = fit.counts(table)
    assert counts["missing"] == 1 and counts["within_2x"] == 29
    assert "1 not computed" in fit.counts_line(table) and "distance undetermined" in fit.counts_line(table)
    assert fit.distance([]) is None


def test_a_table_ii_reading_reads_each_column_from_its_metric():
    from ism_robot import Scenario

    keys = fit.metric_keys(Scenario().replace(**{"table_ii.tau_rms": "after_10ms",
                                                 "table_ii.h_columns": "estimate"}).table_ii)
    assert keys == {"e_rms": "e_rms", "tau_rms": "tau_rms_after_10ms", "h_dec_rms": "h_dec_hat_rms",
                    "h_cen_rms": "h_cen_hat_rms"}
    assert fit.metric_keys() == {c: c for c in fit.COLUMNS}
    row = {"e_rms": 1.0, "tau_rms": 2.0, "tau_rms_after_10ms": 3.0, "h_dec_rms": 4.0, "h_dec_hat_rms": 5.0,
           "h_cen_rms": 6.0, "h_cen_hat_rms": 7.0}
    table = fit.entries(as_joints({"Dec": [row] * 3}), keys)
    ours = {(e["joint"], e["column"]): e["ours"] for e in table}
    assert ours[(1, "tau_rms")] == 3.0 and ours[(1, "h_dec_rms")] == 5.0 and ours[(1, "e_rms")] == 1.0
