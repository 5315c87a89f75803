"""Model uncertainty for any URDF: the controller's estimated model, and plant-only effects.

:class:`ModelPerturbation` builds the estimated model from the true one by editing a copy of
the Pinocchio model (the natural place: inertias and joint placements are fields there);
:func:`write_perturbed_urdf` writes the same edit as a URDF file through yourdfpy, for
viewing or for other tools. :class:`PlantEffects` acts on the simulated plant only: joint
friction and the noise and delay of the task-space measurement.

Everything random is drawn from ``numpy.random.default_rng(seed)``, so a run repeats exactly.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import pinocchio as pin

from taskspace_fsmc.errors import InvalidParameterError
from taskspace_fsmc.model import TaskMeasurement
from taskspace_fsmc.validation import bounded, integer, known_keys, number


@dataclass(frozen=True)
class ModelPerturbation:
    """How the controller's model differs from the true arm (all links alike, then jittered).

    Attributes:
        mass_scale: every link mass (and its rotational inertia) times this factor.
        mass_jitter: each link's factor further times U(1 - j, 1 + j), seeded.
        inertia_scale: rotational inertias times this factor (on top of the mass scaling).
        com_shift_m: each link's centre of mass moved by a random vector of this length (m).
        length_scale: joint origins (link lengths) times this factor.
        payload_kg: an unknown payload at the end-effector frame: present in the *true* arm,
            absent from the estimate (use :meth:`true_model` for the plant).
        payload_offset_m: payload centre relative to the end-effector frame (m).
        seed: seed of the jitter and the com shifts.
    """

    mass_scale: float = 1.0
    mass_jitter: float = 0.0
    inertia_scale: float = 1.0
    com_shift_m: float = 0.0
    length_scale: float = 1.0
    payload_kg: float = 0.0
    payload_offset_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    seed: int = 0

    def __post_init__(self):
        bounded("mass_scale", self.mass_scale, strict=True)
        bounded("inertia_scale", self.inertia_scale, strict=True)
        bounded("length_scale", self.length_scale, strict=True)
        bounded("com_shift_m", self.com_shift_m)
        bounded("payload_kg", self.payload_kg)
        if not 0 <= number("mass_jitter", self.mass_jitter) < 1:
            raise InvalidParameterError(f"mass_jitter must be in [0, 1), got {self.mass_jitter}")
        offset = self.payload_offset_m
        if (not isinstance(offset, (tuple, list, np.ndarray)) or len(offset) != 3
                or not all(np.isfinite(number("payload_offset_m", v)) for v in offset)):
            raise InvalidParameterError(
                f"payload_offset_m must be three finite numbers (m), got {offset!r}")
        integer("seed", self.seed, 0)

    @classmethod
    def from_dict(cls, data: dict) -> ModelPerturbation:
        data = known_keys(cls, data, "the uncertainty settings", "uncertainty keys")
        if isinstance(data.get("payload_offset_m"), list):
            data["payload_offset_m"] = tuple(data["payload_offset_m"])
        return cls(**data)

    def to_dict(self) -> dict:
        return asdict(self)

    def _link_factors(self, model: pin.Model) -> tuple[np.ndarray, np.ndarray]:
        rng = np.random.default_rng(self.seed)
        n = model.njoints
        jitter = rng.uniform(1 - self.mass_jitter, 1 + self.mass_jitter, n)
        directions = rng.normal(size=(n, 3))
        directions /= np.maximum(np.linalg.norm(directions, axis=1, keepdims=True), 1e-12)
        return self.mass_scale * jitter, self.com_shift_m * directions

    def estimated_model(self, model: pin.Model) -> pin.Model:
        """A copy of ``model`` with the estimate's masses, inertias, centres and lengths."""
        est = pin.Model(model)
        factors, shifts = self._link_factors(model)
        for j in range(1, model.njoints):
            inertia = model.inertias[j]
            if inertia.mass <= 0:
                continue
            k = factors[j]
            est.inertias[j] = pin.Inertia(inertia.mass * k, inertia.lever + shifts[j],
                                          inertia.inertia * k * self.inertia_scale)
            placement = model.jointPlacements[j]
            est.jointPlacements[j] = pin.SE3(placement.rotation,
                                             placement.translation * self.length_scale)
        for f in range(len(model.frames)):  # fixed frames (the tool) scale with their links
            frame = est.frames[f]
            frame.placement = pin.SE3(frame.placement.rotation,
                                      frame.placement.translation * self.length_scale)
            est.frames[f] = frame
        return est

    def true_model(self, model: pin.Model, frame: str) -> pin.Model:
        """``model`` with the payload attached to ``frame``'s joint (the plant's truth)."""
        if self.payload_kg == 0:
            return model
        out = pin.Model(model)
        fr = model.frames[model.getFrameId(frame)]
        offset = fr.placement * pin.SE3(np.eye(3), np.asarray(self.payload_offset_m, float))
        # a small solid sphere of radius 3 cm: I = 2/5 m r^2
        inertia = pin.Inertia(self.payload_kg, np.zeros(3),
                              np.eye(3) * 0.4 * self.payload_kg * 0.03**2)
        out.appendBodyToJoint(fr.parentJoint, inertia, offset)
        return out


def write_perturbed_urdf(urdf_path: str | Path, perturbation: ModelPerturbation,
                         out_path: str | Path) -> Path:
    """Write the estimated arm as a URDF (yourdfpy): masses, inertias, origins edited.

    Link order follows the URDF, so the jitter differs from :meth:`estimated_model`'s joint
    order unless mass_jitter and com_shift_m are zero; the deterministic part is identical.
    """
    import yourdfpy

    from taskspace_fsmc.errors import UrdfError
    from taskspace_fsmc.io import atomic_write_text
    from taskspace_fsmc.urdf import check_urdf

    path = Path(urdf_path)
    if not path.is_file():
        raise UrdfError(f"URDF file not found: {path}; pass the path of an existing .urdf file")
    try:
        check_urdf(path.read_bytes(), str(path))
        urdf = yourdfpy.URDF.load(str(path), build_scene_graph=False, load_meshes=False)
    except UrdfError:
        raise
    except Exception as exc:  # noqa: BLE001 - yourdfpy raises lxml, value and key errors
        raise UrdfError(f"cannot parse URDF {path} with yourdfpy: {type(exc).__name__}: "
                        f"{str(exc).splitlines()[0] if str(exc) else ''}") from exc
    rng = np.random.default_rng(perturbation.seed)
    for link in urdf.robot.links:
        if link.inertial is None or link.inertial.mass is None:
            continue
        k = perturbation.mass_scale * rng.uniform(1 - perturbation.mass_jitter,
                                                  1 + perturbation.mass_jitter)
        shift = rng.normal(size=3)
        shift *= perturbation.com_shift_m / max(float(np.linalg.norm(shift)), 1e-12)
        link.inertial.mass = float(link.inertial.mass * k)
        link.inertial.inertia = np.asarray(link.inertial.inertia) * k * perturbation.inertia_scale
        origin = np.array(link.inertial.origin if link.inertial.origin is not None
                          else np.eye(4), dtype=float)
        origin[:3, 3] += shift
        link.inertial.origin = origin
    for joint in urdf.robot.joints:
        if joint.origin is not None:
            origin = np.array(joint.origin, dtype=float)
            origin[:3, 3] *= perturbation.length_scale
            joint.origin = origin
    text = urdf.write_xml_string()
    return atomic_write_text(out_path, text.decode() if isinstance(text, bytes) else text)


@dataclass(frozen=True)
class PlantEffects:
    """What the plant has and the controller's model lacks.

    Attributes:
        viscous: joint viscous friction (N m s/rad), tau_f = -viscous * qd.
        coulomb: joint Coulomb friction (N m), -coulomb * tanh(qd / coulomb_velocity): the
            tanh keeps the ODE smooth for RK4; it is within 1 % of sgn for |qd| > 2.6 times
            coulomb_velocity.
        coulomb_velocity: the tanh's velocity scale (rad/s), > 0.
        position_noise_m: standard deviation of white noise on the measured position (m).
        velocity_noise: standard deviation on the measured velocity (m/s, rad/s).
        rotation_noise_rad: standard deviation of a random rotation on the measured
            orientation (rad, per axis).
        delay_steps: the measurement reaches the controller this many control periods late.
        seed: seed of the noise.
    """

    viscous: float = 0.0
    coulomb: float = 0.0
    coulomb_velocity: float = 0.01
    position_noise_m: float = 0.0
    velocity_noise: float = 0.0
    rotation_noise_rad: float = 0.0
    delay_steps: int = 0
    seed: int = 0

    def __post_init__(self):
        for name in ("viscous", "coulomb", "position_noise_m", "velocity_noise",
                     "rotation_noise_rad"):
            bounded(name, getattr(self, name))
        bounded("coulomb_velocity", self.coulomb_velocity, strict=True)
        integer("delay_steps", self.delay_steps, 0)
        integer("seed", self.seed, 0)

    @classmethod
    def from_dict(cls, data: dict) -> PlantEffects:
        return cls(**known_keys(cls, data, "the plant settings", "plant keys"))

    def to_dict(self) -> dict:
        return asdict(self)

    @property
    def has_friction(self) -> bool:
        return self.viscous > 0 or self.coulomb > 0

    def friction_torque(self, qd: np.ndarray) -> np.ndarray:
        return -self.viscous * qd - self.coulomb * np.tanh(qd / self.coulomb_velocity)

    def sensor(self) -> TaskSensor:
        return TaskSensor(self)


class TaskSensor:
    """Noise and delay on the task-space measurement; one instance per run."""

    def __init__(self, effects: PlantEffects):
        self.effects = effects
        self.rng = np.random.default_rng(effects.seed)
        self.buffer: list[TaskMeasurement] = []

    def __call__(self, truth: TaskMeasurement) -> TaskMeasurement:
        e = self.effects
        position, rotation, velocity = truth.position, truth.rotation, truth.velocity
        if e.position_noise_m > 0:
            position = position + self.rng.normal(scale=e.position_noise_m, size=3)
        if e.velocity_noise > 0:
            velocity = velocity + self.rng.normal(scale=e.velocity_noise, size=6)
        if e.rotation_noise_rad > 0:
            rotation = pin.exp3(self.rng.normal(scale=e.rotation_noise_rad, size=3)) @ rotation
        measured = TaskMeasurement(position, rotation, velocity)
        if e.delay_steps == 0:
            return measured
        self.buffer.append(measured)
        if len(self.buffer) > e.delay_steps + 1:
            self.buffer.pop(0)
        return self.buffer[0]  # before the buffer fills, the oldest sample is held
