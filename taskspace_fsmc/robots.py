"""Loading robots: by name in ``robots/``, by URDF path, or by example-robot-data name.

A :class:`Robot` is a Pinocchio model plus what the toolkit needs to control it in the task
space: the default end-effector frame, the task axes, and a home configuration. Robots in
``robots/`` may ship the controller's estimated model as a second URDF (the paper's arm does).

For a URDF given by path the defaults come from the arm itself:

- frame: the frame farthest from the last joint of the longest chain (the tip);
- task axes (:func:`default_axes`): from the rank of the frame's Jacobian over a few seeded
  configurations inside the joint limits. A spatial arm gets x, y, z; a planar arm the two
  position axes of its plane (a 1-joint arm one axis), plus the rotation about the plane's
  normal when it has a joint to spare (a 3-joint planar arm: x, z, ry);
- home: none; :mod:`taskspace_fsmc.start` chooses one for the run.

Joints: continuous joints take one angle (:mod:`taskspace_fsmc.joints`); ``locked_joints``
fixes joints at given values (the model is reduced); a <mimic> joint and the joint it follows
are locked together, the mimic at multiplier * value + offset, because Pinocchio's forward
dynamics (ABA) cannot simulate mimic joints (a mimic group on the end-effector's chain is
refused). Floating, planar and other free root joints are refused: the toolkit needs a fixed
base.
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

from taskspace_fsmc.errors import (
    InvalidParameterError,
    RobotNotFoundError,
    TaskAxesError,
    UrdfError,
)
from taskspace_fsmc.inputs import MAX_URDF_BYTES, read_bounded
from taskspace_fsmc.joints import (
    FREE_BASE_JOINTS,
    angle_limits,
    joint_names,
    to_angles,
    to_configuration,
)
from taskspace_fsmc.model import (
    AXIS_INDEX,
    TaskSpaceModel,
    check_inertia,
    frame_jacobian,
    parse_axes,
)
from taskspace_fsmc.urdf import Mimic, capture_native_stderr, check_urdf, locate, mimic_joints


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
        home_q: a configuration to start from (Pinocchio's q, rad), or None: none is given
            (a URDF by path without robot.json); the run chooses one
            (:func:`taskspace_fsmc.start.choose_start`).
        package_dirs: folders that resolve ``package://`` mesh paths.
        locked_joints: joints held fixed, with their values (rad or m), mimic joints included.
        home_source: where ``home_q`` comes from ("robot.json", "registry"), None without one.
    """

    name: str
    model: pin.Model
    urdf_path: Path
    frame: str
    task_axes: tuple[str, ...]
    home_q: np.ndarray | None
    package_dirs: tuple[str, ...] = field(default=())
    locked_joints: dict[str, float] = field(default_factory=dict)
    home_source: str | None = None

    @property
    def nq(self) -> int:
        return self.model.nq

    @property
    def joint_names(self) -> list[str]:
        """The moving joints, in the order of user coordinates (``--q0``)."""
        return joint_names(self.model)

    def configuration(self, angles, what: str = "q0") -> np.ndarray:
        """Pinocchio's q from one value per moving joint (continuous joints: one angle)."""
        return to_configuration(self.model, angles, what)

    def angles(self, q: np.ndarray) -> np.ndarray:
        """One value per moving joint from Pinocchio's q."""
        return to_angles(self.model, q)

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
    locked_joints: dict[str, float] | None = None,
    allow_nonphysical_inertia: bool = False,
) -> Robot:
    """Load an arm.

    Args:
        name_or_path: a folder name in ``robots/`` (e.g. ``"two_link"``), a path to a URDF
            file, or an example-robot-data arm (``"ur5"``, ``"panda"``, ...).
        frame: end-effector frame; defaults to the robot's own (by path: the tip of the
            longest chain).
        estimated: load the controller's estimated model (robots/ entries that ship one).
        locked_joints: joint name -> value (rad, m) to hold fixed, e.g. a gripper's
            ``{"finger_joint1": 0.02}``; the model is reduced to the other joints.
        allow_nonphysical_inertia: load a URDF whose link inertias no rigid body has
            (:class:`~taskspace_fsmc.errors.NonPhysicalInertiaError` otherwise).

    Raises:
        RobotNotFoundError: nothing matches ``name_or_path``.
        UrdfError: the URDF is missing or malformed, has a free base, or a mimic joint on
            the end-effector's chain.
        FrameNotFoundError: ``frame`` is not in the model.
        InvalidParameterError: a locked joint does not exist or its value is out of limits.
    """
    key = str(name_or_path)
    local = ROBOTS_DIR / key / "robot.json"
    locks = dict(locked_joints or {})
    options = {"allow_nonphysical_inertia": allow_nonphysical_inertia}
    if local.is_file():
        source = _load_local(local, estimated, options)
    elif key.lower() in EXAMPLE_ROBOTS:
        if estimated:
            raise InvalidParameterError(
                f"robot {key!r} ships no estimated model; estimated=True is allowed only for "
                f"robots/ entries that have one ({_local_with_estimate()})"
            )
        source = _load_example_robot(key.lower(), options)
    elif key.endswith((".urdf", ".xml")) or Path(key).is_file():
        if estimated:
            raise InvalidParameterError(
                "estimated=True needs a robots/ entry with an estimated URDF; "
                f"for a plain URDF path ({key}) pass the estimated URDF's path instead"
            )
        source = _load_urdf_path(Path(key), options)
    else:
        raise RobotNotFoundError(
            f"no robot named {key!r}: not in robots/, not an example-robot-data arm, not a file. "
            f"Known names: {', '.join(available_robots())}; or pass a path to a URDF file"
        )
    return _finish(source, frame, {**source.locks, **locks})


@dataclass
class _Source:
    """A parsed arm before its frame, locks and axes are settled."""

    robot: Robot  # frame/task_axes may be None-like placeholders for a URDF by path
    mimics: dict[str, Mimic]
    locks: dict[str, float]
    from_path: bool


def _finish(source: _Source, frame: str | None, locks: dict[str, float]) -> Robot:
    robot, full = source.robot, source.robot.model
    grouped = {n for m in source.mimics.values() for n in (m.joint, m.follows)}
    chosen = frame or robot.frame or default_frame(full, skip=grouped | set(locks))
    if frame is not None:
        TaskSpaceModel(full, chosen, "x")  # validates the name, listing the frames that exist
    locks = _with_mimics(full, chosen, locks, source.mimics)
    model = _reduce(full, locks) if locks else full
    home = robot.home_q
    if home is not None and locks and len(home) != model.nq:
        home = _drop_locked(full, home, locks)
    axes = robot.task_axes or default_axes(model, chosen)
    return Robot(**{**robot.__dict__, "model": model, "frame": chosen, "task_axes": axes,
                    "home_q": home, "locked_joints": locks})


def _with_mimics(model: pin.Model, frame: str, locks: dict[str, float],
                 mimics: dict[str, Mimic]) -> dict[str, float]:
    """``locks`` plus every mimic group, each at its leader's value (given, else 0 within
    the limits); a mimic group on the frame's chain cannot be simulated and is refused."""
    names = set(joint_names(model))
    unknown = [n for n in locks if n not in names]
    if unknown:
        raise InvalidParameterError(
            f"cannot lock {', '.join(map(repr, unknown))}: not a moving joint of "
            f"{model.name!r}; joints that can be locked: {', '.join(sorted(names))}")
    lower, upper = angle_limits(model)
    index = {n: i for i, n in enumerate(joint_names(model))}
    for name, value in locks.items():
        i = index[name]
        if not (np.isfinite(value) and lower[i] - 1e-12 <= value <= upper[i] + 1e-12):
            raise InvalidParameterError(
                f"cannot lock {name!r} at {value}: outside its limits [{lower[i]:g}, "
                f"{upper[i]:g}]")
    out = dict(locks)
    chain = {model.names[j] for j in model.supports[model.frames[model.getFrameId(frame)]
                                                       .parentJoint]}
    for m in mimics.values():
        if m.joint not in names or m.follows not in names:
            continue
        if m.follows not in out:
            if {m.joint, m.follows} & chain:
                raise UrdfError(
                    f"joint {m.joint!r} mimics {m.follows!r} on the chain of frame {frame!r}; "
                    "Pinocchio's forward dynamics cannot simulate mimic joints, so lock it: "
                    f"locked_joints={{{m.follows!r}: VALUE}} (command line: --lock "
                    f"{m.follows}=VALUE), or choose a frame off that chain")
            i = index[m.follows]
            out[m.follows] = float(np.clip(0.0, lower[i], upper[i]))
        out[m.joint] = m.multiplier * out[m.follows] + m.offset
    return out


def _reduce(model: pin.Model, locks: dict[str, float]) -> pin.Model:
    index = {n: i for i, n in enumerate(joint_names(model))}
    values = np.zeros(model.nv)
    for name, value in locks.items():
        values[index[name]] = value
    reference = to_configuration(model, values, "locked_joints")
    reduced = pin.buildReducedModel(model, [model.getJointId(n) for n in locks], reference)
    reduced.gravity = model.gravity
    if reduced.nv == 0:
        raise InvalidParameterError(
            f"locking {', '.join(locks)} leaves no joint that moves; lock fewer joints")
    return reduced


def _drop_locked(model: pin.Model, q: np.ndarray, locks: dict[str, float]) -> np.ndarray:
    """A full configuration without the entries of the locked joints."""
    keep = [j for j in range(1, model.njoints) if model.names[j] not in locks]
    return np.concatenate([q[model.joints[j].idx_q:model.joints[j].idx_q + model.joints[j].nq]
                           for j in keep])


def _local_with_estimate() -> str:
    names = []
    for p in sorted(ROBOTS_DIR.iterdir()):
        spec = p / "robot.json"
        if spec.is_file() and "estimated_urdf" in json.loads(spec.read_text()):
            names.append(p.name)
    return ", ".join(names) or "none"


def build_model(urdf_path: Path, package_dirs: tuple[str, ...] = (), *,
                allow_nonphysical_inertia: bool = False) -> pin.Model:
    """Parse a URDF into a Pinocchio model; any problem with the file is a :class:`UrdfError`.

    The text is checked first (:func:`taskspace_fsmc.urdf.check_urdf`: well-formed XML, names,
    links that exist, one tree, finite numbers, inertias a body can have), so a mistake is
    reported with its line. What Pinocchio's parser still rejects is reported with the
    parser's own message. The model must have at least one joint that moves and a fixed base.
    """
    return _parse(Path(urdf_path), allow_nonphysical_inertia)[0]


def _parse(urdf_path: Path, allow_nonphysical_inertia: bool = False):
    """(model, mimic joints) of a URDF file; see :func:`build_model`."""
    urdf_path = Path(urdf_path)
    if not urdf_path.is_file():
        what = "is a folder, not a file" if urdf_path.is_dir() else "does not exist"
        raise UrdfError(f"URDF file not found: {urdf_path} {what}; pass the path of a .urdf "
                        f"file or a robot name ({', '.join(available_robots())})")
    try:
        data = read_bounded(urdf_path, MAX_URDF_BYTES, "URDF")  # a size limit (issue 16)
    except InvalidParameterError as exc:
        raise UrdfError(str(exc)) from None
    root = check_urdf(data, str(urdf_path), allow_nonphysical_inertia)
    for el in root.findall("joint"):
        if el.attrib.get("type") in ("floating", "planar"):
            raise UrdfError(
                f"URDF {urdf_path}: line {el.line}: joint {el.attrib['name']!r} is "
                f"{el.attrib['type']}: it lets the robot move freely, but the toolkit needs a "
                "fixed base (an arm bolted to the world); make the joint fixed, or remove it "
                "and its parent link")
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
    check_inertia(model, str(urdf_path))  # no singular or infinite inertia (issue 16)
    return model, mimic_joints(root)


def _parser_message(text: str) -> str:
    """The parser's error lines (urdfdom prints 'Error: ...' and 'at line N in file.cpp')."""
    lines = [ln.strip() for ln in text.splitlines() if ln.strip()]
    errors = [ln.removeprefix("Error:").strip() for ln in lines if ln.startswith("Error:")]
    return "; ".join(dict.fromkeys(errors)) if errors else ""


def _check_model(model: pin.Model, urdf_path: Path) -> None:
    for j in range(1, model.njoints):
        kind = model.joints[j].shortname()
        if kind in FREE_BASE_JOINTS:
            raise UrdfError(
                f"URDF {urdf_path}: joint {model.names[j]!r} is a {kind.removeprefix('JointModel')}"
                " joint, which lets the robot move freely in space; the toolkit needs a fixed "
                "base (an arm bolted to the world): make that joint fixed, or remove it")
    if model.nv == 0:
        raise UrdfError(f"URDF {urdf_path} has no joint that moves (only fixed joints); the "
                        "toolkit needs an arm with at least one revolute, continuous or "
                        "prismatic joint")
    for j in range(1, model.njoints):
        if not (np.all(np.isfinite(model.jointPlacements[j].homogeneous))
                and np.all(np.isfinite(model.inertias[j].toDynamicParameters()))):
            raise UrdfError(f"URDF {urdf_path}: joint {model.names[j]!r} has a non-finite "
                            "origin, mass or inertia; every number must be finite")


#: the keys robot.json may hold (README: "Adding an arm")
ROBOT_JSON_KEYS = ("description", "urdf", "estimated_urdf", "frame", "task_axes", "gravity",
                   "home_q", "locked_joints")


def _load_local(spec_path: Path, estimated: bool, options: dict) -> _Source:
    spec = json.loads(spec_path.read_text())
    unknown = sorted(set(spec) - set(ROBOT_JSON_KEYS))
    if unknown:
        raise InvalidParameterError(f"{spec_path}: unknown keys {', '.join(unknown)}; "
                                    f"robot.json may hold {', '.join(ROBOT_JSON_KEYS)}")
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
    model, mimics = _parse(urdf, **options)
    if "gravity" in spec:
        model.gravity.linear = np.asarray(spec["gravity"], dtype=float)
    locks = {str(k): float(v) for k, v in spec.get("locked_joints", {}).items()}
    home = None
    if "home_q" in spec:  # one value per joint of the URDF, locked ones included
        home = to_configuration(model, spec["home_q"], f"home_q of {spec_path}")
    axes = tuple(spec["task_axes"]) if "task_axes" in spec else ()
    robot = Robot(name=folder.name, model=model, urdf_path=urdf, frame=spec["frame"],
                  task_axes=axes, home_q=home, home_source="robot.json" if home is not None
                  else None)
    return _Source(robot, mimics, locks, from_path=False)


def _load_example_robot(name: str, options: dict) -> _Source:
    entry = EXAMPLE_ROBOTS[name]
    share = example_robot_data_share()
    urdf = share / "example-robot-data" / "robots" / entry.urdf
    model, mimics = _parse(urdf, **options)
    locks = {j: 0.0 for j in entry.locked_joints if model.existJointName(j)}
    full = np.zeros(model.nv)
    index = {n: i for i, n in enumerate(joint_names(model))}
    free = [n for n in joint_names(model) if n not in locks]
    full[[index[n] for n in free]] = entry.home_q
    robot = Robot(name=name, model=model, urdf_path=urdf, frame=entry.frame,
                  task_axes=("x", "y", "z"), home_q=to_configuration(model, full),
                  package_dirs=(str(share),), home_source="registry")
    return _Source(robot, mimics, locks, from_path=False)


def default_frame(model: pin.Model, skip: set[str] | frozenset[str] = frozenset()) -> str:
    """The tip: of the frames on the last joint of the longest chain, the farthest from it.

    Joints in ``skip`` (locked ones and mimic groups, which are locked) do not count: the
    tip of an arm with a gripper is on the wrist, not on a finger. When every such frame
    sits on the joint itself (a URDF without a tool frame, whose last joint would then not
    move it), a frame ``<body>_com`` at the last body's centre of mass is added and chosen.
    """
    moving = [j for j in range(1, model.njoints) if model.names[j] not in skip]
    depth = {j: sum(model.names[k] not in skip for k in model.supports[j]) for j in moving}
    deepest = max(moving, key=lambda j: (depth[j], j))
    data = model.createData()
    pin.framesForwardKinematics(model, data, pin.neutral(model))
    origin = data.oMi[deepest].translation
    best, far = model.frames[0].name, -1.0
    for i, f in enumerate(model.frames):
        if f.parentJoint != deepest:
            continue
        d = float(np.linalg.norm(data.oMf[i].translation - origin))
        if d >= far - 1e-12:
            best, far = f.name, max(d, far)
    com = model.inertias[deepest].lever
    if far < 1e-3 and np.linalg.norm(com) > 1e-3:
        body = next(i for i, f in enumerate(model.frames) if f.parentJoint == deepest)
        name = f"{model.frames[body].name}_com"
        if not model.existFrame(name):
            model.addFrame(pin.Frame(name, deepest, body, pin.SE3(np.eye(3), com),
                                     pin.FrameType.OP_FRAME))
        if _position_rank(model, name) > _position_rank(model, best):
            return name
    return best


def _position_rank(model: pin.Model, frame: str) -> int:
    """The generic rank of the frame's position Jacobian (the largest over seeded q)."""
    fid, data = model.getFrameId(frame), model.createData()
    return max(int(np.linalg.matrix_rank(frame_jacobian(model, data, q, fid)[:3], tol=1e-9))
               for q in sample_configurations(model, 6, seed=2))


def sample_configurations(model: pin.Model, count: int, seed: int = 0,
                          margin: float = 0.1) -> np.ndarray:
    """``count`` seeded configurations (Pinocchio's q) inside the joint limits, ``margin``
    of each range away from them; (-pi, pi) for unlimited revolute and continuous joints,
    +-0.5 m for unlimited prismatic ones."""
    lower, upper = _sampling_box(model, margin)
    rng = np.random.default_rng(seed)
    angles = rng.uniform(lower, upper, size=(count, model.nv))
    return np.array([to_configuration(model, a) for a in angles])


def _sampling_box(model: pin.Model, margin: float) -> tuple[np.ndarray, np.ndarray]:
    lower, upper = angle_limits(model)
    prismatic = np.zeros(model.nv, dtype=bool)
    for j in range(1, model.njoints):
        if model.joints[j].nv and model.joints[j].shortname().startswith(
                ("JointModelP", "JointModelPrismatic")):
            prismatic[model.joints[j].idx_v] = True
    span = np.where(prismatic, 0.5, np.pi)
    lower = np.where(np.isfinite(lower), lower, -span)
    upper = np.where(np.isfinite(upper), upper, span)
    pad = margin * (upper - lower)
    return lower + pad, upper - pad


def _subset_quality(Js: list[np.ndarray], rows: list[int]) -> float:
    """Median over configurations of sigma_min of the selected rows (m/rad)."""
    return float(np.median([np.linalg.svd(J[rows], compute_uv=False)[-1] for J in Js]))


def default_axes(model: pin.Model, frame: str, samples: int = 8) -> tuple[str, ...]:
    """The task axes the arm can move along, from its Jacobian over seeded configurations.

    The rank of the position rows stacked over ``samples`` configurations inside the limits
    says how many world directions the frame moves in: 3 (a spatial arm) gives x, y, z
    (or, with fewer joints, the nv axes best served); 2 (a planar arm) the two world axes
    that best span its plane, and, with a joint to spare, the rotation axes it turns about
    (a 3-joint planar arm in x-z: x, z, ry); 1 one axis. Among equally good subsets, the
    first in x, y, z order.
    """
    fid = model.getFrameId(frame)
    data = model.createData()
    Js = [frame_jacobian(model, data, q, fid)
          for q in sample_configurations(model, samples, seed=1)]
    stacked = np.hstack(Js)
    def rank(rows):  # noqa: E306
        sv = np.linalg.svd(stacked[rows], compute_uv=False)
        return int(np.sum(sv > 1e-8 * max(sv[0], 1e-300))) if sv.size else 0

    lin_rank = rank([0, 1, 2])
    k = min(lin_rank, model.nv)
    if k == 0:
        raise TaskAxesError(f"frame {frame!r} does not move with any joint of {model.name!r} "
                            "(its position never changes); choose a frame on a moving link")
    chosen = _best_rows([0, 1, 2], k, Js)
    spare = model.nv - k
    if lin_rank < 3 and spare > 0:
        rot_rank = rank([3, 4, 5])
        chosen += _best_rows([3, 4, 5], min(rot_rank, spare), Js, chosen)
    names = {v: n for n, v in AXIS_INDEX.items()}
    return tuple(names[r] for r in sorted(chosen))


def _best_rows(pool: list[int], k: int, Js: list[np.ndarray], fixed=()) -> list[int]:
    from itertools import combinations

    if k <= 0:
        return []
    best = max(combinations(pool, k),
               key=lambda c: (round(_subset_quality(Js, [*fixed, *c]), 9),
                              round(sum(float(np.linalg.norm(J[list(c)])) for J in Js), 9),
                              [-i for i in c]))
    return list(best)


def movable_axes(model: pin.Model, frame: str, samples: int = 8) -> tuple[str, ...]:
    """Every world axis (x, y, z, rx, ry, rz) the frame moves along at some configuration."""
    fid = model.getFrameId(frame)
    data = model.createData()
    J = np.hstack([frame_jacobian(model, data, q, fid)
                   for q in sample_configurations(model, samples, seed=1)])
    norms = np.linalg.norm(J, axis=1)
    names = {v: n for n, v in AXIS_INDEX.items()}
    return tuple(names[i] for i in range(6) if norms[i] > 1e-8 * max(norms.max(), 1e-300))


def check_task(model: pin.Model, frame: str, axes: tuple[str, ...]) -> None:
    """Refuse, before a run, a task the arm cannot do: more axes than joints, an axis the
    frame never moves along, or axes that stay dependent at every sampled configuration."""
    can = movable_axes(model, frame)
    hint = (f"the frame {frame!r} of {model.name!r} ({model.nv} joints) can move along "
            f"{', '.join(can) or 'no axis'}; the default is {','.join(default_axes(model, frame))}")
    if len(axes) > model.nv:
        raise TaskAxesError(f"task {','.join(axes)} has {len(axes)} axes but the arm has only "
                            f"{model.nv} joints; {hint}")
    stuck = [a for a in axes if a not in can]
    if stuck:
        raise TaskAxesError(f"task {','.join(axes)}: the arm cannot move along "
                            f"{', '.join(stuck)}; {hint}")
    fid = model.getFrameId(frame)
    data = model.createData()
    rows = [AXIS_INDEX[a] for a in axes]
    sv = max(np.linalg.svd(frame_jacobian(model, data, q, fid)[rows], compute_uv=False)[-1]
             for q in sample_configurations(model, 8, seed=1))
    if sv < 1e-8:
        raise TaskAxesError(f"task {','.join(axes)}: these axes cannot be moved independently "
                            f"at any configuration (singular everywhere); {hint}")


def _load_urdf_path(path: Path, options: dict) -> _Source:
    model, mimics = _parse(path, **options)
    robot = Robot(name=path.stem, model=model, urdf_path=path, frame="", task_axes=(),
                  home_q=None, package_dirs=_package_dirs(path))
    return _Source(robot, mimics, {}, from_path=True)


def _package_dirs(path: Path) -> tuple[str, ...]:
    """Folders that resolve package:// meshes: the URDF's own, and example-robot-data's
    share folder when the file lies under it."""
    dirs = [str(path.parent)]
    try:
        share = example_robot_data_share()
        if share in path.resolve().parents:
            dirs.append(str(share))
    except RobotNotFoundError:
        pass
    return tuple(dirs)
