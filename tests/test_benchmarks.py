"""The benchmark peers compute the same loop as ours (else their timings would compare nothing)."""

import numpy as np
import pytest

from ism_robot import Scenario, build, simulate

pytest.importorskip("mujoco")
from benchmarks.peers import mujoco_loop, straightforward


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
    assert main(["--quick", "--batch-sizes", "1,2", "--batch-repetitions", "2", "--json", str(out)]) == 0
    report = json.loads(out.read_text())
    # The whole process as typed against the straightforward peer's process: the same trajectory.
    whole = report["whole_process"]
    assert whole["command"].startswith("ism-robot run --strategy sw --out sw.npz")
    assert {"ours", "straightforward", "ratio"} <= set(whole)
    assert whole["max_abs_q_difference"] <= 1e-12
    assert {"ours_s", "straightforward_s", "mujoco_s", "peak_rss_mb"} <= set(report["single"])
    assert set(report["batched"]) == {"1", "2"}
    for row in report["batched"].values():
        assert row["min"] <= row["scenario_steps_per_s"] <= row["max"] and row["repetitions"] == 2
        assert row["loop_scenario_steps_per_s"] > 0
    load = report["under_load"]
    assert load["quiet"]["scenario_steps_per_s"] > 0 and load["busy"]["scenario_steps_per_s"] > 0
    assert load["fair_share"] == 0.5 and "of_fair_share" in load
    # The controller cost per robot and mode; the replay computes the recorded runs' torques.
    robots = report["controller"]["robots"]
    assert set(robots) == {"SMART3-S2", "UR5", "Panda"}
    for row in robots.values():
        for mode in ("dec", "cen", "sw"):
            entry = row[mode]
            assert entry["compiled_ns_per_step"] > 0 and entry["python_us_per_step"] > 0
            assert entry["replay_max_abs_tau_difference"] <= 1e-9
        assert set(row["mode2_over_mode1"]) == {"compiled", "python"}
    # --quick leaves out the first run after a fresh install (a cold compilation takes minutes).
    assert report["first_run"] is None and report["skipped"] == ["first_run"]
    # The engine no longer calls Pinocchio's parallel functions: no rows about them.
    assert not {"batched_inverse_dynamics", "pinocchio_ceiling"} & set(report)
    assert {"machine", "goals", "load_average"} <= set(report)


def test_benchmark_help_is_whole(capsys):
    from benchmarks.run import main

    with pytest.raises(SystemExit) as exit_info:
        main(["--help"])
    assert exit_info.value.code == 0
    text = " ".join(capsys.readouterr().out.split())
    assert "nothing is asserted." in text  # the description's last sentence, not a cut-off first line
    assert "comma-separated batch sizes" in text
