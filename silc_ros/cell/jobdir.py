"""One cell per job directory: an OS file lock held while a cell runs on it, and the summary rule.

:class:`JobLock` takes an exclusive ``fcntl.flock`` on the job directory itself.
The kernel drops the lock when the holder dies (any signal, SIGKILL included), so
a stale lock cannot outlive its cell; a second ``silc-cell`` on the same
directory gets :class:`JobLocked` naming the holder's pid (from ``/proc/locks``).

:func:`better_summary` is the rule for ``summary.json``: a summary is never
replaced by one with a worse outcome for the same job (a job once ``done`` stays
done, and the number of completed layers never goes down).
"""
from __future__ import annotations

import fcntl
import os
from pathlib import Path
from typing import Any, Mapping


class JobLocked(RuntimeError):
    """The job directory is locked by a running cell (``pid`` of the holder, ``0`` if unknown)."""

    def __init__(self, directory: Path, pid: int) -> None:
        self.directory, self.pid = directory, pid
        holder = f"pid {pid}" if pid > 0 else "another process"
        super().__init__(f"job directory {directory} is in use by a running cell ({holder}); "
                         "wait for it to end or stop it first")


def _lock_holder(path: Path) -> int:
    """The pid holding a ``flock`` on ``path`` according to ``/proc/locks`` (``0`` if none is listed)."""
    st = os.stat(path)
    wanted = f"{os.major(st.st_dev):02x}:{os.minor(st.st_dev):02x}:{st.st_ino}"
    try:
        lines = Path("/proc/locks").read_text().splitlines()
    except OSError:
        return 0
    for line in lines:
        fields = line.split()
        if "FLOCK" in fields and wanted in fields and "->" not in fields:
            return int(fields[fields.index(wanted) - 1])
    return 0


def holder_pid(job_dir: str | os.PathLike[str]) -> int:
    """The pid of the cell holding ``job_dir``'s lock; ``0`` if it is free (or does not exist), ``-1`` if unknown."""
    try:
        fd = os.open(job_dir, os.O_RDONLY | os.O_DIRECTORY | os.O_CLOEXEC)
    except (FileNotFoundError, NotADirectoryError):
        return 0
    try:
        fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
    except BlockingIOError:
        return _lock_holder(Path(job_dir)) or -1
    else:
        fcntl.flock(fd, fcntl.LOCK_UN)
        return 0
    finally:
        os.close(fd)


class JobLock:
    """Exclusive ``flock`` of a job directory (the directory itself, so the lock adds no file to it).

    Held until :meth:`release` or the end of the process; the kernel drops it when the holder
    dies. Take it after the directory is created (``--force`` replaces the directory).
    """

    def __init__(self, job_dir: str | os.PathLike[str]) -> None:
        self.directory = Path(job_dir)
        self._fd = os.open(self.directory, os.O_RDONLY | os.O_DIRECTORY | os.O_CLOEXEC)
        try:
            fcntl.flock(self._fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            os.close(self._fd)
            raise JobLocked(self.directory, _lock_holder(self.directory)) from None

    def release(self) -> None:
        if self._fd >= 0:
            fcntl.flock(self._fd, fcntl.LOCK_UN)
            os.close(self._fd)
            self._fd = -1


def better_summary(old: Mapping[str, Any] | None, new: Mapping[str, Any]) -> bool:
    """Whether ``new`` may replace ``old`` in ``summary.json``.

    It may unless ``old`` is a summary of the same job that is done while ``new`` is not, or
    that has more completed layers than ``new`` (a resumed run that fails early never hides
    what an earlier run completed).
    """
    if not old or old.get("job_id") != new.get("job_id"):
        return True
    if old.get("outcome") == "done" and new.get("outcome") != "done":
        return False
    return int(new.get("completed_layers", 0)) >= int(old.get("completed_layers", 0))
