"""Campaigns: validation before work, local and Dask runs give one table, kill and resume."""

import json
import re
import shutil
import signal
import subprocess
import time
import tomllib
from pathlib import Path

import pandas as pd
import pytest

from ism_robot import InputError
from ism_robot.campaign import FINGERPRINT_COLUMN, LOCK_NAME, load, parse, sweep
from tests.test_cli import EXE, said

re_chunk = re.compile(r"chunk-\d{5}\.parquet")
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


def load_fingerprint(text=CAMPAIGN):
    return parse(tomllib.loads(text), check=False).fingerprint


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
        # A registered name is checked for every run before any work, also for a strategy that does not use it.
        ({"strategies": ["dec"], "parameters": {"switching.rule": ["hysteresis", "nosuch"]}},
         r"campaign run 1 .*'switching.rule': unknown rule 'nosuch'"),
        ({"parameters": {"mode2.filter": ["nosuch"]}}, r"'mode2.filter': unknown filter 'nosuch'"),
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
    proc = subprocess.run([EXE, "sweep", str(bad), "--out", str(tmp_path / "out")],
                          capture_output=True, text=True)
    assert proc.returncode == 2 and "mismatch.payload" in proc.stderr
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("text", ["", "# nothing but a comment\n"])
def test_an_empty_campaign_file_is_refused_not_run_as_the_defaults(tmp_path, text):
    empty = tmp_path / "c.toml"
    empty.write_text(text)
    proc = _cli("sweep", str(empty), "--out", str(tmp_path / "out"), "--no-progress")
    _one_error_line(proc, f"campaign file {empty} is empty")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["c.toml"]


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
    assert set(t[FINGERPRINT_COLUMN]) == {load_fingerprint()}  # every row says which campaign it belongs to


def test_dask_cluster_gives_the_same_table(campaign_file, reference_table, tmp_path):
    from distributed import LocalCluster

    with LocalCluster(n_workers=1, threads_per_worker=1, processes=True, host="127.0.0.1",
                      dashboard_address=None) as cluster:
        out = sweep(campaign_file, tmp_path / "dask", scheduler=cluster.scheduler_address, progress=False,
                    echo=lambda *_: None)
    pd.testing.assert_frame_equal(_comparable(pd.read_parquet(out)), _comparable(reference_table))


def test_killed_campaign_resumes_to_the_same_table(campaign_file, reference_table, tmp_path):
    out = tmp_path / "killed"
    proc = subprocess.Popen([EXE, "sweep", str(campaign_file), "--out", str(out),
                             "--no-progress"], stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and len(list((out / "chunks").glob("chunk-*.parquet"))) < 2:
        time.sleep(0.05)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    finished = sorted(p.name for p in (out / "chunks").glob("chunk-*.parquet"))
    assert 2 <= len(finished) < 8, finished  # killed mid-campaign
    assert sorted(p.name for p in out.iterdir()) == [".sweep.lock", "campaign.json", "chunks"]  # no table yet
    lines = []
    table = sweep(campaign_file, out, progress=False, echo=lines.append)
    assert f"{len(finished)} finished chunk(s) skipped" in lines[0]
    pd.testing.assert_frame_equal(_comparable(pd.read_parquet(table)), _comparable(reference_table))


def test_sigterm_is_handled_as_ctrl_c_exit_143_and_leaves_whole_chunks_only(campaign_file, tmp_path):
    from ism_robot.campaign import check_chunk

    out = tmp_path / "terminated"
    proc = subprocess.Popen([EXE, "sweep", str(campaign_file), "--out", str(out),
                             "--no-progress"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and len(list((out / "chunks").glob("chunk-*.parquet"))) < 2:
        time.sleep(0.05)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 143, err
    assert err.strip().splitlines() == ["ism-robot: terminated"], err
    finished = sorted(p.name for p in (out / "chunks").iterdir())
    assert 2 <= len(finished) < 8 and all(re_chunk.fullmatch(name) for name in finished), finished  # no .tmp
    assert sorted(p.name for p in out.iterdir()) == ["campaign.json", "chunks"]  # lock released, no table
    campaign = load(campaign_file)
    for name in finished:
        check_chunk(campaign, out, int(name[6:11]))  # each whole, of this campaign, of its runs


def test_another_campaign_cannot_reuse_the_folder(campaign_file, tmp_path):
    out = tmp_path / "o"
    sweep(campaign_file, out, progress=False, echo=lambda *_: None)
    other = tmp_path / "other.toml"
    other.write_text(CAMPAIGN.replace("seed = [0, 1, 2]", "seed = [5]"))
    with pytest.raises(InputError, match="different campaign"):
        sweep(other, out, progress=False, echo=lambda *_: None)


# --- Resume cannot corrupt ------------------------------------------------------------------

SMALL = """
name = "small"
strategies = ["sw"]
horizon_s = 0.02
chunk_runs = 2
[parameters]
seed = [0, 1, 2, 3, 4, 5]
"""


SMALL_OTHER_SEEDS = SMALL.replace("seed = [0, 1, 2, 3, 4, 5]", "seed = [7, 8, 9, 10, 11, 12]")  # same run ids


def _start(campaign_path, out, chunks=(0,)):
    """A campaign killed after writing ``chunks``: the folder as the killed process left it."""
    from ism_robot.campaign import compute_chunk, prepare_output

    campaign = load(campaign_path)
    prepare_output(campaign, out)
    for i in chunks:
        compute_chunk(campaign.chunks()[i], str(out), i, campaign.fingerprint)
    return campaign


@pytest.mark.parametrize("chunk_runs", [3, 1])
def test_resume_with_another_chunking_is_refused_by_name(tmp_path, chunk_runs):
    # Same runs, cut differently: chunk 0 would skip the wrong runs (or none) and repeat others.
    path = tmp_path / "c.toml"
    path.write_text(SMALL)
    out = tmp_path / "out"
    _start(path, out)
    before = sorted(p.name for p in (out / "chunks").iterdir())
    path.write_text(SMALL.replace("chunk_runs = 2", f"chunk_runs = {chunk_runs}"))
    with pytest.raises(InputError, match=f"different campaign.*chunk_runs was 2, is now {chunk_runs}"):
        sweep(path, out, progress=False, echo=lambda *_: None)
    assert sorted(p.name for p in (out / "chunks").iterdir()) == before
    assert sorted(p.name for p in out.iterdir()) == ["campaign.json", "chunks"]


def test_resume_after_a_partial_campaign_gives_the_uninterrupted_table(tmp_path):
    path = tmp_path / "c.toml"
    path.write_text(SMALL)
    whole = pd.read_parquet(sweep(path, tmp_path / "whole", progress=False, echo=lambda *_: None))
    _start(path, tmp_path / "resumed", chunks=(0, 2))
    lines = []
    resumed = pd.read_parquet(sweep(path, tmp_path / "resumed", progress=False, echo=lines.append))
    assert "2 finished chunk(s) skipped, 1 to run" in lines[0]
    pd.testing.assert_frame_equal(_comparable(resumed), _comparable(whole))


def test_a_chunk_file_of_other_runs_is_refused_by_name(tmp_path):
    path = tmp_path / "c.toml"
    path.write_text(SMALL)
    out = tmp_path / "out"
    _start(path, out, chunks=(1,))
    shutil.copy(out / "chunks" / "chunk-00001.parquet", out / "chunks" / "chunk-00000.parquet")
    with pytest.raises(InputError, match="chunk-00000.parquet does not hold runs 0..1"):
        sweep(path, out, progress=False, echo=lambda *_: None)


# --- A folder belongs to one campaign ----------------------------------------------------------

def _listing(folder: Path) -> list[str]:
    return sorted(str(p.relative_to(folder)) for p in folder.rglob("*"))


def _fingerprints(path: Path) -> set:
    return set(pd.read_parquet(path, columns=[FINGERPRINT_COLUMN])[FINGERPRINT_COLUMN])


def test_a_sweep_into_a_folder_another_sweep_holds_is_refused_by_name(tmp_path):
    import fcntl

    path = tmp_path / "c.toml"
    path.write_text(SMALL)
    out = tmp_path / "out"
    out.mkdir()
    with open(out / LOCK_NAME, "w") as held:  # what a running sweep holds
        fcntl.flock(held, fcntl.LOCK_EX | fcntl.LOCK_NB)
        held.write("4242")
        held.flush()
        proc = _cli("sweep", str(path), "--out", str(out), "--no-progress")
        _one_error_line(proc, f"output folder {out} is being written by another sweep (process 4242)")
        assert _listing(out) == [LOCK_NAME]  # nothing written, the other sweep's lock left alone


def test_two_campaigns_swept_into_one_folder_at_once_never_mix(tmp_path):
    texts = {"a": SMALL, "b": SMALL_OTHER_SEEDS}
    out = tmp_path / "out"
    procs = {}
    for name, text in texts.items():
        (tmp_path / f"{name}.toml").write_text(text)
    for name in texts:  # started together: either may take the folder first
        procs[name] = subprocess.Popen([EXE, "sweep", str(tmp_path / f"{name}.toml"), "--out",
                                        str(out), "--no-progress"], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                       text=True)
    results = {name: (proc.wait(timeout=300), proc.stderr.read()) for name, proc in procs.items()}
    codes = sorted(code for code, _ in results.values())
    assert codes == [0, 2], results
    winner = next(name for name, (code, _) in results.items() if code == 0)
    loser_err = next(err for code, err in results.values() if code == 2)
    assert len(loser_err.strip().splitlines()) == 1 and "Traceback" not in loser_err, loser_err
    assert "being written by another sweep" in loser_err or "different campaign" in loser_err, loser_err
    fingerprint = load_fingerprint(texts[winner])
    table = pd.read_parquet(out / "results.parquet")
    assert set(table[FINGERPRINT_COLUMN]) == {fingerprint} and len(table) == 6
    assert list(table["seed"]) == [int(line) for line in
                                   texts[winner].split("seed = [")[1].split("]")[0].split(", ")]
    for chunk in (out / "chunks").glob("*"):
        assert _fingerprints(chunk) == {fingerprint}, chunk
    assert json.loads((out / "campaign.json").read_text())["fingerprint"] == fingerprint


def test_a_folder_with_chunks_but_no_manifest_is_refused(tmp_path):
    path = tmp_path / "c.toml"
    path.write_text(SMALL)
    out = tmp_path / "out"
    _start(path, out, chunks=(0, 1))
    (out / "campaign.json").unlink()
    before = _listing(out)
    other = tmp_path / "other.toml"
    other.write_text(SMALL_OTHER_SEEDS)
    _one_error_line(_cli("sweep", str(other), "--out", str(out), "--no-progress"),
                    f"{out} holds 2 chunk file(s) but no campaign.json")
    assert _listing(out) == before


def test_a_chunk_of_another_campaign_is_refused_by_name(tmp_path):
    # Same run ids and strategies, other seeds: only the fingerprint tells them apart.
    path = tmp_path / "c.toml"
    path.write_text(SMALL)
    other = tmp_path / "other.toml"
    other.write_text(SMALL_OTHER_SEEDS)
    out = tmp_path / "out"
    mine = _start(path, out, chunks=(0,))
    theirs = _start(other, tmp_path / "other", chunks=(1,))
    shutil.copy(tmp_path / "other" / "chunks" / "chunk-00001.parquet", out / "chunks" / "chunk-00001.parquet")
    before = _listing(out)
    _one_error_line(_cli("sweep", str(path), "--out", str(out), "--no-progress"),
                    f"chunk-00001.parquet belongs to another campaign (fingerprint {theirs.fingerprint}, "
                    f"this campaign's {mine.fingerprint})")
    assert _listing(out) == before


def test_a_chunk_is_not_written_into_a_folder_of_another_campaign(tmp_path):
    from ism_robot.campaign import compute_chunk

    path = tmp_path / "c.toml"
    path.write_text(SMALL)
    out = tmp_path / "out"
    campaign = _start(path, out, chunks=())
    with pytest.raises(InputError, match=f"{out} now belongs to another campaign .*the chunk was not written"):
        compute_chunk(campaign.chunks()[0], str(out), 0, "0123456789abcdef")
    assert _listing(out) == ["campaign.json", "chunks"]


@pytest.mark.parametrize("flaw", ['chunk_runs = 0', 'sampling = "latin"', '[parameters]\n"noise.qstd" = [1e-6]',
                                  '[parameters]\nseed = []'])
def test_a_refused_campaign_does_not_run_its_imports(tmp_path, flaw):
    ran = tmp_path / "ran"
    module = tmp_path / "mod.py"
    module.write_text(f"open({str(ran)!r}, 'w').close()\n")
    path = tmp_path / "c.toml"
    path.write_text(f'imports = ["mod.py"]\nstrategies = ["sw"]\nhorizon_s = 0.02\n{flaw}\n')
    proc = _cli("sweep", str(path), "--out", str(tmp_path / "out"), "--no-progress")
    assert proc.returncode == 2 and "Traceback" not in proc.stderr, proc.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["c.toml", "mod.py"]  # neither ran nor wrote


def _cli(*args, timeout=120):
    return subprocess.run([EXE, *args], capture_output=True, text=True, timeout=timeout)


def _one_error_line(proc, culprit):
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("ism-robot: error: "), proc.stderr
    assert culprit in lines[0]


@pytest.mark.parametrize("damage, culprit", [
    ("manifest", "campaign.json is not readable JSON"),
    ("manifest-list", "campaign.json is not a campaign manifest"),
    ("chunk", "chunk-00000.parquet is damaged"),
])
def test_damaged_campaign_folders_are_named(tmp_path, damage, culprit):
    path = tmp_path / "c.toml"
    path.write_text(SMALL)
    out = tmp_path / "out"
    _start(path, out)
    if damage == "manifest":
        (out / "campaign.json").write_text('{"fingerprint": "ab')
    elif damage == "manifest-list":
        (out / "campaign.json").write_text("[1, 2]")
    else:
        chunk = out / "chunks" / "chunk-00000.parquet"
        chunk.write_bytes(chunk.read_bytes()[:100])
    _one_error_line(_cli("sweep", str(path), "--out", str(out), "--no-progress"), culprit)
    assert sorted(p.name for p in out.iterdir()) == ["campaign.json", "chunks"]
    assert [p.name for p in (out / "chunks").iterdir()] == ["chunk-00000.parquet"]


# --- A failed campaign does not poison its folder ---------------------------------------------

def test_campaign_that_does_not_fit_its_robot_writes_nothing_and_the_fix_then_runs(tmp_path):
    base = tmp_path / "ur5.toml"
    base.write_text('[robot]\nurdf = "ur5"\n')  # a 6-joint robot, the paper's 3-entry vectors
    bad = tmp_path / "c.toml"
    bad.write_text('base = "ur5.toml"\n' + SMALL)
    out = tmp_path / "out"
    proc = _cli("sweep", str(bad), "--out", str(out), "--no-progress")
    _one_error_line(proc, "6 joints")
    assert "run 0" in proc.stderr
    assert not out.exists()
    bad.write_text(SMALL)
    proc = _cli("sweep", str(bad), "--out", str(out), "--no-progress")
    assert proc.returncode == 0, proc.stderr
    assert len(pd.read_parquet(out / "results.parquet")) == 6


def test_a_folder_left_by_a_campaign_that_finished_no_chunk_is_taken_over(tmp_path):
    from ism_robot.campaign import prepare_output

    first = tmp_path / "first.toml"
    first.write_text(SMALL.replace("seed = [0, 1, 2, 3, 4, 5]", "seed = [9]"))
    out = tmp_path / "out"
    prepare_output(load(first), out)  # e.g. by an older ism-robot that validated later
    path = tmp_path / "c.toml"
    path.write_text(SMALL)
    table = pd.read_parquet(sweep(path, out, progress=False, echo=lambda *_: None))
    assert list(table["seed"]) == [0, 1, 2, 3, 4, 5]


def test_a_campaign_failing_in_its_first_chunk_leaves_no_folder(tmp_path, monkeypatch):
    import ism_robot.campaign as campaign_mod

    def explode(*args, **kwargs):
        raise RuntimeError("the engine broke")

    monkeypatch.setattr(campaign_mod, "run_chunk", explode)
    path = tmp_path / "c.toml"
    path.write_text(SMALL)
    with pytest.raises(RuntimeError):
        sweep(path, tmp_path / "new" / "out", progress=False, echo=lambda *_: None)
    assert list(tmp_path.iterdir()) == [path]


# --- Bad arguments, named before anything is written -----------------------------------------

def _silent_listener():
    """A port that accepts connections and never says anything (a firewall, a wrong service)."""
    import socket

    sock = socket.socket()
    sock.bind(("127.0.0.1", 0))
    sock.listen(8)
    return sock


def _half_handshake_listener():
    """A port that answers like a scheduler's first 8 bytes (a length of 100), then says nothing more."""
    import struct
    import threading

    sock = _silent_listener()
    accepted = []

    def serve():
        while True:
            try:
                conn, _ = sock.accept()
            except OSError:  # closed by the test
                return
            accepted.append(conn)
            conn.sendall(struct.pack("<Q", 100))

    threading.Thread(target=serve, daemon=True).start()
    return sock


def _free_port():
    import socket

    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


@pytest.mark.parametrize("case", ["threads-1", "threads0", "out-is-file", "not-a-url", "refused", "silent",
                                  "half-handshake", "tls", "out-under-a-file"])
def test_bad_sweep_arguments_exit_2_quickly_with_one_line_and_no_folder(tmp_path, case):
    path = tmp_path / "c.toml"
    path.write_text(SMALL)
    out = tmp_path / "out"
    listener = _half_handshake_listener() if case == "half-handshake" else _silent_listener()
    args, culprit = {
        "threads-1": (["--threads", "-1"], "--threads"),
        "threads0": (["--threads", "0"], "--threads"),
        "out-is-file": ([], "is a file"),
        "not-a-url": (["--scheduler", "not a url"], "'not a url' is not a Dask scheduler address"),
        "refused": (["--scheduler", f"tcp://127.0.0.1:{_free_port()}"], "no Dask scheduler answers"),
        "silent": (["--scheduler", f"tcp://127.0.0.1:{listener.getsockname()[1]}"], "no Dask scheduler answers"),
        "half-handshake": (["--scheduler", f"tcp://127.0.0.1:{listener.getsockname()[1]}"],
                           "no whole handshake within 5 s"),
        "tls": (["--scheduler", f"tls://127.0.0.1:{listener.getsockname()[1]}"], "only tcp:// scheduler addresses"),
        "out-under-a-file": ([], "is a file, not a folder"),
    }[case]
    if case == "out-is-file":
        out.write_text("a file")
    if case == "out-under-a-file":
        out.write_text("a file")
        out = out / "sub"
    start = time.monotonic()
    with listener:
        proc = _cli("sweep", str(path), "--out", str(out), "--no-progress", *args)
    # The probe waits 5 s, Dask's own connect 30 s: the bound tells them apart with room for a
    # loaded 2-core machine's start of the process (it took 15 s once beside the whole suite).
    assert time.monotonic() - start < 28
    _one_error_line(proc, culprit)
    if case == "out-under-a-file":
        out = out.parent
    assert sorted(p.name for p in tmp_path.iterdir()) == ["c.toml"] + (["out"] if case.startswith("out") else [])
    assert (out.read_text() == "a file") if case.startswith("out") else not out.exists()


@pytest.mark.parametrize("table, culprit", [
    ('[parameters]\nseed = {}\n"mismatch.payload_kg" = {}\n"noise.q_std" = {}\n'.format(
        list(range(1000)), [0.5 * i for i in range(1000)], [1e-6 * i for i in range(1000)]), "3e+09 runs"),
    ('sampling = "random"\nsamples = 1000000000\n[parameters]\nseed = { low = 0, high = 9, integer = true }\n',
     "3e+09 runs"),
    ('horizon_s = 1000.0\n[parameters]\nseed = {}\n'.format(list(range(2000))), "samples"),
])
def test_absurd_campaigns_are_refused_with_the_estimate_before_any_run_is_made(tmp_path, table, culprit):
    path = tmp_path / "huge.toml"
    path.write_text(table)
    start = time.monotonic()
    proc = _cli("sweep", str(path), "--out", str(tmp_path / "out"), "--no-progress")
    assert time.monotonic() - start < 20  # materializing 3e9 runs would take hours, or all memory
    _one_error_line(proc, culprit)
    assert "days" in proc.stderr and not (tmp_path / "out").exists()


def test_a_chunk_too_large_for_memory_is_refused_with_the_estimate_before_any_run_is_made(tmp_path):
    # 150,000 runs of 50 ms in one chunk passed 4 GB in the batched engine; refused from the estimate.
    path = tmp_path / "wide.toml"
    path.write_text('strategies = ["sw"]\nhorizon_s = 0.05\nchunk_runs = 150000\nsampling = "random"\n'
                    'samples = 150000\n[parameters]\n"mode1.kp" = { low = 1.0, high = 2.0 }\n')
    proc = _cli("sweep", str(path), "--out", str(tmp_path / "out"), "--no-progress", "--threads", "1")
    _one_error_line(proc, "campaign key 'chunk_runs' = 150000: a chunk of 150,000 runs would take about 9.16 GB")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["wide.toml"]


# --- A real Dask cluster: subprocess scheduler and workers, one of them killed ----------------

CLUSTER = """
name = "cluster"
strategies = ["cen"]
horizon_s = 0.3
chunk_runs = 2
[parameters]
seed = [0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11]
"""


def _env(**extra):
    import os
    import sys
    from pathlib import Path

    import ism_robot

    env = dict(os.environ)
    env["PYTHONPATH"] = str(Path(ism_robot.__file__).parents[1])  # the tree under test, on the workers too
    env["PATH"] = f"{Path(sys.executable).parent}{os.pathsep}{env.get('PATH', '')}"
    env.update(extra)
    return env


class Cluster:
    """``dask scheduler`` and ``dask worker`` processes on 127.0.0.1, torn down by :meth:`close`."""

    def __init__(self, folder, n_workers, env):
        import sys

        self.address = f"tcp://127.0.0.1:{_free_port()}"
        self.folder = folder
        self.scheduler = self._start("scheduler", [sys.executable, "-m", "dask", "scheduler", "--host", "127.0.0.1",
                                                   "--port", self.address.rsplit(":", 1)[1], "--no-dashboard"],
                                     _env())
        self.workers = [self._start(f"worker{i}", [sys.executable, "-m", "dask", "worker", self.address,
                                                   "--nthreads", "1", "--no-nanny", "--no-dashboard",
                                                   "--name", f"w{i}"], env)
                        for i in range(n_workers)]
        self._wait_for_workers(n_workers)

    def _start(self, name, args, env):
        log = open(self.folder / f"{name}.log", "w")
        return subprocess.Popen(args, stdout=log, stderr=subprocess.STDOUT, env=env)

    def _wait_for_workers(self, n):
        from distributed import Client

        deadline = time.monotonic() + 60
        while True:
            try:
                with Client(self.address, timeout="2s", set_as_default=False) as client:
                    client.wait_for_workers(n, timeout=max(1, deadline - time.monotonic()))
                    return
            except (OSError, TimeoutError):
                if time.monotonic() > deadline:
                    raise

    def close(self):
        for proc in (*self.workers, self.scheduler):
            if proc.poll() is None:
                proc.kill()
            proc.wait()


@pytest.fixture
def cluster(tmp_path):
    made = []

    def start(n_workers, env=None):
        made.append(Cluster(tmp_path, n_workers, env or _env()))
        return made[-1]

    yield start
    for c in made:
        c.close()


def test_a_worker_killed_mid_campaign_does_not_change_the_table(tmp_path, cluster):
    from distributed import Client

    path = tmp_path / "c.toml"
    path.write_text(CLUSTER)
    start = time.monotonic()
    local = _cli("sweep", str(path), "--out", str(tmp_path / "local"), "--threads", "1", "--no-progress")
    assert local.returncode == 0, local.stderr
    c = cluster(2)
    out = tmp_path / "dask"
    proc = subprocess.Popen([EXE, "sweep", str(path), "--out", str(out), "--no-progress",
                             "--threads", "1", "--scheduler", c.address],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=_env())
    chunks = out / "chunks"
    try:
        with Client(c.address, timeout="5s", set_as_default=False) as watcher:
            victim = next(a for a, w in watcher.scheduler_info()["workers"].items() if w["name"] == "w0")
            # Kill w0 while it holds a chunk, once another chunk is written: mid-campaign, mid-task.
            while proc.poll() is None and not (list(chunks.glob("chunk-*.parquet"))
                                               and watcher.processing().get(victim)):
                time.sleep(0.02)
            lost = list(watcher.processing().get(victim, ()))
            c.workers[0].send_signal(signal.SIGKILL)
        finished_at_kill = len(list(chunks.glob("chunk-*.parquet")))
        stdout, stderr = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert lost, "w0 ran no chunk when it was killed"
    assert proc.returncode == 0, stderr
    assert c.workers[0].wait() == -signal.SIGKILL and 1 <= finished_at_kill < 6
    scheduler_log = (tmp_path / "scheduler.log").read_text()
    assert "Remove worker" in scheduler_log, scheduler_log[-2000:]
    table = pd.read_parquet(out / "results.parquet")
    assert list(table["run_id"]) == list(range(12))
    pd.testing.assert_frame_equal(_comparable(table), _comparable(pd.read_parquet(tmp_path / "local" / "results.parquet")))
    assert not list(chunks.glob(".chunk-*.tmp"))  # a killed worker's half-written file is gone
    print(f"killed-worker campaign: {time.monotonic() - start:.1f} s in all")


def test_workers_without_ism_robot_are_named_and_leave_no_folder(tmp_path, cluster):
    blocker = tmp_path / "blocker"
    blocker.mkdir()
    (blocker / "sitecustomize.py").write_text("import sys\nsys.modules['ism_robot'] = None  # as if not installed\n")
    c = cluster(1, env=_env(PYTHONPATH=str(blocker)))
    path = tmp_path / "c.toml"
    path.write_text(SMALL)
    out = tmp_path / "out"
    start = time.monotonic()
    proc = subprocess.run([EXE, "sweep", str(path), "--out", str(out), "--no-progress",
                           "--scheduler", c.address], capture_output=True, text=True, timeout=120, env=_env())
    assert time.monotonic() - start < 30  # an error, not a hang
    _one_error_line(proc, "cannot run ism_robot")
    assert "ism_robot" in proc.stderr.split("cannot run ism_robot", 1)[1]
    assert not out.exists()


def test_workers_that_do_not_see_the_folder_are_named(tmp_path):
    from ism_robot.campaign import _check_workers

    class Blind:  # the answer of two workers, one on a machine without the shared folder
        def run(self, function, *args):
            return {"tcp://a:1": True, "tcp://b:2": False}

    with pytest.raises(InputError, match="tcp://b:2 of tcp://s:8786 do not see the output folder"):
        _check_workers(Blind(), "tcp://s:8786", tmp_path)


def test_two_workers_writing_the_same_chunk_leave_one_whole_file(tmp_path):
    # What Dask does when it reruns the task of a worker it thinks lost, but that still finishes.
    import concurrent.futures
    import multiprocessing

    from ism_robot.campaign import compute_chunk, prepare_output

    path = tmp_path / "c.toml"
    path.write_text(SMALL)
    campaign = load(path)
    out = tmp_path / "out"
    prepare_output(campaign, out)
    with concurrent.futures.ProcessPoolExecutor(2, mp_context=multiprocessing.get_context("spawn")) as pool:
        written = list(pool.map(compute_chunk, [campaign.chunks()[1]] * 2, [str(out)] * 2, [1, 1],
                                 [campaign.fingerprint] * 2, [1, 1]))
    assert written[0] == written[1]
    assert [p.name for p in (out / "chunks").iterdir()] == ["chunk-00001.parquet"]  # no temporary file left
    table = pd.read_parquet(written[0])
    assert list(table["run_id"]) == [2, 3] and table["e_rms_j1"].notna().all()


def test_a_campaign_shorter_than_the_late_window_still_writes_its_summary(tmp_path):
    # 10 ms: no sample after tau_rms_after_10ms's start, so that column is empty (None), not a crash.
    path = tmp_path / "c.toml"
    path.write_text(SMALL.replace("horizon_s = 0.02", "horizon_s = 0.01"))
    sweep(path, tmp_path / "out", progress=False, echo=lambda *_: None)
    assert (tmp_path / "out" / "summary.png").stat().st_size > 0


# --- The summary figure shows every swept parameter and marks the failures -------------------

FAILING = """
name = "facets"
strategies = ["cen"]
horizon_s = 0.1
chunk_runs = 4
[parameters]
"mismatch.mass_scale" = [1.0, 1.5]
"checks.reaching_s" = [0.05]
"""


def test_summary_has_a_facet_per_swept_parameter_and_marks_lost_sliding(tmp_path):
    """A 50 % heavier controller model: Cen's h_cen exceeds K = 2, sliding is lost after the
    reaching phase; the summary marks that run in every column, and only that run."""
    import numpy as np

    from ism_robot.campaign import SUMMARY_METRICS, _parameter_label, build_summary_figure, summary_metrics

    path = tmp_path / "c.toml"
    path.write_text(FAILING)
    campaign = load(path)
    table = pd.read_parquet(sweep(path, tmp_path / "out", progress=False, echo=lambda *_: None))
    assert (tmp_path / "out" / "summary.png").stat().st_size > 0
    failed = summary_metrics(table)["failed"]
    heavy = (table["mismatch.mass_scale"] == 1.5).to_numpy()
    assert list(failed) == list(heavy)  # the table's own verdict: sliding lost only with the heavy model
    assert not table.loc[heavy, "admissible"].any() and "sliding lost" in table.loc[heavy, "inadmissible_because"].iloc[0]

    fig = build_summary_figure(table, campaign)
    axes = np.array(fig.axes).reshape(len(SUMMARY_METRICS), -1)
    assert axes.shape[1] == len(campaign.parameter_names) == 2
    assert [ax.get_xlabel() for ax in axes[-1]] == [_parameter_label(k) for k in campaign.parameter_names]
    assert _parameter_label("mismatch.mass_scale") == "mismatch.mass_scale [–]"
    assert _parameter_label("checks.reaching_s") == "checks.reaching_s [s]"
    assert [ax.get_ylabel().split(",")[0] for ax in axes[:, 0]][:2] == ["e_RMS", "τ_RMS after 10 ms"]
    ratios = [c for c in table.columns if c.startswith("sigma_band_ratio_")]
    band = max(pd.to_numeric(table.loc[heavy, c]).iloc[0] for c in ratios if pd.notna(table.loc[heavy, c].iloc[0]))
    for c, key in enumerate(campaign.parameter_names):
        marks = [a for a in axes[0, c].collections if a.get_gid() == "failed"]
        assert len(marks) == 1 and len(marks[0].get_offsets()) == 1  # the heavy run only
        assert marks[0].get_offsets()[0][0] == table.loc[heavy, key].iloc[0]
        row_band = next(a for a in axes[2, c].collections if a.get_gid() == "failed")
        assert row_band.get_offsets()[0][1] == pytest.approx(band) and band > 1.0  # its worst joint and mode
    assert fig.legends and any("sliding lost" in t.get_text() for t in fig.legends[0].get_texts())
    # Passes and fails apart: the means are of the runs that passed only, so Cen's mean line has
    # the light model's point alone; the switch count and the Mode-1 share have rows of their own.
    labels = [ax.get_ylabel() for ax in axes[:, 0]]
    assert labels[-2:] == ["switches [–]", "Mode 1 share [%]"]
    mass = campaign.parameter_names.index("mismatch.mass_scale")
    cen = next(line for line in axes[0, mass].get_lines() if line.get_gid() == "mean:Cen")
    assert list(cen.get_xdata()) == [1.0]
    share = next(line for line in axes[-1, mass].get_lines() if line.get_gid() == "mean:Cen")
    assert list(share.get_ydata()) == [0.0]  # Cen is in Mode 2 throughout
    chosen = build_summary_figure(table, campaign, metrics=("switches", "e_rms"))
    assert [ax.get_ylabel() for ax in np.array(chosen.axes).reshape(2, -1)[:, 0]] == [
        "switches [–]", "e_RMS, worst joint [rad]"]


def test_the_summary_marks_failed_what_the_table_judged_inadmissible_not_only_lost_sliding():
    """A run that kept sliding and never toggled but whose estimator was off (or that was not
    judged) is failed in the summary: the table's own verdict, not a second judgement."""
    from ism_robot.campaign import summary_metrics

    table = pd.DataFrame({
        "e_rms_j1": [1e-3, 1e-3, 1e-3], "tau_rms_j1": [10.0, 10.0, 10.0],
        "sigma_band_ratio_mode1_j1": [0.5, 0.5, 2.0], "toggles": [0, 0, 0], "diverged": [False, False, False],
        "estimator_rel_error_mode1": [0.05, 0.6, 0.05], "admissible": [True, False, False],
    })
    assert list(summary_metrics(table)["failed"]) == [False, True, True]
    with pytest.raises(InputError, match="no 'admissible' column"):
        summary_metrics(table.drop(columns="admissible"))


def test_a_run_that_fails_in_a_campaign_is_named_with_its_values(tmp_path):
    plugin = Path(__file__).resolve().parent / "data" / "failing_law.py"
    path = tmp_path / "c.toml"
    path.write_text(f'imports = ["{plugin}"]\nstrategies = ["sw_failing"]\nhorizon_s = 0.02\nchunk_runs = 2\n'
                    '[parameters]\nseed = [0, 1]\n')
    import sys

    from ism_robot.control import base
    from ism_robot.errors import ComponentError

    from ism_robot.control import FILTERS

    registry, filters, module = dict(base._REGISTRY), dict(FILTERS), sys.modules.get("failing_law")
    try:
        with pytest.raises(ComponentError, match=r"campaign run 0 \(values \{'seed': 0\}\): .*'failing_law' failed "
                                                 r"at t = 0.005 s"):
            sweep(path, tmp_path / "out", progress=False, echo=lambda *_: None)
        assert not (tmp_path / "out").exists()  # no chunk finished: nothing is left
        # Runs naming different filters are different batches: the failure is the failing run's alone.
        path.write_text(f'imports = ["{plugin}"]\nstrategies = ["cen"]\nhorizon_s = 0.02\nchunk_runs = 2\n'
                        '[parameters]\n"mode2.filter" = ["first_order", "failing"]\n')
        with pytest.raises(ComponentError, match=r"^campaign run 1 \(values \{'mode2.filter': 'failing'\}\): strategy "
                                                 r"'cen': Mode 2's equivalent-control filter 'dividing_filter' failed"):
            sweep(path, tmp_path / "out2", progress=False, echo=lambda *_: None)
        # A component that does not compile for its signature is refused before any work.
        path.write_text(f'imports = ["{plugin}"]\nstrategies = ["sw", "sw_fourarg"]\nhorizon_s = 0.02\n'
                        'chunk_runs = 1\n[parameters]\nseed = [0]\n')
        with pytest.raises(InputError, match=r"campaign run 1 .*'four_argument_law' does not compile for its signature"):
            sweep(path, tmp_path / "out3", progress=False, echo=lambda *_: None)
        assert not (tmp_path / "out3").exists()
    finally:  # what the plug-in registered does not reach the other tests
        base._REGISTRY.clear()
        base._REGISTRY.update(registry)
        FILTERS.clear()
        FILTERS.update(filters)
        if module is None:
            sys.modules.pop("failing_law", None)


def test_a_diverged_run_of_a_campaign_is_a_marked_row_and_the_others_of_its_chunk_are_kept(tmp_path):
    # Three runs in one chunk (one batch): the middle one diverges within 10 samples. Its row says
    # when and why; the other two are run again without it and keep their metrics; the sweep
    # writes the table and exits 1, saying which run diverged.
    path = tmp_path / "c.toml"
    path.write_text('strategies = ["dec"]\nhorizon_s = 0.02\nchunk_runs = 4\n[parameters]\n'
                    '"mode1.kd" = [5000.0, 1e9, 6000.0]\n')
    out = tmp_path / "out"
    proc = _cli("sweep", str(path), "--out", str(out), "--no-progress")
    assert proc.returncode == 1, proc.stderr
    assert "Traceback" not in proc.stderr
    lines = said(proc)
    assert lines[0].startswith("diverged: run 1 (dec) at t = 0.00045 s: campaign run 1 (values {'mode1.kd': "
                               "1000000000.0}): strategy 'dec': the state is not finite at t = 0.00045 s"), lines
    assert "of the batch" not in proc.stderr
    assert lines[-1] == (f"ism-robot: 1 run(s) of the campaign diverged; their rows in {out / 'results.parquet'} "
                         "are marked diverged (no metrics)")
    table = pd.read_parquet(out / "results.parquet")
    assert table["diverged"].tolist() == [False, True, False]
    assert not table["admissible"][1] and table["inadmissible_because"][1].startswith("diverged: campaign run 1")
    assert table["diverged_at_s"][1] == pytest.approx(0.00045) and table["diverged_at_s"][[0, 2]].isna().all()
    assert table["e_rms_j1"][[0, 2]].notna().all() and pd.isna(table["e_rms_j1"][1])
    # The kept runs are those of a campaign without the diverged one, to the last digit.
    alone = tmp_path / "alone.toml"
    alone.write_text('strategies = ["dec"]\nhorizon_s = 0.02\nchunk_runs = 4\n[parameters]\n'
                     '"mode1.kd" = [5000.0, 6000.0]\n')
    assert _cli("sweep", str(alone), "--out", str(tmp_path / "alone"), "--no-progress").returncode == 0
    reference = pd.read_parquet(tmp_path / "alone" / "results.parquet")
    assert table["e_rms_j1"][[0, 2]].tolist() == reference["e_rms_j1"].tolist()


def test_the_summary_s_ticks_are_readable_and_its_title_clear_of_the_legend():
    """Parameter values like 2e-5 read as 2e-05, not 0.00002000…; the legend is below the panels."""
    import numpy as np
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    from ism_robot.viz.figures import campaign_summary

    y = np.array([1e-3, 2e-3, 1.5e-3, 4e-3])
    measured = {"rows": [("e_rms", "e_RMS [rad]", y, "linear", None)], "failed": np.array([False, False, True, False])}
    fig = campaign_summary(measured, {"noise.q_std [rad]": [1e-5, 2e-5, 1e-5, 2e-5]}, ["Sw", "Sw", "Dec", "Dec"],
                           title="a title")
    FigureCanvasAgg(fig).draw()
    ax = fig.axes[0]
    labels = [t.get_text() for t in ax.get_xticklabels() if t.get_text()]
    assert labels and all(len(text) <= 8 for text in labels), labels
    legend, title = fig.legends[0].get_window_extent(), fig._suptitle.get_window_extent()
    assert not legend.overlaps(title) and legend.y1 < ax.get_window_extent().y0
    # Dec's only passing run is at 2e-5: its mean line has that point alone.
    dec = next(line for line in ax.get_lines() if line.get_gid() == "mean:Dec")
    assert list(dec.get_xdata()) == [2e-5]


def test_the_summary_averages_a_random_sample_in_bins_not_run_by_run():
    import numpy as np

    from ism_robot.viz.figures import MEAN_BINS, campaign_summary

    x = np.linspace(0.005, 0.03, 40)  # a random campaign's values: all distinct
    y = 2.0 * x
    measured = {"rows": [("e_rms", "e_RMS [rad]", y, "linear", None)], "failed": np.zeros(40, dtype=bool)}
    fig = campaign_summary(measured, {"mode1.mu_s [s]": x.tolist()}, ["Sw"] * 40)
    line = next(line for line in fig.axes[0].get_lines() if line.get_gid() == "mean:Sw")
    assert len(line.get_xdata()) == MEAN_BINS
    assert np.allclose(line.get_ydata(), 2.0 * np.asarray(line.get_xdata()))  # each bin's mean at its mean x
