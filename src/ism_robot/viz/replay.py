"""Browser replay of a run with meshcat: a self-contained HTML file, a live server, or inline.

The arm is drawn by Pinocchio's ``MeshcatVisualizer`` from the URDF's visual geometry and moved
by a meshcat ``Animation`` (keyframes, played by three.js in the page), with the reference and
the actual tool-point paths drawn as tubes (WebGL ignores line widths, so a line is one pixel).

The static page also shows the switching: a small script reads the animation clock, colours the
links by the active mode (:data:`MODE_COLOURS`: orange Mode 1, blue Mode 2) and writes the time
and mode in an overlay with a legend. meshcat's own animation tracks cannot do this reliably
(colour tracks are not animated, and mixing property tracks binds them to the wrong property:
meshcat-dev/meshcat#105), so the page does it itself. ``window.ismSeek(t)`` pauses the
animation at simulated time ``t`` (the browser test uses it).

The live server serves meshcat's own page, which runs no script of ours: there this process
plays the replay (:func:`play`), posing the arm frame by frame and setting the links' colour
(meshcat's ``color`` property) when the mode changes; the terminal gets the legend and, on a
tty, the time and mode.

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
import json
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
MODE_COLOURS = {1: 0xED730D, -1: 0x1F77B4}  # links in Mode 1 (the URDF's orange) and Mode 2 (blue)
MODE_NAMES = {1: "Mode 1 (decentralized)", -1: "Mode 2 (centralized)"}
LEGEND = (f"links: orange = {MODE_NAMES[1]}, blue = {MODE_NAMES[-1]}; tool path: wide green = reference, "
          "thin purple = actual")
REFERENCE_COLOUR = 0x2CA02C  # wide green tube
ACTUAL_COLOUR = 0x7B2FBE  # thin purple tube inside it, and the tool point
BACKGROUND = ([1.0, 1.0, 1.0], [0.80, 0.82, 0.85])  # top, bottom: light, so both link colours stand out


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

    def get_scene(self, overlay: dict | None = None) -> str:
        """The self-contained page (meshcat's viewer script inlined, the scene embedded).

        ``overlay`` (from :func:`build_scene`) adds the mode colouring, readout and legend.
        """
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
        if overlay is None:
            return _PAGE.format(script=script, commands=commands, overlay="", ism_script="window.ismReplayReady = true;")
        css = {k: f"#{v:06x}" for k, v in (("mode1", MODE_COLOURS[1]), ("mode2", MODE_COLOURS[-1]),
                                          ("reference", REFERENCE_COLOUR), ("actual", ACTUAL_COLOUR))}
        legend = _OVERLAY.format(**css, mode1_name=MODE_NAMES[1], mode2_name=MODE_NAMES[-1])
        return _PAGE.format(script=script, commands=commands, overlay=legend, ism_script=_ISM_SCRIPT % json.dumps(overlay))


# The page meshcat's server writes, with the commands decoded synchronously (no fetch of data:
# URLs), so the scene is complete when the load event fires.
_PAGE = """<!DOCTYPE html>
<html>
<head><meta charset="utf-8"><title>ism_robot replay</title>
<style>body {{ margin: 0; }} #meshcat-pane {{ width: 100vw; height: 100vh; overflow: hidden; }}
#ism-overlay {{ position: absolute; left: 10px; top: 10px; padding: 8px 12px; background: rgba(255,255,255,0.88);
  font: 14px/1.45 sans-serif; color: #222; border-radius: 4px; box-shadow: 0 1px 4px rgba(0,0,0,0.25); }}
#ism-readout {{ font-weight: bold; font-size: 16px; margin-bottom: 4px; }}
.ism-swatch {{ display: inline-block; width: 22px; height: 10px; margin-right: 6px; vertical-align: middle; }}
</style>
</head>
<body>
<div id="meshcat-pane"></div>
{overlay}
<script>{script}</script>
<script>
var viewer = new MeshCat.Viewer(document.getElementById("meshcat-pane"));
{commands}
{ism_script}
</script>
</body>
</html>
"""

_OVERLAY = """<div id="ism-overlay">
<div id="ism-readout">t = 0.00 s</div>
<div><span class="ism-swatch" style="background:{mode1}"></span>links: {mode1_name}</div>
<div><span class="ism-swatch" style="background:{mode2}"></span>links: {mode2_name}</div>
<div><span class="ism-swatch" style="background:{reference}; opacity: 0.6; height: 8px"></span>reference tool path (wide, see-through)</div>
<div><span class="ism-swatch" style="background:{actual}; height: 4px"></span>actual tool path (thin)</div>
</div>"""

# Reads the animation clock every frame: colours the links by the active mode, writes the readout.
_ISM_SCRIPT = """(function () {
  var ism = %s;
  var links = [];
  ism.links.forEach(function (path) {
    viewer.scene_tree.find(path).object.traverse(function (o) {
      if (o.material) { (Array.isArray(o.material) ? o.material : [o.material]).forEach(function (m) { links.push(m); }); }
    });
  });
  var readout = document.getElementById("ism-readout");
  var shown = null;
  function frame() {
    var actions = viewer.animator.actions;
    var k = actions.length ? Math.round(actions[0].time * ism.fps) : 0;
    return Math.max(0, Math.min(ism.times.length - 1, k));
  }
  function update() {
    var k = frame(), mode = ism.modes[k];
    if (mode !== shown) {
      links.forEach(function (m) { m.color.setHex(ism.colours[String(mode)]); });
      shown = mode;
      viewer.set_dirty();
    }
    readout.textContent = "t = " + ism.times[k].toFixed(2) + " s \u00b7 " + ism.names[String(mode)];
    window.ismMode = mode;
    window.ismTime = ism.times[k];
  }
  function loop() { update(); requestAnimationFrame(loop); }
  window.ismSeek = function (t) {
    var k = 0;
    while (k < ism.times.length - 1 && ism.times[k] < t) { k++; }
    viewer.animator.pause();
    viewer.animator.seek(k / ism.fps);
    update();
    return ism.times[k];
  };
  update();
  loop();
  // Restart the clock once the first frame is on screen, then report ready: set_animation started
  // it while the scene was being decoded and the first (software) render can take seconds, so a
  // screenshot "7 s after ready" showed 8.5 s, and a short clip could end before it was seen.
  requestAnimationFrame(function () {
    requestAnimationFrame(function () {
      if (viewer.animator.actions.length) { viewer.animator.reset(); viewer.animator.play(); }
      update();
      window.ismReplayReady = true;
    });
  });
})();"""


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


def tube(points: np.ndarray, radius: float, sides: int = 8, max_points: int = 400):
    """A tube of ``radius`` along a polyline (shape (k, 3)) as one triangle mesh: vertices, faces.

    The ring at each point is spanned by the normal of the plane of motion (y) and the in-plane
    normal of the path, so it needs the path to lie in planes containing y (it does: x-z)."""
    points = np.asarray(points, dtype=float)
    points = points[np.unique(np.linspace(0, len(points) - 1, min(len(points), max_points)).astype(int))]
    keep = np.concatenate(([True], np.linalg.norm(np.diff(points, axis=0), axis=1) > 1e-9))
    points = points[keep]
    if len(points) < 2:
        points = np.vstack([points[:1], points[:1] + [radius, 0.0, 0.0]])
    tangent = np.gradient(points, axis=0)
    tangent /= np.maximum(np.linalg.norm(tangent, axis=1, keepdims=True), 1e-12)
    up = np.array([0.0, 1.0, 0.0])
    side = np.cross(tangent, up)
    side /= np.maximum(np.linalg.norm(side, axis=1, keepdims=True), 1e-12)
    angles = 2 * np.pi * np.arange(sides) / sides
    ring = np.cos(angles)[None, :, None] * side[:, None, :] + np.sin(angles)[None, :, None] * up[None, None, :]
    vertices = (points[:, None, :] + radius * ring).reshape(-1, 3)
    i, k = np.meshgrid(np.arange(len(points) - 1), np.arange(sides), indexing="ij")
    a, b = i * sides + k, i * sides + (k + 1) % sides
    c, d = a + sides, b + sides
    faces = np.concatenate([np.stack([a, b, d], -1).reshape(-1, 3), np.stack([a, d, c], -1).reshape(-1, 3)])
    return vertices.astype(np.float32), faces.astype(np.uint32)


def _link_nodes(robot: Robot, visual_model, viz) -> list[list[str]]:
    """Scene paths of the links' visual geometry: those in the arm's colour, else every moving part."""
    import pinocchio as pin

    moving = [g for g in visual_model.geometryObjects if g.parentJoint > 0]
    orange = [g for g in moving if np.allclose(np.asarray(g.meshColor)[:3], ARM_COLOUR, atol=0.03)]
    return [["meshcat"] + viz.getViewerNodeName(g, pin.GeometryType.VISUAL).split("/") for g in (orange or moving)]


@dataclass
class Scene:
    """A drawn replay: the keyframes and how to show one (:func:`build_scene`).

    Attributes
    ----------
    keyframes
        The run's sample indices shown, in order.
    fps
        Keyframes per wall-clock second at the options' speed.
    links
        Scene paths of the links' visual geometry (what the mode colours).
    """

    keyframes: np.ndarray
    fps: float
    links: list[str]
    _viz: object
    _robot: Robot
    _q: np.ndarray

    def show(self, vis, frame: int) -> None:
        """Pose the arm and the tool point at keyframe ``frame`` in ``vis`` (a visualizer, or
        an animation frame)."""
        import meshcat.transformations as tf
        import pinocchio as pin

        q = self._q[self.keyframes[frame]]
        self._viz.viewer = vis
        self._viz.display(q)
        tool_id = self._robot.tool_frame_id
        pin.updateFramePlacement(self._robot.model, self._viz.data, tool_id)
        vis["paths"]["tool"].set_transform(tf.translation_matrix(self._viz.data.oMf[tool_id].translation))


def build_scene(vis, result: Result, robot: Robot, options: ReplayOptions, overlay: dict | None = None, *,
                animate: bool = True) -> Scene:
    """Draw the arm, both tool paths and (with ``animate``) the animation into a meshcat visualizer.

    Parameters
    ----------
    overlay
        If given, filled with what the static page's script needs to colour the links by mode
        and write the readout (keyframe times and modes, the clip's frame rate, the link paths).
    animate
        Send the keyframes as a meshcat animation (the static page). Without it the arm stands
        at the first keyframe, and :func:`play` moves it.

    Returns
    -------
    Scene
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
    centre, size = _extent(robot, result["q"][idx], tool_act)
    for name, points, colour, radius in (("reference", tool_ref, REFERENCE_COLOUR, 0.007 * size),
                                         ("actual", tool_act, ACTUAL_COLOUR, 0.0035 * size)):
        vertices, faces = tube(points, radius)
        see_through = dict(opacity=0.45, transparent=True) if name == "reference" else {}  # shows the actual inside
        vis["paths"][name].set_object(mg.TriangularMeshGeometry(vertices, faces),
                                      mg.MeshLambertMaterial(color=colour, **see_through))
    vis["paths"]["tool"].set_object(mg.Sphere(0.012 * size), mg.MeshLambertMaterial(color=ACTUAL_COLOUR))

    # The camera orbits the origin: shift the scene so that the arm's middle sits there, and look
    # along y at the plane of motion (x-z), level with it.
    for node in (robot.name, "paths"):
        vis[node].set_transform(tf.translation_matrix(-centre))
    vis["/Grid"].set_property("visible", False)  # the floor grid would cut through the hanging arm
    vis["/Axes"].set_property("visible", False)
    vis["/Background"].set_property("top_color", BACKGROUND[0])
    vis["/Background"].set_property("bottom_color", BACKGROUND[1])
    # In the camera's frame (three.js, y up) "+z" is the world's -y.
    vis["/Cameras/default/rotated/<object>"].set_property("position", [0.0, 0.0, 1.1 * size + 0.3])

    sim_fps = 1.0 / (result.sample_time * _keyframe_step(result, options.max_fps))
    links = _link_nodes(robot, visual_model, viz)
    scene = Scene(keyframes=idx, fps=sim_fps * options.speed, links=["/".join(path[1:]) for path in links],
                  _viz=viz, _robot=robot, _q=result["q"])
    if animate:
        anim = Animation(default_framerate=scene.fps)
        for frame in range(len(idx)):
            with anim.at_frame(vis, frame) as frame_vis:
                scene.show(frame_vis, frame)
    scene.show(vis, 0)
    if animate:
        vis.set_animation(anim, play=True, repetitions=options.loop)
    if overlay is not None:
        overlay.update(
            times=[round(float(x), 5) for x in result["t"][idx]],
            modes=[int(m) for m in result["mode_flag"][idx]],
            fps=scene.fps,
            links=links,
            colours={str(m): c for m, c in MODE_COLOURS.items()},
            names={str(m): name for m, name in MODE_NAMES.items()},
        )
    return scene


def _rgba(colour: int) -> list[float]:
    return [((colour >> shift) & 0xFF) / 255.0 for shift in (16, 8, 0)] + [1.0]


def play(vis, scene: Scene, result: Result, *, stop, readout=None, clock=time.monotonic, sleep=time.sleep) -> int:
    """Play the keyframes into ``vis`` at ``scene.fps`` from this process, from the start again at
    the end, until ``stop()``: the arm posed frame by frame and its links coloured by the active
    mode (:data:`MODE_COLOURS`) whenever it changes. ``readout(t, mode)`` is called each frame.

    The live server cannot run the static page's script, so the colours come from here.

    Returns
    -------
    int
        Frames shown.
    """
    modes = np.asarray(result["mode_flag"])
    times = np.asarray(result["t"])
    shown, frames, frame = None, 0, 0
    start = clock()
    while not stop():
        k = scene.keyframes[frame]
        mode = int(modes[k])
        scene.show(vis, frame)
        if mode != shown:
            for path in scene.links:
                vis[path].set_property("color", _rgba(MODE_COLOURS[mode]))
            shown = mode
        if readout is not None:
            readout(float(times[k]), mode)
        frames += 1
        frame += 1
        if frame == len(scene.keyframes):
            frame, start = 0, clock() + 1.0 / scene.fps
        delay = start + frame / scene.fps - clock()
        if delay > 0:
            sleep(delay)
    return frames


def replay_html(result: Result, options: ReplayOptions | None = None) -> str:
    """The replay as one self-contained HTML page (no server, no network)."""
    import meshcat

    window = RecordingWindow()
    overlay: dict = {}
    build_scene(meshcat.Visualizer(window=window), result, robot_of(result), options or ReplayOptions(), overlay)
    return window.get_scene(overlay)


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
        env={**os.environ, "ISM_ROBOT_PARENT_PID": str(os.getpid())},  # it ends when we do, even by SIGKILL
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


def serve_live(result: Result, options: ReplayOptions | None = None, *, on_url=print, stop_after: float | None = None,
               readout=None) -> None:
    """Serve the replay on a meshcat server bound to 127.0.0.1 until Ctrl-C (or ``stop_after`` s).

    This process plays it (:func:`play`): the links take the active mode's colour, and
    ``readout(t, mode)`` hears the time and mode of each frame. ``on_url`` gets the viewer's
    address, the server's pid and the colours' legend. The server process is always stopped
    before returning.
    """
    import meshcat

    server, zmq_url = _start_loopback_server()
    try:
        vis = meshcat.Visualizer(zmq_url=zmq_url)
        scene = build_scene(vis, result, robot_of(result), options or ReplayOptions(), animate=False)
        on_url(vis.url())
        on_url(f"meshcat server pid {server.pid}; Ctrl-C to stop")
        on_url(LEGEND)
        deadline = None if stop_after is None else time.monotonic() + stop_after
        previous = signal.signal(signal.SIGTERM, _interrupt)  # a kill stops as cleanly as Ctrl-C
        try:
            play(vis, scene, result, stop=lambda: deadline is not None and time.monotonic() >= deadline,
                 readout=readout)
        except KeyboardInterrupt:
            pass
        finally:
            signal.signal(signal.SIGTERM, previous)
    finally:
        server.kill()
        server.wait()
