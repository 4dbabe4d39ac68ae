"""The job directory of ``silc-cell``: its layout (:class:`JobDir`), the lock held while a cell runs on it,
and the summary rule.

:class:`JobDir` is the one place that knows where things are in a job directory ``DIR``::

    DIR/metadata.yaml, DIR/DIR_0.mcap       the recording (a rosbag2 bag): part ``.``
    DIR/resume_<k>/                         the recording of the k-th ``silc-cell --resume`` (a rosbag2 bag)
    DIR/cell/job.json                       job id, the options that define the job, run options, parts
    DIR/cell/state/<job>.<role>.npz         durable node state (printer, controller, supervisor)
    DIR/cell/summary.json                   the supervisor's summary (every layer so far)
    DIR/cell/reference.npz                  the job's reference as it started (``--resume`` prints the same part)
    DIR/cell/error_weights.npy              its error weights (``--error-weights``)
    DIR/cell/keys.json                      the run key of every part (mode 0600)
    DIR/cell/foxglove_layout.json           the Foxglove layout of the cell (``--foxglove``)
    DIR/report.png                          the report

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
import json
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping

from ..errors import InputError
from .auth import CellKey

#: Prefix of the directory of a ``--resume`` part (``resume_1``, ``resume_2``, ...).
RESUME_PREFIX = "resume_"


@dataclass(frozen=True)
class JobDir:
    """The layout of one job directory (see the module docstring); paths only, nothing is created here
    except by the ``write_*`` / ``save_*`` methods."""

    path: Path

    def __init__(self, path: str | os.PathLike[str]) -> None:
        object.__setattr__(self, "path", Path(path))

    @property
    def cell_dir(self) -> Path:
        return self.path / "cell"

    @property
    def job_file(self) -> Path:
        return self.cell_dir / "job.json"

    @property
    def summary_file(self) -> Path:
        return self.cell_dir / "summary.json"

    @property
    def state_dir(self) -> Path:
        return self.cell_dir / "state"

    @property
    def reference_file(self) -> Path:
        return self.cell_dir / "reference.npz"

    @property
    def weights_file(self) -> Path:
        return self.cell_dir / "error_weights.npy"

    @property
    def qa_dir(self) -> Path:
        """QA pictures of the exchange printer's registered scans (one per layer)."""
        return self.cell_dir / "qa"

    @property
    def keys_file(self) -> Path:
        return self.cell_dir / "keys.json"

    @property
    def foxglove_layout(self) -> Path:
        return self.cell_dir / "foxglove_layout.json"

    @property
    def report(self) -> Path:
        return self.path / "report.png"

    def parts(self) -> list[Path]:
        """The recordings of the job in order: the directory itself and its ``resume_<k>`` continuations."""
        resumes = sorted((p for p in self.path.glob(f"{RESUME_PREFIX}*")
                          if p.is_dir() and p.name[len(RESUME_PREFIX):].isdigit()),
                         key=lambda p: int(p.name[len(RESUME_PREFIX):]))
        return [self.path, *resumes]

    def next_part(self) -> Path:
        """Where the next ``--resume`` records: ``resume_<k+1>`` after the last one."""
        numbers = [int(p.name[len(RESUME_PREFIX):]) for p in self.parts()[1:]]
        return self.path / f"{RESUME_PREFIX}{max(numbers, default=0) + 1}"

    def part_name(self, part: str | os.PathLike[str]) -> str:
        """A part as named in ``job.json`` and ``keys.json`` (``.`` or ``resume_<k>``)."""
        return os.path.relpath(Path(part), self.path)

    def read_job(self) -> dict[str, Any]:
        """``job.json`` (:class:`InputError` when missing or unreadable: the directory is then no job to resume)."""
        if not self.path.is_dir():
            raise InputError(f"{self.path}: no such directory")
        if not self.job_file.exists():
            raise InputError(f"{self.path}: no job was started there (no {self.job_file}: the cell stopped before "
                             "recording began)")
        try:
            job = json.loads(self.job_file.read_text())
            if not (isinstance(job, dict) and isinstance(job["options"], dict) and isinstance(job["parts"], list)):
                raise ValueError("not a job file")
        except (OSError, ValueError, KeyError) as exc:
            raise InputError(f"{self.job_file} is unreadable ({exc})") from None
        return job

    def write_job(self, job: Mapping[str, Any]) -> None:
        """Replace ``job.json`` atomically."""
        self.cell_dir.mkdir(parents=True, exist_ok=True)
        tmp = self.job_file.with_suffix(".tmp")
        tmp.write_text(json.dumps(job, indent=2))
        os.replace(tmp, self.job_file)

    def summary(self) -> dict[str, Any] | None:
        """The supervisor's last summary (``None`` when there is none or it cannot be read)."""
        try:
            summary = json.loads(self.summary_file.read_text())
        except (OSError, ValueError):
            return None
        return summary if isinstance(summary, dict) else None

    def save_part_key(self, part: str | os.PathLike[str], token: str) -> None:
        """Keep the run key of ``part`` in ``keys.json`` (mode 0600): readers of the job directory need it to
        tell the cell's messages from foreign ones in the bag."""
        self.cell_dir.mkdir(parents=True, exist_ok=True)
        try:
            keys = json.loads(self.keys_file.read_text())
        except FileNotFoundError:
            keys = {}
        keys[self.part_name(part)] = token
        tmp = self.keys_file.with_suffix(".tmp")
        fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
        with os.fdopen(fd, "w") as f:
            json.dump(keys, f)
        os.replace(tmp, self.keys_file)

    def part_key(self, part: str | os.PathLike[str]) -> CellKey | None:
        """The run key of ``part`` (``None`` when the job directory keeps none)."""
        try:
            token = json.loads(self.keys_file.read_text()).get(self.part_name(part))
        except (OSError, ValueError, AttributeError):
            return None
        return CellKey.from_hex(token) if token else None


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
