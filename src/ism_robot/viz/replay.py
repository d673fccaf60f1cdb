"""Browser replay of a run with meshcat: a self-contained HTML file, a live server, inline, or a video.

The arm is drawn by Pinocchio's ``MeshcatVisualizer`` from the URDF's visual geometry (any URDF:
``package://`` mesh names resolve through :func:`package_dirs_of`, and a robot's meshes are
bounded by :data:`MAX_MESH_BYTES`) and moved by a meshcat ``Animation`` (keyframes, played by
three.js in the page), with the reference and the actual tool-point paths drawn as tubes (WebGL
ignores line widths, so a line is one pixel). The page frames the camera, whatever the robot's
size, on the box the joints and the tool sweep over the run together with the arm's drawn
meshes (``window.ismFraming()`` gives that box's extent on screen).

The page also shows the switching: a small script reads the clock, colours the links by the
active mode (:data:`MODE_COLOURS`: orange Mode 1, blue Mode 2) and writes the time and mode in an
overlay with a legend, a time slider and a play/pause button. It repaints every frame, from the
materials the link nodes hold then, so meshes decoded late (and multi-material Collada meshes,
whose material arrays have holes) take the mode's colour too, and it reports ready
(``window.ismReplayReady``) only once every link's meshes are there and painted. meshcat's own
animation tracks cannot do this (colour tracks are not animated, and mixing property tracks binds
them to the wrong property: meshcat-dev/meshcat#105), nor can its ``color`` property (it assumes
one material per mesh). ``window.ismSeek(t)`` pauses the animation at simulated time ``t``
(screenshots, videos and the browser test use it); ``window.ismLinkColours()`` lists the link
materials' colours.

The live server (:func:`serve_live`, :mod:`ism_robot.viz._meshcat_server`) serves the same page,
connected to it by a websocket: there this process plays the replay (:func:`play`), posing the arm
frame by frame, and tells the page the frame shown through the transform of an empty node
(:data:`CLOCK_NODE`; a transform replaces the last one on meshcat's server, a property would pile
up), from which the page colours the links and writes the readout.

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

from .._io import atomic_open, atomic_path
from ..errors import InputError, shown
from ..results import Result
from ..robot import Robot

MAX_FPS = 60.0
MIN_VIDEO_FPS = 0.1  # a frame every 10 s of video; a GIF cannot hold a frame much longer (65.5 s)
MAX_REPETITIONS = 1_000_000  # times an animation plays: meshcat's message holds 64 bits, a page far fewer
MAX_MESH_BYTES = 64 * 2**20  # a robot's visual meshes, summed (example-robot-data's UR5: 6 MB, Panda: 10 MB, Z1: 20 MB)
MAX_ROBOT_FILE_BYTES = 16 * 2**20  # a run's URDF or data file, read by the replay
MAX_PAGE_BYTES = 160 * 2**20  # a replay page: the meshes in base64 and the keyframes
CAMERA_MARGIN = 1.2  # the framed box fills 1 / CAMERA_MARGIN of the view's height or width
CLOCK_NODE = "ism_clock"  # live page: an empty node whose x translation is the keyframe shown
VIDEO_SIZE = (960, 720)  # pixels: a multiple of 16 each, as H.264 wants
MAX_VIDEO_FRAMES = 3000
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

        ``overlay`` (from :func:`build_scene`) adds the mode colouring, readout, legend and controls.
        """
        from meshcat.servers.tree import walk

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
        return page(commands, overlay)


def page(commands: str, overlay: dict | None, *, connect: bool = False) -> str:
    """The replay page: meshcat's viewer script inlined, then ``commands`` (JavaScript that builds
    the scene), then with ``overlay`` the mode colouring, readout, legend and controls.

    With ``connect`` the page takes its scene from the websocket of the live server that serves
    it, at ``ws`` beside the page's own (token-carrying) path, and shows no controls: the server's
    client plays it.
    """
    from meshcat.servers.zmqserver import VIEWER_ROOT

    script = Path(VIEWER_ROOT, "main.min.js").read_text(encoding="utf-8")
    if connect:
        commands += ('\nviewer.connect((location.protocol === "https:" ? "wss://" : "ws://") + location.host + '
                     'location.pathname.replace(/\\/?$/, "/") + "ws");')
    if overlay is None:
        return _PAGE.format(script=script, commands=commands, overlay="", ism_script="window.ismReplayReady = true;")
    css = {k: f"#{v:06x}" for k, v in (("mode1", MODE_COLOURS[1]), ("mode2", MODE_COLOURS[-1]),
                                      ("reference", REFERENCE_COLOUR), ("actual", ACTUAL_COLOUR))}
    controls = "" if connect else _CONTROLS.format(last=len(overlay["times"]) - 1)
    legend = _OVERLAY.format(**css, mode1_name=MODE_NAMES[1], mode2_name=MODE_NAMES[-1], controls=controls)
    return _PAGE.format(script=script, commands=commands, overlay=legend,
                        ism_script=_ISM_SCRIPT % json.dumps({**overlay, "live": connect}))


# The page meshcat's server writes, with the commands decoded synchronously (no fetch of data:
# URLs), so the scene is complete when the load event fires.
_PAGE = """<!DOCTYPE html>
<html>
<head><meta charset="utf-8"><title>ism_robot replay</title>
<style>body {{ margin: 0; }} #meshcat-pane {{ width: 100vw; height: 100vh; overflow: hidden; }}
#ism-overlay {{ position: absolute; left: 10px; top: 10px; padding: 8px 12px; background: rgba(255,255,255,0.88);
  font: 14px/1.45 sans-serif; color: #222; border-radius: 4px; box-shadow: 0 1px 4px rgba(0,0,0,0.25); }}
#ism-readout {{ font-weight: bold; font-size: 16px; margin-bottom: 4px; }}
#ism-controls {{ margin-top: 6px; display: flex; align-items: center; gap: 8px; }}
#ism-slider {{ width: 220px; }}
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
{controls}</div>"""

_CONTROLS = """<div id="ism-controls"><button id="ism-play" type="button">Pause</button>
<input id="ism-slider" type="range" min="0" max="{last}" step="1" value="0" aria-label="simulated time"></div>
"""

# Every frame: the keyframe shown (the animation clock, or on the live page the clock node the
# server's client moves), the links painted in its mode's colour, the readout and controls updated.
_ISM_SCRIPT = """(function () {
  var ism = %s;
  var THREE = MeshCat.THREE;
  var last = ism.times.length - 1;
  var readout = document.getElementById("ism-readout");
  var slider = document.getElementById("ism-slider");
  var button = document.getElementById("ism-play");
  var dragging = false;
  function linkMaterials(path) {
    var found = [];
    var node = viewer.scene_tree.find(path);
    if (node && node.object) {
      node.object.traverse(function (o) {
        if (!o.material) { return; }
        // Collada meshes with several materials come as arrays with holes: keep the real ones.
        (Array.isArray(o.material) ? o.material : [o.material]).forEach(function (m) {
          if (m && m.color) { found.push(m); }
        });
      });
    }
    return found;
  }
  function allMaterials() {
    return ism.links.reduce(function (all, path) { return all.concat(linkMaterials(path)); }, []);
  }
  function frame() {
    var k;
    if (ism.live) {
      k = viewer.scene_tree.find(ism.clock).object.position.x;
    } else {
      var actions = viewer.animator.actions;
      k = actions.length ? actions[0].time * ism.fps : 0;
    }
    return Math.max(0, Math.min(last, Math.round(k) || 0));
  }
  function paint(mode) {
    // Taken afresh each time: a mesh decoded after the last frame has new materials.
    var hex = ism.colours[String(mode)], changed = false;
    allMaterials().forEach(function (m) {
      if (m.color.getHex() !== hex) { m.color.setHex(hex); changed = true; }
    });
    if (changed) { viewer.set_dirty(); }
  }
  function update() {
    var k = frame(), mode = ism.modes[k];
    paint(mode);
    readout.textContent = "t = " + ism.times[k].toFixed(2) + " s \\u00b7 " + ism.names[String(mode)];
    if (slider && !dragging) { slider.value = k; }
    if (button) { button.textContent = viewer.animator.playing ? "Pause" : "Play"; }
    window.ismMode = mode;
    window.ismTime = ism.times[k];
  }
  function seekFrame(k) {
    viewer.animator.pause();
    viewer.animator.seek(k / ism.fps);
    update();
  }
  function loop() { update(); requestAnimationFrame(loop); }
  function framedBox() {
    // In the scene's (meshcat's, z up) frame: the arm's meshes as drawn now, and the box the
    // joints and tool sweep over the run (the scene is shifted so that it is centred on the origin).
    var root = viewer.scene_tree.find(["meshcat"]).object;
    viewer.scene.updateMatrixWorld(true);
    var drawn = new THREE.Box3().setFromObject(root), box = new THREE.Box3(), s = ism.swept;
    // The scene is turned by a quarter turn: the world box's opposite corners stay opposite.
    [drawn.min, drawn.max].forEach(function (c) { box.expandByPoint(viewer.scene.worldToLocal(c.clone())); });
    return box.union(new THREE.Box3(new THREE.Vector3(-s[0], -s[1], -s[2]), new THREE.Vector3(s[0], s[1], s[2])));
  }
  function frameCamera() {
    // Look along +y at the box's middle, from where its x-z extent fills the view but a margin.
    var box = framedBox(), cam = viewer.camera;
    var centre = box.getCenter(new THREE.Vector3()), half = box.getSize(new THREE.Vector3()).multiplyScalar(0.5);
    var tan = Math.tan(cam.fov * Math.PI / 360);
    var distance = ism.margin * Math.max(half.z, half.x / Math.max(cam.aspect, 1e-3), 0.02) / tan + half.y;
    var eye = viewer.scene.localToWorld(new THREE.Vector3(centre.x, centre.y - distance, centre.z));
    var target = viewer.scene.localToWorld(centre.clone());
    cam.position.copy(cam.parent.worldToLocal(eye));
    viewer.controls.target.copy(cam.parent.worldToLocal(target));
    viewer.controls.update();
    viewer.set_dirty();
  }
  window.ismFraming = function () {
    // The framed box's corners on screen (normalised device coordinates, -1 to 1 across the view).
    var box = framedBox(), cam = viewer.camera, lo = [Infinity, Infinity], hi = [-Infinity, -Infinity];
    cam.updateMatrixWorld(true);
    [box.min, box.max].forEach(function (a) { [box.min, box.max].forEach(function (b) { [box.min, box.max].forEach(function (c) {
      var p = viewer.scene.localToWorld(new THREE.Vector3(a.x, b.y, c.z)).project(cam);
      lo = [Math.min(lo[0], p.x), Math.min(lo[1], p.y)]; hi = [Math.max(hi[0], p.x), Math.max(hi[1], p.y)];
    }); }); });
    return {x: [lo[0], hi[0]], y: [lo[1], hi[1]]};
  };
  window.addEventListener("resize", function () { requestAnimationFrame(frameCamera); });
  window.ismSeek = function (t) {
    var lo = 0, hi = last;  // the first keyframe at or after t
    while (lo < hi) { var mid = (lo + hi) >> 1; if (ism.times[mid] < t) { lo = mid + 1; } else { hi = mid; } }
    seekFrame(lo);
    return ism.times[lo];
  };
  window.ismLinkColours = function () {
    var seen = {};
    allMaterials().forEach(function (m) { seen[m.color.getHex()] = true; });
    return Object.keys(seen).map(Number);
  };
  if (slider) {
    slider.addEventListener("input", function () { dragging = true; seekFrame(Number(slider.value)); });
    slider.addEventListener("change", function () { dragging = false; });
  }
  if (button) {
    button.addEventListener("click", function () {
      if (viewer.animator.playing) { viewer.animator.pause(); }
      else { if (frame() >= last) { viewer.animator.reset(); } viewer.animator.play(); }
      update();
    });
  }
  loop();
  // Ready once every link holds its meshes (on the live page they come by websocket), they are
  // painted, and a frame is on screen. The clock restarts then: set_animation started it while
  // the scene was being decoded and the first (software) render can take seconds.
  function whenReady() {
    var missing = ism.links.filter(function (path) { return linkMaterials(path).length === 0; });
    window.ismStatus = missing.length ? "waiting for the meshes of " + missing.map(function (p) { return p.join("/"); }).join(", ")
                                      : "ready";
    if (missing.length) { setTimeout(whenReady, 50); return; }
    update();
    frameCamera();
    requestAnimationFrame(function () {
      requestAnimationFrame(function () {
        if (!ism.live && viewer.animator.actions.length) { viewer.animator.reset(); viewer.animator.play(); }
        update();
        window.ismReplayReady = true;
      });
    });
  }
  whenReady();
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
        if not 0 < self.speed < float("inf"):
            raise InputError(f"replay speed must be a positive number, got {self.speed}")
        if not 0 < self.max_fps <= MAX_FPS:
            raise InputError(f"replay fps must be in (0, {MAX_FPS:g}], got {self.max_fps}")
        if not 1 <= self.loop <= MAX_REPETITIONS:
            raise InputError(f"replay repetitions (--repetitions) must be from 1 to {MAX_REPETITIONS:,}, "
                             f"got {shown(self.loop)}")


def robot_of(result: Result) -> Robot:
    """The robot a result was computed with (from its scenario).

    A result file names its robot's files (URDF, data file) in its metadata: they are refused
    beyond :data:`MAX_ROBOT_FILE_BYTES` before they are read.
    """
    from ..robot import load_robot

    robot_cfg = result.scenario.get("robot", {})
    for key in ("urdf", "data"):
        value = robot_cfg.get(key)
        if isinstance(value, str) and value and Path(value).is_file() and Path(value).stat().st_size > MAX_ROBOT_FILE_BYTES:
            raise InputError(f"the run's robot {key} file {value} has {Path(value).stat().st_size / 2**20:.0f} MB; "
                             f"the replay reads at most {MAX_ROBOT_FILE_BYTES / 2**20:.0f} MB")
    if robot_cfg.get("urdf"):
        return load_robot(robot_cfg["urdf"], data=robot_cfg.get("data") or None)
    if robot_cfg.get("data"):
        return load_robot(robot_cfg["data"])
    return load_robot()


def package_dirs_of(robot: Robot, extra: tuple[str | os.PathLike, ...] | list = ()) -> list[str]:
    """Folders where the URDF's ``package://NAME/...`` meshes are looked for, in order.

    ``extra`` (``replay --package-dir``) first, then the robot's own (its data file's
    ``package_dirs``, or example-robot-data's share folder), then the folders above the URDF (a
    URDF inside its package tree, the layout of ROS packages and of example-robot-data).

    Raises
    ------
    InputError
        If an ``extra`` folder does not exist.
    """
    for folder in extra:
        if not Path(folder).is_dir():
            raise InputError(f"--package-dir {folder} is not a folder")
    above = [str(folder) for folder in Path(robot.urdf_path).resolve().parents if folder.parent != folder]
    return list(dict.fromkeys([str(Path(folder).resolve()) for folder in extra] + list(robot.package_dirs) + above))


def visual_meshes(urdf: Path, package_dirs: list[str]) -> list[Path]:
    """The mesh files of the URDF's visual geometry, resolved as Pinocchio resolves them.

    Raises
    ------
    InputError
        If a mesh is not found (one line: the mesh, where it was looked for, how to say where it
        is), or the meshes together exceed :data:`MAX_MESH_BYTES`.
    """
    import xml.etree.ElementTree as ET

    try:
        root = ET.parse(urdf).getroot()
    except (ET.ParseError, OSError) as exc:
        raise InputError(f"URDF {urdf} does not parse: {exc}") from exc
    found: dict[Path, None] = {}
    for mesh in root.iterfind("link/visual/geometry/mesh"):
        name = mesh.get("filename") or ""
        if name.startswith("package://"):
            relative = name[len("package://"):]
            path = next((Path(d, relative) for d in package_dirs if Path(d, relative).is_file()), None)
            if path is None:
                shown = ", ".join(package_dirs[:3]) + (f" and {len(package_dirs) - 3} more" if len(package_dirs) > 3 else "")
                raise InputError(f"URDF {urdf}: visual mesh {name} is in none of the package folders ({shown}); "
                                 f"give the folder that holds '{relative.split('/')[0]}/' with --package-dir DIR or "
                                 "the robot data file's package_dirs")
        else:
            path = Path(name[len("file://"):] if name.startswith("file://") else name)
            path = path if path.is_absolute() else urdf.parent / path
            if not path.is_file():
                raise InputError(f"URDF {urdf}: visual mesh {name} does not exist ({path})")
        found[path.resolve()] = None
    total = sum(path.stat().st_size for path in found)
    if total > MAX_MESH_BYTES:
        raise InputError(f"URDF {urdf}: its visual meshes take {total / 2**20:.0f} MB; the replay draws at most "
                         f"{MAX_MESH_BYTES / 2**20:.0f} MB of meshes (a page of about 1.4 times that)")
    return list(found)


def _keyframe_step(result: Result, max_fps: float) -> int:
    """Samples between keyframes: at most ``max_fps`` keyframes per second of simulated time."""
    # (At most the run's length: a tiny max_fps makes one keyframe and the last, not a step of 1e300 samples.)
    step = np.ceil(1.0 / (max_fps * result.sample_time)) if max_fps * result.sample_time > 0 else np.inf
    return int(min(max(1.0, step), max(result.n_samples, 1)))


def keyframes(result: Result, max_fps: float = MAX_FPS) -> np.ndarray:
    """Indices of the samples shown: at most ``max_fps`` per second of simulated time."""
    idx = np.arange(0, result.n_samples, _keyframe_step(result, max_fps))
    if idx[-1] != result.n_samples - 1:
        idx = np.append(idx, result.n_samples - 1)
    return idx


def _extent(robot: Robot, qs: np.ndarray, tool: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Centre and half sizes (x, y, z) of the box swept by the joints and the tool over the shown
    frames."""
    import pinocchio as pin

    data = robot.model.createData()
    points = [tool]
    for q in qs[:: max(1, len(qs) // 50)]:
        pin.forwardKinematics(robot.model, data, q)
        points.append(np.array([m.translation for m in data.oMi[1:]]))  # [0] is the world origin
    cloud = np.vstack(points)
    low, high = cloud.min(axis=0), cloud.max(axis=0)
    return (low + high) / 2, (high - low) / 2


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
                animate: bool = True, package_dirs: tuple[str, ...] | list = ()) -> Scene:
    """Draw the arm, both tool paths and (with ``animate``) the animation into a meshcat visualizer.

    Parameters
    ----------
    overlay
        If given, filled with what the page's script needs to colour the links by mode and write
        the readout (keyframe times and modes, the clip's frame rate, the link paths, the clock node).
    animate
        Send the keyframes as a meshcat animation (the static page). Without it the arm stands
        at the first keyframe, and :func:`play` moves it.
    package_dirs
        Folders holding the URDF's ``package://`` meshes, looked in first (:func:`package_dirs_of`).

    Returns
    -------
    Scene

    Raises
    ------
    InputError
        If a visual mesh is missing or the meshes are too large (:func:`visual_meshes`).
    """
    import pinocchio as pin
    from pinocchio.visualize import MeshcatVisualizer

    mg, tf, Animation = _meshcat()
    dirs = package_dirs_of(robot, package_dirs)
    visual_meshes(Path(robot.urdf_path), dirs)  # before Pinocchio reads them: found, and bounded
    try:
        visual_model = pin.buildGeomFromUrdf(robot.model, str(robot.urdf_path), pin.GeometryType.VISUAL,
                                             package_dirs=dirs)
    except (RuntimeError, ValueError) as exc:
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise InputError(f"URDF {robot.urdf_path}: its visual geometry does not load: {first}") from exc
    viz = MeshcatVisualizer(robot.model, None, visual_model)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # meshcat 0.3.2 lacks get_image: pin warns, we never use it
        viz.initViewer(viewer=vis)
    viz.loadViewerModel(rootNodeName=robot.name)

    idx = keyframes(result, options.max_fps)
    tool_ref = robot.tool_position(result["q_ref"][idx])
    tool_act = robot.tool_position(result["q"][idx])
    centre, half_size = _extent(robot, result["q"][idx], tool_act)
    size = max(2 * float(np.linalg.norm(half_size)), 0.1)
    for name, points, colour, radius in (("reference", tool_ref, REFERENCE_COLOUR, 0.007 * size),
                                         ("actual", tool_act, ACTUAL_COLOUR, 0.0035 * size)):
        vertices, faces = tube(points, radius)
        see_through = dict(opacity=0.45, transparent=True) if name == "reference" else {}  # shows the actual inside
        vis["paths"][name].set_object(mg.TriangularMeshGeometry(vertices, faces),
                                      mg.MeshLambertMaterial(color=colour, **see_through))
    vis["paths"]["tool"].set_object(mg.Sphere(0.012 * size), mg.MeshLambertMaterial(color=ACTUAL_COLOUR))

    # Shift the scene so that the swept box's middle sits at the origin; the page then frames the
    # camera on it and on the arm's drawn geometry (only the browser knows the meshes' extent).
    for node in (robot.name, "paths"):
        vis[node].set_transform(tf.translation_matrix(-centre))
    vis["/Grid"].set_property("visible", False)  # the floor grid would cut through the hanging arm
    vis["/Axes"].set_property("visible", False)
    vis["/Background"].set_property("top_color", BACKGROUND[0])
    vis["/Background"].set_property("bottom_color", BACKGROUND[1])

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
            clock=["meshcat", CLOCK_NODE],
            swept=[round(float(h), 5) for h in half_size],
            margin=CAMERA_MARGIN,
            colours={str(m): c for m, c in MODE_COLOURS.items()},
            names={str(m): name for m, name in MODE_NAMES.items()},
        )
    return scene


def play(vis, scene: Scene, result: Result, *, stop, readout=None, clock=time.monotonic, sleep=time.sleep) -> int:
    """Play the keyframes into ``vis`` at ``scene.fps`` from this process, from the start again at
    the end, until ``stop()``: the arm posed frame by frame, and the frame's index sent as the x
    translation of :data:`CLOCK_NODE`, from which the page colours the links by the active mode.
    ``readout(t, mode)`` is called each frame.

    Returns
    -------
    int
        Frames shown.
    """
    import meshcat.transformations as tf

    modes = np.asarray(result["mode_flag"])
    times = np.asarray(result["t"])
    frames, frame = 0, 0
    start = clock()
    while not stop():
        k = scene.keyframes[frame]
        scene.show(vis, frame)
        vis[CLOCK_NODE].set_transform(tf.translation_matrix([float(frame), 0.0, 0.0]))
        if readout is not None:
            readout(float(times[k]), int(modes[k]))
        frames += 1
        frame += 1
        if frame == len(scene.keyframes):
            frame, start = 0, clock() + 1.0 / scene.fps
        delay = start + frame / scene.fps - clock()
        if delay > 0:
            sleep(delay)
    return frames


def _check_page_size(page_text: str) -> str:
    if len(page_text) > MAX_PAGE_BYTES:
        raise InputError(f"the replay page would take {len(page_text) / 2**20:.0f} MB, beyond the "
                         f"{MAX_PAGE_BYTES / 2**20:.0f} MB a page may take: lower --fps")
    return page_text


def replay_html(result: Result, options: ReplayOptions | None = None, *,
                package_dirs: tuple[str, ...] | list = ()) -> str:
    """The replay as one self-contained HTML page (no server, no network).

    ``package_dirs``: folders holding the URDF's ``package://`` meshes (:func:`package_dirs_of`).
    """
    import meshcat

    window = RecordingWindow()
    overlay: dict = {}
    build_scene(meshcat.Visualizer(window=window), result, robot_of(result), options or ReplayOptions(), overlay,
                package_dirs=package_dirs)
    return _check_page_size(window.get_scene(overlay))


def write_replay_html(result: Result, path: str | os.PathLike, options: ReplayOptions | None = None, *,
                      package_dirs: tuple[str, ...] | list = ()) -> Path:
    """Write :func:`replay_html` to ``path`` atomically."""
    path = Path(path)
    if path.suffix.lower() not in (".html", ".htm"):
        raise InputError(f"replay file must end in .html: {path}")
    text = replay_html(result, options, package_dirs=package_dirs)
    with atomic_open(path, "w") as handle:
        handle.write(text)
    return path


VIDEO_FORMATS = (".mp4", ".gif")


def video_times(result: Result, options: ReplayOptions, video_fps: float) -> np.ndarray:
    """Simulated times of a video's frames: ``video_fps`` frames a second of video, the run
    played at ``options.speed``, from the first sample to the last."""
    if not MIN_VIDEO_FPS <= video_fps <= MAX_FPS:
        raise InputError(f"video fps (--video-fps) must be from {MIN_VIDEO_FPS:g} to {MAX_FPS:g}, got {video_fps}")
    t0, t1 = float(result["t"][0]), float(result["t"][-1])
    count = int(np.floor((t1 - t0) * video_fps / options.speed)) + 1
    if count > MAX_VIDEO_FRAMES:
        raise InputError(f"the video would have {count} frames, more than {MAX_VIDEO_FRAMES}: "
                         "lower --video-fps or raise --speed")
    return t0 + np.arange(count) * options.speed / video_fps


def write_replay_video(result: Result, path: str | os.PathLike, options: ReplayOptions | None = None, *,
                       video_fps: float = 25.0, package_dirs: tuple[str, ...] | list = (),
                       on_frame=None) -> Path:
    """Render the replay in headless Chromium frame by frame and write it as MP4 (H.264) or GIF.

    Each frame is the page sought to its simulated time (:func:`video_times`), so the video shows
    exactly what the page shows there, whatever the machine's speed. Needs ``imageio`` (and
    ``imageio-ffmpeg`` for MP4): ``pip install 'ism_robot[viz]'``, plus Playwright and Chromium
    (:mod:`ism_robot.viz.browser`). ``on_frame(done, total)`` hears the progress.

    Returns
    -------
    Path
        ``path``, written atomically.
    """
    import tempfile

    from .browser import render_frames

    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in VIDEO_FORMATS:
        raise InputError(f"video file must end in {' or '.join(VIDEO_FORMATS)}: {path}")
    try:
        import imageio.v2 as imageio
        if suffix == ".mp4":
            import imageio_ffmpeg  # noqa: F401
    except ImportError as exc:
        raise InputError(f"--video {suffix} needs imageio{' and imageio-ffmpeg' if suffix == '.mp4' else ''}: "
                         "pip install 'ism_robot[viz]'") from exc
    options = options or ReplayOptions()
    times = video_times(result, options, video_fps)
    with tempfile.TemporaryDirectory(prefix="ism-video-") as work, atomic_path(path, keep_suffix=True) as tmp:
        page_path = write_replay_html(result, Path(work, "replay.html"), options, package_dirs=package_dirs)
        if suffix == ".mp4":
            writer = imageio.get_writer(tmp, format="FFMPEG", fps=video_fps, codec="libx264", pixelformat="yuv420p",
                                        macro_block_size=16, ffmpeg_log_level="error")
        else:  # a GIF holds its frames until closed: half size keeps it small
            writer = imageio.get_writer(tmp, format="GIF", mode="I", duration=1000.0 / video_fps, loop=0)
        with writer:
            width, height = VIDEO_SIZE
            for done, png in enumerate(render_frames(page_path, times, width=width, height=height), start=1):
                frame = imageio.imread(png, format="PNG")[..., :3]
                writer.append_data(frame if suffix == ".mp4" else frame[::2, ::2])
                if on_frame is not None:
                    on_frame(done, len(times))
    return path


def inline(result: Result, options: ReplayOptions | None = None, *, height: int = 480,
           package_dirs: tuple[str, ...] | list = ()):
    """The replay for a notebook cell: the static page in an iframe ``srcdoc``.

    It needs no server, so it also works on remote kernels.
    """
    from IPython.display import HTML

    text = html.escape(replay_html(result, options, package_dirs=package_dirs), quote=True)
    with warnings.catch_warnings():
        # IPython suggests IFrame, which needs a URL; srcdoc is what makes this work remotely.
        warnings.filterwarnings("ignore", message="Consider using IPython.display.IFrame")
        return HTML(
            f'<iframe srcdoc="{text}" style="width: 100%; height: {height}px; border: none" '
            'sandbox="allow-scripts"></iframe>'
        )


def _interrupt(signum, frame):
    raise KeyboardInterrupt


def serve_live(result: Result, options: ReplayOptions | None = None, *, on_url=print, stop_after: float | None = None,
               readout=None, package_dirs: tuple[str, ...] | list = ()) -> None:
    """Serve the replay on a private meshcat server (:class:`~ism_robot.viz._meshcat_server.LiveServer`)
    until Ctrl-C (or ``stop_after`` s).

    This process plays it (:func:`play`); the page served colours the links by the active mode,
    and ``readout(t, mode)`` hears the time and mode of each frame. ``on_url`` gets the viewer's
    address (with its token), the server's pid and the colours' legend. The server process is
    always stopped before returning.
    """
    import meshcat

    from ._meshcat_server import LiveServer

    with LiveServer() as server:
        vis = meshcat.Visualizer(zmq_url=server.zmq_url)
        overlay: dict = {}
        scene = build_scene(vis, result, robot_of(result), options or ReplayOptions(), overlay, animate=False,
                            package_dirs=package_dirs)
        server.publish(_check_page_size(page("", overlay, connect=True)))
        on_url(server.url)
        on_url(f"meshcat server pid {server.pid}; Ctrl-C to stop")
        on_url(LEGEND)
        deadline = None if stop_after is None else time.monotonic() + stop_after
        # A kill stops as cleanly as Ctrl-C; a caller's own SIGTERM handler (the CLI's: exit 143)
        # is kept, and what it raises goes on to it once the server is stopped.
        own = signal.getsignal(signal.SIGTERM) in (signal.SIG_DFL, None)
        previous = signal.signal(signal.SIGTERM, _interrupt) if own else None
        try:
            play(vis, scene, result, stop=lambda: deadline is not None and time.monotonic() >= deadline,
                 readout=readout)
        except KeyboardInterrupt as exc:
            if type(exc) is not KeyboardInterrupt:  # the caller's termination, not the Ctrl-C that ends the replay
                raise
        finally:
            if own:
                signal.signal(signal.SIGTERM, previous)
