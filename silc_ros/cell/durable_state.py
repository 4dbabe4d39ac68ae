"""Atomic per-job state files (``np.savez``), so the part outlives the processes.

A state file is written to a temporary file in the same directory, flushed and
``fsync``-ed, then ``os.replace``-d over the old one and the directory is
``fsync``-ed: a reader (or a node restarted after SIGKILL) sees either the old
or the new state, never a torn one. Files are read with
``allow_pickle=False``: only plain numeric and string arrays are stored.

Files: ``<state_dir>/<job_id>.<role>.npz`` with role ``printer`` or ``controller``.
"""
from __future__ import annotations

import os
import tempfile
from pathlib import Path
from typing import Any, BinaryIO, Callable

import numpy as np

from .messages import check_job_id


def state_path(state_dir: str | os.PathLike[str], job_id: str, role: str) -> Path:
    """``<state_dir>/<job_id>.<role>.npz`` (the job id is validated, so it cannot escape the directory)."""
    return Path(state_dir) / f"{check_job_id(job_id)}.{role}.npz"


def atomic_write(path: str | os.PathLike[str], write: Callable[[BinaryIO], None]) -> Path:
    """Write ``path`` atomically: ``write(f)`` into a temporary file of the same directory, ``fsync``,
    ``os.replace`` over ``path``, ``fsync`` of the directory (a reader sees the old or the new file)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            write(f)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        raise
    dir_fd = os.open(path.parent, os.O_RDONLY)
    try:
        os.fsync(dir_fd)
    finally:
        os.close(dir_fd)
    return path


def atomic_write_bytes(path: str | os.PathLike[str], data: bytes) -> Path:
    """:func:`atomic_write` of ``data``."""
    return atomic_write(path, lambda f: f.write(data))


def save_state(path: str | os.PathLike[str], **arrays: Any) -> Path:
    """Atomically write ``arrays`` (numbers, strings, numeric arrays) to ``path``."""
    return atomic_write(path, lambda f: np.savez(f, **{k: np.asarray(v) for k, v in arrays.items()}))


def load_state(path: str | os.PathLike[str]) -> dict[str, np.ndarray] | None:
    """The arrays of a state file, or ``None`` if there is none (``ValueError`` if it is unreadable)."""
    path = Path(path)
    if not path.exists():
        return None
    try:
        with np.load(path, allow_pickle=False) as data:
            return {k: data[k] for k in data.files}
    except Exception as exc:  # noqa: BLE001 - report any corruption the same way
        raise ValueError(f"state file {path} is unreadable: {exc}") from None


def scalar(state: dict[str, np.ndarray], key: str) -> Any:
    """A 0-d entry as a Python scalar (``str`` for strings)."""
    value = state[key]
    return value.item() if value.ndim == 0 else value


class FileStore:
    """A :class:`~silc_ros.cell.events.StateStore` of ``<state_dir>/<job_id>.<role>.npz`` files."""

    def __init__(self, state_dir: str | os.PathLike[str], role: str) -> None:
        self.state_dir, self.role = Path(state_dir), role

    def where(self, job_id: str) -> str:
        return str(state_path(self.state_dir, job_id, self.role))

    def load(self, job_id: str) -> dict[str, np.ndarray] | None:
        return load_state(state_path(self.state_dir, job_id, self.role))

    def save(self, job_id: str, state: dict[str, Any]) -> None:
        save_state(state_path(self.state_dir, job_id, self.role), **state)


class MemoryStore:
    """A :class:`~silc_ros.cell.events.StateStore` in memory, with the same round trip as the files.

    Values are stored as ``np.asarray`` copies (what ``np.savez``/``np.load`` give back), so a role
    "killed" and rebuilt on the same store sees exactly what a restarted process would read.
    """

    def __init__(self, role: str = "") -> None:
        self.role = role
        self.states: dict[str, dict[str, np.ndarray]] = {}

    def where(self, job_id: str) -> str:
        return f"memory:{job_id}.{self.role}"

    def load(self, job_id: str) -> dict[str, np.ndarray] | None:
        state = self.states.get(job_id)
        return None if state is None else {k: v.copy() for k, v in state.items()}

    def save(self, job_id: str, state: dict[str, Any]) -> None:
        self.states[job_id] = {k: np.array(v) for k, v in state.items()}
