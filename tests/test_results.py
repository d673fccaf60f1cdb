"""The result type: validation, save/load round trip, atomic writes."""

import json as _json
import zipfile

import numpy as np
import pytest

from ism_robot import InputError, Result, simulate
from ism_robot.results import BOTH_LOOPS_SERIES, SERIES
from tests.test_cli import EXE


@pytest.fixture(scope="module")
def result(short_setup):
    return simulate(short_setup, "sw")


def test_round_trip_keeps_arrays_scenario_seed_versions(result, tmp_path):
    path = result.save(tmp_path / "r.npz")
    back = Result.load(path)
    assert back.strategy == result.strategy and back.seed == result.seed
    assert back.scenario == result.scenario and back.versions == result.versions
    assert back.facts["switch_times_s"] == result.facts["switch_times_s"]
    for name, value in result.series.items():
        np.testing.assert_array_equal(back[name], value)


def test_printing_a_result_says_what_it_is_without_the_arrays(result):
    n, switches = result.n_samples, len(result.facts["switch_times_s"])
    text = str(result)
    headline = (f"Result 'sw': {n} samples, horizon 0.3 s, engine {result.facts['engine']}, seed 0, "
                f"{switches} switch{'es' if switches != 1 else ''}")
    assert text.splitlines()[0] == headline
    assert text.splitlines()[1:] == [
        f"  series ({n},): t, p_sw, threshold, mode_flag, controller_ns",
        f"  series ({n}, 3): q, dq, ddq, q_ref, dq_ref, ddq_ref, e, de, tau, sigma, Sigma, h_hat, h_true",
        f"  series ({n}, 2): tool_xz",
    ]
    assert len(text) < 600 and "array" not in text and "e-" not in text
    assert repr(result) == f"<{headline}, {len(SERIES) - len(BOTH_LOOPS_SERIES)} series>"  # one loop running


def test_time_is_the_first_axis_and_series_are_labelled(result):
    n = result.n_samples
    assert result["t"].shape == (n,) and result["q"].shape == (n, 3) and result["p_sw"].shape == (n,)
    np.testing.assert_allclose(np.diff(result["t"]), result.sample_time)


def test_inconsistent_series_are_rejected(result):
    series = dict(result.series)
    series["q"] = series["q"][:-1]
    with pytest.raises(InputError, match="'q'"):
        Result(strategy="sw", series=series, scenario=result.scenario, seed=0)


@pytest.mark.parametrize("compress", [False, True])
def test_failed_save_leaves_no_file(result, tmp_path, monkeypatch, compress):
    from numpy.lib import format as npy

    target = tmp_path / "r.npz"
    write_array = npy.write_array
    written = []

    def explode(*args, **kwargs):  # fails mid-archive, with members already in the temporary file
        if len(written) == 3:
            raise RuntimeError("disk full")
        written.append(write_array(*args, **kwargs))

    monkeypatch.setattr(npy, "write_array", explode)
    with pytest.raises(RuntimeError):
        result.save(target, compress=compress)
    assert len(written) == 3 and list(tmp_path.iterdir()) == []


def _assert_same(back, result):
    assert back.metadata() == result.metadata()
    for name, value in result.series.items():
        assert back[name].dtype == value.dtype, name
        np.testing.assert_array_equal(back[name], value)


def test_default_save_stores_the_members_uncompressed_and_round_trips_exactly(result, tmp_path):
    path = result.save(tmp_path / "r.npz")
    with zipfile.ZipFile(path) as archive:
        infos = archive.infolist()
    assert {info.filename for info in infos} == {f"{name}.npy" for name in ["__metadata__", *SERIES]
                                                        if name not in BOTH_LOOPS_SERIES}
    assert all(info.compress_type == zipfile.ZIP_STORED for info in infos)
    assert all(info.compress_size == info.file_size for info in infos)
    _assert_same(Result.load(path), result)
    with np.load(path, allow_pickle=False) as archive:  # a plain npz, readable without us
        np.testing.assert_array_equal(archive["q"], result["q"])


def test_compressed_save_deflates_every_member_and_round_trips_exactly(result, tmp_path):
    stored = result.save(tmp_path / "stored.npz")
    path = result.save(tmp_path / "r.npz", compress=True)
    with zipfile.ZipFile(path) as archive:
        assert all(info.compress_type == zipfile.ZIP_DEFLATED for info in archive.infolist())
    assert path.stat().st_size < stored.stat().st_size
    _assert_same(Result.load(path), result)


def test_a_file_of_earlier_versions_still_loads(result, tmp_path):
    # What save wrote before it stored the members: np.savez_compressed (zlib's default level).
    path = tmp_path / "old.npz"
    np.savez_compressed(path, __metadata__=np.array(_json.dumps(result.metadata())), **result.series)
    with zipfile.ZipFile(path) as archive:
        assert all(info.compress_type == zipfile.ZIP_DEFLATED for info in archive.infolist())
    _assert_same(Result.load(path), result)


def test_loading_something_else_is_a_clear_error(tmp_path):
    junk = tmp_path / "junk.npz"
    junk.write_bytes(b"not a zip")
    with pytest.raises(InputError, match="junk.npz"):
        Result.load(junk)
    with pytest.raises(InputError, match="absent.npz"):
        Result.load(tmp_path / "absent.npz")


# --- Damaged and crafted files ----------------------------------------------------------------

import subprocess
import sys


def _rewrite(source, target, change):
    """Copy an npz, letting ``change(name, array)`` replace or drop (None) members."""
    with np.load(source, allow_pickle=False) as archive:
        members = {k: archive[k] for k in archive.files}
    out = {}
    for name, value in members.items():
        value = change(name, value)
        if value is not None:
            out[name] = value
    np.savez_compressed(target, **out)
    return target


def _meta(change):
    def apply(name, value):
        if name != "__metadata__":
            return value
        return np.array(change(str(value)))
    return apply


def _series(which, make):
    return lambda name, value: make(value) if name == which else value


def _flip_in_member(source, target, member):
    data = bytearray(source.read_bytes())
    with zipfile.ZipFile(source) as archive:
        info = archive.getinfo(member)
    start = info.header_offset + 30 + len(info.filename) + len(info.extra)
    data[start + info.compress_size // 2] ^= 0xFF
    target.write_bytes(bytes(data))
    return target


DAMAGES = {
    "truncated": (lambda src, dst: dst.write_bytes(src.read_bytes()[: src.stat().st_size // 2]) and dst,
                  "not a readable .npz"),
    "bad_crc": (lambda src, dst: _flip_in_member(src, dst, "q.npy"), "r.npz"),
    "empty": (lambda src, dst: dst.write_bytes(b"") or dst, "is empty"),
    "not_a_zip": (lambda src, dst: dst.write_bytes(b"PK\x03\x04 but no more") and dst, "not a readable .npz"),
    "metadata_not_json": (lambda src, dst: _rewrite(src, dst, _meta(lambda m: "{strategy: sw")), "metadata is not JSON"),
    "metadata_a_list": (lambda src, dst: _rewrite(src, dst, _meta(lambda m: "[1, 2]")), "not a JSON table"),
    "metadata_seed_text": (lambda src, dst: _rewrite(src, dst, _meta(
        lambda m: _json.dumps({**_json.loads(m), "seed": "zero"}))), "'seed'"),
    "q_wrong_shape": (lambda src, dst: _rewrite(src, dst, _series("q", lambda v: v[:, :2])), "'q' has shape"),
    "q_wrong_length": (lambda src, dst: _rewrite(src, dst, _series("q", lambda v: v[:-1])), "'q' has shape"),
    "q_wrong_dtype": (lambda src, dst: _rewrite(src, dst, _series("q", lambda v: v.astype(np.complex128))),
                      "'q' has dtype"),
    "q_nan": (lambda src, dst: _rewrite(src, dst, _series("q", lambda v: np.where(v == v[3, 1], np.nan, v))),
              "'q' has non-finite"),
    "tau_strings": (lambda src, dst: _rewrite(src, dst, _series("tau", lambda v: v.astype(str))), "'tau' has dtype"),
    "missing_series": (lambda src, dst: _rewrite(src, dst, lambda n, v: None if n == "dq" else v),
                       "missing series ['dq']"),
    # Nested metadata: what the readers of a result would take as given.
    "robot_a_number": (lambda src, dst: _rewrite(src, dst, _meta(lambda m: _json.dumps(
        {**_json.loads(m), "facts": {**_json.loads(m)["facts"], "robot": 3}}))), "fact 'robot' must be name, got 3"),
    "scenario_robot_a_number": (lambda src, dst: _rewrite(src, dst, _meta(lambda m: _json.dumps(
        {**_json.loads(m), "scenario": {**_json.loads(m)["scenario"], "robot": 3}}))),
        "metadata's scenario: scenario key 'robot' must be a table"),
    "band_of_two_joints": (lambda src, dst: _rewrite(src, dst, _meta(lambda m: _json.dumps(
        {**_json.loads(m), "facts": {**_json.loads(m)["facts"], "sliding_band": [[1, 2], [3, 4]]}}))),
        "fact 'sliding_band' must be 2 x 3 limits"),
    "seed_float": (lambda src, dst: _rewrite(src, dst, _meta(lambda m: _json.dumps({**_json.loads(m), "seed": 1.5}))),
                   "metadata key 'seed' is missing or not a int (it is float)"),
    "seed_2_to_64": (lambda src, dst: _rewrite(src, dst, _meta(lambda m: _json.dumps({**_json.loads(m), "seed": 2**64}))),
                     "outside [0, 2**64)"),
    "strategy_5_mb": (lambda src, dst: _rewrite(src, dst, _meta(lambda m: _json.dumps(
        {**_json.loads(m), "strategy": "s" * 5_000_000}))), "the strategy name has 5,000,000 characters"),
    "json_nested_deep": (lambda src, dst: _rewrite(src, dst, _meta(lambda m: m[:-1] + ', "deep": ' + "[" * 100_000
                                                                    + "]" * 100_000 + "}")), "nested too deeply"),
    "mode_flag_0": (lambda src, dst: _rewrite(src, dst, _series("mode_flag", lambda v: np.where(v == v[5], 0, v))),
                    "'mode_flag' has values [0]"),
    "mode_flag_7": (lambda src, dst: _rewrite(src, dst, _series("mode_flag", lambda v: np.where(v == v[5], 7, v))),
                    "'mode_flag' has values [7]"),
    "q_float16": (lambda src, dst: _rewrite(src, dst, _series("q", lambda v: v.astype(np.float16))),
                  "'q' has dtype float16, expected float64"),
    "facts_empty": (lambda src, dst: _rewrite(src, dst, _meta(lambda m: _json.dumps({**_json.loads(m), "facts": {}}))),
                    "metadata's facts lack 'engine', 'robot', 'joint_names', 'switch_times_s', 'gear_ratio', "
                    "'torque_limit', 'sliding_band'"),
    "facts_without_band": (lambda src, dst: _rewrite(src, dst, _meta(lambda m: _json.dumps(
        {**_json.loads(m), "facts": {k: v for k, v in _json.loads(m)["facts"].items() if k != "sliding_band"}}))),
        "metadata's facts lack 'sliding_band'"),
    "facts_a_list": (lambda src, dst: _rewrite(src, dst, _meta(lambda m: _json.dumps({**_json.loads(m), "facts": []}))),
                     "metadata key 'facts' is missing or not a dict (it is list)"),
    "encrypted_member": (lambda src, dst: _set_flag_bits(src, dst, "q.npy", 0x1), "cannot open"),
    "unknown_compression": (lambda src, dst: _set_method(src, dst, "q.npy", 99), "cannot open"),
}


def _zip_entries(data: bytes, member: str):
    """Offsets of ``member``'s local header and central-directory entry in a zip's bytes."""
    import struct

    offsets = []
    position = 0
    while True:
        local = data.find(b"PK\x03\x04", position)
        if local < 0:
            break
        name_length = struct.unpack_from("<H", data, local + 26)[0]
        if data[local + 30 : local + 30 + name_length] == member.encode():
            offsets.append(local)
        position = local + 4
    central = data.find(b"PK\x01\x02")
    while central >= 0:
        name_length = struct.unpack_from("<H", data, central + 28)[0]
        if data[central + 46 : central + 46 + name_length] == member.encode():
            offsets.append(central)
        central = data.find(b"PK\x01\x02", central + 4)
    return offsets[0], offsets[-1]


def _set_flag_bits(source, target, member, bits):
    import struct

    data = bytearray(source.read_bytes())
    local, central = _zip_entries(bytes(data), member)
    for offset, field in ((local, 6), (central, 8)):
        flags = struct.unpack_from("<H", data, offset + field)[0]
        struct.pack_into("<H", data, offset + field, flags | bits)
    target.write_bytes(bytes(data))
    return target


def _set_method(source, target, member, method):
    import struct

    data = bytearray(source.read_bytes())
    local, central = _zip_entries(bytes(data), member)
    struct.pack_into("<H", data, local + 8, method)
    struct.pack_into("<H", data, central + 10, method)
    target.write_bytes(bytes(data))
    return target


@pytest.fixture(scope="module")
def saved(result, tmp_path_factory):
    return result.save(tmp_path_factory.mktemp("saved") / "good.npz")


@pytest.mark.parametrize("damage", sorted(DAMAGES))
def test_damaged_result_files_are_named(saved, tmp_path, damage):
    make, problem = DAMAGES[damage]
    path = make(saved, tmp_path / "r.npz")
    with pytest.raises(InputError, match="r.npz") as info:
        Result.load(path)
    assert problem in str(info.value)


@pytest.mark.parametrize("damage", ["truncated", "bad_crc", "metadata_not_json", "tau_strings", "q_nan",
                                    "robot_a_number", "mode_flag_7", "q_float16", "json_nested_deep", "facts_empty",
                                    "encrypted_member", "unknown_compression", "strategy_5_mb"])
def test_replay_and_figures_of_a_damaged_file_exit_2_with_one_line(saved, tmp_path, damage):
    make, problem = DAMAGES[damage]
    path = make(saved, tmp_path / "r.npz")
    exe = EXE
    for args, output in ((["replay", str(path), "--html", str(tmp_path / "o.html")], tmp_path / "o.html"),
                         (["figures", "--runs", str(path), "--out", str(tmp_path / "figs")], tmp_path / "figs")):
        proc = subprocess.run([exe, *args], capture_output=True, text=True, timeout=120)
        assert proc.returncode == 2, proc.stderr
        lines = proc.stderr.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("ism-robot: error: ") and "r.npz" in lines[0], proc.stderr
        assert problem in lines[0] and not output.exists()


def _bomb(path, n_samples, declared_rows=None, data_rows=None):
    """A result file whose q declares ``declared_rows`` x 3 float64 (default ``n_samples``) and
    holds ``data_rows`` of zeros (default: all of them), deflated: GBs in MBs on disk. The
    metadata agrees with the declared size, and so does the zip's record of the member's size:
    only the memory bound stands between the file and the allocation."""
    rows = declared_rows or n_samples
    meta = {"format_version": 1, "strategy": "sw", "seed": 0, "versions": {}, "facts": {},
            "scenario": {"horizon_s": rows * 5e-5, "sample_time_s": 5e-5, "initial": {"q": [0.0] * 3}}}
    from numpy.lib import format as npy

    with zipfile.ZipFile(path, "w", compression=zipfile.ZIP_DEFLATED, compresslevel=6) as archive:
        with archive.open("__metadata__.npy", "w") as handle:
            npy.write_array(handle, np.array(_json.dumps(meta)))
        with archive.open("q.npy", "w", force_zip64=True) as handle:
            npy.write_array_header_2_0(handle, {"descr": "<f8", "fortran_order": False, "shape": (rows, 3)})
            block = bytes(2**24)
            for _ in range((data_rows or rows) * 24 // len(block)):
                handle.write(block)
        info = archive.filelist[-1]
        header = info.file_size - (data_rows or rows) * 24  # the npy header's bytes
        info.file_size = header + rows * 24  # the central directory, written at close, records the declared size
    return path


# Peak RSS of the loading process beyond what its imports took. VmHWM, not ru_maxrss: after
# fork + exec, Linux's ru_maxrss still counts the parent's pages at the fork (a large pytest
# process), VmHWM only this image's.
PEAK = """
import sys
from ism_robot import InputError, Result
def peak():
    return int(open("/proc/self/status").read().split("VmHWM:")[1].split()[0]) // 1024
before = peak()
try:
    Result.load(sys.argv[1])
except InputError as exc:
    print(exc)
print(peak() - before)
"""
LOAD_MEMORY_MB = 50  # what the README says a crafted file can make Result.load take


@pytest.mark.parametrize("kind", ["gigabytes_of_zeros", "declares_1.46_TiB"])
def test_a_crafted_bomb_is_refused_from_its_headers_in_little_memory(tmp_path, kind):
    if kind == "gigabytes_of_zeros":  # 3 GiB of q in ~3 MB, metadata consistent with it
        path = _bomb(tmp_path / "bomb.npz", 2**27)
        assert path.stat().st_size < 5 * 2**20
        problem = "would take 3 GiB"
    else:  # a header, metadata and zip record declaring 6.7e10 x 3 float64 = 1.46 TiB, over 384 MiB of zeros
        path = _bomb(tmp_path / "bomb.npz", 2000, declared_rows=67_000_000_000, data_rows=2**24)
        with zipfile.ZipFile(path) as archive:
            info = archive.getinfo("q.npy")
            assert info.file_size > 1.46 * 2**40 and info.compress_size > 300_000  # it holds data
        problem = "would take 1.5e+03 GiB"
    proc = subprocess.run([sys.executable, "-c", PEAK, str(path)], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    message, grown_mb = proc.stdout.strip().splitlines()
    assert "bomb.npz" in message and problem in message, message
    print(f"{kind}: the load took {grown_mb} MB beyond the imports")
    assert int(grown_mb) < LOAD_MEMORY_MB


def test_save_refuses_what_load_would_refuse(result, tmp_path):
    target = tmp_path / "r.npz"
    cases = [
        (dict(series={**result.series, "q": np.where(result["q"] == result["q"][3, 1], np.nan, result["q"])}),
         "series 'q' has non-finite values"),
        (dict(seed=3.0), "metadata key 'seed' is missing or not a int (it is float)"),
        (dict(seed=2**64), "outside [0, 2**64)"),
        (dict(strategy="s" * 5_000_000), "the strategy name has 5,000,000 characters"),
        (dict(series={**result.series, "mode_flag": np.zeros_like(result["mode_flag"])}), "'mode_flag' has values [0]"),
        (dict(series={**result.series, "q": result["q"].astype(np.float16)}), "'q' has dtype float16"),
        (dict(facts={**result.facts, "robot": 3}), "fact 'robot' must be name"),
        (dict(facts={}), "metadata's facts lack 'engine'"),
        (dict(scenario={**result.scenario, "name": "n" * 20_000_000}), "metadata takes"),
    ]
    for change, problem in cases:
        fields = dict(strategy=result.strategy, series=result.series, scenario=result.scenario, seed=result.seed,
                      versions=result.versions, facts=result.facts)
        fields.update(change)
        with pytest.raises(InputError, match="result not saved to .*r.npz") as info:
            Result(**fields).save(target)
        assert problem in str(info.value), (problem, str(info.value)[:300])
        assert sorted(p.name for p in tmp_path.iterdir()) == [], change.keys()  # nothing written, no temporary file
