"""Table II entry by entry: marks, the distance, and the ranking of a campaign."""

import math

import pytest

from ism_robot import fit, paper


def test_marks_by_factor_either_way():
    assert fit.mark(1.9) == fit.mark(1 / 1.9) == fit.WITHIN_2X
    assert fit.mark(2.5) == fit.WITHIN_3X and fit.mark(0.2) == fit.WITHIN_10X
    assert fit.mark(11) == fit.BEYOND and fit.mark(None) == fit.BEYOND


def test_the_papers_own_table_is_at_distance_zero_and_a_factor_ten_at_one():
    own = {label: rows for label, rows in paper.TABLE_II.items()}
    table = fit.entries(own)
    assert len(table) == 30
    assert fit.distance(table) == pytest.approx(0.0)
    assert fit.counts(table)["within_2x"] == 30
    tenfold = {label: [{k: (None if v is None else 10 * v) for k, v in row.items()} for row in rows]
               for label, rows in paper.TABLE_II.items()}
    assert fit.distance(fit.entries(tenfold)) == pytest.approx(1.0)


def test_a_missing_entry_makes_the_distance_infinite():
    rows = {label: rows for label, rows in paper.TABLE_II.items() if label != "Cen"}
    table = fit.entries(rows)
    assert math.isinf(fit.distance(table))
