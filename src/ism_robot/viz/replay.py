"""Browser replay of a run with meshcat: a self-contained HTML file, a live server, or inline.

The arm is drawn by Pinocchio's ``MeshcatVisualizer`` from the URDF's visual geometry and moved
by a meshcat ``Animation`` (keyframes, played by three.js in the page), with the reference and
the actual tool-point paths drawn as lines.

Static export does not need a server: :class:`RecordingWindow` takes the place of meshcat's
ZMQ window and keeps the scene tree exactly as meshcat's server does, then writes the same
self-contained page (meshcat's JavaScript inlined, the scene as embedded data), which opens with
no server and no network. Known traps avoided: no camera call that meshcat 0.3.2 lacks
(``set_cam_target``/``set_cam_pos``), and never ``captureImage`` or ``play(capture=True)``,
which block forever without a browser.
"""

from __future__ import annotations

import base64
import html
import os
import signal
import time
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .._io import atomic_open
from ..errors import InputError
from ..results import Result
from ..robot import Robot

MAX_FPS = 60.0
ARM_COLOUR = (0.93, 0.45, 0.05)  # the URDF's comau_orange; the browser test looks for it
REFERENCE_COLOUR = 0x1F77B4
ACTUAL_COLOUR = 0xD62728


def _meshcat():
    try:
        import meshcat.geometry as mg
        import meshcat.transformations as tf
        from meshcat.animation import Animation
    except ImportError as exc:  # pragma: no cover - depends on the install
        raise InputError("the replay needs meshcat: pip install 'ism_robot[viz]'") from exc
    return mg, tf, Animation


class RecordingWindow:
    """Stands in for meshcat's ZMQ window: records the scene tree, writes the static page.

    It applies each command to a scene tree with the same rules as meshcat's server
    (``meshcat.servers.zmqserver.ZMQWebSocketBridge.handle_zmq``), so the page it writes is the
    one the server's ``static_html`` would give.
    """

    def __init__(self) -> None:
        from meshcat.servers.tree import SceneTree

        self.tree = SceneTree()
        self.web_url = None

    def send(self, command) -> None:
        import umsgpack
        from meshcat.servers.tree import SceneTree, find_node

        data = command.lower()
        kind = data["type"]
        path = [p for p in data["path"].split("/") if p]
        packed = umsgpack.packb(data)
        node = find_node(self.tree, path)
        if kind == "set_transform":
            node.transform = packed
        elif kind == "set_object":
            node.object = packed
            node.properties = []
        elif kind == "set_property":
            node.properties.append(packed)
        elif kind == "set_animation":
            node.animation = packed
        elif kind == "delete":
            if path:
                parent = find_node(self.tree, path[:-1])
                parent.pop(path[-1], None)
            else:
                self.tree = SceneTree()
        else:
            raise ValueError(f"meshcat command '{kind}' cannot be recorded")

    def get_scene(self) -> str:
        """The self-contained page (meshcat's viewer script inlined, the scene embedded)."""
        from meshcat.servers.tree import walk
        from meshcat.servers.zmqserver import VIEWER_ROOT

        blobs = []
        for node in walk(self.tree):
            blobs += [node.object] if node.object is not None else []
            blobs += list(node.properties)
            blobs += [node.transform] if node.transform is not None else []
            blobs += [node.animation] if node.animation is not None else []
        commands = "\n".join(
            'viewer.handle_command_bytearray(Uint8Array.from(atob("{}"), c => c.charCodeAt(0)));'.format(
                base64.b64encode(blob).decode("ascii")
            )
            for blob in blobs
        )
        script = Path(VIEWER_ROOT, "main.min.js").read_text(encoding="utf-8")
        return _PAGE.format(script=script, commands=commands)


# The page meshcat's server writes, with the commands decoded synchronously (no fetch of data:
# URLs), so the scene is complete when the load event fires.
_PAGE = """<!DOCTYPE html>
<html>
<head><meta charset="utf-8"><title>ism_robot replay</title>
<style>body {{ margin: 0; }} #meshcat-pane {{ width: 100vw; height: 100vh; overflow: hidden; }}</style>
</head>
<body>
<div id="meshcat-pane"></div>
<script>{script}</script>
<script>
var viewer = new MeshCat.Viewer(document.getElementById("meshcat-pane"));
{commands}
window.ismReplayReady = true;
</script>
</body>
</html>
"""


@dataclass(frozen=True)
class ReplayOptions:
    """How to replay.

    Parameters
    ----------
    speed
        Playback speed: 1 is real time, 0.5 half speed.
    max_fps
        Keyframes per second of simulated time (at most 60).
    loop
        Number of repetitions of the animation.
    """

    speed: float = 1.0
    max_fps: float = MAX_FPS
    loop: int = 1

    def __post_init__(self) -> None:
        if not self.speed > 0:
            raise InputError(f"replay speed must be positive, got {self.speed}")
        if not 0 < self.max_fps <= MAX_FPS:
            raise InputError(f"replay fps must be in (0, {MAX_FPS:g}], got {self.max_fps}")
        if self.loop < 1:
            raise InputError(f"replay repetitions must be at least 1, got {self.loop}")


def robot_of(result: Result) -> Robot:
    """The robot a result was computed with (from its scenario)."""
    from ..robot import load_robot

    robot_cfg = result.scenario.get("robot", {})
    if robot_cfg.get("urdf"):
        return load_robot(robot_cfg["urdf"], data=robot_cfg.get("data") or None)
    if robot_cfg.get("data"):
        return load_robot(robot_cfg["data"])
    return load_robot()


def _keyframe_step(result: Result, max_fps: float) -> int:
    """Samples between keyframes: at most ``max_fps`` keyframes per second of simulated time."""
    return max(1, int(np.ceil(1.0 / (max_fps * result.sample_time))))


def keyframes(result: Result, max_fps: float = MAX_FPS) -> np.ndarray:
    """Indices of the samples shown: at most ``max_fps`` per second of simulated time."""
    idx = np.arange(0, result.n_samples, _keyframe_step(result, max_fps))
    if idx[-1] != result.n_samples - 1:
        idx = np.append(idx, result.n_samples - 1)
    return idx


def _extent(robot: Robot, qs: np.ndarray, tool: np.ndarray) -> tuple[np.ndarray, float]:
    """Centre and size of the box swept by the joints and the tool over the shown frames."""
    import pinocchio as pin

    data = robot.model.createData()
    points = [tool]
    for q in qs[:: max(1, len(qs) // 50)]:
        pin.forwardKinematics(robot.model, data, q)
        points.append(np.array([m.translation for m in data.oMi[1:]]))  # [0] is the world origin
    cloud = np.vstack(points)
    low, high = cloud.min(axis=0), cloud.max(axis=0)
    return (low + high) / 2, float(np.linalg.norm(high - low))


def build_scene(vis, result: Result, robot: Robot, options: ReplayOptions) -> int:
    """Draw the arm, both tool paths and the animation into a meshcat visualizer.

    Returns
    -------
    int
        Number of animation keyframes.
    """
    import pinocchio as pin
    from pinocchio.visualize import MeshcatVisualizer

    mg, tf, Animation = _meshcat()
    visual_model = pin.buildGeomFromUrdf(robot.model, str(robot.urdf_path), pin.GeometryType.VISUAL,
                                         package_dirs=list(robot.package_dirs) or None)
    viz = MeshcatVisualizer(robot.model, None, visual_model)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # meshcat 0.3.2 lacks get_image: pin warns, we never use it
        viz.initViewer(viewer=vis)
    viz.loadViewerModel(rootNodeName=robot.name)

    idx = keyframes(result, options.max_fps)
    tool_ref = robot.tool_position(result["q_ref"][idx])
    tool_act = robot.tool_position(result["q"][idx])
    for name, points, colour in (("reference", tool_ref, REFERENCE_COLOUR), ("actual", tool_act, ACTUAL_COLOUR)):
        vis["paths"][name].set_object(
            mg.Line(mg.PointsGeometry(points.T.astype(np.float32)), mg.LineBasicMaterial(color=colour, linewidth=3))
        )
    vis["paths"]["tool"].set_object(mg.Sphere(0.025), mg.MeshLambertMaterial(color=ACTUAL_COLOUR))

    # The camera orbits the origin: shift the scene so that the arm's middle sits there, the
    # and look at the plane of motion from the side (-y).
    centre, size = _extent(robot, result["q"][idx], tool_act)
    for node in (robot.name, "paths"):
        vis[node].set_transform(tf.translation_matrix(-centre))
    vis["/Grid"].set_property("visible", False)  # the floor grid would cut through the hanging arm
    vis["/Axes"].set_property("visible", False)
    # In the camera's frame (three.js, y up) "+z" is the world's -y.
    vis["/Cameras/default/rotated/<object>"].set_property("position", [0.0, 0.1 * size, 1.1 * size + 0.3])

    sim_fps = 1.0 / (result.sample_time * _keyframe_step(result, options.max_fps))
    anim = Animation(default_framerate=sim_fps * options.speed)
    tool_id = robot.tool_frame_id
    for frame, k in enumerate(idx):
        with anim.at_frame(vis, frame) as frame_vis:
            viz.viewer = frame_vis
            viz.display(result["q"][k])
            pin.updateFramePlacement(robot.model, viz.data, tool_id)
            frame_vis["paths"]["tool"].set_transform(tf.translation_matrix(viz.data.oMf[tool_id].translation))
    viz.viewer = vis
    viz.display(result["q"][0])
    vis.set_animation(anim, play=True, repetitions=options.loop)
    return len(idx)


def replay_html(result: Result, options: ReplayOptions | None = None) -> str:
    """The replay as one self-contained HTML page (no server, no network)."""
    import meshcat

    window = RecordingWindow()
    build_scene(meshcat.Visualizer(window=window), result, robot_of(result), options or ReplayOptions())
    return window.get_scene()


def write_replay_html(result: Result, path: str | os.PathLike, options: ReplayOptions | None = None) -> Path:
    """Write :func:`replay_html` to ``path`` atomically."""
    path = Path(path)
    if path.suffix.lower() not in (".html", ".htm"):
        raise InputError(f"replay file must end in .html: {path}")
    page = replay_html(result, options)
    with atomic_open(path, "w") as handle:
        handle.write(page)
    return path


def inline(result: Result, options: ReplayOptions | None = None, *, height: int = 480):
    """The replay for a notebook cell: the static page in an iframe ``srcdoc``.

    It needs no server, so it also works on remote kernels.
    """
    from IPython.display import HTML

    page = html.escape(replay_html(result, options), quote=True)
    with warnings.catch_warnings():
        # IPython suggests IFrame, which needs a URL; srcdoc is what makes this work remotely.
        warnings.filterwarnings("ignore", message="Consider using IPython.display.IFrame")
        return HTML(
            f'<iframe srcdoc="{page}" style="width: 100%; height: {height}px; border: none" '
            'sandbox="allow-scripts"></iframe>'
        )


def _interrupt(signum, frame):
    raise KeyboardInterrupt


def _start_loopback_server():
    """Start meshcat's server (web and ZMQ on 127.0.0.1) as a subprocess; return it and its ZMQ URL."""
    import subprocess
    import sys

    proc = subprocess.Popen(
        [sys.executable, "-u", "-m", "ism_robot.viz._meshcat_server"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        start_new_session=True,  # a Ctrl-C meant for us must not kill it before we clean up
    )
    try:
        line = ""
        while not line.startswith("zmq_url="):
            line = proc.stdout.readline().decode("utf-8").strip()
            if proc.poll() is not None:
                raise RuntimeError(f"the meshcat server exited: {proc.stderr.read().decode('utf-8', 'replace')}")
        return proc, line.split("=", 1)[1]
    except BaseException:
        proc.kill()
        proc.wait()
        raise


def serve_live(result: Result, options: ReplayOptions | None = None, *, on_url=print, stop_after: float | None = None) -> None:
    """Serve the replay on a meshcat server bound to 127.0.0.1 until Ctrl-C (or ``stop_after`` s).

    The server process is always stopped before returning.
    """
    import meshcat

    server, zmq_url = _start_loopback_server()
    try:
        vis = meshcat.Visualizer(zmq_url=zmq_url)
        build_scene(vis, result, robot_of(result), options or ReplayOptions())
        on_url(vis.url())
        on_url(f"meshcat server pid {server.pid}; Ctrl-C to stop")
        deadline = None if stop_after is None else time.monotonic() + stop_after
        previous = signal.signal(signal.SIGTERM, _interrupt)  # a kill stops as cleanly as Ctrl-C
        try:
            while deadline is None or time.monotonic() < deadline:
                time.sleep(0.2)
        except KeyboardInterrupt:
            pass
        finally:
            signal.signal(signal.SIGTERM, previous)
    finally:
        server.kill()
        server.wait()
