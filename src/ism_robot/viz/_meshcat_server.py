"""The live replay's server: meshcat's ZMQ-to-websocket bridge, reachable by this user's page only.

meshcat 0.3.2's own server lets anyone on the host in: its ZMQ socket is a TCP port on 127.0.0.1
(another user could read and delete the scene), its web server serves any path on every
interface, its websocket takes any ``Host`` (DNS rebinding: a page of ``evil.example`` whose name
is made to resolve to 127.0.0.1 gets in), and it prints a line per websocket to a pipe no one read
(about 400 opens filled it, and it stopped serving). This server keeps meshcat's scene tree and
its handling of drawing commands (:class:`meshcat.servers.zmqserver.ZMQWebSocketBridge`) and
changes how one gets to it:

- **ZMQ through an ``ipc://`` socket in a private folder** (made by :class:`LiveServer` with
  ``tempfile.mkdtemp``: this user's, mode 0700, checked again here before binding). Connecting
  to a Unix socket needs search permission on its folder, so no other user can reach it, and
  there is no TCP port for ZMQ at all. (ZMQ's CURVE keys would also do, but need libsodium in
  pyzmq and key handling on both sides; the file system's permissions are simpler to check.)
- **A random token in every web path**: the page at ``/TOKEN/``, its websocket at ``/TOKEN/ws``;
  anything else is refused (404, or 403 for a wrong token). The token (256 bits from
  :mod:`secrets`) comes in the environment, which other users cannot read (``/proc/PID/environ``
  is private, the command line is not).
- **``Host`` must be ``127.0.0.1:PORT`` or ``localhost:PORT``**, and a websocket's ``Origin`` the
  same, on every request.
- **Nothing is printed per request** (no access log, no line per websocket); :class:`LiveServer`
  drains both pipes all the same, keeping the last lines for an error message.
- The web server listens on 127.0.0.1 only, at a port the kernel picks.

Run as ``python -m ism_robot.viz._meshcat_server`` with ``ISM_ROBOT_LIVE_DIR`` (the private
folder), ``ISM_ROBOT_LIVE_TOKEN`` and ``ISM_ROBOT_PARENT_PID``; it prints ``zmq_url=`` and
``web_url=`` lines, then serves until its parent ends.
"""

from __future__ import annotations

import collections
import hmac
import os
import secrets
import stat
import subprocess
import sys
import tempfile
import threading
from pathlib import Path
from urllib.parse import urlsplit

from ..errors import InputError

PAGE_FILE = "page.html"  # in the private folder: written by the client, served at /TOKEN/
SOCKET_FILE = "zmq.sock"
MAX_SOCKET_PATH = 100  # a Unix socket's path is at most 107 bytes on Linux
START_TIMEOUT_S = 30.0


def check_private_folder(folder: str | os.PathLike) -> Path:
    """``folder`` if it is a real folder (no symlink), owned by this user, with mode 0700.

    Raises
    ------
    InputError
        Naming what is wrong (owner, mode or kind).
    """
    path = Path(folder)
    try:
        info = os.lstat(path)
    except OSError as exc:
        raise InputError(f"live server folder {path}: {exc.strerror or exc}") from exc
    if not stat.S_ISDIR(info.st_mode):
        raise InputError(f"live server folder {path} is not a folder")
    if info.st_uid != os.geteuid():
        raise InputError(f"live server folder {path} belongs to uid {info.st_uid}, not to this user ({os.geteuid()})")
    if stat.S_IMODE(info.st_mode) & 0o077:
        raise InputError(f"live server folder {path} has mode {stat.S_IMODE(info.st_mode):04o}: others could "
                         "reach its socket (it must be 0700)")
    return path


def allowed_hosts(port: int) -> set[str]:
    """The ``Host`` values (and ``Origin`` network locations) the server answers."""
    return {f"127.0.0.1:{port}", f"localhost:{port}"}


def _make_app(bridge, token: str, folder: Path):
    import tornado.web
    import tornado.websocket

    hosts: set[str] = set()  # filled once the port is known

    def refused(handler) -> bool:
        """Refuse (403) a request with a foreign Host or a wrong token; True if refused."""
        path_token = handler.path_args[0] if handler.path_args else ""
        if handler.request.host not in hosts or not hmac.compare_digest(path_token.encode(), token.encode()):
            handler.set_status(403)
            handler.finish("forbidden")
            return True
        return False

    class Page(tornado.web.RequestHandler):
        def get(self, _token):
            if refused(self):
                return
            try:
                body = (folder / PAGE_FILE).read_bytes()
            except FileNotFoundError:
                self.set_status(503)
                self.finish("the replay is not ready yet: reload in a moment")
                return
            self.set_header("Content-Type", "text/html; charset=utf-8")
            self.set_header("Cache-Control", "no-store")
            self.set_header("Referrer-Policy", "no-referrer")  # the token stays in this tab
            self.finish(body)

    class Socket(tornado.websocket.WebSocketHandler):
        def prepare(self):
            refused(self)

        def check_origin(self, origin):
            return urlsplit(origin).netloc in hosts

        def open(self, _token):
            bridge.websocket_pool.add(self)
            bridge.send_scene(self)

        def on_message(self, message):
            pass  # meshcat's page sends only captured images, which this server never asks for

        def on_close(self):
            bridge.websocket_pool.discard(self)

    # No access log: a line per request (or per refused probe) is output no one needs.
    app = tornado.web.Application([(r"/([^/]*)/", Page), (r"/([^/]*)/ws", Socket)], log_function=lambda h: None)
    return app, hosts


def serve(folder: Path, token: str) -> None:
    """Bind ZMQ in ``folder`` and the web server on 127.0.0.1, print both addresses, serve."""
    import tornado.httpserver
    import tornado.ioloop
    import tornado.netutil
    from meshcat.servers.tree import SceneTree
    from meshcat.servers.zmqserver import ZMQWebSocketBridge

    folder = check_private_folder(folder)
    bridge = ZMQWebSocketBridge.__new__(ZMQWebSocketBridge)  # its state and handlers, not its __init__'s ports
    bridge.host = "127.0.0.1"
    bridge.websocket_pool = set()
    bridge.tree = SceneTree()
    bridge.ioloop = tornado.ioloop.IOLoop.current()
    app, hosts = _make_app(bridge, token, folder)
    bridge.app = app
    bridge.zmq_socket, bridge.zmq_stream, bridge.zmq_url = bridge.setup_zmq(f"ipc://{folder / SOCKET_FILE}")
    sockets = tornado.netutil.bind_sockets(0, address="127.0.0.1")
    port = sockets[0].getsockname()[1]
    tornado.httpserver.HTTPServer(app).add_sockets(sockets)
    hosts.update(allowed_hosts(port))
    bridge.fileserver_port = port
    bridge.web_url = f"http://127.0.0.1:{port}/{token}/"
    print(f"zmq_url={bridge.zmq_url}", flush=True)
    print(f"web_url={bridge.web_url}", flush=True)
    bridge.ioloop.start()


class LiveServer:
    """The server process, its private folder and token, as a context manager.

    Attributes
    ----------
    url
        The page's address, token included.
    zmq_url
        The ``ipc://`` address a meshcat ``Visualizer`` connects to.
    pid
        The server's process id.
    folder
        The private folder (mode 0700), removed on exit.
    """

    def __init__(self) -> None:
        self.url = self.zmq_url = None
        self.pid = None
        self.folder = None
        self._proc = None
        self._tail: collections.deque[str] = collections.deque(maxlen=20)

    def __enter__(self) -> "LiveServer":
        import zmq

        if not zmq.has("ipc"):
            raise InputError("--live needs ZMQ's ipc:// transport, which this pyzmq lacks (on Windows: use --html)")
        self.folder = Path(tempfile.mkdtemp(prefix="ism-live-"))  # 0700, a new name: no one else's
        if len(str(self.folder / SOCKET_FILE)) > MAX_SOCKET_PATH:
            os.rmdir(self.folder)
            self.folder = Path(tempfile.mkdtemp(prefix="ism-live-", dir="/tmp"))
        check_private_folder(self.folder)
        token = secrets.token_urlsafe(32)
        try:
            self._start(token)
        except BaseException:
            self.__exit__(None, None, None)
            raise
        return self

    def _start(self, token: str) -> None:
        import queue

        env = {**os.environ, "ISM_ROBOT_LIVE_DIR": str(self.folder), "ISM_ROBOT_LIVE_TOKEN": token,
               "ISM_ROBOT_PARENT_PID": str(os.getpid())}  # it ends when we do, even by SIGKILL
        self._proc = subprocess.Popen(
            [sys.executable, "-u", "-m", "ism_robot.viz._meshcat_server"],
            stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
            start_new_session=True,  # a Ctrl-C meant for us must not kill it before we clean up
            env=env,
        )
        self.pid = self._proc.pid
        lines: queue.Queue = queue.Queue()

        def drain(pipe, forward) -> None:
            # Read to the end, always: a pipe no one reads fills, and the server blocks writing.
            for raw in iter(pipe.readline, b""):
                line = raw.decode("utf-8", "replace").rstrip()
                self._tail.append(line)
                if forward:
                    lines.put(line)
            pipe.close()
            if forward:
                lines.put(None)

        for pipe, forward in ((self._proc.stdout, True), (self._proc.stderr, False)):
            threading.Thread(target=drain, args=(pipe, forward), name="live-server-pipe", daemon=True).start()
        found: dict[str, str] = {}
        while len(found) < 2:
            try:
                line = lines.get(timeout=START_TIMEOUT_S)
            except queue.Empty:
                line = None
            if line is None:
                self._proc.kill()
                self._proc.wait()
                tail = "; ".join(x for x in self._tail if x)[-300:]
                raise InputError(f"the live server did not start: {tail or 'no output'}")
            key, _, value = line.partition("=")
            if key in ("zmq_url", "web_url"):
                found[key] = value
        self.zmq_url, self.url = found["zmq_url"], found["web_url"]

    def publish(self, page_html: str) -> None:
        """Make ``page_html`` the page served at the token's address (written atomically)."""
        tmp = self.folder / (PAGE_FILE + ".tmp")
        tmp.write_text(page_html, encoding="utf-8")
        os.replace(tmp, self.folder / PAGE_FILE)

    def __exit__(self, *exc) -> None:
        import shutil

        if self._proc is not None and self._proc.poll() is None:
            self._proc.kill()
        if self._proc is not None:
            self._proc.wait()
        if self.folder is not None:
            shutil.rmtree(self.folder, ignore_errors=True)


def _die_with_parent(folder: Path) -> None:
    """End this server when the process that started it ends, even by SIGKILL (no cleanup runs
    there), removing the private ``folder`` first.

    On Linux the kernel sends SIGTERM when the parent dies (``PR_SET_PDEATHSIG``); everywhere a
    thread also polls the parent's pid. The parent's pid comes in ``ISM_ROBOT_PARENT_PID``: if it
    is already gone (it died before this line), the server stops at once.
    """
    import shutil
    import signal
    import time

    def end(*_args) -> None:
        shutil.rmtree(folder, ignore_errors=True)
        os._exit(0)

    signal.signal(signal.SIGTERM, end)
    parent = int(os.environ.get("ISM_ROBOT_PARENT_PID", "0") or 0)
    if not parent:
        return
    if sys.platform.startswith("linux"):
        import ctypes

        PR_SET_PDEATHSIG = 1
        try:
            ctypes.CDLL(None, use_errno=True).prctl(PR_SET_PDEATHSIG, int(signal.SIGTERM), 0, 0, 0)
        except (OSError, AttributeError):
            pass  # the polling thread below still does it
    if os.getppid() != parent:
        end()

    def watch() -> None:
        while os.getppid() == parent:
            time.sleep(0.5)
        end()

    threading.Thread(target=watch, name="parent-watch", daemon=True).start()


def main() -> int:
    folder, token = os.environ.get("ISM_ROBOT_LIVE_DIR"), os.environ.get("ISM_ROBOT_LIVE_TOKEN")
    if not folder or not token or len(token) < 32:
        print("ism_robot live server: ISM_ROBOT_LIVE_DIR and ISM_ROBOT_LIVE_TOKEN (32+ characters) must be set",
              file=sys.stderr)
        return 2
    try:
        check_private_folder(folder)  # before anything of it is removed or used
        _die_with_parent(Path(folder))
        serve(Path(folder), token)
    except InputError as exc:
        print(f"ism_robot live server: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        pass
    return 0


if __name__ == "__main__":
    sys.exit(main())
