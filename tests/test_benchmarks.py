"""The benchmark peers compute the same loop as ours (else their timings would compare nothing)."""

import numpy as np
import pytest

from ism_robot import Scenario, build, simulate

pytest.importorskip("mujoco")
from benchmarks.peers import mujoco_loop, straightforward  # noqa: E402


@pytest.fixture(scope="module")
def setup_and_ours():
    setup = build(Scenario().replace(horizon_s=0.3))
    return setup, simulate(setup, "sw", engine="fast")


def test_straightforward_peer_runs_the_same_loop(setup_and_ours):
    setup, ours = setup_and_ours
    peer = straightforward.run(setup)
    np.testing.assert_allclose(peer["q"], ours["q"], rtol=0, atol=1e-12)
    assert peer["switch_times_s"] == pytest.approx(ours.facts["switch_times_s"])


def test_mujoco_peer_runs_the_same_loop_on_the_same_urdf(setup_and_ours):
    setup, ours = setup_and_ours
    peer = mujoco_loop.run(setup)
    # MuJoCo's own dynamics: the same model to its rounding, so close trajectories.
    np.testing.assert_allclose(peer["q"], ours["q"], rtol=0, atol=1e-6)
    assert peer["switch_times_s"] == pytest.approx(ours.facts["switch_times_s"])
