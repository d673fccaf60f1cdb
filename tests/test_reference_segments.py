"""Sequences of moves (pick and place): waypoints reached on time, continuity, validation."""

import numpy as np
import pytest

from ism_robot import InputError, build, config
from ism_robot.reference import SegmentedProfile
from ism_robot.scenarios import named


def test_waypoints_are_reached_at_their_times_and_held_during_pauses():
    profile = SegmentedProfile([0.0, 1.0], [[1.0, 1.0], [0.5, -1.0]], [2.0, 1.0], pause=0.5, repeat=2)
    q, dq, _ = profile.sample(np.array([2.0, 2.25, 2.5, 3.5, 4.0]))
    np.testing.assert_allclose(q[0], [1.0, 1.0], atol=1e-12)
    np.testing.assert_allclose(q[1], [1.0, 1.0], atol=1e-12)  # pausing
    np.testing.assert_allclose(dq[1], 0.0, atol=1e-12)
    np.testing.assert_allclose(q[3], [0.5, -1.0], atol=1e-12)
    assert profile.end_time == pytest.approx(2 * (2.0 + 0.5 + 1.0 + 0.5))
    t = np.linspace(0, profile.end_time, 40001)
    q, dq, _ = profile.sample(t)
    assert np.max(np.abs(np.diff(q, axis=0))) < 2 * np.max(np.abs(dq)) * (t[1] - t[0])  # continuous


def test_pick_and_place_builds_and_moves_faster_than_the_paper():
    setup = build(named("pick_and_place"))
    _, dq, ddq = setup.reference.sample(np.linspace(0, setup.scenario.horizon_s, 4000))
    assert np.max(np.abs(dq)) > 10 * 0.1728 / 2


def test_waypoint_sizes_are_checked():
    with pytest.raises(InputError, match="durations"):
        config.from_dict({"reference": {"waypoints": [[0.0, 0.1, 0.2]], "durations": []}})
    with pytest.raises(InputError, match=r"waypoints\[0\]"):
        build(config.from_dict({"reference": {"waypoints": [[0.0, 0.1]], "durations": [1.0]}}))
