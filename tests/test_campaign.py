"""Campaigns: validation before work, local and Dask runs give one table, kill and resume."""

import shutil
import signal
import subprocess
import time

import pandas as pd
import pytest

from ism_robot import InputError
from ism_robot.campaign import load, parse, sweep

CAMPAIGN = """
name = "test"
strategies = ["sw", "dec"]
horizon_s = 0.06
chunk_runs = 3
[parameters]
seed = [0, 1, 2]
"mismatch.payload_kg" = [0.0, 1.5]
"reference.speed_factor" = [1.0, 2.0]
"""


@pytest.fixture
def campaign_file(tmp_path):
    path = tmp_path / "c.toml"
    path.write_text(CAMPAIGN)
    return path


def test_grid_expands_every_combination_and_strategy(campaign_file):
    c = load(campaign_file)
    assert len(c.runs) == 3 * 2 * 2 * 2 and len(c.chunks()) == 8
    fast = [r for r in c.runs if r.values["reference.speed_factor"] == 2.0][0].scenario
    assert fast.reference.cruise_speed[0] == pytest.approx(2 * 0.0648)
    assert fast.reference.t_end[0] == pytest.approx(6.7 / 2)


def test_random_sampling_is_seeded():
    table = {"sampling": "random", "samples": 5, "seed": 3, "horizon_s": 0.05,
             "parameters": {"switching.a_min": {"low": 0.01, "high": 0.3, "log": True},
                            "seed": {"low": 0, "high": 100, "integer": True}}}
    a, b = parse(table), parse(table)
    assert [r.values for r in a.runs] == [r.values for r in b.runs]
    assert all(0.01 <= r.scenario.switching.a_min <= 0.3 for r in a.runs)


@pytest.mark.parametrize(
    "table, culprit",
    [
        ({"parameters": {"noise.qstd": [1e-6]}}, "noise.qstd"),
        ({"parameters": {"seed": []}}, "seed"),
        ({"sampling": "random", "samples": 3, "parameters": {"mode1.kp": {"low": 5.0, "high": 5.0}}}, "mode1.kp"),
        ({"parameters": {"noise.q_std": ["loud"]}}, "noise.q_std"),
        ({"parameters": {"seed": [0.5]}}, "seed"),
        ({"strategies": ["sw", "nope"]}, "nope"),
        ({"chunk_runs": 0}, "chunk_runs"),
        ({"colour": 1}, "colour"),
        ({"sampling": "latin"}, "sampling"),
    ],
)
def test_bad_campaigns_fail_before_any_work_naming_the_culprit(table, culprit):
    with pytest.raises(InputError, match=culprit):
        parse({"horizon_s": 0.05, **table})


def test_bad_campaign_from_the_cli_exits_2_and_writes_nothing(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text('[parameters]\n"mismatch.payload" = [1.0]\n')
    proc = subprocess.run([shutil.which("ism-robot"), "sweep", str(bad), "--out", str(tmp_path / "out")],
                          capture_output=True, text=True)
    assert proc.returncode == 2 and "mismatch.payload" in proc.stderr
    assert not (tmp_path / "out").exists()


@pytest.fixture(scope="module")
def reference_table(tmp_path_factory):
    folder = tmp_path_factory.mktemp("camp")
    path = folder / "c.toml"
    path.write_text(CAMPAIGN)
    out = sweep(path, folder / "local", progress=False, echo=lambda *_: None)
    return pd.read_parquet(out)


def _comparable(table):
    return table.drop(columns=["wall_s"]).sort_values("run_id", ignore_index=True)


def test_local_table_has_a_row_per_run_with_parameters_and_metrics(reference_table):
    t = reference_table
    assert len(t) == 24 and list(t["run_id"]) == list(range(24))
    for column in ("strategy", "seed", "mismatch.payload_kg", "reference.speed_factor", "e_rms_j1", "tau_rms_j3",
                   "h_dec_rms_j1", "n_switches", "mode1_share", "estimator_rel_error_mode2", "max_abs_sigma_int_j2"):
        assert column in t.columns
    assert t["e_rms_j1"].notna().all()


def test_dask_cluster_gives_the_same_table(campaign_file, reference_table, tmp_path):
    from distributed import LocalCluster

    with LocalCluster(n_workers=1, threads_per_worker=1, processes=True, host="127.0.0.1",
                      dashboard_address=None) as cluster:
        out = sweep(campaign_file, tmp_path / "dask", scheduler=cluster.scheduler_address, progress=False,
                    echo=lambda *_: None)
    pd.testing.assert_frame_equal(_comparable(pd.read_parquet(out)), _comparable(reference_table))


def test_killed_campaign_resumes_to_the_same_table(campaign_file, reference_table, tmp_path):
    out = tmp_path / "killed"
    proc = subprocess.Popen([shutil.which("ism-robot"), "sweep", str(campaign_file), "--out", str(out),
                             "--no-progress"], stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and len(list((out / "chunks").glob("chunk-*.parquet"))) < 2:
        time.sleep(0.05)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    finished = sorted(p.name for p in (out / "chunks").glob("chunk-*.parquet"))
    assert 2 <= len(finished) < 8, finished  # killed mid-campaign
    assert not (out / "results.parquet").exists()
    lines = []
    table = sweep(campaign_file, out, progress=False, echo=lines.append)
    assert f"{len(finished)} finished chunk(s) skipped" in lines[0]
    pd.testing.assert_frame_equal(_comparable(pd.read_parquet(table)), _comparable(reference_table))


def test_another_campaign_cannot_reuse_the_folder(campaign_file, tmp_path):
    out = tmp_path / "o"
    sweep(campaign_file, out, progress=False, echo=lambda *_: None)
    other = tmp_path / "other.toml"
    other.write_text(CAMPAIGN.replace("seed = [0, 1, 2]", "seed = [5]"))
    with pytest.raises(InputError, match="different campaign"):
        sweep(other, out, progress=False, echo=lambda *_: None)
