"""The driver compiled ahead of time with the package (:mod:`ism_robot.kernels.aot`): taken only
when its fingerprint is this installation's, and the same numbers as the driver compiled on
first use."""

import json
import os
import shutil
import subprocess
import sys

import numpy as np
import pytest

from ism_robot.kernels import aot, driver


def _fake_folder(tmp_path, monkeypatch, stamp):
    """The kernels' sources in ``tmp_path`` with a fingerprint ``stamp`` (None: none written)."""
    for path in aot.FOLDER.glob("*.py"):
        shutil.copy(path, tmp_path / path.name)
    if stamp is not None:
        (tmp_path / f"{aot.MODULE}.json").write_text(json.dumps(stamp))
    monkeypatch.setattr(aot, "FOLDER", tmp_path)


def test_a_driver_built_from_other_sources_or_another_numba_is_not_taken(tmp_path, monkeypatch):
    monkeypatch.delenv("ISM_ROBOT_AOT", raising=False)
    here = aot.fingerprint()
    _fake_folder(tmp_path, monkeypatch, dict(here, numba="0.0.1"))
    assert aot.load("run_chunk_single") is None and aot.why_not() == "the driver compiled with the package is for other numba"
    (tmp_path / "driver.py").write_text((tmp_path / "driver.py").read_text() + "\n# edited\n")
    (tmp_path / f"{aot.MODULE}.json").write_text(json.dumps(here))
    assert aot.load("run_chunk_single") is None and "for other kernels_sha256" in aot.why_not()


def test_no_build_and_the_switch_off_are_said(tmp_path, monkeypatch):
    _fake_folder(tmp_path, monkeypatch, None)
    assert aot.load("run_chunk_single") is None and aot.why_not() == "no driver was compiled with the package"
    monkeypatch.setenv("ISM_ROBOT_AOT", "0")
    assert aot.load("run_chunk_single") is None and aot.why_not() == "ISM_ROBOT_AOT=0"


def _run(tmp_path, name, **env):
    out = tmp_path / f"{name}.npz"
    proc = subprocess.run([sys.executable, "-m", "ism_robot.cli", "run", "--strategy", "sw", "--horizon", "0.05",
                           "--out", str(out)], capture_output=True, text=True, env=dict(os.environ, **env),
                          timeout=600)
    assert proc.returncode == 0, proc.stderr
    return np.load(out)


def _require_the_ahead_of_time_driver():
    if not driver.AHEAD_OF_TIME:
        if os.environ.get("ISM_ROBOT_REQUIRE_AOT") == "1":
            pytest.fail(f"the driver should be compiled with the package here: {driver.NOT_AHEAD_OF_TIME_BECAUSE}")
        pytest.skip(f"no driver compiled ahead of time in this installation: {driver.NOT_AHEAD_OF_TIME_BECAUSE}")


def test_the_ahead_of_time_driver_gives_the_numbers_of_the_one_compiled_on_first_use(tmp_path):
    _require_the_ahead_of_time_driver()
    ahead, on_first_use = _run(tmp_path, "aot"), _run(tmp_path, "jit", ISM_ROBOT_AOT="0")
    series = [key for key in ahead.files if key not in ("__metadata__", "controller_ns")]
    assert {"q", "tau", "Sigma", "h_hat", "h_true", "mode_flag"} <= set(series)
    for key in series:
        np.testing.assert_array_equal(ahead[key], on_first_use[key], err_msg=key)


def test_the_ahead_of_time_driver_releases_the_gil():
    # The run's helper thread draws the next chunk's inputs while the driver runs: a driver that
    # held the GIL made them wait for each other (the in-process run 1.8x slower).
    _require_the_ahead_of_time_driver()
    import importlib

    module = importlib.import_module(f"ism_robot.kernels.{aot.MODULE}")
    assert aot.releases_the_gil(module.__file__)


def test_the_release_check_sees_a_library_without_it(tmp_path):
    library = tmp_path / f"{aot.MODULE}.so"
    library.write_bytes(b"\x7fELF no thread release here")
    assert not aot.releases_the_gil(library)
