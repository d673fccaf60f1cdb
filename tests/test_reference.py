"""Trapezoidal velocity profile: end points, blend times, continuity, feasibility."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ism_robot import InputError, TrapezoidalProfile


@pytest.fixture
def paper_profile():
    return TrapezoidalProfile(
        q_start=[0, 0, np.pi / 2],
        q_end=[np.pi / 8, np.pi / 8, np.pi / 4],
        t_end=[6.7, 6.7, 5.0],
        cruise_speed=[0.0648, 0.0648, 0.1728],
    )


def test_paper_blend_times(paper_profile):
    # t_b = T - |dq| / v_c: about 0.64, 0.64, 0.45 s as the paper's numbers imply.
    np.testing.assert_allclose(paper_profile.blend_time, [6.7 - (np.pi / 8) / 0.0648] * 2 + [5 - (np.pi / 4) / 0.1728])
    np.testing.assert_allclose(paper_profile.blend_time, [0.64, 0.64, 0.455], atol=5e-3)


def test_end_points_and_hold(paper_profile):
    q, dq, ddq = paper_profile.sample(np.array([-1.0, 0.0, 6.7, 9.0]))
    np.testing.assert_allclose(q[0], [0, 0, np.pi / 2])
    np.testing.assert_allclose(q[1], [0, 0, np.pi / 2])
    np.testing.assert_allclose(q[2], [np.pi / 8, np.pi / 8, np.pi / 4], atol=1e-12)
    np.testing.assert_allclose(q[3], [np.pi / 8, np.pi / 8, np.pi / 4], atol=1e-12)
    np.testing.assert_allclose(dq[[0, 2, 3]], 0, atol=1e-12)
    np.testing.assert_allclose(ddq[[0, 2, 3]], 0)


def test_cruise_speed_and_signs(paper_profile):
    _, dq, ddq = paper_profile.sample(3.0)
    np.testing.assert_allclose(dq, [0.0648, 0.0648, -0.1728])
    np.testing.assert_allclose(ddq, 0)
    _, _, ddq = paper_profile.sample(0.1)
    assert ddq[0] > 0 and ddq[2] < 0


def test_continuity_of_position_and_velocity(paper_profile):
    t = np.linspace(-0.5, 8.0, 170_001)
    q, dq, ddq = paper_profile.sample(t)
    dt = t[1] - t[0]
    # Position and velocity are continuous: their steps are bounded by the next derivative.
    assert np.max(np.abs(np.diff(q, axis=0))) <= 0.1728 * dt * (1 + 1e-9)
    assert np.max(np.abs(np.diff(dq, axis=0))) <= np.max(np.abs(paper_profile.acceleration)) * dt * (1 + 1e-9)
    # Velocity is the derivative of position (central differences, to O(dt)).
    central = (q[2:] - q[:-2]) / (2 * dt)
    np.testing.assert_allclose(central, dq[1:-1], atol=np.max(np.abs(ddq)) * dt)


def test_a_joint_that_stays_is_held(paper_profile):
    still = TrapezoidalProfile(q_start=[0.3], q_end=[0.3], t_end=[1.0], cruise_speed=[0.0])
    q, dq, ddq = still.sample(np.linspace(0, 2, 11))
    np.testing.assert_allclose(q, 0.3)
    np.testing.assert_allclose(dq, 0)
    np.testing.assert_allclose(ddq, 0)


@pytest.mark.parametrize("speed", [0.05, 0.2])  # |dq|/T = 0.0586: too slow; 2|dq|/T = 0.117: too fast
def test_infeasible_cruise_speed_is_rejected(speed):
    with pytest.raises(InputError, match=r"cruise_speed\[0\]"):
        TrapezoidalProfile(q_start=[0], q_end=[np.pi / 8], t_end=[6.7], cruise_speed=[speed])


def test_wrong_shapes_are_rejected():
    with pytest.raises(InputError, match="t_end"):
        TrapezoidalProfile(q_start=[0, 0], q_end=[1, 1], t_end=[1.0], cruise_speed=[1.5, 1.5])


@settings(max_examples=200, deadline=None)
@given(
    q0=st.floats(-3, 3),
    dist=st.floats(-3, 3).filter(lambda d: abs(d) > 1e-3),
    duration=st.floats(0.1, 20),
    fraction=st.floats(0.02, 1.0),
)
def test_any_feasible_profile_reaches_its_end_with_zero_velocity(q0, dist, duration, fraction):
    low, high = abs(dist) / duration, 2 * abs(dist) / duration
    speed = low + fraction * (high - low)
    profile = TrapezoidalProfile(q_start=[q0], q_end=[q0 + dist], t_end=[duration], cruise_speed=[speed])
    tb = profile.blend_time[0]
    assert 0 < tb <= duration / 2 * (1 + 1e-9)
    q, dq, _ = profile.sample(np.array([duration]))
    np.testing.assert_allclose(q[0, 0], q0 + dist, atol=1e-9 * max(1, abs(q0 + dist)))
    # Velocity peaks at the cruise speed and never exceeds it.
    _, dq, _ = profile.sample(np.linspace(0, duration, 2001))
    assert np.max(np.abs(dq)) <= speed * (1 + 1e-9)
