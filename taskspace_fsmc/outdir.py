"""One writer per output folder: an OS lock, a writability check, and no leftover debris.

``simulate``, ``tune`` and ``reproduce`` open their ``--out`` folder through
:class:`OutputFolder` before any work:

- the folder is created, or refused with one line if it is a file or cannot be written
  (checked by writing a probe file, since permissions alone do not tell, e.g. for root or
  a full disk);
- an exclusive ``fcntl.flock`` is taken on ``DIR/.taskspace-fsmc.lock``; the kernel drops it
  when the process ends, however it ends (kill -9 included), so a lock never goes stale. A
  second command into the folder gets :class:`~taskspace_fsmc.errors.FolderLockedError`
  naming the process that holds it (its pid and command, written into the lock file);
- the temporary files of atomic writes an earlier, interrupted run left behind
  (``.<name>.<random>.tmp``, see :mod:`taskspace_fsmc.io`) are removed: holding the lock, no
  live writer can own them.

The lock file itself stays (removing it would let two processes lock two different files),
except in a folder the command created and that holds nothing else when the command fails:
a refused run leaves no folder behind.
"""

from __future__ import annotations

import fcntl
import os
import re
import sys
import tempfile
from pathlib import Path

from taskspace_fsmc.errors import FolderLockedError, OutputFolderError

LOCK_NAME = ".taskspace-fsmc.lock"
#: the temporary names of io.atomic_write_bytes: ".<target>.<8 random chars>.tmp"
_TEMP = re.compile(r"^\..+\.[a-z0-9_]{8}\.tmp$")
#: lock descriptors of this process; a forked worker closes its copies (see close_inherited)
_HELD: set[int] = set()


def close_inherited() -> None:
    """In a forked child: close the inherited lock descriptors, so that a child that
    outlives its parent cannot keep the folder locked (closing does not unlock the parent's)."""
    for fd in list(_HELD):
        try:
            os.close(fd)
        except OSError:
            pass
    _HELD.clear()


def prepare(folder: str | Path, option: str = "--out") -> Path:
    """Create ``folder`` if needed and check a file can be written in it."""
    folder = Path(folder)
    if folder.exists() and not folder.is_dir():
        raise OutputFolderError(f"{option} {folder} is a file, not a folder; pass a folder "
                                f"(it is created if missing)")
    try:
        folder.mkdir(parents=True, exist_ok=True)
        fd, probe = tempfile.mkstemp(dir=folder, prefix=".write-probe.", suffix=".probe")
        os.close(fd)
        os.unlink(probe)
    except OSError as exc:
        raise OutputFolderError(f"{option} {folder} cannot be written: "
                                f"{exc.strerror or exc}; pass a folder you may write to") from None
    return folder


def remove_stale_temporaries(folder: Path) -> list[Path]:
    """Delete the temporary files of interrupted atomic writes in ``folder``."""
    removed = []
    for path in folder.iterdir():
        if _TEMP.match(path.name) and path.is_file():
            try:
                path.unlink()
                removed.append(path)
            except OSError:
                pass
    return removed


class OutputFolder:
    """Context manager: the folder prepared, locked and cleaned for the duration of a command.

    Args:
        folder: the output folder.
        command: what holds the lock, written into the lock file for the refusal message.
    """

    def __init__(self, folder: str | Path, command: str = "", option: str = "--out"):
        self.folder = Path(folder)
        self.command = command or " ".join(sys.argv)
        self.option = option
        self.fd: int | None = None
        self.created = False

    def __enter__(self) -> OutputFolder:
        self.created = not self.folder.exists()
        prepare(self.folder, self.option)
        path = self.folder / LOCK_NAME
        try:
            fd = os.open(path, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o644)
        except OSError as exc:
            self._remove_if_created()
            raise OutputFolderError(f"{self.option} {self.folder}: cannot create its lock file "
                                    f"{LOCK_NAME}: {exc.strerror or exc}") from None
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = _read_holder(fd)
            os.close(fd)
            pid = holder.split(maxsplit=1)[0] if holder else "?"
            raise FolderLockedError(
                f"{self.folder} is in use by process {pid} ({holder or 'unknown command'}); "
                f"one command at a time may write into a folder: wait for it to end, stop it, "
                f"or choose another {self.option}",
                pid=int(pid) if pid.isdigit() else None) from None
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{os.getpid()} {self.command}\n".encode("utf-8", "replace"), 0)
        self.fd = fd
        _HELD.add(fd)
        remove_stale_temporaries(self.folder)
        return self

    def __exit__(self, kind, value, traceback) -> None:
        if self.fd is None:
            return
        failed = kind is not None
        if failed:
            self._remove_if_created()  # still locked: nobody else can be writing here
        _HELD.discard(self.fd)
        try:
            fcntl.flock(self.fd, fcntl.LOCK_UN)
        finally:
            os.close(self.fd)
            self.fd = None

    def _remove_if_created(self) -> None:
        """A folder this command created and left empty (but for the lock) goes again."""
        if not self.created:
            return
        try:
            if {p.name for p in self.folder.iterdir()} <= {LOCK_NAME}:
                (self.folder / LOCK_NAME).unlink(missing_ok=True)
                self.folder.rmdir()
        except OSError:
            pass


def _read_holder(fd: int) -> str:
    try:
        return os.pread(fd, 4096, 0).decode("utf-8", "replace").strip().splitlines()[0]
    except (OSError, IndexError):
        return ""
