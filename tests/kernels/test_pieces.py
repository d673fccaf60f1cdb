"""The compiled pieces."""

import numba
import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from ism_robot.kernels.pieces import tanh


@numba.njit
def _compiled_np_tanh(x):
    return np.tanh(x)


@settings(max_examples=400, deadline=None)
@given(st.one_of(st.floats(allow_nan=False), st.floats(-30.0, 30.0), st.sampled_from([22.0, -22.0, 21.999999999])))
def test_tanh_is_np_tanh_bit_for_bit(x):
    expected = _compiled_np_tanh(x)
    # The kernels' np.tanh (libm's) unchanged; numpy's own vectorised tanh may differ by an ulp
    # below the shortcut, which is why the engines are compared to the reference to 1e-12.
    assert tanh(x) == expected and np.signbit(tanh(x)) == np.signbit(expected)
    if abs(x) >= 22.0:
        assert tanh(x) == np.tanh(x)
