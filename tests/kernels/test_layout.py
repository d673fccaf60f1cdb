"""The compiled arrays' layouts are declared, not numbered: offsets follow the declarations,
no two names share a row, and the metrics' bounds are the program's rows in their order."""

import pytest

from ism_robot.kernels import accumulate, layout
from ism_robot.kernels.declare import Blocks

AXES = [layout.P_AXIS, layout.PJ_AXIS, layout.IP_AXIS, layout.S_AXIS, layout.X_AXIS, layout.WK_AXIS,
        layout.ISM_AXIS, layout.COMPONENT_AXIS, layout.FAIL_AXIS, layout.LOG_AXIS, layout.LOGS_AXIS,
        accumulate.SUMS_AXIS, accumulate.COUNTS_AXIS, accumulate.BOUNDS_AXIS, accumulate.STARTS_AXIS]


def test_blocks_derive_offsets_and_refuse_a_name_twice():
    axis = Blocks("A", "a", ("b", 3), "c")
    assert axis("a", "b", "c") == (0, 1, 4) and axis("b") == 1 and axis.size == 5
    assert axis.rows() == [("a", 0, 1), ("b", 1, 3), ("c", 4, 1)]
    with pytest.raises(ValueError, match="'a' is declared twice"):
        Blocks("A", "a", ("a", 2))
    with pytest.raises(ValueError, match="width 0"):
        Blocks("A", ("a", 0))
    with pytest.raises(KeyError, match="no block d"):
        axis("d")


@pytest.mark.parametrize("axis", AXES, ids=lambda a: a.axis)
def test_every_axis_tiles_its_rows_without_overlap(axis):
    covered = [row for _, offset, width in axis.rows() for row in range(offset, offset + width)]
    assert covered == list(range(axis.size))


def test_the_sizes_the_engines_allocate_are_the_declared_ones():
    assert (layout.NP, layout.NPJ, layout.NIP, layout.NS, layout.NX, layout.NWK, layout.NFAIL, layout.NLOG,
            layout.NLOGS) == tuple(a.size for a in AXES[:6] + AXES[8:11])
    assert layout.W_ISM + layout.ISM_AXIS.size == layout.NWK  # pieces.ism_step writes the last rows


def test_the_metrics_bounds_are_the_programs_rows_in_order():
    # The driver hands accumulate.fold PJ[J_LIMIT:J_BAND + 2] as its bounds.
    assert layout.J_BAND == layout.J_LIMIT + 1 and layout.PJ_AXIS.widths["band"] == 2
    assert [name for name, _, _ in accumulate.BOUNDS_AXIS.rows()] == ["limit", "band_m1", "band_m2"]


def test_the_result_series_are_the_log_rows_by_name():
    assert layout.SERIES == {"q": layout.O_Q, "dq": layout.O_DQ, "ddq": layout.O_DDQ, "tau": layout.O_TAU,
                             "sigma": layout.O_SIGMA, "Sigma": layout.O_SIGMA_INTEGRAL, "h_hat": layout.O_H_HAT,
                             "h_true": layout.O_H_TRUE}
