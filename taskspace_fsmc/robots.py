"""Loading robots: by name in ``robots/``, by URDF path, or by example-robot-data name.

A :class:`Robot` is a Pinocchio model plus what the toolkit needs to control it in the task
space: the default end-effector frame, the task axes, and a home configuration. Robots in
``robots/`` may ship the controller's estimated model as a second URDF (the paper's arm does).
"""

from __future__ import annotations

import json
import site
import sysconfig
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path

import numpy as np
import pinocchio as pin

from taskspace_fsmc.errors import InvalidParameterError, RobotNotFoundError, UrdfError
from taskspace_fsmc.inputs import MAX_URDF_BYTES, read_bounded
from taskspace_fsmc.model import TaskSpaceModel, check_inertia, parse_axes
from taskspace_fsmc.urdf import capture_native_stderr, check_urdf, locate


def _robots_dir() -> Path:
    """Where the robots/ entries are: the package data of an installed wheel, else the
    checkout's robots/ folder (a source checkout or an editable install)."""
    packaged = resources.files("taskspace_fsmc").joinpath("robots_data")
    if packaged.is_dir():
        return Path(str(packaged))
    return Path(__file__).resolve().parent.parent / "robots"


#: The folder of the robots/ entries (robot.json and URDFs per arm).
ROBOTS_DIR = _robots_dir()


@dataclass(frozen=True)
class ExampleRobotEntry:
    """An arm shipped by example-robot-data: where its URDF is and which frame is its tool."""

    urdf: str  # relative to .../share/example-robot-data/robots
    frame: str
    home_q: tuple[float, ...]  # a well-conditioned start, away from joint limits (rad)
    locked_joints: tuple[str, ...] = ()


_UR_HOME = (0.0, -1.2, 1.5, -1.9, -1.57, 0.0)

#: example-robot-data arms with a sensible default end-effector frame and start each.
EXAMPLE_ROBOTS: dict[str, ExampleRobotEntry] = {
    "ur5": ExampleRobotEntry("ur_description/urdf/ur5_robot.urdf", "tool0", _UR_HOME),
    "ur3": ExampleRobotEntry("ur_description/urdf/ur3_robot.urdf", "tool0", _UR_HOME),
    "ur10": ExampleRobotEntry("ur_description/urdf/ur10_robot.urdf", "tool0", _UR_HOME),
    "panda": ExampleRobotEntry(
        "panda_description/urdf/panda.urdf",
        "panda_hand",
        (0.0, -0.5, 0.0, -2.2, 0.0, 1.7, 0.8),
        ("panda_finger_joint1", "panda_finger_joint2"),
    ),
    "xarm7": ExampleRobotEntry("xarm_description/urdf/xarm7.urdf", "link_eef",
                               (0.0, 0.3, 0.0, 0.8, 0.0, 0.5, 0.0)),
}


@dataclass(frozen=True)
class Robot:
    """A loaded arm: its Pinocchio model and its task-space defaults.

    Attributes:
        name: registry name or file stem.
        model: the Pinocchio model (gravity already set).
        urdf_path: the URDF it came from.
        frame: default end-effector frame name.
        task_axes: default task axes, e.g. ("x", "z") for the planar arm.
        home_q: a configuration to start from (rad).
        package_dirs: folders that resolve ``package://`` mesh paths.
    """

    name: str
    model: pin.Model
    urdf_path: Path
    frame: str
    task_axes: tuple[str, ...]
    home_q: np.ndarray
    package_dirs: tuple[str, ...] = field(default=())

    @property
    def nq(self) -> int:
        return self.model.nq

    @property
    def effort_limits(self) -> np.ndarray:
        """Joint torque limits from the URDF (N m); inf where the URDF gives none."""
        limits = np.asarray(self.model.effortLimit, dtype=float).copy()
        limits[~(limits > 0)] = np.inf
        return limits

    def task_model(
        self, frame: str | None = None, axes: tuple[str, ...] | str | None = None
    ) -> TaskSpaceModel:
        """A task-space model of this arm for ``frame`` and ``axes`` (defaults: the robot's)."""
        return TaskSpaceModel(
            self.model,
            frame or self.frame,
            parse_axes(axes) if axes is not None else parse_axes(self.task_axes),
        )


def example_robot_data_share() -> Path:
    """The ``share`` folder that holds example-robot-data's robots (6.x ships no Python loader).

    Its URDFs say ``package://example-robot-data/...``, so this folder is also the package
    directory that resolves their meshes.
    """
    roots = dict.fromkeys([sysconfig.get_paths()["purelib"], *site.getsitepackages()])
    candidates = [Path(p) / "cmeel.prefix" / "share" for p in roots]
    for path in candidates:
        if (path / "example-robot-data" / "robots").is_dir():
            return path
    raise RobotNotFoundError(
        "example-robot-data is not installed (looked for example-robot-data/robots under "
        f"{', '.join(map(str, candidates))}); install it with: pip install example-robot-data"
    )


def available_robots() -> list[str]:
    """Names accepted by :func:`load_robot` besides file paths."""
    local = sorted(p.name for p in ROBOTS_DIR.iterdir() if (p / "robot.json").is_file())
    return local + sorted(EXAMPLE_ROBOTS)


def load_robot(
    name_or_path: str | Path,
    *,
    frame: str | None = None,
    estimated: bool = False,
) -> Robot:
    """Load an arm.

    Args:
        name_or_path: a folder name in ``robots/`` (e.g. ``"two_link"``), a path to a URDF
            file, or an example-robot-data arm (``"ur5"``, ``"panda"``, ...).
        frame: end-effector frame; defaults to the robot's own.
        estimated: load the controller's estimated model (robots/ entries that ship one).

    Raises:
        RobotNotFoundError: nothing matches ``name_or_path``.
        UrdfError: the URDF is missing or malformed.
        FrameNotFoundError: ``frame`` is not in the model.
    """
    key = str(name_or_path)
    local = ROBOTS_DIR / key / "robot.json"
    if local.is_file():
        robot = _load_local(local, estimated)
    elif key.lower() in EXAMPLE_ROBOTS:
        if estimated:
            raise InvalidParameterError(
                f"robot {key!r} ships no estimated model; estimated=True is allowed only for "
                f"robots/ entries that have one ({_local_with_estimate()})"
            )
        robot = _load_example_robot(key.lower())
    elif key.endswith((".urdf", ".xml")) or Path(key).is_file():
        if estimated:
            raise InvalidParameterError(
                "estimated=True needs a robots/ entry with an estimated URDF; "
                f"for a plain URDF path ({key}) pass the estimated URDF's path instead"
            )
        robot = _load_urdf_path(Path(key))
    else:
        raise RobotNotFoundError(
            f"no robot named {key!r}: not in robots/, not an example-robot-data arm, not a file. "
            f"Known names: {', '.join(available_robots())}; or pass a path to a URDF file"
        )
    if frame is not None:
        robot.task_model(frame, axes="x")  # validates the name, listing the frames that exist
        from_path = not local.is_file() and key.lower() not in EXAMPLE_ROBOTS
        task_axes = default_axes(robot.model, frame) if from_path else robot.task_axes
        robot = Robot(**{**robot.__dict__, "frame": frame, "task_axes": task_axes})
    return robot


def _local_with_estimate() -> str:
    names = []
    for p in sorted(ROBOTS_DIR.iterdir()):
        spec = p / "robot.json"
        if spec.is_file() and "estimated_urdf" in json.loads(spec.read_text()):
            names.append(p.name)
    return ", ".join(names) or "none"


def build_model(urdf_path: Path, package_dirs: tuple[str, ...] = ()) -> pin.Model:
    """Parse a URDF into a Pinocchio model; any problem with the file is a :class:`UrdfError`.

    The text is checked first (:func:`taskspace_fsmc.urdf.check_urdf`: well-formed XML, names,
    links that exist, one tree, finite numbers), so a mistake is reported with its line. What
    Pinocchio's parser still rejects is reported with the parser's own message. The model
    must have at least one joint that moves.
    """
    urdf_path = Path(urdf_path)
    if not urdf_path.is_file():
        what = "is a folder, not a file" if urdf_path.is_dir() else "does not exist"
        raise UrdfError(f"URDF file not found: {urdf_path} {what}; pass the path of a .urdf "
                        f"file or a robot name ({', '.join(available_robots())})")
    try:
        data = read_bounded(urdf_path, MAX_URDF_BYTES, "URDF")  # issue 16: a size limit
    except InvalidParameterError as exc:
        raise UrdfError(str(exc)) from None
    root = check_urdf(data, str(urdf_path))
    with capture_native_stderr() as native:
        try:
            model = pin.buildModelFromUrdf(str(urdf_path))
            failure = None
        except Exception as exc:  # noqa: BLE001 - the binding raises ValueError or RuntimeError
            failure = exc
    said = _parser_message(native[0] if native else "")
    if failure is not None:
        detail = said if said else str(failure).splitlines()[0]
        raise UrdfError(f"cannot parse URDF {urdf_path}: {locate(root, detail)}{detail} "
                        "(Pinocchio's URDF parser)") from failure
    if said:  # the parser complained but returned a model: part of the file was dropped
        raise UrdfError(f"invalid URDF {urdf_path}: {locate(root, said)}{said} (Pinocchio's "
                        "URDF parser)")
    _check_model(model, urdf_path)
    check_inertia(model, str(urdf_path))  # issue 16: no singular or infinite inertia
    return model


def _parser_message(text: str) -> str:
    """The parser's error lines (urdfdom prints 'Error: ...' and 'at line N in file.cpp')."""
    lines = [ln.strip() for ln in text.splitlines() if ln.strip()]
    errors = [ln.removeprefix("Error:").strip() for ln in lines if ln.startswith("Error:")]
    return "; ".join(dict.fromkeys(errors)) if errors else ""


def _check_model(model: pin.Model, urdf_path: Path) -> None:
    if model.nv == 0:
        raise UrdfError(f"URDF {urdf_path} has no joint that moves (only fixed joints); the "
                        "toolkit needs an arm with at least one revolute, continuous or "
                        "prismatic joint")
    for j in range(1, model.njoints):
        if not (np.all(np.isfinite(model.jointPlacements[j].homogeneous))
                and np.all(np.isfinite(model.inertias[j].toDynamicParameters()))):
            raise UrdfError(f"URDF {urdf_path}: joint {model.names[j]!r} has a non-finite "
                            "origin, mass or inertia; every number must be finite")


def _load_local(spec_path: Path, estimated: bool) -> Robot:
    spec = json.loads(spec_path.read_text())
    folder = spec_path.parent
    if estimated:
        if "estimated_urdf" not in spec:
            raise InvalidParameterError(
                f"robot {folder.name!r} ships no estimated model (no 'estimated_urdf' in "
                f"{spec_path}); robots with one: {_local_with_estimate()}"
            )
        urdf = folder / spec["estimated_urdf"]
    else:
        urdf = folder / spec["urdf"]
    model = build_model(urdf)
    if "gravity" in spec:
        model.gravity.linear = np.asarray(spec["gravity"], dtype=float)
    home = np.asarray(spec.get("home_q", pin.neutral(model)), dtype=float)
    return Robot(
        name=folder.name,
        model=model,
        urdf_path=urdf,
        frame=spec["frame"],
        task_axes=tuple(spec.get("task_axes", ("x", "y", "z"))),
        home_q=home,
    )


def _load_example_robot(name: str) -> Robot:
    entry = EXAMPLE_ROBOTS[name]
    share = example_robot_data_share()
    urdf = share / "example-robot-data" / "robots" / entry.urdf
    model = build_model(urdf)
    if entry.locked_joints:
        ids = [model.getJointId(j) for j in entry.locked_joints if model.existJointName(j)]
        model = pin.buildReducedModel(model, ids, pin.neutral(model))
    home = np.asarray(entry.home_q, dtype=float)
    return Robot(
        name=name,
        model=model,
        urdf_path=urdf,
        frame=entry.frame,
        task_axes=("x", "y", "z"),
        home_q=home,
        package_dirs=(str(share),),
    )


def default_axes(model: pin.Model, frame: str) -> tuple[str, ...]:
    """x, y, z for arms with 3+ joints; else the nv world axes the frame moves along most.

    Measured by the Jacobian's row norms at a fixed generic configuration, so a planar arm
    in the x-z plane gets ("x", "z").
    """
    if model.nv >= 3:
        return ("x", "y", "z")
    q = pin.neutral(model) + 0.37 * np.arange(1, model.nq + 1)
    data = model.createData()
    fid = model.getFrameId(frame)
    J = pin.computeFrameJacobian(model, data, q, fid, pin.LOCAL_WORLD_ALIGNED)[:3]
    best = np.argsort(-np.linalg.norm(J, axis=1), kind="stable")[: model.nv]
    return tuple("xyz"[i] for i in sorted(best))


def _load_urdf_path(path: Path) -> Robot:
    model = build_model(path)
    last_frame = model.frames[len(model.frames) - 1].name  # the tree's last frame: a tip
    return Robot(
        name=path.stem,
        model=model,
        urdf_path=path,
        frame=last_frame,
        task_axes=default_axes(model, last_frame),
        home_q=pin.neutral(model),
        package_dirs=(str(path.parent),),
    )
