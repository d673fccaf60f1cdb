"""The browser replay: a self-contained page, a live server on 127.0.0.1, a real browser."""

import contextlib
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from ism_robot import Result, simulate
from ism_robot.viz.replay import ARM_COLOUR, MODE_COLOURS, ReplayOptions, inline, keyframes, replay_html, write_replay_html
from tests.test_cli import EXE

ARTIFACTS = Path(os.environ.get("ISM_ROBOT_ARTIFACTS", Path(__file__).resolve().parents[2] / "test-artifacts"))


@pytest.fixture(scope="module")
def run_file(tmp_path_factory):
    from ism_robot import Scenario, build

    result = simulate(build(Scenario().replace(horizon_s=3.0)), "sw")
    return result.save(tmp_path_factory.mktemp("replay") / "run.npz")


def test_keyframes_are_at_most_60_per_simulated_second(run_file):
    r = Result.load(run_file)
    idx = keyframes(r, 60.0)
    assert idx[0] == 0 and idx[-1] == r.n_samples - 1
    assert np.all(np.diff(r["t"][idx])[:-1] >= 1 / 60 - 1e-12)
    assert len(idx) <= 3.0 * 60 + 2


def test_static_page_is_self_contained(run_file, tmp_path):
    path = write_replay_html(Result.load(run_file), tmp_path / "replay.html")
    page = path.read_text()
    assert "<script src" not in page and not re.search(r"fetch\(\s*[\"']http", page)
    assert "MeshCat.Viewer" in page and "handle_command_bytearray" in page
    assert path.stat().st_size < 5_000_000
    # The switching is shown: links coloured by mode from the clock, a readout and a legend.
    assert 'id="ism-overlay"' in page and "ismSeek" in page and "Mode 2 (centralized)" in page
    assert "window.ismReplayReady = true" in page


def test_bad_options_are_named():
    from ism_robot import InputError

    with pytest.raises(InputError, match="speed"):
        ReplayOptions(speed=0)
    with pytest.raises(InputError, match="fps"):
        ReplayOptions(max_fps=120)


def test_speed_sets_the_animation_clock(run_file):
    r = Result.load(run_file)
    fast, slow = replay_html(r, ReplayOptions(speed=2.0)), replay_html(r, ReplayOptions(speed=0.5))
    assert fast != slow  # the clip's fps (keyframes per wall second) differs, the keyframes do not


def test_notebook_inline_uses_srcdoc(run_file):
    shown = inline(Result.load(run_file))
    assert "<iframe srcdoc=" in shown.data and "MeshCat" in shown.data


class _Commands:
    """Stands in for meshcat's window: keeps what is sent."""

    def __init__(self) -> None:
        self.sent = []

    def send(self, command) -> None:
        self.sent.append(command.lower())


def test_live_playback_poses_the_arm_and_tells_the_page_each_frame(run_file):
    import meshcat

    from ism_robot.viz.replay import CLOCK_NODE, build_scene, play, robot_of

    result = Result.load(run_file)
    window = _Commands()
    vis = meshcat.Visualizer(window=window)
    scene = build_scene(vis, result, robot_of(result), ReplayOptions(), animate=False)
    assert not any(c["type"] == "set_animation" for c in window.sent)  # the live scene is played, not animated
    window.sent.clear()
    total = len(scene.keyframes) + 3  # one pass and the start of the next
    frames, modes, slept = [], [], []
    count = play(vis, scene, result, stop=lambda: len(frames) >= total,
                 readout=lambda t, mode: (frames.append(t), modes.append(mode)), clock=lambda: 0.0,
                 sleep=slept.append)
    assert count == total
    keyframe_modes = result["mode_flag"][scene.keyframes]
    assert modes == [int(m) for m in np.concatenate([keyframe_modes, keyframe_modes[:3]])]
    assert set(modes) == {1, -1}  # the run switches: both modes are shown
    # The page learns the frame shown from the clock node's x translation (its colours follow).
    clock = [c["matrix"][12] for c in window.sent if c["type"] == "set_transform" and c["path"] == f"/meshcat/{CLOCK_NODE}"]
    assert clock == [float(k) for k in list(range(len(scene.keyframes))) + [0, 1, 2]]
    # No meshcat colour property: it assumes one material per mesh and breaks on multi-material meshes.
    assert not any(c["type"] == "set_property" and c["property"] == "color" for c in window.sent)
    posed = [c for c in window.sent if c["type"] == "set_transform" and c["path"].endswith("/paths/tool")]
    assert len(posed) == total  # the tool point moved every frame
    assert all(d > 0 for d in slept)  # paced at the scene's frame rate (a frozen clock: every frame waits)


@contextlib.contextmanager
def _live(run_file):
    """``ism-robot replay --live`` running: yields its URL (token included) and the server's pid."""
    proc = subprocess.Popen([EXE, "replay", str(run_file), "--live"], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    try:
        url, pid = None, None
        deadline = time.monotonic() + 60
        while (url is None or pid is None) and time.monotonic() < deadline:
            line = proc.stdout.readline()
            if not line:
                break
            if line.startswith("http://"):
                url = line.strip()
            match = re.search(r"server pid (\d+)", line)
            if match:
                pid = int(match.group(1))
        assert url and url.startswith("http://127.0.0.1:"), (url, proc.stderr.read() if proc.poll() is not None else "")
        yield proc, url, pid
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()


def _get(url, host=None):
    """Status and body of a GET (an HTTP error's status too), with an optional Host header."""
    import urllib.error
    import urllib.request

    request = urllib.request.Request(url, headers={"Host": host} if host else {})
    try:
        with urllib.request.urlopen(request, timeout=10) as response:
            return response.status, response.read().decode("utf-8", "replace")
    except urllib.error.HTTPError as exc:
        return exc.code, ""


def _websocket_opens(url, count, host=None, origin=None):
    """Open and close ``count`` websockets one after the other; returns how many opened."""
    import asyncio

    from tornado.httpclient import HTTPClientError, HTTPRequest
    from tornado.websocket import websocket_connect

    async def go():
        opened = 0
        for _ in range(count):
            headers = {k: v for k, v in (("Host", host), ("Origin", origin)) if v}
            try:
                conn = await websocket_connect(HTTPRequest(url, headers=headers, connect_timeout=10, request_timeout=10))
            except HTTPClientError:
                continue
            opened += 1
            conn.close()
        return opened

    return asyncio.run(go())


def test_live_server_binds_loopback_and_stops_cleanly_on_ctrl_c(run_file):
    with _live(run_file) as (proc, url, pid):
        status, body = _get(url)
        assert status == 200 and 'id="ism-overlay"' in body and "viewer.connect(" in body
        port = int(re.search(r":(\d+)/", url).group(1))
        assert _listening_addresses(port) == {"127.0.0.1"}  # loopback only, no 0.0.0.0 or [::]
        assert Path(f"/proc/{pid}").exists()
        proc.send_signal(signal.SIGINT)
        assert proc.wait(timeout=30) == 0
        time.sleep(0.2)
        assert not Path(f"/proc/{pid}").exists() or "zombie" in Path(f"/proc/{pid}/status").read_text().lower()


def test_live_server_is_terminated_by_sigterm_with_exit_143_and_stops_its_server(run_file):
    # The review: SIGTERM exited 0, as the Ctrl-C that ends a replay does; every other command exits 143.
    with _live(run_file) as (proc, url, pid):
        assert _get(url)[0] == 200
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(timeout=30) == 143
        time.sleep(0.2)
        assert not Path(f"/proc/{pid}").exists() or "zombie" in Path(f"/proc/{pid}/status").read_text().lower()


def test_live_server_serves_only_with_its_token_and_its_own_host_names(run_file):
    with _live(run_file) as (proc, url, pid):
        base, token = re.match(r"(http://127\.0\.0\.1:\d+)/([^/]+)/$", url).groups()
        assert len(token) >= 40  # 32 random bytes, URL-safe base64
        port = int(base.rsplit(":", 1)[1])
        assert _get(url)[0] == 200
        assert _get(url.replace("127.0.0.1", "localhost"))[0] == 200
        for path in ("/", "/static/", "/static/main.min.js", f"/{token[:-1]}x/", "//", f"/{token}/../"):
            assert _get(base + path)[0] in (403, 404), path  # no token, no page (nor meshcat's files)
        # DNS rebinding: a foreign name that resolves here sends its own Host, and is refused.
        assert _get(url, host=f"evil.example:{port}")[0] == 403
        ws = f"ws://127.0.0.1:{port}/{token}/ws"
        assert _websocket_opens(ws, 1) == 1
        assert _websocket_opens(ws, 1, host=f"evil.example:{port}", origin=f"http://evil.example:{port}") == 0
        assert _websocket_opens(ws, 1, origin="http://evil.example") == 0
        assert _websocket_opens(f"ws://127.0.0.1:{port}/{token[:-1]}x/ws", 1) == 0


def test_live_server_keeps_serving_after_hundreds_of_websocket_opens(run_file):
    """meshcat's server printed a line per websocket to a pipe no one read: ~400 opens blocked it."""
    with _live(run_file) as (proc, url, pid):
        port = int(re.search(r":(\d+)/", url).group(1))
        token = url.rstrip("/").rsplit("/", 1)[1]
        assert _websocket_opens(f"ws://127.0.0.1:{port}/{token}/ws", 450) == 450
        for _ in range(200):  # refused probes (each a log line on meshcat's server) too
            assert _get(f"http://127.0.0.1:{port}/nope/")[0] == 403
        start = time.monotonic()
        assert _get(url)[0] == 200
        assert time.monotonic() - start < 5
        assert proc.poll() is None
        # Killed outright, the client runs no cleanup: the server ends with it and removes its folder.
        folder = _server_folder(pid)
        proc.kill()
        proc.wait()
        deadline = time.monotonic() + 10
        while folder.exists() and time.monotonic() < deadline:
            time.sleep(0.1)
        assert not folder.exists()


def _server_folder(pid: int) -> Path:
    environ = Path(f"/proc/{pid}/environ").read_bytes().split(b"\0")
    return Path(next(v for v in environ if v.startswith(b"ISM_ROBOT_LIVE_DIR=")).split(b"=", 1)[1].decode())


def _tcp_listening_ports(pid: int) -> set[int]:
    """TCP ports the process listens on (its socket inodes matched against /proc/net/tcp*)."""
    inodes = set()
    for fd in Path(f"/proc/{pid}/fd").iterdir():
        with contextlib.suppress(OSError):
            target = os.readlink(fd)
            if target.startswith("socket:["):
                inodes.add(target[8:-1])
    ports = set()
    for table in ("/proc/net/tcp", "/proc/net/tcp6"):
        for line in Path(table).read_text().splitlines()[1:]:
            fields = line.split()
            if fields[3] == "0A" and fields[9] in inodes:
                ports.add(int(fields[1].rsplit(":", 1)[1], 16))
    return ports


def _connect_as(uid: int | None, path: Path) -> str:
    """Connect to the Unix socket ``path`` from a forked child, as ``uid`` (None: as we are)."""
    import socket

    read_end, write_end = os.pipe()
    child = os.fork()
    if child == 0:  # pragma: no cover - the child
        outcome = b"connected"
        try:
            if uid is not None:
                os.setgroups([])
                os.setgid(uid)
                os.setuid(uid)
            with socket.socket(socket.AF_UNIX, socket.SOCK_STREAM) as sock:
                sock.connect(str(path))
        except PermissionError:
            outcome = b"permission denied"
        except OSError as exc:
            outcome = f"error {exc}".encode()
        os.write(write_end, outcome)
        os._exit(0)
    os.close(write_end)
    os.waitpid(child, 0)
    with os.fdopen(read_end, "rb") as reader:
        return reader.read().decode()


def test_live_server_zmq_socket_is_private_to_this_user(run_file):
    with _live(run_file) as (proc, url, pid):
        folder = _server_folder(pid)
        info = folder.stat()
        assert info.st_uid == os.geteuid() and (info.st_mode & 0o777) == 0o700
        sock = folder / "zmq.sock"
        assert sock.is_socket()
        port = int(re.search(r":(\d+)/", url).group(1))
        assert _tcp_listening_ports(pid) == {port}  # ZMQ has no TCP port: only the web server listens
        assert _connect_as(None, sock) == "connected"  # the probe can get in, as this user
        if os.geteuid() == 0:
            assert _connect_as(65534, sock) == "permission denied"  # another user (nobody) cannot
        proc.send_signal(signal.SIGINT)
        assert proc.wait(timeout=30) == 0
        assert not folder.exists()  # removed with the server
    if os.geteuid() != 0:
        pytest.skip("no second user to try as (not root); the folder's owner and mode were checked")


def test_live_server_refuses_a_folder_others_can_enter(tmp_path):
    from ism_robot import InputError
    from ism_robot.viz._meshcat_server import check_private_folder

    folder = tmp_path / "live"
    folder.mkdir(mode=0o700)
    os.chmod(folder, 0o700)
    assert check_private_folder(folder) == folder
    os.chmod(folder, 0o755)
    with pytest.raises(InputError, match="mode 0755"):
        check_private_folder(folder)
    link = tmp_path / "link"
    os.chmod(folder, 0o700)
    link.symlink_to(folder)
    with pytest.raises(InputError, match="not a folder"):
        check_private_folder(link)
    if os.geteuid() == 0:
        os.chown(folder, 65534, 65534)
        with pytest.raises(InputError, match="belongs to uid 65534"):
            check_private_folder(folder)
    env = {**os.environ, "ISM_ROBOT_LIVE_DIR": str(tmp_path), "ISM_ROBOT_LIVE_TOKEN": "x" * 43}
    os.chmod(tmp_path, 0o755)
    proc = subprocess.run([sys.executable, "-m", "ism_robot.viz._meshcat_server"], env=env, capture_output=True,
                          text=True, timeout=60)
    assert proc.returncode == 2 and "mode 0755" in proc.stderr and "Traceback" not in proc.stderr


def _listening_addresses(port: int) -> set[str]:
    """Addresses with a socket listening on ``port``, from /proc/net/tcp and tcp6."""
    import ipaddress

    found = set()
    for table in ("/proc/net/tcp", "/proc/net/tcp6"):
        for line in Path(table).read_text().splitlines()[1:]:
            local, state = line.split()[1], line.split()[3]
            address, hex_port = local.split(":")
            if state == "0A" and int(hex_port, 16) == port:  # 0A: LISTEN
                raw = bytes.fromhex(address)
                # The kernel prints each 32-bit word in host (little-endian) order.
                words = b"".join(raw[i : i + 4][::-1] for i in range(0, len(raw), 4))
                found.add(str(ipaddress.ip_address(words)))
    return found


def _browser_available():
    from ism_robot.viz.browser import chromium_path

    try:
        import playwright  # noqa: F401

        chromium_path()
        return True
    except Exception:
        return False


browser = pytest.mark.skipif(
    not _browser_available() and not os.environ.get("ISM_ROBOT_REQUIRE_BROWSER"),
    reason="no Chromium/Playwright here (CI installs them and sets ISM_ROBOT_REQUIRE_BROWSER=1)",
)


def _overlay_free(rgb: np.ndarray) -> np.ndarray:
    """Mask of the view outside the legend overlay (top left), whose swatches carry both link colours."""
    keep = np.ones(rgb.shape[:2], dtype=bool)
    keep[: int(0.22 * rgb.shape[0]), : int(0.40 * rgb.shape[1])] = False
    return keep


def _arm_pixels(png: Path) -> np.ndarray:
    """Mask of pixels of the arm's Mode-1 colour (lit or shaded orange), outside the overlay."""
    from matplotlib.image import imread

    rgb = imread(png)[..., :3]
    r, g, b = rgb[..., 0], rgb[..., 1], rgb[..., 2]
    target = np.array(ARM_COLOUR)
    hue_like = (r > 0.5) & (r > 1.4 * g) & (g > 1.5 * b)  # orange: red > green > blue
    return hue_like & (np.abs(g / np.maximum(r, 1e-3) - target[1] / target[0]) < 0.2) & _overlay_free(rgb)


def _link_masks(png: Path) -> dict[int, np.ndarray]:
    """Pixels of each mode's link colour (orange Mode 1, blue Mode 2), outside the overlay."""
    from matplotlib.image import imread

    rgb = imread(png)[..., :3]
    norm = rgb / np.maximum(rgb.sum(axis=-1, keepdims=True), 1e-3)
    saturated = (rgb.max(axis=-1) - rgb.min(axis=-1)) > 0.25
    masks = {}
    for mode, hex_colour in MODE_COLOURS.items():
        target = np.array([(hex_colour >> s) & 0xFF for s in (16, 8, 0)]) / 255.0
        # lit or shaded: the same chromaticity at any brightness above the shadows
        close = np.linalg.norm(norm - target / target.sum(), axis=-1) < 0.08
        masks[mode] = close & saturated & _overlay_free(rgb)
    return masks


def _link_colour_counts(png: Path) -> dict[int, int]:
    return {mode: int(np.count_nonzero(mask)) for mode, mask in _link_masks(png).items()}


@browser
def test_replay_in_headless_chromium_draws_the_arm_and_moves(run_file):
    from matplotlib.image import imread

    from ism_robot.viz.browser import screenshots

    ARTIFACTS.mkdir(parents=True, exist_ok=True)
    page = write_replay_html(Result.load(run_file), ARTIFACTS / "replay.html")
    first, later = ARTIFACTS / "replay_t0.png", ARTIFACTS / "replay_t2.png"
    screenshots(page, [0.0, 2.5], [first, later], seek=False)  # as it plays
    masks = _link_masks(first)
    arm0 = masks[1] | masks[-1]
    # The arm is drawn: a long shape in a mode's colour hanging from the mount in the middle of the view.
    assert arm0.mean() > 0.005, arm0.mean()  # the arm silhouette covers about 1 % of the view
    rows, cols = np.nonzero(arm0)
    height, width = arm0.shape
    assert rows.max() - rows.min() > 0.3 * height  # it spans a good part of the view vertically
    assert 0.2 * width < cols.mean() < 0.8 * width
    # A later frame of the animation differs from the first.
    a, b = imread(first)[..., :3], imread(later)[..., :3]
    moved = np.any(np.abs(a - b) > 0.2, axis=-1) & _overlay_free(a)
    assert moved.mean() > 0.002, moved.mean()
    # At t = 0 the run is in Mode 1: the links are in the URDF's orange.
    screenshots(page, [0.0], [first], seek=True)
    assert _arm_pixels(first).mean() > 0.005


@pytest.fixture(scope="module")
def two_mode_run(tmp_path_factory):
    """The paper's Sw run to 6 s: Mode 2 from 0.06 s to 5.05 s, Mode 1 after 5.06 s."""
    from ism_robot import Scenario, build

    result = simulate(build(Scenario().replace(horizon_s=6.0)), "sw", engine="fast")
    return result.save(tmp_path_factory.mktemp("replay2") / "run.npz")


def _share() -> Path:
    from ism_robot.robot import example_robots_dir

    return example_robots_dir().parents[1]  # the folder holding example-robot-data/


@pytest.fixture(scope="module")
def pendulum_run(tmp_path_factory):
    """A short run of example-robot-data's double pendulum (package:// meshes, a small arm)."""
    from ism_robot import build
    from ism_robot.scenarios import for_robot

    result = simulate(build(for_robot("double_pendulum").replace(horizon_s=0.2)), "sw", engine="fast")
    return result.save(tmp_path_factory.mktemp("pendulum") / "run.npz")


def _with_robot(run_file, tmp_path, urdf: Path, data: str = "") -> Path:
    """The run file with its scenario's robot replaced by ``urdf`` (and ``data``)."""
    import dataclasses

    r = Result.load(run_file)
    scenario = {**r.scenario, "robot": {"urdf": str(urdf), "data": data}}
    return dataclasses.replace(r, scenario=scenario).save(tmp_path / "moved.npz")


def _cli(*args):
    return subprocess.run([EXE, *map(str, args)], capture_output=True, text=True, timeout=300)


def test_package_meshes_of_a_urdf_given_by_path(pendulum_run, tmp_path):
    source = _share() / "example-robot-data/robots/double_pendulum_description/urdf/double_pendulum.urdf"
    # In its package tree: the folders above the URDF hold example-robot-data/.
    in_tree = _with_robot(pendulum_run, tmp_path, source)
    proc = _cli("replay", in_tree, "--html", tmp_path / "a.html")
    assert proc.returncode == 0, proc.stderr
    # Copied elsewhere: its package:// meshes are nowhere near it, one line and exit 2, nothing written.
    copy = tmp_path / "urdf" / "pendulum.urdf"
    copy.parent.mkdir()
    copy.write_text(source.read_text())
    moved = _with_robot(pendulum_run, tmp_path, copy)
    proc = _cli("replay", moved, "--html", tmp_path / "b.html")
    assert proc.returncode == 2 and "Traceback" not in proc.stderr, proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1 and "base_link.stl" in proc.stderr
    assert "--package-dir" in proc.stderr and not (tmp_path / "b.html").exists()
    # --package-dir names the folder that holds the package.
    proc = _cli("replay", moved, "--html", tmp_path / "b.html", "--package-dir", _share())
    assert proc.returncode == 0, proc.stderr
    assert (tmp_path / "b.html").stat().st_size > 100_000
    proc = _cli("replay", moved, "--html", tmp_path / "c.html", "--package-dir", tmp_path / "nowhere")
    assert proc.returncode == 2 and "nowhere" in proc.stderr and "Traceback" not in proc.stderr
    # The robot data file's package_dirs, relative to the file, does the same.
    data = tmp_path / "urdf" / "pendulum.toml"
    data.write_text(f'urdf = "pendulum.urdf"\npackage_dirs = ["{os.path.relpath(_share(), data.parent)}"]\n')
    from ism_robot.robot import load_robot

    assert load_robot(data).package_dirs == (str(_share().resolve()),)
    proc = _cli("replay", _with_robot(pendulum_run, tmp_path, copy, data=str(data)), "--html", tmp_path / "d.html")
    assert proc.returncode == 0, proc.stderr
    data.write_text('urdf = "pendulum.urdf"\npackage_dirs = "meshes"\n')
    from ism_robot import InputError

    with pytest.raises(InputError, match="package_dirs"):
        load_robot(data)


def test_the_robot_files_a_result_names_are_bounded(pendulum_run, tmp_path):
    from ism_robot.viz.replay import MAX_MESH_BYTES, MAX_ROBOT_FILE_BYTES

    source = _share() / "example-robot-data/robots/double_pendulum_description/urdf/double_pendulum.urdf"
    folder = tmp_path / "big"
    folder.mkdir()
    huge_mesh = folder / "huge.stl"
    with open(huge_mesh, "wb") as handle:  # sparse: takes no disk
        handle.truncate(MAX_MESH_BYTES + 1)
    urdf = folder / "pendulum.urdf"
    urdf.write_text(source.read_text().replace(
        "package://example-robot-data/robots/double_pendulum_description/meshes/link1.stl", "huge.stl"))
    proc = _cli("replay", _with_robot(pendulum_run, tmp_path, urdf), "--html", tmp_path / "a.html",
                "--package-dir", _share())
    assert proc.returncode == 2 and "MB of meshes" in proc.stderr and "Traceback" not in proc.stderr, proc.stderr
    assert not (tmp_path / "a.html").exists()
    big_urdf = folder / "big.urdf"
    with open(big_urdf, "wb") as handle:
        handle.truncate(MAX_ROBOT_FILE_BYTES + 1)
    proc = _cli("replay", _with_robot(pendulum_run, tmp_path, big_urdf), "--html", tmp_path / "a.html")
    assert proc.returncode == 2 and "at most 16 MB" in proc.stderr and "Traceback" not in proc.stderr, proc.stderr


def test_replay_options_refused_before_any_work(run_file, tmp_path):
    for args, words in (([ "--screenshot", tmp_path / "s.png", "--at", "99"], "outside the run"),
                        (["--screenshot", tmp_path / "s.png", "--at", "-1"], "outside the run"),
                        (["--video", tmp_path / "v.avi"], ".mp4 or .gif"),
                        (["--html", tmp_path / "a.html", "--video", tmp_path / "v.gif", "--video-fps", "0"], "video fps"),
                        (["--html", tmp_path / "a.html", "--speed", "inf"], "speed"),
                        ([], "replay needs")):
        proc = _cli("replay", run_file, *args)
        assert proc.returncode == 2 and words in proc.stderr and "Traceback" not in proc.stderr, (args, proc.stderr)
    assert list(tmp_path.iterdir()) == []


def test_a_browser_failure_is_one_line(run_file, tmp_path):
    pytest.importorskip("playwright")
    fake = tmp_path / "chromium"
    fake.write_text("#!/bin/sh\nexit 3\n")
    fake.chmod(0o755)
    proc = subprocess.run([EXE, "replay", str(run_file), "--screenshot", str(tmp_path / "s.png")],
                          capture_output=True, text=True, timeout=120, env={**os.environ, "CHROMIUM": str(fake)})
    assert proc.returncode == 1 and "Traceback" not in proc.stderr, proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1 and "Chromium" in proc.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["chromium"]  # no screenshot, no temporary file


@pytest.fixture(scope="module")
def mesh_runs(tmp_path_factory):
    """UR5 and Panda runs of 0.8 s (their designed moves): Mode 2 from 0.034 s, Mode 1 after 0.675 s."""
    from ism_robot import build
    from ism_robot.scenarios import for_robot

    folder = tmp_path_factory.mktemp("mesh_runs")
    return {name: simulate(build(for_robot(name).replace(horizon_s=0.8)), "sw", engine="fast").save(folder / f"{name}.npz")
            for name in ("ur5", "panda")}


def _mode_times(result: Result) -> dict[int, float]:
    """A time in the middle of the longest stretch of each mode (the run must have both)."""
    t, modes = result["t"], result["mode_flag"]
    edges = np.concatenate(([0], np.nonzero(np.diff(modes))[0] + 1, [len(modes)]))
    best: dict[int, tuple[int, float]] = {}
    for a, b in zip(edges[:-1], edges[1:]):
        mode = int(modes[a])
        if b - a > best.get(mode, (0, 0.0))[0]:
            best[mode] = (b - a, float(t[(a + b) // 2]))
    assert set(best) == {1, -1}, best  # the run switches: both modes are there to be shown
    return {mode: at for mode, (_, at) in best.items()}


@browser
@pytest.mark.parametrize("robot", ["smart3s2", "ur5", "panda"])
def test_the_links_take_the_active_modes_colour_on_every_robot(robot, two_mode_run, mesh_runs, tmp_path):
    """The page's link materials, read in the browser, and the pixels, follow the mode."""
    from ism_robot.viz.browser import replay_page

    run = two_mode_run if robot == "smart3s2" else mesh_runs[robot]
    result = Result.load(run)
    at = _mode_times(result)
    ARTIFACTS.mkdir(parents=True, exist_ok=True)
    page_path = write_replay_html(result, ARTIFACTS / f"replay_{robot}.html")
    with replay_page(page_path) as page:
        _assert_framed(page.evaluate("window.ismFraming()"), robot)
        for mode in (-1, 1, -1):
            shown = page.evaluate("t => window.ismSeek(t)", at[mode])
            page.evaluate("() => new Promise(r => requestAnimationFrame(() => requestAnimationFrame(r)))")
            assert page.evaluate("window.ismMode") == mode, (robot, mode, shown)
            assert page.evaluate("window.ismLinkColours()") == [MODE_COLOURS[mode]], robot
            shot = ARTIFACTS / f"replay_{robot}_mode{1 if mode == 1 else 2}.png"
            shot.write_bytes(page.screenshot())
            counts = _link_colour_counts(shot)
            assert counts[mode] > 0.004 * 960 * 720, (robot, mode, counts)
            assert counts[mode] > 5 * counts[-mode], (robot, mode, counts)
            readout = page.inner_text("#ism-readout")
            assert ("Mode 1" if mode == 1 else "Mode 2") in readout and f"t = {shown:.2f} s" in readout


def _assert_framed(box: dict, robot: str) -> None:
    """The box the page frames (its corners on screen, -1 to 1) is all in view, and fills it."""
    for axis in ("x", "y"):
        low, high = box[axis]
        assert -1.0 <= low < high <= 1.0, (robot, box)
    assert max(box["x"][1] - box["x"][0], box["y"][1] - box["y"][0]) > 1.2, (robot, box)


@browser
def test_the_camera_frames_a_small_arm(pendulum_run, tmp_path):
    """The double pendulum's links are 0.2 m long: the view is framed on it all the same (the
    SMART3-S2 and the Panda are checked in the colour test)."""
    from ism_robot.viz.browser import replay_page

    with replay_page(write_replay_html(Result.load(pendulum_run), tmp_path / "replay.html")) as page:
        _assert_framed(page.evaluate("window.ismFraming()"), "double_pendulum")


@browser
def test_the_slider_and_the_play_button(run_file, tmp_path):
    from ism_robot.viz.browser import replay_page

    result = Result.load(run_file)
    idx = keyframes(result)
    with replay_page(write_replay_html(result, tmp_path / "replay.html")) as page:
        assert page.inner_text("#ism-play") == "Pause"  # it plays once ready
        page.click("#ism-play")
        assert page.inner_text("#ism-play") == "Play"
        paused = page.evaluate("window.ismTime")
        page.wait_for_timeout(300)
        assert page.evaluate("window.ismTime") == paused  # paused: the clock stands
        k = len(idx) // 2
        page.evaluate("k => { var s = document.getElementById('ism-slider'); s.value = k; "
                      "s.dispatchEvent(new Event('input')); }", k)
        assert page.evaluate("window.ismTime") == pytest.approx(result["t"][idx[k]], abs=1e-4)
        page.click("#ism-play")
        page.wait_for_timeout(500)
        assert page.evaluate("window.ismTime") > result["t"][idx[k]]  # playing on from there


@browser
@pytest.mark.parametrize("suffix", [".mp4", ".gif"])
def test_replay_video_is_a_playable_file(suffix, tmp_path):
    import imageio.v2 as imageio

    from ism_robot.viz.replay import VIDEO_SIZE

    from ism_robot import Scenario, build

    out = tmp_path / f"replay{suffix}"
    # A 0.5-s run (last sample 0.49995 s) at 4x slow motion, 5 frames a second: 0.49995 * 5 * 4 + 1 frames.
    short = simulate(build(Scenario().replace(horizon_s=0.5)), "sw", engine="fast").save(tmp_path / "short.npz")
    proc = _cli("replay", short, "--video", out, "--video-fps", "5", "--speed", "0.25")
    assert proc.returncode == 0 and "Traceback" not in proc.stderr, proc.stderr
    reader = imageio.get_reader(out)
    frames = [frame for frame in reader]
    assert len(frames) == 10
    width, height = VIDEO_SIZE if suffix == ".mp4" else (VIDEO_SIZE[0] // 2, VIDEO_SIZE[1] // 2)
    assert all(frame.shape[:2] == (height, width) for frame in frames)
    assert np.abs(frames[0][..., :3].astype(int) - frames[-1][..., :3].astype(int)).max() > 50  # it moves
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted([out.name, "short.npz"])


@browser
def test_the_live_page_colours_the_links_by_the_mode_played(two_mode_run):
    from playwright.sync_api import sync_playwright

    from ism_robot.viz.browser import CHROMIUM_ARGS, chromium_path

    with _live(two_mode_run) as (proc, url, pid), sync_playwright() as pw:
        chromium = pw.chromium.launch(executable_path=chromium_path(), args=CHROMIUM_ARGS, headless=True)
        try:
            page = chromium.new_page(viewport={"width": 960, "height": 720})
            errors = []
            page.on("pageerror", lambda exc: errors.append(str(exc)))
            page.goto(url, wait_until="load", timeout=60_000)
            page.wait_for_function("window.ismReplayReady === true", timeout=60_000)
            seen = set()
            deadline = time.monotonic() + 20
            while seen != {1, -1} and time.monotonic() < deadline:  # the run is in Mode 2 from 0.06 s to 5.05 s
                mode, colours = page.evaluate("[window.ismMode, window.ismLinkColours()]")
                if colours == [MODE_COLOURS[mode]]:
                    seen.add(mode)
                page.wait_for_timeout(100)
            assert seen == {1, -1} and not errors, (seen, errors)
        finally:
            chromium.close()


@browser
def test_a_page_script_error_ends_the_wait_at_once_in_one_line(tmp_path):
    """The UR5 page used to throw, never become ready, and hold --screenshot for 60 s."""
    from ism_robot.viz.browser import BrowserError, screenshots

    page = tmp_path / "broken.html"
    page.write_text("<html><body><script>throw new Error('setHex of undefined');</script></body></html>")
    start = time.monotonic()
    with pytest.raises(BrowserError, match="failed: .*setHex of undefined") as caught:
        screenshots(page, [0.0], [tmp_path / "shot.png"], timeout_s=60)
    assert time.monotonic() - start < 30 and "\n" not in str(caught.value)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["broken.html"]
    page.write_text("<html><body><script>window.ismStatus = 'waiting for the meshes of arm/link1';</script></body></html>")
    with pytest.raises(BrowserError, match="not ready after 1 s .waiting for the meshes of arm/link1"):
        screenshots(page, [0.0], [tmp_path / "shot.png"], timeout_s=1)
