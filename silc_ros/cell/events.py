"""What the job protocols of :mod:`silc_ros.cell` return: outgoing messages, logs and diagnostics as data.

Every protocol method (``PrinterJob.on_map``, ``ControllerJob.on_scan``,
``SupervisorJob.tick``, ...) takes decoded events and the current time and
returns a list of these outputs, in order. The ROS nodes publish, log and
diagnose them; the in-memory tests route them through an adversarial channel.
Nothing here touches ROS, a clock or a file.

Durable state goes through a :class:`StateStore` (plain dicts of numbers,
strings and numeric arrays): :class:`~silc_ros.cell.durable_state.FileStore`
writes atomic ``.npz`` files, :class:`~silc_ros.cell.durable_state.MemoryStore`
keeps copies in memory (tests, the "kill and restore" property test).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Mapping, Protocol

import numpy as np

from .messages import ERROR, OK, WARN, JobCommand

DEBUG, INFO = "debug", "info"
LOG_LEVELS = (DEBUG, INFO, "warn", "error")


@dataclass(frozen=True)
class Log:
    """One log line of the node (``level`` one of :data:`LOG_LEVELS`)."""

    level: str
    text: str

    def __post_init__(self) -> None:
        if self.level not in LOG_LEVELS:
            raise ValueError(f"log level {self.level!r} is not one of {LOG_LEVELS}")


@dataclass(frozen=True)
class Diag:
    """One ``DiagnosticStatus`` to publish (``level`` OK / WARN / ERROR; values become KeyValues)."""

    level: int
    name: str
    message: str
    values: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.level not in (OK, WARN, ERROR):
            raise ValueError(f"diagnostic level {self.level!r} is not OK, WARN or ERROR")


@dataclass(frozen=True, eq=False)
class ScanOut:
    """Publish the scan of ``layer`` (array + image); ``republished`` for a stored one sent again."""

    job_id: str
    layer: int
    array: np.ndarray
    republished: bool = False


@dataclass(frozen=True, eq=False)
class MapOut:
    """Publish the pulse-width map (µs) that prints ``layer``."""

    job_id: str
    layer: int
    array: np.ndarray


@dataclass(frozen=True)
class CommandOut:
    """Publish a job command (transient-local)."""

    command: JobCommand


@dataclass(frozen=True)
class Say:
    """A line of the supervisor's own output (progress on stdout, problems on stderr)."""

    text: str
    stderr: bool = False


@dataclass(frozen=True)
class SummaryOut:
    """The job summary to write (``summary_json``), with its outcome."""

    outcome: str
    summary: Mapping[str, Any]


@dataclass(frozen=True)
class Finished:
    """The supervisor's job is over; the process exits with ``exit_code``."""

    exit_code: int


@dataclass(frozen=True)
class Transition:
    """Ask the managed (lifecycle) node ``node`` for a transition: ``configure``, ``activate``, ..."""

    node: str
    transition: str


Output = Log | Diag | ScanOut | MapOut | CommandOut | Say | SummaryOut | Finished | Transition


def refusal(name: str, what: str, reason: str, *, level: int = ERROR, verb: str = "refused", log_suffix: str = "",
            **values: Any) -> list[Output]:
    """One log line and one diagnostic for a refused input (``level`` ERROR for real faults)."""
    text = f"{verb} {what}: {reason}"
    log = "error" if level >= ERROR else "warn" if level >= WARN else INFO
    return [Log(log, text + log_suffix), Diag(level, name, text, {"reason": reason, **values})]


class StateStore(Protocol):
    """Durable per-job state of one role (see the module docstring)."""

    def load(self, job_id: str) -> dict[str, np.ndarray] | None:
        """The stored state of ``job_id``, ``None`` if there is none; ``ValueError`` if it is unreadable."""

    def save(self, job_id: str, state: Mapping[str, Any]) -> None:
        """Store ``state`` atomically (a reader sees the old or the new state, never a torn one)."""

    def where(self, job_id: str) -> str:
        """Where the state of ``job_id`` lives (for messages)."""
