"""One exception hierarchy for the package.

Every error derives from :class:`TaskspaceFsmcError` and, where it fits, from the matching
builtin, so ``except ValueError`` in user code still catches a bad gain.
"""

from __future__ import annotations


class TaskspaceFsmcError(Exception):
    """Root of every error raised by taskspace_fsmc."""


class InvalidParameterError(TaskspaceFsmcError, ValueError):
    """A user-supplied value (gain, bound, setting) is outside what is allowed."""


class ShapeError(InvalidParameterError):
    """An array has the wrong shape; the message gives the expected and the found shape."""


class RobotNotFoundError(TaskspaceFsmcError, LookupError):
    """A robot name matches no entry in robots/, no file, and no example-robot-data arm."""


class UrdfError(TaskspaceFsmcError, ValueError):
    """A URDF file is missing or cannot be parsed."""


class FrameNotFoundError(TaskspaceFsmcError, KeyError):
    """A frame name does not exist in the model; the message lists those that do."""

    def __str__(self) -> str:  # KeyError would quote the message
        return str(self.args[0]) if self.args else ""


class SimulationError(TaskspaceFsmcError, RuntimeError):
    """A closed-loop simulation had to stop; ``time`` says when (seconds)."""

    def __init__(self, message: str, time: float | None = None):
        super().__init__(message)
        self.time = time


class SimulationDivergedError(SimulationError):
    """The state grew beyond its bound or stopped being finite."""


class SingularConfigurationError(SimulationError):
    """The arm reached a configuration where the task Jacobian loses rank."""


class WorkerLostError(TaskspaceFsmcError, RuntimeError):
    """Worker processes kept dying while a batch ran, more often than the retries allow."""


class ResumeError(TaskspaceFsmcError):
    """A tuning run cannot be resumed from the folder it was pointed at."""


class CheckpointNotFoundError(ResumeError, FileNotFoundError):
    """The folder given to resume from holds no tuning checkpoint."""

    def __str__(self) -> str:  # OSError would prefix an errno
        return str(self.args[0]) if self.args else ""


class CheckpointExistsError(ResumeError, FileExistsError):
    """A new run would overwrite the checkpoint of an unfinished run in the same folder."""

    def __str__(self) -> str:  # OSError would prefix an errno
        return str(self.args[0]) if self.args else ""


class CheckpointMismatchError(ResumeError, ValueError):
    """The checkpoint is of another run: its settings differ from the ones given."""


class ResumeMismatchError(ResumeError, RuntimeError):
    """Replaying a checkpoint, the optimizer asked for points other than the journaled ones."""


class TrajectoryError(InvalidParameterError):
    """The reference cannot be followed; found before the run, at ``time`` (s) and ``point``.

    ``point`` holds the reference's task coordinates at that time (m, rad).
    """

    def __init__(self, message: str, time: float | None = None, point=None):
        super().__init__(message)
        self.time = time
        self.point = point


class WorkspaceError(TrajectoryError):
    """The reference leaves the arm's reachable workspace."""


class TrajectorySingularError(TrajectoryError):
    """Following the reference takes the arm through (or too near) a singular configuration."""


class JointLimitError(TrajectoryError):
    """Following the reference drives a joint of a non-redundant arm beyond its position limit.

    ``joint`` names the joint and ``limit`` is the limit it would pass (rad, m).
    """

    def __init__(self, message: str, time: float | None = None, point=None,
                 joint: str | None = None, limit: float | None = None):
        super().__init__(message, time=time, point=point)
        self.joint = joint
        self.limit = limit
