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


class NonPhysicalInertiaError(UrdfError):
    """A link's inertia is one no rigid body has (not positive semi-definite, or principal
    moments that break the triangle inequality); the message names the link and its line."""


class TaskAxesError(InvalidParameterError):
    """A task the arm cannot do: more axes than joints, or axes its frame cannot move along;
    the message names the axes it can move."""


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


class ControlLoopInputError(InvalidParameterError):
    """A control tick was given (or produced) something it cannot use: a non-finite or
    misshapen state, time or measurement."""


class TickTimingError(TaskspaceFsmcError, ValueError):
    """A control tick's time went backwards, repeated, or jumped past the allowed gap."""


class EngineUnavailableError(InvalidParameterError):
    """engine="compiled" was asked for but the compiled kernel is not built or has no law for
    this controller (engine="auto" then runs Python)."""


class NonFiniteError(InvalidParameterError):
    """An input holds NaN or infinity where a finite number is needed."""


class NonFiniteResultError(TaskspaceFsmcError, FloatingPointError):
    """A computation on finite inputs gave NaN or infinity (an overflow, a singular model)."""


class ResourceLimitError(TaskspaceFsmcError, MemoryError):
    """The work asked for would need more memory (or a larger input) than is allowed.

    Raised before the work starts; the message gives the estimate and the limit.
    """


class InputTooLargeError(ResourceLimitError):
    """An input file is larger or deeper than the limit for its kind."""


class SavedRunError(TaskspaceFsmcError, ValueError):
    """A run folder (simulate's metrics.json and timeseries.npz) that cannot be read back:
    the message names the file and what is missing or wrong in it."""


class FolderLockedError(TaskspaceFsmcError, BlockingIOError):
    """Another live command holds the lock on the output folder; ``pid`` names it."""

    def __init__(self, message: str, pid: int | None = None):
        super().__init__(message)
        self.pid = pid

    def __str__(self) -> str:  # OSError would prefix an errno
        return str(self.args[0]) if self.args else ""


class OutputFolderError(TaskspaceFsmcError, PermissionError):
    """The output folder cannot be created or written (a file, read-only, no space)."""

    def __str__(self) -> str:  # OSError would prefix an errno
        return str(self.args[0]) if self.args else ""


class WorkerTimeoutError(WorkerLostError):
    """Workers stopped answering (stopped, hung) more often than the retries allow."""


class DaskConnectionError(TaskspaceFsmcError, ConnectionError):
    """The Dask scheduler cannot be reached, or its TLS files cannot be read."""

    def __str__(self) -> str:  # OSError would prefix an errno
        return str(self.args[0]) if self.args else ""


class CheckpointCorruptError(CheckpointMismatchError):
    """checkpoint.npz or tune_command.json is damaged: empty, truncated, or of wrong types."""


class AllEvaluationsFailedError(TaskspaceFsmcError, RuntimeError):
    """Every evaluation of a tuning run failed, so it has no best gains to report."""


class JointLimitError(TrajectoryError):
    """Following the reference drives a joint of a non-redundant arm beyond its position limit.

    ``joint`` names the joint and ``limit`` is the limit it would pass (rad, m).
    """

    def __init__(self, message: str, time: float | None = None, point=None,
                 joint: str | None = None, limit: float | None = None):
        super().__init__(message, time=time, point=point)
        self.joint = joint
        self.limit = limit


class BudgetWarning(UserWarning):
    """An optimizer's evaluation budget is too small for what it was asked to do: below the
    population (the run ends before its first generation is complete) or too small to pay
    for SAMBA's polish (it is skipped)."""
