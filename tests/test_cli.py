"""The command line, as a user runs it: the installed ``ism-robot`` console script."""

import json
import os
import shutil
import subprocess
import sys
import tomllib
from pathlib import Path

import numpy as np
import pytest

from ism_robot import Result, Scenario, config
from ism_robot.cli import BENCH_ELSEWHERE

# The console script of the interpreter running the tests (a venv not on PATH too), else PATH's.
EXE = shutil.which("ism-robot", path=os.pathsep.join([str(Path(sys.executable).parent), os.environ.get("PATH", "")]))
ROOT = Path(__file__).resolve().parents[1]


def cli(*args, cwd=None):
    assert EXE, "the ism-robot console script is not installed"
    return subprocess.run([EXE, *args], capture_output=True, text=True, cwd=cwd, timeout=600)


def said(proc) -> list[str]:
    """The non-blank lines of a command's stderr but the note of a first run's compile, which
    whichever test first runs a robot or a component prints (its order is the scheduler's)."""
    return [line for line in proc.stderr.splitlines() if line.strip() and not line.startswith("ism-robot: compiling")]


def test_compare_prints_table_ii_beside_the_paper_and_writes_json(tmp_path):
    out = tmp_path / "cmp.json"
    proc = cli("compare", "--horizon", "0.2", "--json", str(out))
    assert proc.returncode == 0, proc.stderr
    text = proc.stdout
    assert "Table II" in text and "ours | paper" in text
    assert "302.78" in text and "0.0468" in text  # the paper's column is there
    for label in ("Sw", "Dec", "Cen"):
        assert f"{label}:" in text
    report = json.loads(out.read_text())
    assert report["scenario"] == "paper" and report["horizon_s"] == 0.2
    assert report["sample_time_s"] == 5e-5 and report["seed"] == 0
    assert set(report["versions"]) >= {"ism_robot", "pinocchio", "numpy"}
    assert set(report["strategies"]) == {"Sw", "Dec", "Cen"}
    for label, entry in report["strategies"].items():
        assert len(entry["joints"]) == 3
        assert set(entry["joints"][0]) >= {"e_rms", "tau_rms", "h_dec_rms", "h_cen_rms"}
        for key in ("switch_times_s", "mode1_share", "peak_abs_tau", "max_abs_sigma_int", "wall_s"):
            assert key in entry
        assert set(entry["estimator_rel_error"]) == {"mode1", "mode2"}
        assert set(entry["controller_us_per_step"]) == {"mode1", "mode2"}
    # A strategy that never uses a mode writes null for it.
    assert report["strategies"]["Cen"]["controller_us_per_step"]["mode1"] is None
    assert report["strategies"]["Dec"]["joints"][0]["h_cen_rms"] is None
    assert report["strategies"]["Dec"]["estimator_rel_error"]["mode2"] is None
    assert report["paper"]["table_ii"]["Sw"][0]["tau_rms"] == 302.78
    assert config.from_dict(report["config"]).horizon_s == 0.2  # the full configuration travels


def test_a_run_of_a_robot_given_by_a_relative_path_names_it_wherever_the_result_is_read(tmp_path, monkeypatch):
    # The review: `run --robot my.toml` in one folder, `replay` from another found no robot.
    made = tmp_path / "made"
    made.mkdir()
    for name in ("mixed_joints.toml", "mixed_joints.urdf"):
        shutil.copy(ROOT / "tests" / "data" / name, made / name)
    proc = cli("run", "--strategy", "dec", "--robot", "mixed_joints.toml", "--horizon", "0.01", "--out", "r.npz", cwd=made)
    assert proc.returncode == 0, proc.stderr
    result = Result.load(made / "r.npz")
    assert Path(result.scenario["robot"]["urdf"]) == made / "mixed_joints.toml"
    assert Path(result.facts["urdf"]) == made / "mixed_joints.urdf"
    from ism_robot.viz.replay import robot_of

    monkeypatch.chdir(tmp_path)  # elsewhere: the same robot
    assert robot_of(result).model.nq == 5


def test_compare_runs_an_arm_of_continuous_prismatic_and_revolute_joints_compiled(tmp_path):
    data = ROOT / "tests" / "data" / "mixed_joints.toml"
    out = tmp_path / "mixed.json"
    proc = cli("compare", "--robot", str(data), "--horizon", "0.2", "--no-progress", "--json", str(out))
    assert proc.returncode == 0, proc.stderr
    assert proc.stderr == ""  # no "fast engine unavailable ... ran the reference engine"
    assert proc.stdout.startswith("Scenario 'mixed_joints_move': horizon 0.2 s")
    # Each of Sw, Dec, Cen ran in the compiled loop, which does not time the controller.
    assert proc.stdout.count("controller time per step [us]:   not measured by the fast engine") == 3
    assert "joint(s) 2, 4 prismatic: e in m, tau in N, h_cen in m/s^2" in proc.stdout  # the lift and the telescope
    report = json.loads(out.read_text())
    assert report["engine"] == "fast" and set(report["strategies"]) == {"Sw", "Dec", "Cen"}
    assert report["prismatic_joints"] == [2, 4]
    for entry in report["strategies"].values():
        assert len(entry["joints"]) == 5 and all(0 < joint["e_rms"] < 0.05 for joint in entry["joints"])
    run = tmp_path / "mixed.npz"
    proc = cli("run", "--robot", str(data), "--strategy", "sw", "--horizon", "0.05", "--no-progress", "--out", str(run))
    assert proc.returncode == 0, proc.stderr
    result = Result.load(run)
    assert result.facts["engine"] == "fast" and "engine_note" not in result.facts
    assert result["q"].shape == (1000, 5)


def test_run_saves_a_result_that_loads_back(tmp_path):
    out = tmp_path / "run.npz"
    proc = cli("run", "--strategy", "sw", "--horizon", "0.1", "--seed", "7", "--out", str(out))
    assert proc.returncode == 0, proc.stderr
    r = Result.load(out)
    assert r.strategy == "sw" and r.seed == 7 and r.scenario["seed"] == 7
    assert r.n_samples == 2000 and r["q"].shape == (2000, 3) and r["tool_xz"].shape == (2000, 2)
    assert r.versions["pinocchio"]
    assert not list(tmp_path.glob(".*tmp"))


def test_strategies_are_labelled_one_way_the_papers_and_their_variants():
    from ism_robot.comparison import label, labels

    assert labels(["sw", "dec", "cen"]) == {"sw": "Sw", "dec": "Dec", "cen": "Cen"}
    assert [label(name) for name in ("sw_bl", "sw_st", "dec_bl", "dec_st", "cen_bl", "cen_st")] == \
        ["Sw-BL", "Sw-ST", "Dec-BL", "Dec-ST", "Cen-BL", "Cen-ST"]
    assert [label(name) for name in ("my_law", "sw_mine", "xsw_bl")] == ["my_law", "sw_mine", "xsw_bl"]  # plug-ins


def test_compare_and_run_print_the_same_labels(tmp_path):
    out = tmp_path / "c.json"
    proc = cli("compare", "--strategies", "sw,sw_bl,dec_st", "--horizon", "0.01", "--no-progress", "--json", str(out))
    assert proc.returncode == 0, proc.stderr
    starts = {line.split(":")[0] for line in proc.stdout.splitlines() if ": " in line and not line.startswith(" ")}
    assert {"Sw", "Sw-BL", "Dec-ST"} <= starts and not starts & {"sw", "sw_bl", "dec_st"}
    assert set(json.loads(out.read_text())["strategies"]) == {"Sw", "Sw-BL", "Dec-ST"}
    run = cli("run", "--strategy", "sw_bl", "--horizon", "0.01", "--no-progress", "--out", str(tmp_path / "r.npz"))
    assert run.returncode == 0, run.stderr
    assert run.stdout.startswith("Sw-BL: 200 samples")
    assert Result.load(tmp_path / "r.npz").strategy == "sw_bl"  # the file keeps the registry name


@pytest.mark.parametrize("compress", [False, True])
def test_run_stores_the_file_unless_asked_to_compress(tmp_path, compress):
    import zipfile

    out = tmp_path / "run.npz"
    proc = cli("run", "--strategy", "sw", "--horizon", "0.05", "--out", str(out), *(["--compress"] * compress))
    assert proc.returncode == 0, proc.stderr
    with zipfile.ZipFile(out) as archive:
        kinds = {info.compress_type for info in archive.infolist()}
    assert kinds == {zipfile.ZIP_DEFLATED if compress else zipfile.ZIP_STORED}
    assert Result.load(out).n_samples == 1000


def test_run_takes_a_scenario_file(tmp_path):
    scenario = tmp_path / "s.toml"
    scenario.write_text("horizon_s = 0.05\nseed = 3\n[mode2]\nK = [1.0, 1.0, 4.0]\n")
    out = tmp_path / "r.npz"
    proc = cli("run", "--strategy", "cen", "--config", str(scenario), "--out", str(out))
    assert proc.returncode == 0, proc.stderr
    r = Result.load(out)
    assert r.scenario["mode2"]["K"] == [1.0, 1.0, 4.0] and r.seed == 3 and r.n_samples == 1000


def test_scenario_dump_is_the_default_as_toml():
    proc = cli("scenario", "--dump")
    assert proc.returncode == 0
    assert config.from_dict(tomllib.loads(proc.stdout)) == Scenario()


def test_scenario_check_gains_reports_K_against_sup_h():
    proc = cli("scenario", "--check-gains")
    assert proc.returncode == 0
    assert "sup|h|" in proc.stdout and "mode1" in proc.stdout and "mode2" in proc.stdout


def test_strategies_lists_the_registry():
    proc = cli("strategies")
    assert proc.returncode == 0
    assert {"sw", "dec", "cen"} <= {line.split()[0] for line in proc.stdout.splitlines()}


def _bad_files(tmp_path):
    broken_urdf = tmp_path / "broken.urdf"
    broken_urdf.write_text("<robot name='x'><link></robot>")
    files = {
        "malformed.toml": "horizon_s = = 1\n",
        "unknown_key.toml": "[switching]\ntmax = 3.0\n",
        "wrong_type.toml": "seed = 'zero'\n",
        "missing_urdf.toml": "[robot]\nurdf = 'no_such_robot.urdf'\n",
        "broken_urdf.toml": f"[robot]\nurdf = '{broken_urdf}'\n",
        "wrong_size.toml": "[initial]\nq = [0.0, 0.1]\n",
    }
    paths = {}
    for name, text in files.items():
        paths[name] = tmp_path / name
        paths[name].write_text(text)
    return paths


CULPRITS = {
    "malformed.toml": "malformed.toml",
    "unknown_key.toml": "switching.tmax",
    "wrong_type.toml": "seed",
    "missing_urdf.toml": "no_such_robot.urdf",
    "broken_urdf.toml": "broken.urdf",
    "wrong_size.toml": "initial.q",
}


@pytest.mark.parametrize("name", sorted(CULPRITS))
def test_bad_scenario_files_exit_2_naming_the_culprit_and_write_nothing(tmp_path, name):
    path = _bad_files(tmp_path)[name]
    out = tmp_path / "out.npz"
    proc = cli("run", "--strategy", "sw", "--config", str(path), "--out", str(out))
    assert proc.returncode == 2, proc.stderr
    assert CULPRITS[name] in proc.stderr
    assert "Traceback" not in proc.stderr
    assert not out.exists() and not list(tmp_path.glob(".out.npz*"))


@pytest.mark.parametrize(
    "args, culprit",
    [
        (["run", "--strategy", "nope"], "nope"),
        (["run", "--strategy", "sw", "--sample-time", "0"], "sample_time_s"),
        (["run", "--strategy", "sw", "--sample-time=-1e-4"], "sample_time_s"),
        (["run", "--strategy", "sw", "--horizon", "0"], "horizon_s"),
        (["run", "--strategy", "sw", "--horizon", "-3"], "horizon_s"),
    ],
)
def test_bad_arguments_exit_2_naming_the_culprit_and_write_nothing(tmp_path, args, culprit):
    out = tmp_path / "out.npz"
    proc = cli(*args, "--out", str(out))
    assert proc.returncode == 2
    assert culprit in proc.stderr
    assert not out.exists()


def test_compare_with_unknown_strategy_or_bad_output_exits_2(tmp_path):
    out = tmp_path / "c.json"
    proc = cli("compare", "--strategies", "sw,zzz", "--horizon", "0.01", "--json", str(out))
    assert proc.returncode == 2 and "zzz" in proc.stderr and not out.exists()
    proc = cli("compare", "--horizon", "0.01", "--json", str(tmp_path / "missing" / "c.json"))
    assert proc.returncode == 2 and "missing" in proc.stderr


def test_diverging_run_exits_1_and_leaves_no_file(tmp_path):
    # Euler at T = 2e-3 cannot hold Mode 1's fast pole (KD = 5e3): the state blows up.
    out = tmp_path / "div.npz"
    proc = cli("run", "--strategy", "dec", "--sample-time", "2e-3", "--horizon", "2", "--out", str(out))
    assert proc.returncode == 1, proc.stderr
    assert "not finite" in proc.stderr
    assert not out.exists()


def test_progress_bar_is_silent_when_not_a_terminal(tmp_path):
    proc = cli("run", "--strategy", "dec", "--horizon", "0.05", "--out", str(tmp_path / "r.npz"))
    assert proc.returncode == 0
    assert "step/s" not in proc.stderr and "%|" not in proc.stderr


def test_design_writes_a_scenario_that_runs(tmp_path):
    out = tmp_path / "designed.toml"
    proc = cli("design", "--robot", "double_pendulum", "--out", str(out))
    assert proc.returncode == 0, proc.stderr
    assert "designed" in proc.stdout and "coupling" in proc.stdout
    designed = config.load(out)
    assert len(designed.mode1.K) == 2 and designed.robot.urdf == "double_pendulum"
    run = cli("run", "--strategy", "cen", "--config", str(out), "--horizon", "0.05", "--out", str(tmp_path / "r.npz"))
    assert run.returncode == 0, run.stderr


def test_design_of_a_file_on_a_robot_it_does_not_fit_is_named(tmp_path):
    scenario = tmp_path / "s.toml"
    scenario.write_text("horizon_s = 1.0\n")
    proc = cli("design", "--config", str(scenario), "--robot", "ur5")
    assert proc.returncode == 2 and "reference" in proc.stderr and "6 joints" in proc.stderr


def test_design_takes_a_file_by_config_and_a_name_by_scenario_as_compare_does(tmp_path):
    scenario = tmp_path / "s.toml"
    scenario.write_text("horizon_s = 1.0\n")
    by_file = cli("design", "--config", str(scenario), "--out", str(tmp_path / "a.toml"))
    assert by_file.returncode == 0, by_file.stderr
    assert config.load(tmp_path / "a.toml").horizon_s == 1.0
    by_name = cli("design", "--scenario", "fast:2", "--out", str(tmp_path / "b.toml"))
    assert by_name.returncode == 0, by_name.stderr
    assert config.load(tmp_path / "b.toml").name == "fast_x2"
    assert not [line for line in by_name.stderr.splitlines() if "warning" in line]  # progress lines only
    # The old spelling, --scenario FILE, still works and says what to type instead.
    old = cli("design", "--scenario", str(scenario), "--out", str(tmp_path / "c.toml"))
    assert old.returncode == 0, old.stderr
    assert [line for line in old.stderr.splitlines() if "warning" in line] == [
        f"ism-robot: warning: design --scenario FILE is deprecated; use --config {scenario}"]
    assert (tmp_path / "c.toml").read_text() == (tmp_path / "a.toml").read_text()
    both = cli("design", "--config", str(scenario), "--scenario", "paper", "--out", str(tmp_path / "d.toml"))
    assert both.returncode == 2 and "not both" in both.stderr and not (tmp_path / "d.toml").exists()
    help_text = cli("design", "--help").stdout
    assert "--config FILE.toml" in help_text and "--scenario NAME" in help_text


PYTHON_DEC = """
from ism_robot.control import DecentralizedISM, register


@register
class HalfDec(DecentralizedISM):
    \"\"\"Dec at half its torque, computed in Python: the fast engine cannot run it.\"\"\"

    name = "test_half_dec"

    def compute(self, state, t, q, dq, q_ref, dq_ref, ddq_ref=None):
        return 0.5 * super().compute(state, t, q, dq, q_ref, dq_ref)
"""


@pytest.mark.parametrize("command", ["run", "compare"])
def test_a_fallback_to_the_reference_engine_is_one_line_of_ours(tmp_path, command):
    plugin = tmp_path / "half_dec.py"
    plugin.write_text(PYTHON_DEC)
    args = {"run": ["run", "--strategy", "test_half_dec", "--out", str(tmp_path / "r.npz")],
            "compare": ["compare", "--strategies", "test_half_dec,dec"]}[command]
    proc = cli(*args, "--import", str(plugin), "--horizon", "0.02", "--no-progress")
    assert proc.returncode == 0, proc.stderr
    # One line, ours; no "UserWarning", no path into the package, no source line.
    assert proc.stderr.splitlines() == [
        "ism-robot: warning: strategy 'test_half_dec': fast engine unavailable (HalfDec overrides compute() in "
        "Python); ran the reference engine"]
    if command == "run":
        assert Result.load(tmp_path / "r.npz").facts["engine"] == "reference"


def _installed_copy(tmp_path):
    """The package copied alone into a site folder, as a wheel installs it: no benchmarks/ beside it."""
    import ism_robot

    site = tmp_path / "lib" / "site-packages"
    shutil.copytree(Path(ism_robot.__file__).parent, site / "ism_robot",
                    ignore=shutil.ignore_patterns("__pycache__", "*.nbi", "*.nbc"))
    return site


def test_bench_outside_the_checkout_says_where_the_benchmarks_are(tmp_path):
    site = _installed_copy(tmp_path)
    env = {**os.environ, "PYTHONPATH": str(site)}

    def bench(*args):
        return subprocess.run([sys.executable, "-m", "ism_robot.cli", "bench", *args], capture_output=True,
                              text=True, cwd=tmp_path, env=env, timeout=120)

    helped = bench("--help")
    assert helped.returncode == 0, helped.stderr
    assert helped.stdout.startswith("usage: ism-robot bench") and "source checkout" in helped.stdout
    assert helped.stderr == ""
    for args in ((), ("--horizon", "1")):
        proc = bench(*args)
        assert proc.returncode == 2, proc.stderr
        assert proc.stderr.splitlines() == [f"ism-robot: error: {BENCH_ELSEWHERE}"] and proc.stdout == ""
    assert "source checkout" in BENCH_ELSEWHERE


def test_bench_help_in_the_checkout_is_the_benchmarks_own():
    proc = cli("bench", "--help", cwd=ROOT)
    assert proc.returncode == 0, proc.stderr
    assert "--batch-sizes" in proc.stdout


# --- Ctrl-C, a closed pipe, duplicate runs ----------------------------------------------------

import fcntl
import pty
import re
import select
import signal
import struct
import termios
import time


def _interrupt_once_running(args, marker, cwd=None):
    """Start ``ism-robot`` with a terminal as stderr, SIGINT it once ``marker`` shows there."""
    master, slave = pty.openpty()
    # A terminal of 80 columns: a new pty has none, and tqdm then draws its bar in zero columns.
    fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", 24, 80, 0, 0))
    # SIGINT's default disposition in the child: a shell that starts pytest in the background
    # makes it ignored, which is inherited, and Python then installs no KeyboardInterrupt for it.
    proc = subprocess.Popen([EXE, *args], stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=slave, cwd=cwd,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    os.close(slave)
    seen = b""

    def read(until):
        nonlocal seen
        while time.monotonic() < until:
            ready, _, _ = select.select([master], [], [], 0.2)
            if ready:
                try:
                    chunk = os.read(master, 4096)
                except OSError:  # the child closed the terminal
                    return
                if not chunk:
                    return
                seen += chunk
                if marker is not None and re.search(marker, seen):
                    return
            elif proc.poll() is not None:
                return

    # The progress bar says the loop is running (a measured rate, so past any first compile);
    # failing that, 20 s is far past the imports (about 2 s), and well within the run (minutes).
    read(time.monotonic() + 20)
    try:
        assert proc.poll() is None, seen[-2000:]
        proc.send_signal(signal.SIGINT)
        marker = None
        read(time.monotonic() + 60)
        return proc.wait(timeout=60), seen.decode(errors="replace")
    finally:
        if proc.poll() is None:
            proc.kill()
        os.close(master)


@pytest.mark.parametrize("command", ["run", "compare", "sweep"])
def test_ctrl_c_exits_130_with_one_line_and_no_traceback(tmp_path, command):
    campaign = tmp_path / "c.toml"
    # Minutes on the batched engine (about 1e6 scenario-steps/s here): 256 runs of 30 s.
    campaign.write_text('strategies = ["sw"]\nhorizon_s = 30.0\nchunk_runs = 2\n[parameters]\nseed = %s\n' % list(range(256)))
    args, marker = {
        # The reference engine: minutes for 200 s, about 30 us a step here (the compiled default
        # could finish before the signal; 300 s would make a result file too large to be run).
        # The marker is a measured rate: the loop runs.
        "run": (["run", "--strategy", "sw", "--engine", "reference", "--horizon", "200", "--out", str(tmp_path / "r.npz")],
                rb"[0-9][kM]?step/s"),
        "compare": (["compare", "--engine", "reference", "--horizon", "300", "--json", str(tmp_path / "c.json")],
                    rb"[0-9][kM]?step/s"),
        "sweep": (["sweep", str(campaign), "--out", str(tmp_path / "out")], rb"run/s"),
    }[command]
    code, stderr = _interrupt_once_running(args, marker)
    assert code == 130, stderr[-2000:]
    assert "Traceback" not in stderr and "KeyboardInterrupt" not in stderr
    # The progress bar's line is cleared ("\x1b[K") first. (A first run on a terminal also says,
    # once, that it compiles.)
    lines = [line.replace("\x1b[K", "") for line in stderr.splitlines()]
    assert [line for line in lines if "ism-robot:" in line and "ism-robot: compiling" not in line] \
        == ["ism-robot: interrupted"]
    assert not (tmp_path / "r.npz").exists() and not (tmp_path / "c.json").exists()
    assert not list(tmp_path.glob(".*.tmp"))


@pytest.mark.parametrize("args", [["strategies"], ["compare", "--horizon", "0.01"], ["scenario", "--dump"]])
def test_a_closed_stdout_is_not_a_traceback(args):
    # What `ism-robot compare | head -1` does: the reader leaves before the writer is done.
    proc = subprocess.Popen([EXE, *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    proc.stdout.close()
    stderr = proc.stderr.read().decode()
    assert proc.wait(timeout=300) == 141, stderr
    # (A first run on a cold cache says, once, that it compiles: no part of the pipe's story.)
    assert [line for line in stderr.splitlines() if not line.startswith("ism-robot: compiling")] == []


def test_compare_into_a_closed_pipe_still_writes_its_json(tmp_path):
    # `ism-robot compare --json x.json | head`: the table meets a closed pipe, the file is complete.
    out = tmp_path / "c.json"
    proc = subprocess.Popen([EXE, "compare", "--horizon", "0.01", "--no-progress", "--json", str(out)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    proc.stdout.close()
    stderr = proc.stderr.read().decode()
    assert proc.wait(timeout=300) == 141, stderr
    assert stderr == ""
    report = json.loads(out.read_text())
    assert report["horizon_s"] == 0.01 and set(report["strategies"]) == {"Sw", "Dec", "Cen"}
    assert not list(tmp_path.glob(".*tmp"))


def test_figures_of_two_runs_of_one_strategy_are_refused_by_name(tmp_path):
    from ism_robot import simulate

    result = simulate(Scenario().replace(horizon_s=0.02), "sw")
    first, second = result.save(tmp_path / "first.npz"), result.save(tmp_path / "second.npz")
    proc = cli("figures", "--runs", str(first), str(second), "--out", str(tmp_path / "figs"))
    assert proc.returncode == 2, proc.stderr
    assert "first.npz" in proc.stderr and "second.npz" in proc.stderr and "'sw'" in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1 and not (tmp_path / "figs").exists()


def _strict(text):
    """Parse JSON as the standard has it: no Infinity, -Infinity or NaN."""
    def refuse(constant):
        raise ValueError(f"{constant} is not JSON")
    return json.loads(text, parse_constant=refuse)


def test_compare_json_is_standard_json_where_an_entry_of_ours_is_zero(tmp_path):
    # On 50 ms some entries are not computed (a mode the run never used), so the distance to the
    # paper is undetermined (null, said as such), never Infinity; strict_json's table of what was
    # not finite is tested below.
    out = tmp_path / "cmp.json"
    proc = cli("compare", "--horizon", "0.05", "--no-progress", "--json", str(out))
    assert proc.returncode == 0, proc.stderr
    report = _strict(out.read_text())
    assert report["table_ii_distance"] is None and report["table_ii_counts"]["missing"] > 0
    assert "distance undetermined" in proc.stdout


def test_strict_json_replaces_every_non_finite_float_by_null_with_its_path():
    from ism_robot._io import strict_json

    report = _strict(strict_json({"a": 1.0, "b": [0.5, float("nan"), {"c": float("-inf")}], "d": "inf"}))
    assert report["a"] == 1.0 and report["b"][1] is None and report["b"][2]["c"] is None and report["d"] == "inf"
    assert report["non_finite"]["values"] == {"b[1]": "nan", "b[2].c": "-inf"}
    assert "non_finite" not in _strict(strict_json({"a": 1.0}))


@pytest.mark.parametrize("engine", ["fast", "reference"])
def test_a_diverged_run_names_the_sample_time_and_keeps_the_samples_before_it(tmp_path, engine):
    config_file = tmp_path / "div.toml"
    config_file.write_text("horizon_s = 1.0\n[mode1]\nkd = 1e9\n")  # diverges within 10 samples
    out = tmp_path / "r.npz"
    proc = cli("run", "--strategy", "dec", "--config", str(config_file), "--out", str(out), "--no-progress",
               "--engine", engine)
    assert proc.returncode == 1, proc.stderr
    lines = said(proc)
    assert len(lines) == 1 and "Traceback" not in proc.stderr, proc.stderr
    partial = tmp_path / "r.partial.npz"
    assert "the state is not finite at t = 0.00045 s" in lines[0]
    assert lines[0].endswith(f"the 8 samples before it were saved to {partial}"), lines[0]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["div.toml", "r.partial.npz"]  # no r.npz
    kept = Result.load(partial)
    assert kept.n_samples == 8 and kept.scenario["horizon_s"] == pytest.approx(8 * 5e-5)
    assert kept.facts["stopped_at_s"] == pytest.approx(8 * 5e-5) and "not finite" in kept.facts["stopped_because"]
    assert kept.facts["engine"] == engine
    from ism_robot.results import REQUIRED_FACTS

    assert set(REQUIRED_FACTS) <= set(kept.facts) and kept.facts["switch_times_s"] == []  # the figures can draw it
    assert np.isfinite(kept["q"]).all() and kept["q"][0] == pytest.approx(Scenario().initial.q)


def test_a_diverged_run_whose_samples_make_no_valid_result_says_so_in_its_one_line(tmp_path):
    # Diverges after 5 samples (an initial speed of 1e12 rad/s; 1e300 is now refused as input): a
    # 0.25-ms result with mu_s = 50 ms is no valid scenario (mu_s at most 100 horizons), so the
    # partial file cannot be written; the divergence is still what is reported, exit 1.
    config_file = tmp_path / "div.toml"
    config_file.write_text("horizon_s = 0.02\n[initial]\ndq = [1e12, 0.0, 0.0]\n[mode1]\nmu_s = 0.05\n")
    proc = cli("run", "--strategy", "sw", "--config", str(config_file), "--out", str(tmp_path / "r.npz"),
               "--no-progress")
    assert proc.returncode == 1, proc.stderr
    lines = said(proc)
    assert len(lines) == 1 and lines[0].startswith("ism-robot: simulation failed: strategy 'sw': the state is not "
                                                   "finite at t = 0.0003 s"), proc.stderr
    assert ("the 5 samples before it were not kept: as a run of 0.00025 s they are not a valid result (result not "
            "saved to") in lines[0] and "mode1.mu_s" in lines[0]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["div.toml"]


# --- The quick start as installed: a command whose extra is missing says so, before any work ---

BLOCKED_RUN = """
import sys
for name in {blocked!r}:
    sys.modules[name] = None  # what an interpreter without the package sees: the import fails
import ism_robot.cli as cli
def no_work(*args, **kwargs):
    raise SystemExit("work started")  # the refusal must come first
cli.simulate = cli.run_comparison = no_work
sys.exit(cli.main({argv!r}))
"""


@pytest.mark.parametrize("blocked, argv, extra", [
    (["matplotlib"], ["figures", "--out", "{tmp}/figs"], "viz"),
    (["meshcat"], ["reproduce", "--out", "{tmp}/report"], "viz"),
    (["matplotlib"], ["reproduce", "--out", "{tmp}/report"], "viz"),
    (["meshcat"], ["replay", "{tmp}/sw.npz", "--html", "{tmp}/r.html"], "viz"),
    (["playwright"], ["replay", "{tmp}/sw.npz", "--html", "{tmp}/r.html", "--screenshot", "{tmp}/r.png"], "browser"),
    (["pandas"], ["sweep", str(ROOT / "examples" / "campaign_robustness.toml"), "--out", "{tmp}/sweep"], "campaigns"),
    (["pyarrow"], ["sweep", str(ROOT / "examples" / "campaign_robustness.toml"), "--out", "{tmp}/sweep"], "campaigns"),
], ids=lambda v: v if isinstance(v, str) else "-".join(v[:1]))
def test_a_command_without_its_extra_names_it_in_one_line_before_any_work(tmp_path, blocked, argv, extra):
    argv = [a.replace("{tmp}", str(tmp_path)) for a in argv]
    proc = subprocess.run([sys.executable, "-c", BLOCKED_RUN.format(blocked=blocked, argv=argv)],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 2, (proc.stdout, proc.stderr)
    assert proc.stderr.splitlines() == [
        f"ism-robot: error: ism-robot {argv[0]} needs {blocked[0]}: pip install 'ism_robot[{extra}]'"]
    assert list(tmp_path.iterdir()) == []  # nothing written


def test_the_commands_of_the_quick_start_check_for_their_extras_and_the_core_ones_need_none():
    from ism_robot.cli import EXTRAS, make_parser

    commands = set(make_parser()._subparsers._group_actions[0].choices)
    assert {"figures", "reproduce", "replay", "sweep"} <= set(EXTRAS) <= commands
    # What the core install runs needs nothing beyond the core dependencies.
    assert not {"compare", "run", "design", "scenario", "strategies"} & set(EXTRAS)


def test_version_and_the_help_on_robots():
    from ism_robot import __version__
    from ism_robot.robot import available_robots

    proc = cli("--version")
    assert proc.returncode == 0 and proc.stdout.strip() == f"ism-robot {__version__}"
    for command in ("run", "compare", "design"):
        text = " ".join(cli(command, "--help").stdout.split())  # argparse wraps the lines
        assert "URDF" in text and all(name in text for name in available_robots()), command
    assert "URDF" in " ".join(cli("--help").stdout.split())


def test_a_run_whose_checks_fail_on_another_robot_points_to_design(tmp_path):
    # (The UR5 and the Panda run shipped tuned gains that pass; the double pendulum the model's proposal.)
    proc = cli("run", "--robot", "double_pendulum", "--strategy", "sw", "--horizon", "1", "--no-progress",
               "--out", str(tmp_path / "pendulum.npz"))
    assert proc.returncode == 0, proc.stderr
    lines = proc.stdout.splitlines()
    warnings = [line for line in lines if line.startswith("warning: ")]
    assert warnings  # the model's proposal loses sliding on the direct-drive double pendulum
    hints = [line for line in lines if line.startswith("hint: ")]
    assert hints == ["hint: the checks failed on this robot; 'ism-robot design --robot double_pendulum --out "
                     "designed.toml' designs gains for it and checks them in closed loop, then run with --config "
                     "designed.toml"]
    # On the paper's robot, with the paper's gains, no such hint (nothing failed, and design is no fix there).
    proc = cli("run", "--strategy", "sw", "--horizon", "0.5", "--no-progress", "--out", str(tmp_path / "sw.npz"))
    assert proc.returncode == 0 and "hint:" not in proc.stdout
    # A run too short to be judged failed nothing: "not verified", and no hint that checks failed.
    proc = cli("run", "--robot", "double_pendulum", "--strategy", "sw", "--horizon", "0.01", "--no-progress",
               "--out", str(tmp_path / "short.npz"))
    assert proc.returncode == 0, proc.stderr
    assert any("not verified" in line for line in proc.stdout.splitlines()) and "hint:" not in proc.stdout, proc.stdout


def test_progress_off_a_terminal_is_a_plain_line_now_and_then(monkeypatch, capsys):
    from ism_robot import cli as cli_mod
    from ism_robot import simulate

    monkeypatch.setattr(cli_mod, "PROGRESS_LOG_EVERY_S", 0.0)  # every chunk, for the test
    simulate(Scenario().replace(horizon_s=0.2), "sw", observers=[cli_mod.TqdmProgress()], engine="fast")
    lines = capsys.readouterr().err.splitlines()
    assert lines and all(line.startswith("ism-robot: Sw: ") and " % of 4000 steps after " in line for line in lines)
    assert lines[-1].startswith("ism-robot: Sw: 100 % ")
    monkeypatch.setattr(cli_mod, "PROGRESS_LOG_EVERY_S", 3600.0)  # a short run in a log: no line at all
    simulate(Scenario().replace(horizon_s=0.2), "sw", observers=[cli_mod.TqdmProgress()], engine="fast")
    assert capsys.readouterr().err == ""


def test_figures_say_each_step_as_it_starts(tmp_path):
    run = tmp_path / "sw.npz"
    assert cli("run", "--strategy", "sw", "--horizon", "0.2", "--no-progress", "--out", str(run)).returncode == 0
    proc = subprocess.Popen([EXE, "figures", "--runs", str(run), "--out", str(tmp_path / "figs"), "--formats", "png"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    first = proc.stderr.readline()  # arrives while the figures are drawn, not with the rest at the end
    assert first == "ism-robot: drawing fig2_overview (1 of 5)\n" and proc.poll() is None
    rest = proc.stderr.read().splitlines()
    assert proc.wait(timeout=300) == 0
    assert rest == [f"ism-robot: drawing {name} ({i} of 5)" for i, name in
                    enumerate(("fig3_sliding", "fig4_joints", "comparison", "estimator"), 2)]


def test_figures_take_a_window_joints_and_the_paper_style_and_refuse_bad_ones_before_the_runs(tmp_path):
    from matplotlib.image import imread

    out = tmp_path / "figs"
    proc = cli("figures", "--horizon", "0.2", "--window", "0.05,0.15", "--joints", "1,3", "--style", "paper",
               "--formats", "png", "--no-progress", "--out", str(out))
    assert proc.returncode == 0, proc.stderr
    width = imread(out / "fig4_joints.png").shape[1]
    assert 1900 <= width <= 2300  # 7 in at 300 dpi: a paper's text width
    for args, needle in ((["--joints", "4"], "among 1..3"), (["--window", "3,4"], "holds no stretch"),
                         (["--window", "1"], "--window takes 2")):
        proc = cli("figures", "--horizon", "0.2", "--no-progress", "--out", str(tmp_path / "bad"), *args)
        assert proc.returncode == 2 and needle in proc.stderr and len(proc.stderr.splitlines()) == 1, proc.stderr
        assert not (tmp_path / "bad").exists()


def test_every_command_that_may_compile_takes_no_progress():
    # The review: design and replay, which may compile on a first run too, had no --no-progress.
    from ism_robot.cli import make_parser

    parser = make_parser()
    commands = parser._subparsers._group_actions[0].choices
    quiet = {name for name, sub in commands.items() if "--no-progress" in sub._option_string_actions}
    assert quiet >= {"compare", "reproduce", "readings", "run", "replay", "figures", "sweep", "design", "fit", "tune"}
    assert parser.parse_args(["design", "--no-progress"]).no_progress
    assert parser.parse_args(["replay", "r.npz", "--no-progress"]).no_progress


@pytest.mark.parametrize("number", [signal.SIGINT, signal.SIGTERM])
def test_a_signal_once_the_result_file_is_in_place_finds_the_run_done(tmp_path, number):
    # The review: run summarised its result after saving it (0.5-0.9 s), and a Ctrl-C then gave
    # exit 130 beside a whole file. (SIGINT's default disposition in the child: see above.)
    out = tmp_path / "r.npz"
    proc = subprocess.Popen([EXE, "run", "--strategy", "sw", "--horizon", "4", "--no-progress", "--out", str(out)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    deadline = time.monotonic() + 300
    while not out.exists() and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.001)
    proc.send_signal(number)
    stdout, stderr = proc.communicate(timeout=120)
    assert proc.returncode == 0, stderr
    assert stdout.rstrip().endswith(f"wrote {out}") and "interrupted" not in stderr and "terminated" not in stderr
    assert Result.load(out).n_samples == 80000
