"""A controller you can put in your own loop: one call per control tick, with safety checks.

Users drive their own simulator or a robot's torque interface (1 kHz, say)::

    loop = tf.ControlLoop.from_defaults("panda")      # what `simulate --robot panda` builds
    loop.reset()
    while running:
        q, qd = read_joint_state()
        tau = loop(q, qd, t)                          # joint torques, order loop.joint_names
        send_torque(tau)

Each tick the loop samples the reference at ``t``, takes the end-effector measurement (the
user's, or by default the one the controller's model computes from ``q, qd``), runs the
control law, applies the torque clamp and the optional torque-rate limit, and checks that
everything it read and everything it returns is finite. A tick whose time goes backwards,
repeats, or jumps by more than ``max_gap_periods`` control periods is refused: on a real
robot a stale or repeated state is a fault, not a command.

Two engines compute the same tick (to 1e-12 relative): ``"python"`` calls the controller's
:meth:`~taskspace_fsmc.controllers.TaskSpaceController.compute`; ``"compiled"`` makes one C++
call per tick (``taskspace_fsmc._kernel.Tick``: the checks, the built-in references, the model
terms, the control law shared with the compiled rollouts, the posture and the limits).
``engine="auto"`` (default) takes the compiled one when the kernel is built and the
controller's class names a compiled law (``kernel_law``).
"""

from __future__ import annotations

import math
from dataclasses import replace
from typing import Any

import numpy as np

from taskspace_fsmc.controllers.base import ControlCommand, TaskSpaceController
from taskspace_fsmc.errors import (
    ControlLoopInputError,
    EngineUnavailableError,
    InvalidParameterError,
    NonFiniteError,
    TickTimingError,
)
from taskspace_fsmc.model import TaskMeasurement
from taskspace_fsmc.references import Reference
from taskspace_fsmc.validation import all_finite, limit_vector, positive


def task_measurement(position, rotation=None, twist=None) -> TaskMeasurement:
    """A sensed end-effector, in the world frame, for :meth:`ControlLoop.__call__`.

    Args:
        position: the task frame's origin in the world (m), 3 numbers.
        rotation: its orientation, a 3 x 3 rotation matrix (world from frame); None means
            identity and is allowed for position-only tasks, which never read it.
        twist: its spatial velocity at the frame's origin, world-aligned: [vx, vy, vz] (m/s)
            or [vx, vy, vz, wx, wy, wz] (m/s, rad/s); None means at rest.

    Raises:
        ControlLoopInputError: a shape is wrong or a value is not finite.
    """
    p = _finite_array("measurement position", position, (3,))
    R = np.eye(3) if rotation is None else _finite_array("measurement rotation", rotation,
                                                          (3, 3))
    if rotation is not None and not np.allclose(R @ R.T, np.eye(3), atol=1e-6):
        raise ControlLoopInputError(
            f"measurement rotation must be a rotation matrix (R R^T = I to 1e-6), got "
            f"{R.tolist()}")
    if twist is None:
        v = np.zeros(6)
    else:
        v = np.asarray(twist, dtype=float)
        if v.shape == (3,):
            v = np.concatenate([v, np.zeros(3)])
        v = _finite_array("measurement twist", v, (6,))
    return TaskMeasurement(p, R, v)


def _float_array(name: str, value: Any, shape: tuple[int, ...]) -> np.ndarray:
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ControlLoopInputError(f"{name} must be numbers, got {value!r}") from None
    if arr.shape != shape:
        raise ControlLoopInputError(f"{name} must have shape {shape}, got {arr.shape}")
    return arr


def _finite_array(name: str, value: Any, shape: tuple[int, ...]) -> np.ndarray:
    arr = _float_array(name, value, shape)
    if not all_finite(arr):
        raise ControlLoopInputError(f"{name} must be finite, got {arr.tolist()}")
    return arr


def _finite_state(q: Any, qd: Any, nq: int, nv: int) -> tuple[np.ndarray, np.ndarray]:
    """(q, qd) as float arrays of the model's sizes, both finite: one check for the two,
    the culprit named only when it fails."""
    q, qd = _float_array("q", q, (nq,)), _float_array("qd", qd, (nv,))
    if not all_finite(q, qd):
        _finite_array("q", q, (nq,))
        _finite_array("qd", qd, (nv,))
    return q, qd


class ControlLoop:
    """Per-tick use of a task-space controller: ``tau = loop(q, qd, t)``.

    Args:
        controller: any :class:`~taskspace_fsmc.controllers.TaskSpaceController` (it holds
            the model the controller believes in).
        reference: the desired trajectory; ``reference.sample(t).x`` is the desired task
            vector at time t (s).
        dt: the control period the loop is called at (s); it sizes the timing checks and the
            torque-rate limit.
        torque_limit: |tau| bound per joint (N m), a number or one per joint; None: the
            controller's own limit only.
        torque_rate_limit: |d tau / dt| bound per joint (N m/s), applied between consecutive
            ticks (real drives have one: Franka's is 1,000 N m/s); None: none.
        max_gap_periods: a tick more than this many periods after the previous one raises.
        engine: "auto" (default: compiled when available), "python" or "compiled" (raises
            EngineUnavailableError when the kernel is not built or the controller has no
            compiled law). The compiled engine copies the controller's gains, limits and
            posture settings when the loop is built.

    Attributes:
        joint_names: the order of q, qd and the returned torque.
        command: the last tick's full :class:`ControlCommand` (u after every limit).
        engine: the engine that runs the ticks, "python" or "compiled".
        q0: a start configuration when built by :meth:`from_defaults`, else None.
    """

    def __init__(self, controller: TaskSpaceController, reference: Reference, *,
                 dt: float = 1e-3, torque_limit=None, torque_rate_limit=None,
                 max_gap_periods: float = 10.0, engine: str = "auto"):
        model = controller.model
        if reference.dim != model.n_axes:
            raise ControlLoopInputError(
                f"reference has {reference.dim} axes but the controller's task {model.axes} "
                f"has {model.n_axes}")
        self.controller = controller
        self.reference = reference
        self.dt = positive("dt", dt)
        self.max_gap_periods = positive("max_gap_periods", max_gap_periods)
        self.torque_limit = limit_vector("torque_limit", torque_limit, model.nv)
        self.torque_rate_limit = limit_vector("torque_rate_limit", torque_rate_limit, model.nv)
        self.joint_names = tuple(model.joint_names)
        self._nv = model.nv
        self.q0: np.ndarray | None = None
        self._command: ControlCommand | None = None
        self._t_last: float | None = None
        self._u_last: np.ndarray | None = None
        self.engine = _choose_engine(engine, controller)
        self._tick: Any = None
        self._tick_samples_reference = False
        self._ticked = False
        self._law_command: tuple[ControlCommand, np.ndarray] | None = None
        if self.engine == "compiled":
            from taskspace_fsmc.simulation import compiled

            self._tick, self._tick_samples_reference = compiled.control_tick(
                controller, reference, dt=self.dt, max_gap_periods=self.max_gap_periods,
                torque_limit=self.torque_limit, torque_rate_limit=self.torque_rate_limit)

    @property
    def command(self) -> ControlCommand | None:
        """The last tick's full :class:`ControlCommand` (None before the first tick)."""
        if self._command is None and self._ticked:
            if self._tick is not None:
                self._command = ControlCommand(**self._tick.command())
            elif self._law_command is not None:  # on demand: replace() costs as much as a law
                cmd, u = self._law_command
                self._command = replace(cmd, u=u) if u is not cmd.u else cmd
        return self._command

    @classmethod
    def from_defaults(cls, robot: str, **overrides: Any) -> ControlLoop:
        """Exactly what ``taskspace-fsmc simulate --robot ROBOT`` builds with the same options.

        ``overrides`` are fields of :class:`taskspace_fsmc.experiment.ExperimentSpec`
        (``task``, ``controller``, ``gains``, ``perturbation``, ``q0``, ``radius_m``,
        ``period_s``, ``dt_s``, ``frame``, ``trajectory``, ...), plus the loop's own
        ``torque_limit``, ``torque_rate_limit``, ``max_gap_periods`` and ``engine``. The
        loop's ``q0`` is the start configuration simulate would use, ``reference`` its
        trajectory, ``dt`` its control period; the controller's model is the estimate
        simulate gives the controller.
        """
        from taskspace_fsmc import experiment
        from taskspace_fsmc.controllers import controller_class

        loop_options = {k: overrides.pop(k) for k in
                        ("torque_limit", "torque_rate_limit", "max_gap_periods", "engine")
                        if k in overrides}
        spec = replace(experiment.ExperimentSpec(robot=robot), **overrides)
        setup = experiment.prepare(spec)
        controller = controller_class(spec.controller)(setup.estimate, setup.gains)
        loop = cls(controller, setup.reference, dt=setup.spec.dt_s, **loop_options)
        loop.q0 = setup.start.q
        return loop

    def reset(self) -> None:
        """Start a new run: forget the controller's captured posture and the last tick."""
        self.controller.reset()
        self._command = None
        self._t_last = None
        self._u_last = None
        self._ticked = False
        if self._tick is not None:
            self._tick.reset()

    def __call__(self, q, qd, t: float, measurement: TaskMeasurement | None = None) -> np.ndarray:
        """Joint torques (N m, order :attr:`joint_names`) for the state at time ``t`` (s).

        ``measurement`` is the sensed end-effector (see :func:`task_measurement`: world
        frame, velocity at the task frame's origin); None computes it from (q, qd) with the
        controller's model.

        Raises:
            ControlLoopInputError: q, qd, t or the measurement is not finite or has the
                wrong shape.
            TickTimingError: t went backwards, repeated, or jumped by more than
                ``max_gap_periods`` periods since the previous tick.
            NonFiniteResultError: the control law's command overflowed (gains or errors
                too large for floating point).

        A tick refused for its input or its time changes nothing: the next one is computed
        as if it had not come.
        """
        tick = self._tick
        if tick is not None:  # the compiled engine, inline: a Python call costs ~0.1 us
            if type(t) is not float:
                t = _time_value(t)
            if measurement is not None or not self._tick_samples_reference:
                # handed over before the step, so q and qd must not be refused after it
                q, qd = _finite_state(q, qd, self.controller.model.nq, self._nv)
                if measurement is not None:
                    self._hand_over_measurement(measurement)
                if not self._tick_samples_reference:
                    self._sample_for_tick(t)
            self._command = None
            u = np.empty(self._nv)
            try:  # the checks of the Python path, in C++; q, qd read in place
                tick.step(q, qd, t, u)
            except TypeError:  # not 1-D float64 arrays: convert (or refuse) and call again
                tick.step(_finite_array("q", q, (self.controller.model.nq,)),
                          _finite_array("qd", qd, (self._nv,)), t, u)
            self._ticked = True
            return u
        model = self.controller.model
        q, qd = _finite_state(q, qd, model.nq, model.nv)
        t = self._check_time(t)
        if measurement is not None:  # None: the controller measures with its own model
            _check_measurement(measurement)
        # dt: the controller's own torque-rate limit and anti-windup decay act per period,
        # as in simulate
        cmd = self.controller.compute(q, qd, measurement, self.reference.sample(t), dt=self.dt)
        u = cmd.u
        if self.torque_rate_limit is not None and self._u_last is not None:
            step = self.torque_rate_limit * (t - self._t_last)  # type: ignore[operator]
            u = u.clip(self._u_last - step, self._u_last + step)
        if self.torque_limit is not None:
            u = u.clip(-self.torque_limit, self.torque_limit)
        if not all_finite(u):
            raise ControlLoopInputError(
                f"the controller returned a non-finite torque {u.tolist()} at t = {t} s from "
                f"q = {q.tolist()}, qd = {qd.tolist()}; the state is outside what its model "
                "can handle")
        self._command, self._law_command, self._ticked = None, (cmd, u), True
        self._t_last, self._u_last = t, u
        return u.copy()

    def _hand_over_measurement(self, measurement: TaskMeasurement) -> None:
        _check_measurement(measurement)
        self._tick.set_measurement(
            np.ascontiguousarray(measurement.position, dtype=float),
            np.ascontiguousarray(measurement.rotation, dtype=float).reshape(-1),
            np.ascontiguousarray(measurement.velocity, dtype=float))

    def _sample_for_tick(self, t: float) -> None:
        ref = self.reference.sample(t)
        for name, value in (("x", ref.x), ("xdot", ref.xdot), ("xddot", ref.xddot),
                            ("rotation", ref.rotation)):
            if value is not None and not np.all(np.isfinite(value)):
                raise NonFiniteError(f"compute(): reference {name} must be finite, got "
                                     f"{np.asarray(value).tolist()}")
        rotation = (np.empty(0) if ref.rotation is None
                    else np.ascontiguousarray(ref.rotation, dtype=float).reshape(-1))
        self._tick.set_sample(*(np.ascontiguousarray(v, dtype=float)
                                for v in (ref.x, ref.xdot, ref.xddot)), rotation)

    def _check_time(self, t: Any) -> float:
        t = _time_value(t)
        if not math.isfinite(t):
            raise ControlLoopInputError(f"t must be finite, got {t}")
        last = self._t_last
        if last is not None:
            if t < last:
                raise TickTimingError(f"t went backwards: {t} s after {last} s; call reset() "
                                      "to start a new run")
            if t == last:
                raise TickTimingError(f"t = {t} s repeats the previous tick: a stale state")
            if t - last > self.max_gap_periods * self.dt:
                raise TickTimingError(
                    f"t jumped by {t - last:.6g} s, more than max_gap_periods = "
                    f"{self.max_gap_periods:g} periods of {self.dt:g} s; call reset() to "
                    "start a new run")
        return t


def _time_value(t: Any) -> float:
    """t as a float, refusing what is not a number of seconds (finiteness is checked next)."""
    if isinstance(t, (bool, np.bool_)):
        raise ControlLoopInputError(f"t must be a number of seconds, got {t!r}")
    try:
        return float(t)
    except (TypeError, ValueError):
        raise ControlLoopInputError(f"t must be a number of seconds, got {t!r}") from None


def _choose_engine(engine: str, controller: TaskSpaceController) -> str:
    """"python" or "compiled" for the loop's engine option (as simulate's engine=)."""
    from taskspace_fsmc.simulation import compiled
    from taskspace_fsmc.simulation.settings import ENGINES

    if engine not in ENGINES:
        raise InvalidParameterError(f"engine {engine!r} is not known; choose one of {ENGINES}")
    if engine == "python":
        return "python"
    reason = compiled.unsupported_reason(controller.model, controller)
    if reason is None:
        return "compiled"
    if engine == "compiled":
        raise EngineUnavailableError(f"engine='compiled' cannot run this loop: {reason}")
    return "python"


def _check_measurement(m: Any) -> None:
    if not isinstance(m, TaskMeasurement):
        raise ControlLoopInputError(
            f"measurement must be a TaskMeasurement (see task_measurement()), got "
            f"{type(m).__name__}")
    _finite_array("measurement position", m.position, (3,))
    _finite_array("measurement rotation", m.rotation, (3, 3))
    _finite_array("measurement velocity", m.velocity, (6,))

