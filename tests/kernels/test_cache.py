"""The compiled layer's on-disk cache is stamped by every module of the layer: an edit of the
pieces invalidates the driver that inlines them."""

import shutil

from ism_robot.kernels import _cache, driver, pieces
from tests.test_cli import EXE


def test_the_kernels_are_cached_under_the_package_stamp():
    assert _cache.INSTALLED
    pieces.rms_index  # noqa: B018  (a cached kernel of another module than the driver)
    for dispatcher in (driver.control, pieces.rms_index):
        locator = dispatcher._cache._impl._locator
        assert getattr(type(locator), "_ism_robot", False), type(locator)
        assert locator.get_source_stamp() == (_cache.package_stamp(), ())


def test_a_compiled_function_elsewhere_in_the_package_is_stamped_by_the_layer_and_its_own_file():
    from ism_robot import metrics

    locator = metrics._filter_segments._cache._impl._locator
    assert getattr(type(locator), "_ism_robot", False), type(locator)
    layer, own = locator.get_source_stamp()
    assert layer == _cache.package_stamp() and own  # an edit of metrics.py or of the layer recompiles it


def test_editing_any_module_of_the_layer_changes_the_stamp(tmp_path):
    copy = tmp_path / "kernels"
    shutil.copytree(_cache.HERE, copy, ignore=shutil.ignore_patterns("__pycache__"))
    before = _cache.package_stamp(copy)
    assert before == _cache.package_stamp()
    pieces_file = copy / "pieces.py"
    pieces_file.write_text(pieces_file.read_text() + "\n# an edit\n")
    assert _cache.package_stamp(copy) != before


# --- Nobody else's code through the cache -------------------------------------------------------

import os  # noqa: E402
import pickle  # noqa: E402
import stat  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import textwrap  # noqa: E402
from pathlib import Path  # noqa: E402

import pytest  # noqa: E402

from ism_robot import InputError  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]


def test_a_folder_of_another_owner_is_refused_by_name(tmp_path):
    info = os.stat(tmp_path)
    with pytest.raises(InputError, match=f"cache folder {tmp_path} is owned by uid {info.st_uid}, not by you "
                                         f"\\(uid {info.st_uid + 1}\\): refused"):
        _cache.check_private(tmp_path, info, uid=info.st_uid + 1)  # the owner as another user sees it


def test_an_open_folder_of_ours_is_made_private_and_a_link_is_refused(tmp_path):
    folder = tmp_path / "cache"
    folder.mkdir()
    folder.chmod(0o777)
    assert _cache.private_folder(folder / "deep" / "er", root=folder) == folder / "deep" / "er"
    for path in (folder, folder / "deep", folder / "deep" / "er"):
        assert stat.S_IMODE(os.stat(path).st_mode) == 0o700, path
    (tmp_path / "link").symlink_to(folder)
    with pytest.raises(InputError, match="is a symbolic link: refused"):
        _cache.private_folder(tmp_path / "link" / "x", root=tmp_path / "link", follow_root=False)
    (tmp_path / "top").mkdir()
    (tmp_path / "top" / "inner").symlink_to(folder)
    with pytest.raises(InputError, match="inner is a symbolic link: refused"):  # a link below the root, too
        _cache.private_folder(tmp_path / "top" / "inner" / "x", root=tmp_path / "top")


def _env(**extra):
    env = {k: v for k, v in os.environ.items() if k not in ("ISM_ROBOT_CACHE_DIR", "XDG_CACHE_HOME", "TMPDIR")}
    env.update(extra)
    return env


def test_the_temporary_fallback_planted_by_someone_else_is_refused_through_the_console_script(tmp_path):
    # No writable home cache: the generated code would go to TMPDIR/ism_robot-UID, which another
    # user could have made first. Here it is a link to a folder of the "attacker" (a link is what
    # a test without a second user can plant; a folder of another owner is refused the same way).
    blocked = tmp_path / "not-a-folder"
    blocked.write_text("")
    shared = tmp_path / "tmp"
    (tmp_path / "attacker").mkdir(mode=0o777)
    shared.mkdir()
    (shared / f"ism_robot-{os.getuid()}").symlink_to(tmp_path / "attacker")
    proc = subprocess.run([sys.executable, "-m", "ism_robot.cli", "run", "--strategy", "dec", "--horizon", "0.01",
                           "--out", str(tmp_path / "r.npz"), "--no-progress"], capture_output=True, text=True,
                          env=_env(XDG_CACHE_HOME=str(blocked / "cache"), TMPDIR=str(shared)), timeout=300)
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in proc.stderr, proc.stderr
    assert f"cache folder {shared / f'ism_robot-{os.getuid()}'} is a symbolic link: refused" in lines[0]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["attacker", "not-a-folder", "tmp"]  # no result


PROBE = """
import sys
sys.path.insert(0, {folder!r})
import ism_robot.kernels  # our locator and signed cache files, as in any run
import ism_robot_generated_probe as probe
print(probe.twice(21.0))
"""


def test_planted_or_damaged_machine_code_is_not_loaded_but_rebuilt_with_a_note(tmp_path):
    # A cached function of ours (named as generated code is), compiled once; then its index and
    # data files are replaced by pickles that would run code when loaded.
    code = tmp_path / "code"
    code.mkdir(mode=0o700)
    (code / "ism_robot_generated_probe.py").write_text(textwrap.dedent("""
        import numba

        @numba.njit(cache=True)
        def twice(x):
            return 2 * x
    """))
    env = _env(NUMBA_CACHE_DIR=str(tmp_path / "numba"), ISM_ROBOT_CACHE_DIR=str(tmp_path / "gen"))
    probe = [sys.executable, "-c", PROBE.format(folder=str(code))]
    first = subprocess.run(probe, capture_output=True, text=True, env=env, timeout=300)
    assert first.returncode == 0 and first.stdout.strip() == "42.0" and first.stderr == "", first.stderr
    cached = sorted(p for p in (tmp_path / "numba").rglob("*") if p.suffix in (".nbi", ".nbc"))
    assert [p.suffix for p in cached] == [".nbc", ".nbi"] and all(".signed" in p.name for p in cached), cached
    assert all(_cache.SIGNED_MAGIC in p.read_bytes() for p in cached)  # written signed

    class Exploit:
        def __reduce__(self):
            return (open, (str(tmp_path / "pwned"), "w"))

    for path in cached:
        path.write_bytes(pickle.dumps(Exploit()))
    second = subprocess.run(probe, capture_output=True, text=True, env=env, timeout=300)
    assert second.returncode == 0 and second.stdout.strip() == "42.0", second.stderr
    assert not (tmp_path / "pwned").exists()  # the planted pickles were never loaded
    notes = second.stderr.strip().splitlines()
    assert notes and all(line.startswith("ism-robot: note: cache entry ") and "failed its integrity check" in line
                         for line in notes), second.stderr
    assert "Traceback" not in second.stderr
    third = subprocess.run(probe, capture_output=True, text=True, env=env, timeout=300)  # rebuilt and signed again
    assert third.returncode == 0 and third.stdout.strip() == "42.0" and third.stderr == "", third.stderr
    for folder in (tmp_path / "gen", *[p for p in (tmp_path / "numba").rglob("*") if p.is_dir()]):
        assert stat.S_IMODE(os.stat(folder).st_mode) == 0o700, folder


def test_a_damaged_generated_module_is_written_again_with_a_note_and_no_pyc_is_run(tmp_path):
    # A run writes the robot's generated modules; then one is made invalid UTF-8, the others are
    # cut in half, and beside the first an unchecked hash-based .pyc is planted (Python would run
    # it without looking at the source). The next run writes each module again, says so once a
    # module, runs none of the planted bytecode, and ends as the first did.
    import importlib.util

    gen = tmp_path / "gen"
    gen.mkdir(mode=0o700)
    # The session's signing key, so that numba's cache (the session's) stays valid: only the
    # generated modules of this folder are compiled anew (for the small double pendulum).
    key = gen / _cache.KEY_NAME
    key.write_bytes(_cache.signing_key())
    key.chmod(0o600)
    env = _env(ISM_ROBOT_CACHE_DIR=str(gen))
    command = [sys.executable, "-m", "ism_robot.cli", "run", "--strategy", "dec", "--robot", "double_pendulum",
               "--horizon", "0.01", "--out", str(tmp_path / "r.npz"), "--no-progress"]
    first = subprocess.run(command, capture_output=True, text=True, env=env, timeout=300)
    assert first.returncode == 0 and "note" not in first.stderr, first.stderr
    modules = sorted(gen.glob("ism_robot_generated_*.py"))
    saved = {path: path.read_bytes() for path in modules}
    assert modules
    modules[0].write_bytes(b"\xff\xfe not UTF-8")
    for path in modules[1:]:
        path.write_bytes(saved[path][: len(saved[path]) // 2])
    planted = Path(importlib.util.cache_from_source(str(modules[0])))
    planted.parent.mkdir(exist_ok=True)
    planted.write_bytes(importlib.util.MAGIC_NUMBER + (1).to_bytes(4, "little") + b"\0" * 8 + b"garbage")
    second = subprocess.run(command, capture_output=True, text=True, env=env, timeout=300)
    assert second.returncode == 0 and "Traceback" not in second.stderr, second.stderr
    notes = [line for line in second.stderr.splitlines() if line.startswith("ism-robot: note: ")]
    assert sorted(notes) == [f"ism-robot: note: generated module {path} is not the code it was generated as "
                             "(damaged or edited); writing it again" for path in modules], second.stderr
    assert all(path.read_bytes() == saved[path] for path in modules)
    assert second.stdout.splitlines()[0].startswith("Dec: 200 samples, wall ")


def test_a_file_signed_under_another_key_of_the_users_is_said_so_and_rebuilt(tmp_path, monkeypatch, capsys):
    # The same numba cache beside another ISM_ROBOT_CACHE_DIR (another key): not damage.
    monkeypatch.setattr(_cache, "_NOTED", set())  # what this process noted before is no part of the test
    payload = b"numba's bytes"
    signed = _cache.sign(payload)
    assert _cache.verified(signed) == (payload, "ok")
    monkeypatch.setattr(_cache, "_KEY", b"\x01" * 32)  # another key of the user's
    assert _cache.verified(signed) == (None, "other key")
    tampered = signed[:-1] + bytes([signed[-1] ^ 1])
    monkeypatch.setattr(_cache, "_KEY", None)
    assert _cache.verified(tampered) == (None, "damaged")
    assert _cache.verified(b"planted pickle") == (None, "damaged")
    assert _cache.verified(_cache.EARLIER_MAGICS[0] + b"x" * 40) == (None, "other format")
    _cache._note("/cache/a.nbi", "other key")
    _cache._note("/cache/b.nbi", "other format")  # an earlier version's file: written again, no note
    _cache._note("/cache/c.nbi", "other key")  # once a process: changing XDG_CACHE_HOME gave 8 lines a run
    _cache._note("/cache/d.nbi", "damaged")
    key = _cache.generated_folder() / _cache.KEY_NAME
    assert capsys.readouterr().err.splitlines() == [
        f"ism-robot: note: cache entry /cache/a.nbi was signed with another cache key of yours (the key is {key}, "
        "under ISM_ROBOT_CACHE_DIR, else XDG_CACHE_HOME or HOME, one of which changed beside the same numba cache); "
        "not loaded, compiling it again, and any other entry signed so, without a further note",
        "ism-robot: note: cache entry /cache/d.nbi failed its integrity check (damaged, or not written by "
        "ism_robot); not loaded, compiling it again"]


KEY_PROBE = "from ism_robot.kernels import _cache; print(_cache.signing_key().hex())"


def test_processes_creating_the_key_at_once_all_read_the_same_whole_key(tmp_path):
    # The key is written whole and linked into place: none reads it half written (a second process
    # used to find 0 bytes between the first one's creation and its write, and stop).
    gen = tmp_path / "gen"
    env = _env(ISM_ROBOT_CACHE_DIR=str(gen))
    procs = [subprocess.Popen([sys.executable, "-c", KEY_PROBE], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                              text=True, env=env) for _ in range(8)]
    results = [proc.communicate(timeout=300) for proc in procs]
    assert all(proc.returncode == 0 for proc in procs), [err for _, err in results]
    keys = {out.strip() for out, _ in results}
    assert len(keys) == 1 and len(keys.pop()) == 64
    assert sorted(p.name for p in gen.iterdir() if p.name.startswith(_cache.KEY_NAME)) == [_cache.KEY_NAME]


@pytest.mark.parametrize("variable", ["ISM_ROBOT_CACHE_DIR", "NUMBA_CACHE_DIR"])
def test_a_cache_folder_configured_as_a_file_is_refused_naming_the_variable(tmp_path, variable):
    # The review: it ran, compiling everything again (NUMBA_CACHE_DIR), or fell back to another
    # folder with notes about other cache keys (ISM_ROBOT_CACHE_DIR), never naming the variable.
    afile = tmp_path / "afile"
    afile.write_text("")
    env = {**os.environ, "ISM_ROBOT_CACHE_DIR": str(tmp_path / "gen"), "NUMBA_CACHE_DIR": str(tmp_path / "nb"),
           variable: str(afile)}
    proc = subprocess.run([EXE, "run", "--strategy", "sw", "--horizon", "0.01", "--out",
                           str(tmp_path / "o.npz")], capture_output=True, text=True, env=env, timeout=300)
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr.strip().splitlines() == [
        f"ism-robot: error: {variable}={afile} cannot be the cache folder: a file, not a folder"]
    assert not (tmp_path / "o.npz").exists()
