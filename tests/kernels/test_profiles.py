"""The compiled TVP sampling (:mod:`ism_robot.kernels.profiles`) gives the NumPy oracle's numbers,
bit for bit, for one profile and for a batch."""

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from ism_robot.reference import ProfileBatch, TrapezoidalProfile
from tests.oracle import profiles as oracle


@st.composite
def tvps(draw, n=3):
    q_start = np.array(draw(st.lists(st.floats(-3, 3), min_size=n, max_size=n)))
    # A move of none or of at least a micro-radian: for a subnormal one (5e-324, drawn by CI once)
    # the speed below rounds onto the bound of its range, which the profile rightly refuses.
    step = np.array(draw(st.lists(st.one_of(st.just(0.0), st.floats(1e-6, 2), st.floats(-2, -1e-6)),
                                  min_size=n, max_size=n)))
    t_start = draw(st.floats(0, 1))
    duration = np.array(draw(st.lists(st.floats(0.1, 5), min_size=n, max_size=n)))
    # cruise speed in (|dq| / T, 2 |dq| / T]: a fraction of the way from the lower end
    # (at most 0.99: q_end - q_start differs from step in its last bits, so 2 |step| / T can lie
    # just beyond the profile's own bound 2 |q_end - q_start| / T)
    fraction = np.array(draw(st.lists(st.floats(0.01, 0.99), min_size=n, max_size=n)))
    speed = np.abs(step) / duration * (1 + fraction)
    return TrapezoidalProfile(q_start=q_start, q_end=q_start + step, t_end=t_start + duration, cruise_speed=speed,
                              t_start=t_start)


def _oracle(profile, t):
    return oracle.trapezoid(t[:, None] - profile.t_start, profile.t_end - profile.t_start, profile.blend_time,
                            profile.acceleration, profile.q_start, profile.q_end)


TIMES = np.concatenate([np.linspace(-0.5, 7.0, 1501), [0.0, 1.0]])


@settings(max_examples=60, deadline=None)
@given(tvps())
def test_one_profile_is_the_oracles_bit_for_bit(profile):
    for got, want in zip(profile.sample(TIMES), _oracle(profile, TIMES)):
        np.testing.assert_array_equal(got, want)
    # at the profile's own corners: start, end of the blends, arrival
    corners = np.concatenate([profile.t_start + profile.blend_time, profile.t_end - profile.blend_time,
                              profile.t_end, [profile.t_start]])
    for got, want in zip(profile.sample(corners), _oracle(profile, corners)):
        np.testing.assert_array_equal(got, want)


@settings(max_examples=20, deadline=None)
@given(st.lists(tvps(), min_size=1, max_size=4), st.lists(st.integers(0, 3), min_size=1, max_size=6))
def test_a_batch_is_each_profiles_own(profiles, picks):
    chosen = [profiles[i % len(profiles)] for i in picks]  # repeats share a column
    batch = ProfileBatch(chosen)
    sampled = batch.sample(TIMES)
    assert sampled.shape == (3, TIMES.size, len(chosen), 3)
    for b, profile in enumerate(chosen):
        for k, want in enumerate(_oracle(profile, TIMES)):
            np.testing.assert_array_equal(sampled[k, :, b], want)


def test_a_scalar_time_gives_one_row():
    profile = TrapezoidalProfile(q_start=np.zeros(2), q_end=np.ones(2), t_end=np.array([2.0, 3.0]),
                                 cruise_speed=np.array([0.75, 0.5]))
    q, dq, ddq = profile.sample(1.0)
    assert q.shape == dq.shape == ddq.shape == (2,)
    np.testing.assert_array_equal(np.stack([q, dq, ddq]), np.stack(profile.sample(np.array([1.0])))[:, 0])
