"""Self-contained HTML animations of a simulation run, drawn by meshcat's viewer.

The page is meshcat's static export made without meshcat's server: this module lowers the
scene (objects, transforms, one animation) into meshcat's wire messages itself, packs each
with msgpack and embeds them, base64-encoded, beside the viewer script that the meshcat
package ships (``meshcat/viewer/dist/main.min.js``). The page replays them through
``viewer.handle_command_bytearray``. Nothing here imports meshcat's Python package (whose
import creates a ZeroMQ context and whose ``Visualizer`` starts a server that listens on
all interfaces): writing an animation opens no socket and starts no process, and the page
opens from ``file://`` with no network.

What is drawn: the arm's visual geometry from the URDF through Pinocchio's geometry model
(meshes as triangle meshes, primitives as primitives) or, for an arm without visuals such
as the paper's point-mass arm, a skeleton: a cylinder per link, a sphere per point mass. The
end effector carries a marker and a triad; the desired path is a dark line and the actual
path is traced in red as the animation plays.
"""

from __future__ import annotations

import base64
import html
import importlib.util
import json
import uuid
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pinocchio as pin
import umsgpack

from taskspace_fsmc.errors import InvalidParameterError, ShapeError
from taskspace_fsmc.io import atomic_write_text
from taskspace_fsmc.robots import Robot
from taskspace_fsmc.simulation import SimulationResult

#: scene paths the page exposes (tests and users read them through ``window.viewer``)
ROBOT_PATH = "/meshcat/robot"
EE_PATH = "/meshcat/robot/end_effector"
DESIRED_PATH = "/meshcat/paths/desired"
ACTUAL_PATH = "/meshcat/paths/actual"

LINK_COLOR = 0xE07B39
MASS_COLOR = 0x1F4E79
JOINT_COLOR = 0x444444
EE_COLOR = 0x2CA02C
DESIRED_COLOR = 0x202020
ACTUAL_COLOR = 0xD62728

_AXIS_INDEX = {"x": 0, "y": 1, "z": 2}
#: z-up world (Pinocchio) to y-up three.js world, as the viewer's scene root turns it
_Y_UP = np.array([[1.0, 0, 0], [0, 0, 1.0], [0, -1.0, 0]])
_CAMERA_FOV_DEG = 75.0  # the viewer's default PerspectiveCamera
_MSGPACK_FLOAT32 = 0x17  # msgpack extension codes the viewer decodes into typed arrays
_MSGPACK_UINT32 = 0x16


def viewer_script_path() -> Path:
    """The viewer script shipped in the meshcat package, found without importing meshcat."""
    spec = importlib.util.find_spec("meshcat")
    if spec is None or not spec.submodule_search_locations:
        raise ModuleNotFoundError("meshcat is not installed; install it with: pip install meshcat")
    for root in spec.submodule_search_locations:
        path = Path(root) / "viewer" / "dist" / "main.min.js"
        if path.is_file():
            return path
    raise FileNotFoundError(
        f"meshcat's viewer script viewer/dist/main.min.js is missing under "
        f"{list(spec.submodule_search_locations)}; reinstall meshcat")


# --- lowering: three.js JSON objects and meshcat commands as plain dicts -----------------


class _Ids:
    """Deterministic uuids, so the same run gives the same file byte for byte."""

    def __init__(self):
        self.count = 0

    def __call__(self) -> str:
        self.count += 1
        return str(uuid.UUID(int=self.count))


def _float32(array) -> umsgpack.Ext:
    return umsgpack.Ext(_MSGPACK_FLOAT32, np.ascontiguousarray(array, dtype="<f4").tobytes())


def _column_major(matrix: np.ndarray) -> list[float]:
    return [float(v) for v in np.asarray(matrix, dtype=float).flatten(order="F")]


def _material(ids: _Ids, kind: str, color: int, opacity: float = 1.0, **extra) -> dict:
    return {"uuid": ids(), "type": kind, "color": int(color), "opacity": float(opacity),
            "transparent": bool(opacity < 1.0), "side": 2, **extra}


def _object(ids: _Ids, kind: str, geometry: dict, material: dict,
            matrix: np.ndarray | None = None) -> dict:
    return {
        "metadata": {"version": 4.5, "type": "Object"},
        "geometries": [geometry],
        "materials": [material],
        "object": {"uuid": ids(), "type": kind, "geometry": geometry["uuid"],
                   "material": material["uuid"],
                   "matrix": _column_major(np.eye(4) if matrix is None else matrix)},
    }


def _buffer_geometry(ids: _Ids, points: np.ndarray, faces: np.ndarray | None = None) -> dict:
    data: dict[str, Any] = {"attributes": {"position": {"itemSize": 3, "type": "Float32Array",
                                        "array": _float32(points), "normalized": False}}}
    if faces is not None:
        data["index"] = {"itemSize": 1, "type": "Uint32Array", "normalized": False,
                         "array": umsgpack.Ext(_MSGPACK_UINT32, np.ascontiguousarray(
                             faces, dtype="<u4").tobytes())}
    return {"uuid": ids(), "type": "BufferGeometry", "data": data}


def _sphere(ids: _Ids, radius: float, color: int) -> dict:
    geometry = {"uuid": ids(), "type": "SphereGeometry", "radius": float(radius),
                "widthSegments": 24, "heightSegments": 16}
    return _object(ids, "Mesh", geometry, _material(ids, "MeshPhongMaterial", color))


def _cylinder_between(ids: _Ids, a, b, radius: float, color: int) -> dict | None:
    """A cylinder from point a to point b (three.js cylinders run along their y axis)."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    length = float(np.linalg.norm(b - a))
    if length < 1e-9:
        return None
    y = (b - a) / length
    helper = np.array([1.0, 0, 0]) if abs(y[0]) < 0.9 else np.array([0, 0, 1.0])
    x = np.cross(y, helper)
    x /= np.linalg.norm(x)
    M = np.eye(4)
    M[:3, :3] = np.column_stack([x, y, np.cross(x, y)])
    M[:3, 3] = (a + b) / 2
    geometry = {"uuid": ids(), "type": "CylinderGeometry", "radiusTop": float(radius),
                "radiusBottom": float(radius), "height": length, "radialSegments": 24}
    return _object(ids, "Mesh", geometry, _material(ids, "MeshPhongMaterial", color), M)


def _line(ids: _Ids, points: np.ndarray, color: int) -> dict:
    return _object(ids, "Line", _buffer_geometry(ids, points),
                   _material(ids, "LineBasicMaterial", color, linewidth=2))


def _set_object(path: str, obj: dict) -> dict:
    return {"type": "set_object", "path": path, "object": obj}


def _set_transform(path: str, M: np.ndarray) -> dict:
    return {"type": "set_transform", "path": path, "matrix": _column_major(M)}


def _set_property(path: str, key: str, value) -> dict:
    return {"type": "set_property", "path": path, "property": key, "value": value}


# --- what moves: poses of the robot's parts at the animation's frames -------------------


@dataclass
class _Part:
    """A scene node that moves rigidly: its path, its static shapes, its poses per frame."""

    path: str
    shapes: list[dict]
    poses: list[pin.SE3]


def _visual_parts(robot: Robot, geom_model, qs: np.ndarray, ids: _Ids) -> list[_Part]:
    """One part per visual geometry object of the URDF (meshes become triangle meshes)."""
    model = robot.model
    data, gdata = model.createData(), pin.GeometryData(geom_model)
    parts, kept = [], []
    for i, go in enumerate(geom_model.geometryObjects):
        shape = _geometry_shape(ids, go)
        if shape is not None:
            parts.append(_Part(f"{ROBOT_PATH}/visuals/{i:02d}_{_safe(go.name)}", [shape], []))
            kept.append(i)
    for q in qs:
        pin.forwardKinematics(model, data, q)
        pin.updateGeometryPlacements(model, data, geom_model, gdata)
        for part, i in zip(parts, kept, strict=True):
            part.poses.append(pin.SE3(gdata.oMg[i]))
    return parts


def _geometry_shape(ids: _Ids, go) -> dict | None:
    """A three.js object for one Pinocchio geometry object, or None if its type is unknown."""
    import coal

    geom = go.geometry
    rgba = np.clip(np.asarray(go.meshColor, dtype=float), 0.0, 1.0)
    color = int(rgba[0] * 255) << 16 | int(rgba[1] * 255) << 8 | int(rgba[2] * 255)
    if isinstance(geom, (coal.BVHModelBase, coal.ConvexBase)):
        if isinstance(geom, coal.BVHModelBase):
            points = np.asarray(geom.vertices(), dtype=float)
            tris = [geom.tri_indices(k) for k in range(geom.num_tris)]
        else:
            points = np.asarray(geom.points(), dtype=float)
            tris = [geom.polygons(k) for k in range(geom.num_polygons)]
        faces = np.array([[t[0], t[1], t[2]] for t in tris], dtype=np.uint32)
        return _object(ids, "Mesh", _buffer_geometry(ids, points, faces),
                       _material(ids, "MeshPhongMaterial", color, float(rgba[3])))
    R_y_to_z = np.array([[1.0, 0, 0, 0], [0, 0, -1, 0], [0, 1, 0, 0], [0, 0, 0, 1]])
    spec: tuple[dict[str, Any], np.ndarray | None]
    if isinstance(geom, coal.Sphere):
        spec = ({"type": "SphereGeometry", "radius": geom.radius, "widthSegments": 24,
                 "heightSegments": 16}, None)
    elif isinstance(geom, coal.Box):
        w, h, d = (2 * np.asarray(geom.halfSide)).tolist()
        spec = ({"type": "BoxGeometry", "width": w, "height": h, "depth": d}, None)
    elif isinstance(geom, (coal.Cylinder, coal.Capsule)):
        spec = ({"type": "CylinderGeometry", "radiusTop": geom.radius,
                 "radiusBottom": geom.radius, "height": 2 * geom.halfLength,
                 "radialSegments": 24}, R_y_to_z)
    elif isinstance(geom, coal.Cone):
        spec = ({"type": "CylinderGeometry", "radiusTop": 0.0, "radiusBottom": geom.radius,
                 "height": 2 * geom.halfLength, "radialSegments": 24}, R_y_to_z)
    else:
        return None
    geometry = {"uuid": ids(), **{k: (float(v) if isinstance(v, float) else v)
                                  for k, v in spec[0].items()}}
    return _object(ids, "Mesh", geometry,
                   _material(ids, "MeshPhongMaterial", color, float(rgba[3])), spec[1])


def _skeleton_parts(robot: Robot, frame_id: int, qs: np.ndarray, size: float,
                    ids: _Ids) -> list[_Part]:
    """Links as cylinders between joint origins, point masses as spheres, joints as balls."""
    model = robot.model
    data = model.createData()
    r_link, r_joint = 0.014 * size, 0.024 * size
    masses = [model.inertias[j].mass for j in range(1, model.njoints)]
    m_ref = max(masses) if masses and max(masses) > 0 else 1.0
    parts = []
    base = [_sphere(ids, r_joint * 1.4, JOINT_COLOR)]
    first = model.jointPlacements[1].translation if model.njoints > 1 else np.zeros(3)
    link = _cylinder_between(ids, np.zeros(3), first, r_link, LINK_COLOR)
    if link is not None:  # None for a first joint at the base's origin
        base.append(link)
    parts.append(_Part(f"{ROBOT_PATH}/base", base, []))
    ee_parent = model.frames[frame_id].parentJoint
    for j in range(1, model.njoints):
        shapes = [_sphere(ids, r_joint, JOINT_COLOR)]
        ends = [model.jointPlacements[c].translation for c in range(1, model.njoints)
                if model.parents[c] == j]
        if j == ee_parent:
            ends.append(model.frames[frame_id].placement.translation)
        for end in ends:
            cyl = _cylinder_between(ids, np.zeros(3), end, r_link, LINK_COLOR)
            if cyl is not None:
                shapes.append(cyl)
        inertia = model.inertias[j]
        if inertia.mass > 0:
            radius = 0.04 * size * (inertia.mass / m_ref) ** (1.0 / 3.0)
            mass = _sphere(ids, radius, MASS_COLOR)
            mass["object"]["matrix"] = _column_major(pin.SE3(np.eye(3), inertia.lever)
                                                     .homogeneous)
            shapes.append(mass)
        parts.append(_Part(f"{ROBOT_PATH}/joint_{j}_{_safe(model.names[j])}", shapes, []))
    for q in qs:
        pin.forwardKinematics(model, data, q)
        parts[0].poses.append(pin.SE3.Identity())
        for j in range(1, model.njoints):
            parts[j].poses.append(pin.SE3(data.oMi[j]))
    return parts


def _safe(name: str) -> str:
    return "".join(c if c.isalnum() or c in "_-." else "_" for c in name) or "unnamed"


def _track_pair(poses: list[pin.SE3], frames: np.ndarray) -> list[dict]:
    """Position and quaternion tracks, the quaternion's sign kept continuous."""
    pos = np.array([p.translation for p in poses])
    quat = np.array([pin.Quaternion(p.rotation).coeffs() for p in poses])  # x, y, z, w
    for k in range(1, len(quat)):
        if quat[k] @ quat[k - 1] < 0:
            quat[k] = -quat[k]
    times = _float32(frames)
    return [{"name": ".position", "type": "vector3", "times": times, "values": _float32(pos)},
            {"name": ".quaternion", "type": "quaternion", "times": times,
             "values": _float32(quat)}]


# --- the page ----------------------------------------------------------------------------


def _frame_indices(result: SimulationResult, fps: float) -> tuple[np.ndarray, float]:
    """Samples to show: every stride-th control tick (and the last), and the frame rate."""
    n = len(result.t)
    dt = float(result.t[1] - result.t[0]) if n > 1 else 1.0
    stride = max(1, int(round(1.0 / (fps * dt))))
    idx = np.arange(0, n, stride)
    if idx[-1] != n - 1:
        idx = np.append(idx, n - 1)
    return idx, 1.0 / (stride * dt)


def _frame_id(robot: Robot, frame: str | None) -> int:
    name = frame or robot.frame
    if not robot.model.existFrame(name):
        names = [f.name for f in robot.model.frames]
        raise InvalidParameterError(f"frame {name!r} is not in the model; frames: {names}")
    return robot.model.getFrameId(name)


def _ee_positions(robot: Robot, frame_id: int, qs: np.ndarray) -> tuple[np.ndarray, list]:
    model, data = robot.model, robot.model.createData()
    poses = []
    for q in qs:
        pin.framesForwardKinematics(model, data, q)
        poses.append(pin.SE3(data.oMf[frame_id]))
    return np.array([p.translation for p in poses]), poses


def _camera_commands(points: np.ndarray, plane_normal: np.ndarray | None) -> tuple[list, list]:
    """Commands and the orbit target (three.js world) that frame ``points`` (z up) in view."""
    lo, hi = points.min(axis=0), points.max(axis=0)
    center = (lo + hi) / 2
    radius = max(float(np.linalg.norm(hi - lo)) / 2, 0.05)
    if plane_normal is not None:  # look at the plane of motion, slightly from above
        n = plane_normal / np.linalg.norm(plane_normal)
        if n @ np.array([0.3, -1.0, 0.2]) < 0:
            n = -n
        direction = n + np.array([0.15, 0.0, 0.25])
    else:
        direction = np.array([1.0, -1.4, 0.8])
    direction /= np.linalg.norm(direction)
    distance = 1.15 * radius / np.sin(np.radians(_CAMERA_FOV_DEG) / 2)
    # The viewer turns the whole scene by -90 deg about x (three.js is y-up) and hangs the
    # camera under a node turned back by +90 deg, so the camera's position and its orbit
    # target are both given in three.js world coordinates: (x, y, z) -> (x, z, -y).
    local = _Y_UP @ (center + direction * distance)
    commands = [_set_property("/Cameras/default/rotated/<object>", "position",
                              [float(v) for v in local])]
    return commands, [float(v) for v in _Y_UP @ center]


def _plane_normal(points: np.ndarray) -> np.ndarray | None:
    """The normal of the points' best plane if they are (nearly) planar, else None."""
    centered = points - points.mean(axis=0)
    _, sv, vt = np.linalg.svd(centered, full_matrices=False)
    if sv[0] <= 0 or sv[-1] > 0.02 * sv[0]:
        return None
    return vt[-1]


def animation_html(
    result: SimulationResult,
    robot: Robot,
    *,
    fps: float = 30.0,
    title: str | None = None,
    frame: str | None = None,
    trace_segments: int = 60,
    max_path_points: int = 2000,
) -> str:
    """The animation page as a string (see :func:`write_animation`)."""
    if not (np.isfinite(fps) and fps > 0):
        raise InvalidParameterError(f"fps must be finite and > 0, got {fps!r}")
    if int(trace_segments) != trace_segments or trace_segments < 1:
        raise InvalidParameterError(f"trace_segments must be an integer >= 1, got "
                                    f"{trace_segments!r}")
    q = np.asarray(result.q, dtype=float)
    if q.ndim != 2 or q.shape[1] != robot.model.nq or q.shape[0] != len(result.t):
        raise ShapeError(f"result.q has shape {q.shape} but robot {robot.name!r} has nq = "
                         f"{robot.model.nq} and the result {len(result.t)} samples; pass the "
                         "robot the result was simulated on")
    frame_id = _frame_id(robot, frame)
    ids = _Ids()
    idx, fps_eff = _frame_indices(result, fps)
    frames = result.t[idx] * fps_eff  # key times in frames of the clip
    duration = float(result.t[idx[-1]])

    line_idx = np.unique(np.linspace(0, len(result.t) - 1, min(max_path_points, len(result.t)))
                         .round().astype(int))
    actual, _ = _ee_positions(robot, frame_id, q[line_idx])
    desired = actual.copy()  # position axes outside the task follow the actual path
    for col, axis in enumerate(result.axes):
        if axis in _AXIS_INDEX:  # orientation rows (rx, ry, rz) are not drawn
            desired[:, _AXIS_INDEX[axis]] = result.x_d[line_idx, col]
    ee_points, ee_poses = _ee_positions(robot, frame_id, q[idx])

    geom_model = pin.buildGeomFromUrdf(robot.model, str(robot.urdf_path), pin.GeometryType.VISUAL,
                                       package_dirs=list(robot.package_dirs))
    joint_points = np.array([pin.SE3(robot.model.jointPlacements[j]).translation
                             for j in range(robot.model.njoints)])
    size = float(np.sum(np.linalg.norm(joint_points, axis=1))
                 + np.linalg.norm(robot.model.frames[frame_id].placement.translation)) or 1.0
    if geom_model.ngeoms > 0:
        parts = _visual_parts(robot, geom_model, q[idx], ids)
    else:
        parts = _skeleton_parts(robot, frame_id, q[idx], size, ids)
    ee_size = 0.04 * size
    triad = np.array([[0, 0, 0], [1, 0, 0], [0, 0, 0], [0, 1, 0], [0, 0, 0], [0, 0, 1]]) * (
        2.5 * ee_size)
    triad_colors = np.array([[1, 0, 0], [1, 0, 0], [0, 0.7, 0], [0, 0.7, 0], [0, 0, 1],
                             [0, 0, 1]], dtype=float)
    triad_geometry = _buffer_geometry(ids, triad)
    triad_geometry["data"]["attributes"]["color"] = {
        "itemSize": 3, "type": "Float32Array", "array": _float32(triad_colors),
        "normalized": False}
    parts.append(_Part(EE_PATH, [
        _sphere(ids, 0.5 * ee_size, EE_COLOR),
        _object(ids, "LineSegments", triad_geometry,
                _material(ids, "LineBasicMaterial", 0xFFFFFF, vertexColors=2)),
    ], ee_poses))

    commands: list[dict] = []
    for part in parts:
        for k, shape in enumerate(part.shapes):
            commands.append(_set_object(f"{part.path}/shape_{k}", shape))
    commands.append(_set_object(DESIRED_PATH, _line(ids, desired, DESIRED_COLOR)))
    clips = [{"path": part.path, "clip": {"fps": fps_eff, "name": "default",
                                          "tracks": _track_pair(part.poses, frames)}}
             for part in parts]
    # the actual path appears piece by piece as the end effector draws it
    bounds = np.unique(np.linspace(0, len(line_idx) - 1, trace_segments + 1).round()
                       .astype(int))
    end_frame = float(frames[-1])
    for s in range(len(bounds) - 1):
        a, b = bounds[s], bounds[s + 1]
        seg_path = f"{ACTUAL_PATH}/segment_{s:03d}"
        commands.append(_set_object(seg_path, _line(ids, actual[a:b + 1], ACTUAL_COLOR)))
        shown = float(result.t[line_idx[b]] * fps_eff)
        keys = sorted({0.0: False, shown: True, end_frame: True}.items())
        clips.append({"path": seg_path, "clip": {"fps": fps_eff, "name": "default", "tracks": [
            {"name": ".visible", "type": "boolean",
             "keys": [{"time": t, "value": v} for t, v in keys]}]}})
    cam_points = np.vstack([desired, actual] + [np.array([p.translation for p in part.poses])
                                                for part in parts])
    cam_commands, target = _camera_commands(cam_points, _plane_normal(cam_points))
    commands += cam_commands
    commands.append({"type": "set_animation", "animations": clips,
                     "options": {"play": True, "repetitions": 1}, "path": ""})

    info = {
        "title": title or f"{result.controller} on {robot.name}",
        "robot": robot.name, "frame": robot.model.frames[frame_id].name,
        "controller": result.controller, "duration_s": duration, "fps": fps_eff,
        "n_frames": int(len(idx)), "end_effector_path": EE_PATH, "robot_path": ROBOT_PATH,
        "camera_target": target, "frame_times_s": [float(t) for t in result.t[idx]],
    }
    return _page(commands, info)


def _page(commands: list[dict], info: dict) -> str:
    viewer_js = viewer_script_path().read_text(encoding="utf-8")
    packed = [base64.b64encode(umsgpack.packb(c)).decode("ascii") for c in commands]
    title = html.escape(info["title"])
    info_json = json.dumps(info).replace("</", "<\\/")
    return f"""<!DOCTYPE html>
<html lang="en">
<head>
<meta charset="utf-8">
<title>{title}</title>
<style>
  body {{ margin: 0; font-family: system-ui, sans-serif; }}
  #meshcat-pane {{ width: 100vw; height: 100vh; overflow: hidden; }}
  #caption {{ position: absolute; left: 8px; bottom: 8px; padding: 4px 8px; font-size: 13px;
             background: rgba(255, 255, 255, 0.8); border-radius: 4px; }}
</style>
</head>
<body>
<div id="meshcat-pane"></div>
<div id="caption"><b>{title}</b> &mdash; {info['duration_s']:g} s;
desired path black, actual path red. Open Controls &rarr; Animations to play or seek.</div>
<script>
{viewer_js}
</script>
<script>
var viewer = new MeshCat.Viewer(document.getElementById("meshcat-pane"));
var TASKSPACE_FSMC_ANIMATION = {info_json};
(function () {{
  var commands = {json.dumps(packed)};
  for (var i = 0; i < commands.length; i++) {{
    var text = atob(commands[i]);
    var bytes = new Uint8Array(text.length);
    for (var k = 0; k < text.length; k++) bytes[k] = text.charCodeAt(k);
    viewer.handle_command_bytearray(bytes);
  }}
  var c = TASKSPACE_FSMC_ANIMATION.camera_target;
  viewer.controls.target.set(c[0], c[1], c[2]);
  viewer.set_dirty();
}})();
</script>
</body>
</html>
"""


def write_animation(
    result: SimulationResult,
    robot: Robot,
    path: str | Path,
    *,
    fps: float = 30.0,
    title: str | None = None,
    frame: str | None = None,
) -> Path:
    """Write ``result`` as one self-contained HTML animation that opens from ``file://``.

    Args:
        result: a run of :func:`~taskspace_fsmc.simulate`.
        robot: the arm it ran on (its URDF gives the meshes; arms without visuals get
            cylinders and spheres).
        path: the .html file to write (atomically).
        fps: frames per second of the animation (the run is subsampled to about this).
        title: caption and page title; defaults to "<controller> on <robot>".
        frame: the end-effector frame to mark (default: the robot's).

    Returns:
        The path written. No server is started and no port is opened.

    Raises:
        ShapeError: the result's joint dimension does not match the robot.
        InvalidParameterError: bad fps or an unknown frame.
    """
    return atomic_write_text(path, animation_html(result, robot, fps=fps, title=title,
                                                  frame=frame))
