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


def test_mujoco_peer_runs_the_same_loop_on_the_same_urdf():
    # MuJoCo's rounding differs from Pinocchio's; a sign decision near Sigma = 0 can amplify it,
    # more often the larger the noise (the paper scenario's fitted noise: 1.2e-6 rad by 0.064 s).
    # The loops are compared at encoder-like noise.
    from ism_robot import config

    setup = build(config.from_dict({"horizon_s": 0.3, "noise": {"q_std": 1e-6, "dq_std": 1e-5}}))
    ours = simulate(setup, "sw", engine="fast")
    peer = mujoco_loop.run(setup)
    # MuJoCo's own dynamics: the same model to its rounding, so close trajectories.
    np.testing.assert_allclose(peer["q"], ours["q"], rtol=0, atol=1e-6)
    assert peer["switch_times_s"] == pytest.approx(ours.facts["switch_times_s"])


def test_benchmark_report_has_the_promised_shape(tmp_path):
    import json

    from benchmarks.run import main

    out = tmp_path / "bench.json"
    assert main(["--horizon", "0.02", "--repetitions", "1", "--peer-repetitions", "1", "--batch-sizes", "1,2",
                 "--batch-horizon", "0.06", "--batch-repetitions", "2", "--json", str(out)]) == 0
    report = json.loads(out.read_text())
    assert {"ours_s", "straightforward_s", "mujoco_s", "peak_rss_mb"} <= set(report["single"])
    assert set(report["batched"]) == {"1", "2"}
    for row in report["batched"].values():
        assert row["min"] <= row["scenario_steps_per_s"] <= row["max"] and row["repetitions"] == 2
    both = report["batched_inverse_dynamics"]
    assert both["B"] == 2 and both["pinocchio"]["inverse_dynamics"] == "pinocchio"
    assert set(both["pinocchio_alone"]) == {"aba", "aba_and_rnea"}  # measured, not compared
    assert {"mode1", "mode2"} <= set(report["controller_us_per_step"]) and "machine" in report
