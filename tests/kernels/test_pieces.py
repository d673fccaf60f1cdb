"""The compiled pieces."""

import numba
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ism_robot.kernels.pieces import borrow, friction, tanh

ULP_OF_ONE = np.spacing(1.0)


@settings(max_examples=400, deadline=None)
@given(st.one_of(st.floats(allow_nan=False), st.floats(-30.0, 30.0), st.floats(-1e-6, 1e-6),
                 st.sampled_from([0.0, -0.0, 22.0, -22.0, 21.999999999])))
def test_tanh_is_np_tanh_to_an_ulp_of_one(x):
    value = tanh(x)
    assert abs(value - np.tanh(x)) <= ULP_OF_ONE
    assert value == -tanh(-x)  # odd
    assert -1.0 <= value <= 1.0
    if abs(x) >= 22.0:
        assert value == np.sign(x)


def test_tanh_error_over_a_dense_grid():
    x = np.concatenate([np.linspace(-25.0, 25.0, 200_001), np.geomspace(1e-12, 1.0, 10_001)])
    values = np.array([tanh(v) for v in x])
    assert np.abs(values - np.tanh(x)).max() <= ULP_OF_ONE


def test_friction_without_coulomb_is_viscous_only():
    dq = np.array([0.3, -1e-4, 0.0])
    out = friction(np.array([2.0, 3.0, 4.0]), np.zeros(3), 1e-3, dq, np.empty(3))
    assert np.array_equal(out, np.array([2.0, 3.0, 4.0]) * dq)
    with_coulomb = friction(np.array([2.0, 3.0, 4.0]), np.array([1.0, 1.0, 1.0]), 1e-3, dq, np.empty(3))
    np.testing.assert_allclose(with_coulomb, [2.0 * 0.3 + 1.0, -3e-4 + np.tanh(-0.1), 0.0], rtol=0, atol=1e-15)


@numba.njit
def _write_rows_through_borrowed(array):
    view = borrow(array)
    for i in range(view.shape[0]):
        row = view[i]  # a view of a borrowed array: the same memory, no reference count
        for j in range(row.shape[0]):
            row[j] = 10.0 * i + j
    return view.sum()


def test_a_borrowed_array_is_the_same_memory():
    array = np.zeros((3, 4))
    total = _write_rows_through_borrowed(array)
    np.testing.assert_array_equal(array, 10.0 * np.arange(3)[:, None] + np.arange(4))
    assert total == array.sum()


def test_a_component_of_the_wrong_return_type_is_named_in_plain_words():
    """numba's typing error, its highlighting codes and its temporaries' names left out."""
    from ism_robot.errors import InputError
    from ism_robot.kernels import pieces

    @numba.njit
    def one_value_law(Sigma, K, a, b, w, dt):
        return -K * Sigma

    with pytest.raises(InputError) as caught:
        pieces.law_address(one_value_law)
    assert str(caught.value).endswith("-> UniTuple(float64 x 2): No conversion from float64 to UniTuple(float64 x 2)")
    assert "\x1b" not in str(caught.value) and "$" not in str(caught.value)
