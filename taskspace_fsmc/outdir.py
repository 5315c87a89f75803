"""One writer per output folder: an OS lock, a writability check, and no leftover debris.

``simulate``, ``tune`` and ``reproduce`` open their ``--out`` folder through
:class:`OutputFolder` before any work:

- the folder is created, or refused with one line if it is a file or cannot be written
  (checked by writing a probe file, since permissions alone do not tell, e.g. for root or
  a full disk);
- an exclusive ``fcntl.flock`` is taken on the folder itself (a descriptor of the
  directory: no lock file joins the outputs); the kernel drops it when the process ends,
  however it ends (kill -9 included), so a lock never goes stale. A second command into the
  folder gets :class:`~taskspace_fsmc.errors.FolderLockedError` naming the process that
  holds it (its pid from /proc/locks and its command line from /proc/PID/cmdline);
- the temporary files of atomic writes an earlier, interrupted run left behind
  (``.<name>.<random>.tmp``, see :mod:`taskspace_fsmc.io`) are removed: holding the lock, no
  live writer can own them.

A folder the command created is removed again when the command fails and left it empty: a
refused run leaves no folder behind.
"""

from __future__ import annotations

import fcntl
import os
import re
import tempfile
from pathlib import Path

from taskspace_fsmc.errors import FolderLockedError, OutputFolderError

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
        option: the option that named it, for messages.
    """

    def __init__(self, folder: str | Path, option: str = "--out"):
        self.folder = Path(folder)
        self.option = option
        self.fd: int | None = None
        self.created = False

    def __enter__(self) -> OutputFolder:
        self.created = not self.folder.exists()
        prepare(self.folder, self.option)
        try:
            fd = os.open(self.folder, os.O_RDONLY | os.O_DIRECTORY | os.O_CLOEXEC)
        except OSError as exc:
            raise OutputFolderError(f"{self.option} {self.folder} cannot be opened: "
                                    f"{exc.strerror or exc}") from None
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            pid = _lock_holder(os.fstat(fd))
            os.close(fd)
            who = (f"process {pid} ({_command_line(pid)})" if pid is not None
                   else "another process")
            raise FolderLockedError(
                f"{self.folder} is in use by {who}; one command at a time may write into a "
                f"folder: wait for it to end, stop it, or choose another {self.option}",
                pid=pid) from None
        self.fd = fd
        _HELD.add(fd)
        remove_stale_temporaries(self.folder)
        return self

    def __exit__(self, kind, value, traceback) -> None:
        if self.fd is None:
            return
        if kind is not None:
            self._remove_if_created()  # still locked: nobody else can be writing here
        _HELD.discard(self.fd)
        try:
            fcntl.flock(self.fd, fcntl.LOCK_UN)
        finally:
            os.close(self.fd)
            self.fd = None

    def _remove_if_created(self) -> None:
        """A folder this command created and left empty goes again."""
        if self.created:
            try:
                self.folder.rmdir()  # fails, harmlessly, unless empty
            except OSError:
                pass


def _lock_holder(st: os.stat_result) -> int | None:
    """The pid holding a flock on the file of ``st``, from /proc/locks (Linux), or None."""
    device = f"{os.major(st.st_dev):02x}:{os.minor(st.st_dev):02x}:{st.st_ino}"
    try:
        lines = Path("/proc/locks").read_text().splitlines()
    except OSError:
        return None
    for line in lines:
        fields = line.split()
        # "1: FLOCK  ADVISORY  WRITE 12345 fd:01:1234567 0 EOF" ("->" marks a waiter)
        if "->" not in fields and len(fields) >= 6 and fields[1] == "FLOCK" and \
                fields[5] == device and fields[4].lstrip("-").isdigit():
            pid = int(fields[4])
            return pid if pid > 0 else None
    return None


def _command_line(pid: int) -> str:
    try:
        raw = Path(f"/proc/{pid}/cmdline").read_bytes()
    except OSError:
        return "command unknown"
    text = raw.replace(b"\0", b" ").decode("utf-8", "replace").strip()
    return text[:160] or "command unknown"
