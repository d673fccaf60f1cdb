"""The scenario library and scenarios for other robots, with designed gains."""

from pathlib import Path

import numpy as np
import pytest

from ism_robot import InputError, build, load_robot, simulate, summarize
from ism_robot.control import available
from ism_robot.design import design
from ism_robot.scenarios import for_robot, named

ROBOTS = ["ur5", "panda", "double_pendulum"]


@pytest.mark.parametrize("name", ROBOTS)
def test_example_robots_load_offline_with_direct_drive_defaults(name):
    robot = load_robot(name)
    assert robot.nv == {"ur5": 6, "panda": 7, "double_pendulum": 2}[name]  # panda's fingers locked
    np.testing.assert_array_equal(robot.gear_ratio, 1.0)
    assert np.all(robot.mean_inertia_diagonal() > 0)
    assert robot.model.existFrame(robot.tool_frame)


def test_continuous_joints_load_and_floating_joints_and_unknown_names_are_refused(tmp_path):
    urdf = tmp_path / "wheel.urdf"
    wheel = """<robot name="w"><link name="a"/><link name="b"><inertial><mass value="1"/>
      <inertia ixx="1" iyy="1" izz="1" ixy="0" ixz="0" iyz="0"/></inertial></link>
      <joint name="spin" type="TYPE"><parent link="a"/><child link="b"/><axis xyz="0 0 1"/></joint></robot>"""
    urdf.write_text(wheel.replace("TYPE", "continuous"))
    assert load_robot(urdf).model.joints[1].shortname() == "JointModelRZ"  # an angle, no limits
    urdf.write_text(wheel.replace("TYPE", "floating"))
    with pytest.raises(InputError, match="joint 'spin' is a floating joint"):
        load_robot(urdf)
    with pytest.raises(InputError, match="unknown robot 'kuka'"):
        load_robot("kuka")


MIXED_JOINTS = Path(__file__).resolve().parent / "data" / "mixed_joints.toml"


def test_the_engines_agree_on_an_arm_of_continuous_prismatic_and_revolute_joints():
    """The compiled engine (generated dynamics) and the reference engine (Pinocchio) on the test
    arm's designed move: every series to 1e-9 of its scale, the same mode sequence."""
    setup = build(for_robot(str(MIXED_JOINTS)).replace(horizon_s=0.15))
    assert setup.scenario.name == "mixed_joints_move"
    fast = simulate(setup, "sw", engine="fast")
    reference = simulate(setup, "sw", engine="reference")
    assert fast.facts["engine"] == "fast" and "engine_note" not in fast.facts
    assert reference.facts["engine"] == "reference"
    np.testing.assert_array_equal(fast["mode_flag"], reference["mode_flag"])
    for key in ("q", "dq", "ddq", "tau", "sigma", "Sigma", "h_hat", "h_true"):
        scale = max(1.0, float(np.max(np.abs(reference[key]))))
        np.testing.assert_allclose(fast[key], reference[key], rtol=0, atol=1e-9 * scale, err_msg=key)
    assert np.max(np.abs(fast["q"][-1] - fast["q"][0])) > 1e-3  # it moved


@pytest.fixture(scope="module", params=ROBOTS)
def robot_setup(request):
    setup = build(for_robot(request.param).replace(horizon_s=0.6))
    return request.param, setup, design(setup)


def test_every_strategy_tracks_and_slides_on_every_robot(robot_setup):
    """Tracking everywhere; sliding wherever the design guarantees it: always in Mode 2, and in
    Mode 1 only with diagonal dominance, which the direct-drive arms lack (tested below)."""
    name, setup, designed = robot_setup
    n = setup.robot.nv
    for strategy in ("sw", "dec", "cen"):
        assert strategy in available()
        r = simulate(setup, strategy, engine="fast")
        assert r.facts["engine"] == "fast"
        e = np.abs(r["e"])
        # Tracking while moving: the initial error of joint 1 decays (Mode 2's slow pole is
        # 2 rad/s: below 40 % after 0.6 s), the others stay small.
        assert e[-1, 0] < 0.4 * e[0, 0], (name, strategy, e[-1])
        assert np.max(e[-1, 1:]) < 1e-3, (name, strategy, e[-1])
        assert summarize(r).joints[n - 1].e_rms < 0.05
        late = r["t"] > 0.3
        if not designed.mode1_sliding_guaranteed:
            late &= r["mode_flag"] == -1
        if not late.any():  # Dec on a direct-drive arm: nothing to check for sliding
            continue
        # Sliding: |Sigma| within the discrete band T (K + |h|) plus noise, per active mode.
        K = np.where(r["mode_flag"][late, None] == 1, setup.scenario.mode1.K, setup.scenario.mode2.K)
        band = 2 * setup.dt * (K + np.max(np.abs(r["h_true"][late]), axis=0)) + 6 * np.hypot(1e-6, 1e-5)
        assert np.all(np.abs(r["Sigma"][late]) <= band), (name, strategy)


def test_design_keeps_the_paper_gains_where_they_are_safe_and_meets_the_existence_condition():
    from ism_robot import Scenario

    d = design(build(Scenario()))
    assert d.mode1_kd == 5000.0 and d.mode1_kp == 25000.0
    assert d.toggle_free_along_reference
    for mode in ("mode1", "mode2"):
        assert np.all(np.array(d.K(mode)) > np.array(d.sup_abs_h[mode]))
    # 20 T <= mu <= the shortest blend / 20
    assert 20 * 5e-5 <= d.mu_s <= 0.455 / 20


def test_direct_drive_robots_get_a_slower_mode1_pd():
    d = design(build(for_robot("panda")))
    assert d.mode1_kd < 5000.0


def test_named_scenarios():
    fast = named("fast:4")
    assert fast.reference.cruise_speed[0] == pytest.approx(4 * 0.0648)
    assert max(fast.reference.t_end) == pytest.approx(6.7 / 4)
    step = named("payload_step")
    assert step.mismatch.payload_kg > 0 and step.mismatch.payload_from_s > 0
    with pytest.raises(InputError, match="unknown scenario 'slow'"):
        named("slow")


def test_payload_picked_up_mid_run_changes_the_plant_then_only():
    from ism_robot import config

    step = config.from_dict({"horizon_s": 0.4, "mismatch": {"payload_kg": 5.0, "payload_from_s": 0.2}})
    none = config.from_dict({"horizon_s": 0.4})
    a, b = simulate(build(step), "cen"), simulate(build(none), "cen")
    before, after = a["t"] < 0.2, a["t"] > 0.25
    np.testing.assert_array_equal(a["q"][before], b["q"][before])
    assert np.max(np.abs(a["h_true"][after] - b["h_true"][after])) > 0.1  # the unknown load shows in h


def test_mode1_sliding_needs_diagonal_dominance_which_gears_give():
    from ism_robot import Scenario

    assert design(build(Scenario())).mode1_coupling < 1  # the geared SMART3-S2
    for name in ROBOTS:  # direct drive: the joints' switching couples more than it acts
        d = design(build(for_robot(name)))
        assert d.mode1_coupling > 1 and not d.mode1_sliding_guaranteed


def test_every_registered_strategy_runs_on_every_robot(robot_setup):
    """The variants (boundary layer, super-twisting) too: they run, stay finite and track."""
    import warnings

    name, setup, _ = robot_setup
    short = build(setup.scenario.replace(horizon_s=0.3))
    for strategy in available():
        if strategy.startswith("test_"):
            continue  # registered by other tests
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # the variants say they fall back to the reference engine
            r = simulate(short, strategy, engine="fast")
        assert np.all(np.isfinite(r["q"])), (name, strategy)
        assert np.max(np.abs(r["e"][-1])) <= np.max(np.abs(r["e"][0])) + 1e-3, (name, strategy)


@pytest.mark.parametrize("robot", ["ur5", "panda"])
def test_compare_on_a_bundled_robot_runs_its_shipped_tuned_gains_without_toggling_and_keeps_sliding(robot):
    """--robot ur5 / panda take the tuned scenario shipped with the package (ism-robot tune's
    output, its provenance in the header), not the model's proposal: a short comparison shows Sw
    without toggling and every mode's sliding kept after the reaching phase."""
    from ism_robot.scenarios import for_robot_with_gains, provenance, tuned_file

    from .test_cli import cli

    path = tuned_file(robot)
    assert path is not None and "ism-robot tune --robot " + robot in provenance(path)
    scenario, said = for_robot_with_gains(robot)
    assert said.startswith("tuned, checked in closed loop") and scenario.robot.urdf == robot
    proc = cli("compare", "--robot", robot, "--horizon", "1.5", "--no-progress")
    assert proc.returncode == 0, proc.stderr
    assert "warning:" not in proc.stdout, proc.stdout  # no sliding lost, no K <= sup|h|, no toggling
    assert f"gains (--robot {robot}): tuned, checked in closed loop" in proc.stdout
    sw = next(line for line in proc.stdout.splitlines() if line.startswith("Sw: "))
    assert "switch(es)" in sw
    assert tuned_file("double_pendulum") is None and tuned_file("../x") is None
