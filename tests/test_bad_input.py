"""Bad input through the console script: one named error line, exit 2, nothing written.

Files (encoding, unwritable or wrong kind of output, a full disk), values (seed, mu, payload,
repeat, robot data and URDFs, campaign factors, threads, strategies, margin), sizes (a run too
long for memory) and the life of the live replay server.
"""

import os
import re
import resource
import shutil
import signal
import socket
import subprocess
import time
from pathlib import Path

import pytest

from tests.test_cli import EXE, cli

ROOT = Path(__file__).resolve().parents[1]
URDF = ROOT / "urdf" / "smart3s2.urdf"
DATA = ROOT / "urdf" / "smart3s2.toml"


def assert_refused(proc, *needles):
    """Exit 2, one line 'ism-robot: error: ...' naming every needle, no traceback."""
    assert proc.returncode == 2, (proc.returncode, proc.stdout, proc.stderr)
    # (A first run on a cold cache says once that it compiles: that line is no part of the error.)
    lines = [line for line in proc.stderr.strip().splitlines() if not line.startswith("ism-robot: compiling")]
    assert len(lines) == 1 and lines[0].startswith("ism-robot: error: "), proc.stderr
    assert "Traceback" not in proc.stderr
    for needle in needles:
        assert needle in lines[0], (needle, lines[0])
    return lines[0]


def leftovers(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir())


# ---------------------------------------------------------------- files


def test_a_scenario_file_that_is_not_utf8_is_named(tmp_path):
    bad = tmp_path / "latin1.toml"
    bad.write_bytes('name = "Genève"\nhorizon_s = 0.05\n'.encode("latin-1"))
    out = tmp_path / "r.npz"
    assert_refused(cli("run", "--strategy", "sw", "--config", str(bad), "--out", str(out)), str(bad), "UTF-8")
    assert leftovers(tmp_path) == ["latin1.toml"]


def test_a_robot_data_file_that_is_not_utf8_is_named(tmp_path):
    shutil.copy(URDF, tmp_path / "smart3s2.urdf")
    data = tmp_path / "robot.toml"
    data.write_bytes(DATA.read_bytes() + '\n# réglage\n'.encode("latin-1"))
    scenario = tmp_path / "s.toml"
    scenario.write_text('horizon_s = 0.05\n[robot]\ndata = "robot.toml"\n')
    assert_refused(cli("run", "--strategy", "sw", "--config", str(scenario), "--out", str(tmp_path / "r.npz")),
                   "robot data file", "robot.toml", "UTF-8")
    assert not (tmp_path / "r.npz").exists()


def test_an_output_path_that_is_a_folder_is_refused_before_the_run(tmp_path):
    (tmp_path / "r.npz").mkdir()
    start = time.monotonic()
    proc = cli("run", "--strategy", "sw", "--horizon", "500", "--out", str(tmp_path / "r.npz"))
    assert_refused(proc, "r.npz", "folder")
    assert time.monotonic() - start < 60  # refused up front: 500 s of simulation would take far longer
    assert leftovers(tmp_path / "r.npz") == []
    (tmp_path / "cmp.json").mkdir()
    assert_refused(cli("compare", "--horizon", "500", "--json", str(tmp_path / "cmp.json")), "cmp.json", "folder")


def test_an_output_folder_that_cannot_be_written_is_refused_before_the_run():
    # /sys refuses new files even to root (for whom a chmod 555 folder is writable).
    if os.access("/sys", os.W_OK):
        try:
            (Path("/sys") / "ism-robot-probe").touch()
        except OSError:
            pass
        else:  # pragma: no cover
            pytest.skip("/sys is writable here")
    proc = cli("run", "--strategy", "sw", "--horizon", "500", "--out", "/sys/r.npz")
    assert_refused(proc, "/sys")
    assert not Path("/sys/r.npz").exists()
    assert_refused(cli("figures", "--horizon", "500", "--out", "/sys/figs"), "/sys")
    assert_refused(cli("reproduce", "--horizon", "500", "--out", "/sys/report"), "/sys")
    assert_refused(cli("design", "--out", "/sys/d.toml"), "/sys")


def _file_size_limit(limit_bytes):
    """A child whose files cannot grow past limit_bytes: write() fails with EFBIG, as on a full disk
    (Python ignores SIGXFSZ, so the write returns the error instead of killing the process)."""

    def apply():
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit_bytes, limit_bytes))

    return apply


def test_a_disk_that_fills_during_the_write_leaves_nothing_and_names_the_file(tmp_path):
    # A first run fills the compiled engine's cache, so that the limit meets the result file.
    assert cli("run", "--strategy", "sw", "--horizon", "0.05", "--out", str(tmp_path / "warm.npz")).returncode == 0
    (tmp_path / "warm.npz").unlink()
    out = tmp_path / "r.npz"
    proc = subprocess.run([EXE, "run", "--strategy", "sw", "--horizon", "0.2", "--out", str(out)],
                          capture_output=True, text=True, timeout=600, preexec_fn=_file_size_limit(32 * 1024))
    assert_refused(proc, str(out), "nothing was written")
    assert leftovers(tmp_path) == []  # no result, no temporary file


def test_a_full_disk_elsewhere_is_one_named_error_too(tmp_path):
    # No cache yet in a fresh NUMBA_CACHE_DIR: the compiled engine's cache write meets the limit first.
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path / "cache")}
    proc = subprocess.run([EXE, "run", "--strategy", "sw", "--horizon", "0.05", "--out", str(tmp_path / "r.npz")],
                          capture_output=True, text=True, timeout=600, env=env, preexec_fn=_file_size_limit(1024))
    assert_refused(proc, "could not write", "File too large")
    assert not (tmp_path / "r.npz").exists()


def test_figures_on_a_full_disk_leave_none_of_the_figures(tmp_path):
    run = tmp_path / "sw.npz"
    assert cli("run", "--strategy", "sw", "--horizon", "0.2", "--out", str(run)).returncode == 0
    figs = tmp_path / "figs"
    figs.mkdir()
    (figs / "notes.txt").write_text("mine\n")  # a file of the user's, which must stay
    # 200 kB: the small figures fit, the large ones do not, so a file-by-file writer would leave some.
    proc = subprocess.run([EXE, "figures", "--runs", str(run), "--out", str(figs), "--no-progress"],
                          capture_output=True, text=True,
                          timeout=600, preexec_fn=_file_size_limit(200 * 1024))
    assert_refused(proc, "nothing was written")
    assert leftovers(figs) == ["notes.txt"]
    # Without the limit all of them appear, beside the user's file.
    proc = cli("figures", "--runs", str(run), "--out", str(figs))
    assert proc.returncode == 0, proc.stderr
    names = leftovers(figs)
    assert "notes.txt" in names and "fig2_overview.png" in names and "comparison.svg" in names
    assert not [n for n in names if n.startswith(".")]


def test_figures_and_sweep_refuse_an_out_that_is_a_file(tmp_path):
    existing = tmp_path / "taken"
    existing.write_text("x")
    assert_refused(cli("figures", "--horizon", "500", "--out", str(existing)), str(existing), "file")
    campaign = tmp_path / "c.toml"
    campaign.write_text('strategies = ["sw"]\nhorizon_s = 0.05\n[parameters]\nseed = [0]\n')
    assert_refused(cli("sweep", str(campaign), "--out", str(existing), "--no-progress"), str(existing), "file")
    assert existing.read_text() == "x"


# ---------------------------------------------------------------- values


def _run_config(tmp_path, text, *needles):
    scenario = tmp_path / "s.toml"
    scenario.write_text(text)
    out = tmp_path / "r.npz"
    start = time.monotonic()
    line = assert_refused(cli("run", "--strategy", "sw", "--config", str(scenario), "--out", str(out)), *needles)
    assert time.monotonic() - start < 120
    assert not out.exists()
    return line


def test_a_negative_seed_is_refused(tmp_path):
    assert_refused(cli("run", "--strategy", "sw", "--seed", "-1", "--out", str(tmp_path / "r.npz")), "seed")
    _run_config(tmp_path, "seed = -3\n", "seed", "non-negative")


def test_mu_is_bounded_by_the_horizon(tmp_path):
    _run_config(tmp_path, "horizon_s = 0.05\n[mode1]\nmu_s = 1e300\n", "mode1.mu_s", "horizon_s")
    _run_config(tmp_path, "horizon_s = 0.05\n[mode2]\nmu_s = 5.01\n", "mode2.mu_s", "100 x")


def test_an_absurd_payload_or_mass_scale_is_refused_with_a_reason(tmp_path):
    line = _run_config(tmp_path, "horizon_s = 0.05\n[mismatch]\npayload_kg = 1e30\n", "mismatch.payload_kg",
                       "total mass")
    assert "44 kg" in line  # the SMART3-S2's links: 20 + 22 + 2 kg
    _run_config(tmp_path, "horizon_s = 0.05\n[mismatch]\npayload_kg = -1.0\n", "mismatch.payload_kg")
    _run_config(tmp_path, "horizon_s = 0.05\n[mismatch]\nmass_scale = 1e30\n", "mismatch.mass_scale")
    _run_config(tmp_path, "horizon_s = 0.05\n[mismatch]\nmass_scale = -2.0\n", "mismatch.mass_scale")


def test_a_reference_repeated_far_beyond_the_horizon_is_refused_quickly(tmp_path):
    base = ("horizon_s = 0.05\n[reference]\nwaypoints = [[0.1, 0.1, 1.5], [0.0, 0.0, 1.5708]]\n"
            "durations = [1.0, 1.0]\npause_s = 0.1\n")
    _run_config(tmp_path, base + "repeat = 100000000\n", "reference.repeat")
    _run_config(tmp_path, base + "repeat = 4000\n", "reference.repeat", "horizon")
    # One cycle past the horizon is the sequence a run needs: still accepted.
    scenario = tmp_path / "ok.toml"
    scenario.write_text(base + "repeat = 1\n")
    proc = cli("run", "--strategy", "sw", "--config", str(scenario), "--out", str(tmp_path / "ok.npz"))
    assert proc.returncode == 0, proc.stderr


def _robot_copy(tmp_path, *, urdf_edit=None, data_text=None):
    """A copy of the bundled robot (URDF and data file) with edits; returns a scenario using it."""
    text = URDF.read_text()
    if urdf_edit:
        text = urdf_edit(text)
    (tmp_path / "robot.urdf").write_text(text)
    data = DATA.read_text().replace('urdf = "smart3s2.urdf"', 'urdf = "robot.urdf"')
    (tmp_path / "robot.toml").write_text(data if data_text is None else data_text(data))
    scenario = tmp_path / "s.toml"
    scenario.write_text('horizon_s = 0.05\n[robot]\ndata = "robot.toml"\n')
    return scenario


def _refused_robot(tmp_path, scenario, *needles):
    out = tmp_path / "r.npz"
    line = assert_refused(cli("run", "--strategy", "sw", "--config", str(scenario), "--out", str(out)), *needles)
    assert not out.exists()
    return line


LINK3_INERTIAL = '<mass value="2.0"/>\n      <inertia ixx="0.247277155" ixy="0" ixz="0" iyy="0.247277155" iyz="0" izz="0.01"/>'


def test_a_massless_link_is_refused(tmp_path):
    assert LINK3_INERTIAL in URDF.read_text()
    massless = '<mass value="0.0"/>\n      <inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/>'
    scenario = _robot_copy(tmp_path, urdf_edit=lambda t: t.replace(LINK3_INERTIAL, massless))
    _refused_robot(tmp_path, scenario, "robot.toml", "mass matrix", "singular")


def test_a_negative_link_mass_is_refused(tmp_path):
    scenario = _robot_copy(tmp_path, urdf_edit=lambda t: t.replace('<mass value="2.0"/>', '<mass value="-2.0"/>'))
    _refused_robot(tmp_path, scenario, "<mass value> of link 'link3' ('-2.0')", "non-negative")


@pytest.mark.parametrize("old, new, needles", [
    ('iyy="0.247277155"', 'iyy="nan"', ("<inertia iyy> of link 'link3' ('nan')", "finite number")),  # urdfdom: none
    ('iyy="0.247277155"', 'iyy="-1.0"', ("<inertia> of link 'link3'", "not positive semi-definite", "-1 kg m^2")),
    ('ixy="0"', 'ixy="100"', ("<inertia> of link 'link3'", "not positive semi-definite")),  # it was taken
    ('izz="0.01"', 'izz="-1e-13"', ("<inertia> of link 'link3'", "not positive semi-definite")),  # Pinocchio's traceback
    ('<mass value="2.0"/>', '', ("the <inertial> of link 'link3' has no <mass value>",)),  # another robot, silently
])
def test_a_link_inertia_that_no_body_has_is_refused_naming_the_link(tmp_path, old, new, needles):
    """Before, the first ran another robot silently and the second ended in Pinocchio's traceback."""
    bad = LINK3_INERTIAL.replace(old, new, 1)
    scenario = _robot_copy(tmp_path, urdf_edit=lambda t: t.replace(LINK3_INERTIAL, bad))
    _refused_robot(tmp_path, scenario, "robot.urdf", *needles)


def test_robot_data_of_the_wrong_type_is_named(tmp_path):
    scenario = _robot_copy(tmp_path, data_text=lambda d: re.sub(r"gear_ratio = .*", 'gear_ratio = "abc"', d))
    _refused_robot(tmp_path, scenario, "robot.toml", "gear_ratio", "'abc'")
    scenario = _robot_copy(tmp_path, data_text=lambda d: re.sub(r"gear_ratio = .*", 'gear_ratio = [1.0, "x", 2.0]', d))
    _refused_robot(tmp_path, scenario, "gear_ratio")
    scenario = _robot_copy(tmp_path, data_text=lambda d: d.replace('urdf = "robot.urdf"', "urdf = 3"))
    _refused_robot(tmp_path, scenario, "robot.toml", "'urdf'", "3")
    scenario = _robot_copy(tmp_path, data_text=lambda d: d.replace('tool_frame = "tool"', "tool_frame = 1.5"))
    _refused_robot(tmp_path, scenario, "tool_frame")


def test_a_negative_torque_limit_is_refused(tmp_path):
    # Top-level keys go before the data file's [provenance] table.
    scenario = _robot_copy(tmp_path, data_text=lambda d: d.replace(
        "[provenance]", "torque_limit = [1000.0, -5.0, 39.0]\n\n[provenance]"))
    _refused_robot(tmp_path, scenario, "torque_limit", "positive")
    scenario = _robot_copy(tmp_path, urdf_edit=lambda t: t.replace('effort="39"', 'effort="-39"'))
    _refused_robot(tmp_path, scenario, "robot.urdf", "<limit effort> of joint 'joint3' ('-39')")


def test_a_urdf_effort_of_zero_with_saturation_is_refused_by_joint(tmp_path):
    # effort="0" is what URDFs write for "not given": no limit, which saturation cannot apply (it ran with tau = 0).
    scenario = _robot_copy(tmp_path, urdf_edit=lambda t: t.replace('effort="39"', 'effort="0"'))
    scenario.write_text(scenario.read_text() + "[actuator]\nname = \"saturation\"\n")
    _refused_robot(tmp_path, scenario, "[actuator] name = \"saturation\"", "'joint3'", "no torque limit")


def test_a_plugin_actuator_that_applies_the_limits_is_refused_by_joint_too(tmp_path):
    """The check is the actuator's declaration (needs_torque_limit), not its name."""
    scenario = _robot_copy(tmp_path, urdf_edit=lambda t: t.replace('effort="39"', 'effort="0"'))
    scenario.write_text(scenario.read_text() + "[actuator]\nname = \"motor_lag\"\nparameters = [200.0]\n")
    out = tmp_path / "r.npz"
    plugin = Path(__file__).resolve().parents[1] / "examples" / "plugin_actuator.py"
    assert_refused(cli("run", "--import", str(plugin), "--strategy", "sw", "--config", str(scenario), "--out", str(out)),
                   "[actuator] name = \"motor_lag\" applies the torque limits", "'joint3'", "no torque limit")
    assert not out.exists()


@pytest.mark.parametrize("value", ["-4.6565", "nan"])
@pytest.mark.parametrize("attribute", ["damping", "friction"])
def test_a_negative_or_nan_urdf_friction_is_refused_by_joint(tmp_path, attribute, value):
    original = '<dynamics damping="4.6565" friction="8.2911"/>'
    edited = original.replace('4.6565' if attribute == "damping" else '8.2911', value)
    scenario = _robot_copy(tmp_path, urdf_edit=lambda t: t.replace(original, edited))
    _refused_robot(tmp_path, scenario, "robot.urdf", f"<dynamics {attribute}> of joint 'joint3' ('{value}')",
                   "non-negative")


@pytest.mark.parametrize("value", ["nan", "1e300", "-1", "heavy"])
def test_a_link_mass_that_is_not_a_number_of_kg_is_refused_by_link(tmp_path, value):
    # The review: urdfdom reads mass="nan" as no inertial at all, and the run went on with a massless link.
    scenario = _robot_copy(tmp_path, urdf_edit=lambda t: t.replace('<mass value="22.0"/>', f'<mass value="{value}"/>'))
    _refused_robot(tmp_path, scenario, "robot.urdf", f"<mass value> of link 'link2' ('{value}')", "at most 1e+09")


@pytest.mark.parametrize("axis", ["0 0 0", "0 nan 1", "1 0"])
def test_a_joint_axis_that_is_zero_or_not_three_numbers_is_refused_by_joint(tmp_path, axis):
    scenario = _robot_copy(tmp_path, urdf_edit=lambda t: t.replace('<axis xyz="0 -1 0"/>', f'<axis xyz="{axis}"/>', 1))
    _refused_robot(tmp_path, scenario, "robot.urdf", f"<axis xyz> of joint 'joint1' ('{axis}')", "not all zero")


def test_urdfdoms_own_error_lines_become_our_one_line(tmp_path):
    # A joint origin urdfdom cannot read (our own check reads axes, not origins): it prints
    # "Error: ..." lines in C++ before Pinocchio raises.
    scenario = _robot_copy(tmp_path, urdf_edit=lambda t: t.replace('<origin xyz="0 0 0" rpy="0 0 0"/>',
                                                                   '<origin xyz="0 one 0" rpy="0 0 0"/>', 1))
    assert "one 0" in (tmp_path / "robot.urdf").read_text()
    _refused_robot(tmp_path, scenario, "robot.urdf", "does not parse", "(urdfdom)")


def test_a_urdf_with_a_mimic_joint_is_refused_by_name(tmp_path):
    mimic = '<dynamics damping="4.6565" friction="8.2911"/>\n    <mimic joint="joint2" multiplier="-1" offset="0"/>'
    scenario = _robot_copy(tmp_path, urdf_edit=lambda t: t.replace('<dynamics damping="4.6565" friction="8.2911"/>',
                                                                    mimic))
    assert "<mimic" in (tmp_path / "robot.urdf").read_text()
    _refused_robot(tmp_path, scenario, "joint3", "joint2", "mimic")


def test_campaign_factors_that_are_not_numbers_are_named(tmp_path):
    for key, value in (("mode1.K_scale", '["a"]'), ("mode2.K_scale", "[true]"), ("reference.speed_factor", '["2"]')):
        campaign = tmp_path / "c.toml"
        campaign.write_text(f'strategies = ["sw"]\nhorizon_s = 0.05\n[parameters]\n"{key}" = {value}\n')
        out = tmp_path / "out"
        assert_refused(cli("sweep", str(campaign), "--out", str(out), "--no-progress"), key)
        assert leftovers(tmp_path) == ["c.toml"]  # refused before the folder is made


@pytest.fixture(scope="module")
def saved_run(tmp_path_factory):
    from ism_robot import Scenario, simulate

    return simulate(Scenario().replace(horizon_s=0.02), "sw").save(tmp_path_factory.mktemp("run") / "sw.npz")


@pytest.mark.parametrize("argv, culprit", [
    (["sweep", "{campaign}", "--out", "{tmp}/out", "--threads", "1e20"], "--threads"),
    (["sweep", "{campaign}", "--out", "{tmp}/out", "--threads", "100000000000000000000"], "--threads"),
    (["fit", "--threads", "1e20"], "--threads"),
    (["fit", "--threads", "99999"], "--threads"),
    (["fit", "--generations", "1e9"], "--generations"),
    (["fit", "--search-seed", "-4"], "--search-seed"),
    (["tune", "--out", "{tmp}/t.toml", "--population", "100000000"], "--population"),
    (["tune", "--out", "{tmp}/t.toml", "--tracking-weight", "inf"], "--tracking-weight"),
    (["run", "--strategy", "sw", "--out", "{tmp}/r.npz", "--seed", "1e20"], "--seed"),
    (["run", "--strategy", "sw", "--out", "{tmp}/r.npz", "--horizon", "0.1s"], "--horizon"),
    (["run", "--strategy", "sw", "--out", "{tmp}/r.npz", "--max-memory", "1e400"], "--max-memory"),
    (["replay", "{run}", "--html", "{tmp}/r.html", "--repetitions", "100000000000000000000"], "--repetitions"),
    (["replay", "{run}", "--video", "{tmp}/r.gif", "--video-fps", "1e-300"], "--video-fps"),
    (["replay", "{run}", "--html", "{tmp}/r.html", "--speed", "fast"], "--speed"),
    (["scenario", "--check-gains", "--margin", "1e3x"], "--margin"),
], ids=lambda v: " ".join(v[-2:]) if isinstance(v, list) else v)
def test_an_absurd_numeric_flag_is_one_line_naming_it_before_any_work(tmp_path, saved_run, argv, culprit):
    campaign = tmp_path / "c.toml"
    campaign.write_text('strategies = ["sw"]\nhorizon_s = 0.05\n[parameters]\nseed = [0]\n')
    argv = [a.format(tmp=tmp_path, campaign=campaign, run=saved_run) for a in argv]
    # (tune's budget is refused before its design runs: assert_refused allows no line before the error)
    assert_refused(cli(*argv), culprit)
    assert leftovers(tmp_path) == ["c.toml"]


@pytest.mark.parametrize("argv, culprit", [
    (["design", "--robot", "", "--out", "{tmp}/d.toml"], "--robot is empty"),  # not the paper's robot, silently
    (["run", "--strategy", "sw", "--config", " ", "--out", "{tmp}/r.npz"], "--config is empty"),
    (["run", "--strategy", "sw", "--scenario", "fast:1e300", "--out", "{tmp}/r.npz"],
     "scenario 'fast:1e300': speed factor must be a number from 0.001 to 1000"),  # was numpy's overflow warnings
    (["run", "--strategy", "sw", "--scenario", "fast:0", "--out", "{tmp}/r.npz"], "from 0.001 to 1000, got 0.0"),
    (["sweep", "{fast}", "--out", "{tmp}/out"], "speed factor must be a number from 0.001 to 1000, got 1e+300"),
    (["sweep", "{seed}", "--out", "{tmp}/out"], "must be at most 2**64 - 1, got 636961687321454365392"),
], ids=["empty-robot", "empty-config", "fast-1e300", "fast-0", "campaign-speed-1e300", "campaign-seed-1e300"])
def test_an_empty_option_or_an_absurd_speed_factor_is_refused_before_any_work(tmp_path, argv, culprit):
    fast = tmp_path / "fast.toml"
    fast.write_text('strategies = ["sw"]\nhorizon_s = 0.02\n[parameters]\n"reference.speed_factor" = [1e300]\n')
    seed = tmp_path / "seed.toml"  # a random integer seed up to 1e300: a 300-digit draw, named, not echoed whole
    seed.write_text('strategies = ["sw"]\nhorizon_s = 0.02\nsampling = "random"\nsamples = 2\n[parameters]\n'
                    'seed = { low = 0, high = 1e300, integer = true }\n')
    line = assert_refused(cli(*[a.format(tmp=tmp_path, fast=fast, seed=seed) for a in argv]), culprit)
    assert len(line) < 600
    assert leftovers(tmp_path) == ["fast.toml", "seed.toml"]


def test_every_numeric_flag_of_every_command_refuses_a_non_number_in_one_line(capsys):
    # In-process over the parser itself (nothing runs before the parse), so that a flag added
    # later is covered too; the console script's own line is tested above.
    import argparse

    from ism_robot.cli import main, make_parser

    parser = make_parser()
    commands = parser._subparsers._group_actions[0].choices
    checked = 0
    for name, sub in commands.items():
        for action in sub._actions:
            if action.type not in (int, float) or not action.option_strings:
                continue
            positional = {"sweep": ["c.toml"], "replay": ["r.npz"]}.get(name, [])
            with pytest.raises(SystemExit) as exit_:
                main([name, *positional, action.option_strings[0], "1e20x"])
            line = capsys.readouterr().err.strip()
            assert exit_.value.code == 2 and "\n" not in line, (name, action.option_strings, line)
            assert line.startswith(f"ism-robot: error: argument {action.option_strings[0]}: "), line
            checked += 1
    assert checked >= 20 and isinstance(parser, argparse.ArgumentParser)


def test_a_huge_memory_limit_is_no_limit_and_a_tiny_replay_fps_one_keyframe(tmp_path, saved_run):
    from ism_robot.results import Result
    from ism_robot.viz.replay import keyframes

    out = tmp_path / "r.npz"
    proc = cli("run", "--strategy", "sw", "--horizon", "0.01", "--max-memory", "1e300", "--out", str(out))
    assert proc.returncode == 0 and out.is_file(), proc.stderr
    run = Result.load(saved_run)
    assert keyframes(run, 1e-300).tolist() == [0, run.n_samples - 1]
    assert keyframes(run, 5e-324).tolist() == [0, run.n_samples - 1]


def test_threads_must_be_positive(tmp_path):
    campaign = tmp_path / "c.toml"
    campaign.write_text('strategies = ["sw"]\nhorizon_s = 0.05\n[parameters]\nseed = [0]\n')
    for value in ("-1", "0"):
        assert_refused(cli("sweep", str(campaign), "--out", str(tmp_path / "out"), "--threads", value), "--threads")
    assert not (tmp_path / "out").exists()


def test_an_empty_strategy_list_is_refused(tmp_path):
    assert_refused(cli("compare", "--horizon", "0.05", "--strategies", ","), "--strategies", "no strategy")
    assert_refused(cli("compare", "--horizon", "0.05", "--strategies", " , ,"), "--strategies", "no strategy")
    figs = tmp_path / "figs"
    assert_refused(cli("figures", "--horizon", "0.05", "--strategies", ",", "--out", str(figs)), "--strategies")
    assert not figs.exists()


def test_the_design_margin_must_be_finite_and_non_negative(tmp_path):
    out = tmp_path / "d.toml"
    for value in ("-5", "nan", "inf"):
        assert_refused(cli("design", "--margin", value, "--out", str(out)), "margin", value)
        assert_refused(cli("scenario", "--check-gains", "--margin", value), "margin")
    assert not out.exists()


# ---------------------------------------------------------------- size


def test_a_run_too_long_for_memory_is_refused_before_it_starts(tmp_path):
    out = tmp_path / "r.npz"
    # 1e7 s is 2e11 samples, beyond any run's step bound; 1e4 s fits the bound, not memory.
    for horizon, needles, estimate in (("1e7", ("2e+11 integration steps",), r"about [0-9.e+]+ h"),
                                       ("1e4", ("GB", "--max-memory"), r"about [0-9.e+]+ GB")):
        start = time.monotonic()
        line = assert_refused(cli("run", "--strategy", "sw", "--horizon", horizon, "--out", str(out)), *needles)
        assert time.monotonic() - start < 60
        assert re.search(estimate, line)
    assert_refused(cli("compare", "--horizon", "1e4"), "GB")
    assert_refused(cli("figures", "--horizon", "1e4", "--out", str(tmp_path / "figs")), "GB")
    assert_refused(cli("reproduce", "--horizon", "1e4", "--out", str(tmp_path / "rep")), "GB")
    assert leftovers(tmp_path) == []


def test_max_memory_sets_the_limit(tmp_path):
    # 0.1 s: 2000 samples of about 361 bytes, 0.7 MB: over 0.0001 GB, under 0.01 GB.
    out = tmp_path / "r.npz"
    assert_refused(cli("run", "--strategy", "sw", "--horizon", "0.1", "--max-memory", "0.0001", "--out", str(out)),
                   "0.0001", "GB")
    assert_refused(cli("compare", "--horizon", "0.1", "--max-memory", "0.0001"), "GB")
    assert_refused(cli("run", "--strategy", "sw", "--horizon", "0.1", "--max-memory", "-1", "--out", str(out)),
                   "--max-memory")
    assert not out.exists()
    proc = cli("run", "--strategy", "sw", "--horizon", "0.1", "--max-memory", "0.01", "--out", str(out))
    assert proc.returncode == 0, proc.stderr
    assert out.is_file()


# ---------------------------------------------------------------- live replay


def _listening(port: int) -> bool:
    with socket.socket() as s:
        s.settimeout(0.5)
        return s.connect_ex(("127.0.0.1", port)) == 0


def test_the_live_server_stops_when_its_parent_is_killed(tmp_path):
    pytest.importorskip("meshcat")
    run = tmp_path / "sw.npz"
    assert cli("run", "--strategy", "sw", "--horizon", "0.05", "--out", str(run)).returncode == 0
    parent = subprocess.Popen([EXE, "replay", str(run), "--live"], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                              text=True)
    server_pid = None
    try:
        port = None
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and (port is None or server_pid is None):
            line = parent.stdout.readline()
            if not line:
                break
            m = re.search(r"http://127\.0\.0\.1:(\d+)", line)
            if m:
                port = int(m.group(1))
            m = re.search(r"server pid (\d+)", line)
            if m:
                server_pid = int(m.group(1))
        assert port and server_pid, parent.stderr.read() if parent.poll() is not None else "no URL printed"
        assert _listening(port)
        parent.send_signal(signal.SIGKILL)
        parent.wait(timeout=10)
        deadline = time.monotonic() + 10
        while time.monotonic() < deadline and _listening(port):
            time.sleep(0.2)
        assert not _listening(port), "the meshcat server outlived its SIGKILLed parent"
    finally:
        if parent.poll() is None:
            parent.kill()
            parent.wait()
        if server_pid is not None:
            try:
                os.kill(server_pid, 0)
            except ProcessLookupError:
                pass
            else:  # the test failed: do not leave it behind
                os.kill(server_pid, signal.SIGKILL)


# ---------------------------------------------------------------- tracebacks that became one line


def _deep_toml(folder):
    path = folder / "deep.toml"
    path.write_text("a = " + "[" * 3000 + "]" * 3000 + "\n")
    return ["run", "--strategy", "sw", "--config", str(path), "--out", str(folder / "r.npz")]


def _fifo(folder):
    os.mkfifo(folder / "fifo.toml")
    return ["run", "--strategy", "sw", "--config", str(folder / "fifo.toml"), "--out", str(folder / "r.npz")]


def _folder(folder):
    (folder / "dir.toml").mkdir()
    return ["run", "--strategy", "sw", "--config", str(folder / "dir.toml"), "--out", str(folder / "r.npz")]


def _scenario_file(text):
    def make(folder):
        (folder / "s.toml").write_text(text)
        return ["run", "--strategy", "sw", "--config", str(folder / "s.toml"), "--out", str(folder / "r.npz")]
    return make


def _campaign_file(text):
    def make(folder):
        (folder / "c.toml").write_text(text)
        return ["sweep", str(folder / "c.toml"), "--out", str(folder / "out"), "--no-progress"]
    return make


def _exiting_module(folder):
    (folder / "exits.py").write_text("import sys\nsys.exit(3)\n")
    return ["run", "--import", str(folder / "exits.py"), "--strategy", "sw", "--horizon", "0.01",
            "--out", str(folder / "r.npz")]


TRACEBACKS = {
    "horizon_over_sample_time": (lambda f: ["run", "--strategy", "sw", "--horizon", "1e300", "--sample-time", "1e-10",
                                            "--out", str(f / "r.npz")], "integration steps"),
    "seed_2_to_64": (lambda f: ["run", "--strategy", "sw", "--horizon", "0.01", "--seed", str(2**64),
                                "--out", str(f / "r.npz")], "'seed' must be at most 2**64 - 1"),
    "substeps_1e9": (_scenario_file("horizon_s = 0.01\n[plant]\nsubsteps = 1000000000\n"), "'plant.substeps'"),
    "k_of_two_joints": (_scenario_file("horizon_s = 0.01\n[mode1]\nK = [1.0, 2.0]\n"),
                        "s.toml: scenario key 'mode1.K' has 2 entries; the robot has 3 joints"),
    "toml_3000_deep": (_deep_toml, "nests its arrays or tables too deeply"),
    "config_a_fifo": (_fifo, "is not a regular file"),
    "config_a_folder": (_folder, "is a folder, not a file"),
    "import_calls_sys_exit": (_exiting_module, "called sys.exit(3) while being imported"),
    "campaign_high_inf": (_campaign_file('strategies = ["sw"]\nhorizon_s = 0.02\nsampling = "random"\nsamples = 2\n'
                                         '[parameters]\n"mode1.kp" = { low = 1.0, high = inf }\n'),
                          "low and high must be finite"),
    "campaign_seed_2_to_63": (_campaign_file(f'sampling = "random"\nsamples = 2\nseed = {2**63}\n'
                                             '[parameters]\n"mode1.kp" = { low = 1.0, high = 2.0 }\n'),
                              "campaign key 'seed' must be in [0, 2**63)"),
    "strategy_name_5_mb": (_campaign_file('strategies = ["' + "y" * 5_000_000 + '"]\n'), "(5,000,000 characters)"),
}


@pytest.mark.parametrize("case", sorted(TRACEBACKS))
def test_inputs_that_raised_tracebacks_are_one_named_line_before_any_work(tmp_path, case):
    make, needle = TRACEBACKS[case]
    args = make(tmp_path)
    before = leftovers(tmp_path)
    line = assert_refused(cli(*args), needle)
    assert len(line) < 400, line[:500]  # a value is named, not echoed
    assert leftovers(tmp_path) == before  # nothing written


def test_a_closed_stdout_neither_fails_nor_lands_in_a_file(tmp_path):
    out = tmp_path / "r.npz"
    proc = subprocess.run([EXE, "run", "--strategy", "sw", "--horizon", "0.01", "--out", str(out)],
                          stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, timeout=300,
                          preexec_fn=lambda: os.close(1))
    # The run is saved; what it prints is lost, and it says so (the review: `compare >&-` exits 0 silently).
    said = [line for line in proc.stderr.splitlines() if not line.startswith("ism-robot: compiling")]
    assert proc.returncode == 0 and said == [
        "ism-robot: note: stdout is closed (>&-); what this command prints there is discarded"], proc.stderr
    from ism_robot import Result

    assert Result.load(out).n_samples == 200  # whole: nothing printed went into it


def test_a_full_stdout_is_named_as_such(tmp_path):
    out = tmp_path / "r.npz"
    with open("/dev/full", "w") as full:
        proc = subprocess.run([EXE, "run", "--strategy", "sw", "--horizon", "0.01", "--out", str(out)],
                              stdout=full, stderr=subprocess.PIPE, text=True, timeout=300)
    assert_refused(proc, "could not write to standard output: No space left on device")
    assert leftovers(tmp_path) == ["r.npz"]  # saved whole before the summary could not be printed


def test_a_reaching_phase_beyond_any_run_does_not_overflow(tmp_path):
    # 1e300 s judges no sample, as any reaching_s past the horizon does (what is said of that is checks')
    (tmp_path / "s.toml").write_text("horizon_s = 0.01\n[checks]\nreaching_s = 1e300\n")
    proc = cli("run", "--strategy", "sw", "--config", str(tmp_path / "s.toml"), "--out", str(tmp_path / "r.npz"),
               "--no-progress")
    assert proc.returncode == 0 and "Traceback" not in proc.stderr, proc.stderr
    assert leftovers(tmp_path) == ["r.npz", "s.toml"]


@pytest.mark.parametrize("case", ["long-out", "long-config", "long-import", "loop-out", "loop-sweep", "loop-report",
                                  "dangling-figures"])
def test_a_path_no_file_can_be_at_is_one_line_before_any_work(tmp_path, case):
    # The review: a name over 255 characters, a loop of links or a link to nothing ended in an
    # OSError traceback (reproduce only after 35 s of runs).
    (tmp_path / "loopc").symlink_to(tmp_path / "loopd")
    (tmp_path / "loopd").symlink_to(tmp_path / "loopc")
    (tmp_path / "dang").symlink_to(tmp_path / "nothing")
    long = str(tmp_path / ("x" * 300))
    loop = str(tmp_path / "loopc")
    argv, said = {
        "long-out": (["run", "--strategy", "dec", "--out", long + ".npz"], "--out"),
        "long-config": (["compare", "--config", long + ".toml"], "--config"),
        "long-import": (["run", "--strategy", "sw", "--out", str(tmp_path / "o.npz"), "--import", long + ".py"],
                        "--import"),
        "loop-out": (["run", "--strategy", "dec", "--out", loop], "Too many levels of symbolic links"),
        "loop-sweep": (["sweep", str(tmp_path / "c.toml"), "--out", loop], "Too many levels of symbolic links"),
        "loop-report": (["reproduce", "--out", loop], "Too many levels of symbolic links"),
        "dangling-figures": (["figures", "--out", str(tmp_path / "dang")], "is a symbolic link to nothing"),
    }[case]
    before = sorted(p.name for p in tmp_path.iterdir())
    proc = subprocess.run([EXE, *argv], capture_output=True, text=True, timeout=120)
    assert_refused(proc, said)
    assert "File name too long" in proc.stderr or not case.startswith("long")
    assert sorted(p.name for p in tmp_path.iterdir()) == before


@pytest.mark.parametrize("table, culprit", [
    ("[mode1]\nkp = 1e300\nkd = 1e300\n", "'mode1.kp' must be at most 1e+12 in magnitude"),
    ("[noise]\nq_std = 1e308\n", "'noise.q_std' must be at most 1e+12 in magnitude"),
    ("[initial]\nq = [1e308, 0.0, 0.0]\n", "'initial.q' must be at most 1e+12 in magnitude"),
])
def test_a_finite_but_absurd_scenario_value_is_named_not_blamed_on_a_component(tmp_path, table, culprit):
    # The review: exit 1, "Mode 1's nominal law 'pd_nominal' failed ... returned -inf".
    config_file = tmp_path / "s.toml"
    config_file.write_text(table)
    out = tmp_path / "o.npz"
    assert_refused(cli("run", "--strategy", "sw", "--config", str(config_file), "--out", str(out)), culprit)
    assert leftovers(tmp_path) == ["s.toml"]


def test_an_absurd_design_margin_is_named(tmp_path):
    assert_refused(cli("design", "--margin", "1e300"), "--margin", "from 0 to 100")


def test_no_memory_limit_admits_a_run_the_machine_cannot_hold(monkeypatch):
    """A --max-memory above what the machine has let a 20-GB run start on a 23-GB machine, where
    the kernel killed it (exit 137, no word) after 66 s: it is refused before it starts."""
    from ism_robot import InputError, Scenario, build
    import importlib

    simulate_mod = importlib.import_module("ism_robot.simulate")  # the module; the package's name is the function

    setup = build(Scenario().replace(horizon_s=1.0))
    need = simulate_mod.result_bytes(setup)
    monkeypatch.setattr(simulate_mod, "available_memory", lambda: int(need * 1.1))  # the peak does not fit
    with pytest.raises(InputError, match=r"more than this machine has available .* whatever --max-memory says"):
        simulate_mod.check_memory(setup, limit_bytes=2**60)
    monkeypatch.setattr(simulate_mod, "available_memory", lambda: int(need * 2))
    simulate_mod.check_memory(setup, limit_bytes=2**60)  # it fits


def test_a_run_whose_result_file_could_not_be_read_back_is_refused_before_it_runs(tmp_path):
    """It ran (3.6 GB, 6 s), then failed at the save (second review)."""
    out = tmp_path / "r.npz"
    proc = cli("run", "--strategy", "sw", "--horizon", "400", "--max-memory", "30", "--out", str(out))
    assert_refused(proc, "8000000 samples", "a result file holds at most 2 GiB")
    assert "%" not in proc.stderr and not out.exists()  # no progress bar: refused before the first chunk
