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


def is_refusal(out: Output) -> bool:
    """A line or diagnostic of a refused input (what :func:`refusal` and the supervisor's refusals return)."""
    if isinstance(out, Diag):
        return out.name.endswith("/input") and out.level >= WARN
    text = out.text if isinstance(out, (Log, Say)) else ""
    return text.startswith(("refused ", "ignored "))


class Throttle:
    """Under a flood of bad input, at most ``burst`` refusal lines and diagnostics per ``period_s``.

    One bad message is one ERROR line and one diagnostic; a thousand a second from a foreign
    participant must not drown the log or the ``/diagnostics`` topic (where they would displace the
    genuine statuses in every reader's history). Refusals beyond the burst are counted, and the next
    one let through says how many were held back. Everything else passes unchanged.
    """

    def __init__(self, period_s: float = 1.0, burst: int = 10) -> None:
        self.period_s, self.burst = period_s, burst
        self.window_start = -float("inf")
        self.passed = self.held = 0

    def filter(self, outputs: list[Output], now: float) -> list[Output]:
        out: list[Output] = []
        for item in outputs:
            if not is_refusal(item):
                out.append(item)
                continue
            if now - self.window_start >= self.period_s:
                self.window_start, self.passed = now, 0
            if self.passed >= self.burst:
                self.held += not isinstance(item, Diag)     # one line per refused message
                continue
            self.passed += 1
            if self.held and isinstance(item, (Log, Say)):
                note = f" ({self.held} more refusals held back)"
                item = Log(item.level, item.text + note) if isinstance(item, Log) \
                    else Say(item.text + note, item.stderr)
                self.held = 0
            out.append(item)
        return out


class StateStore(Protocol):
    """Durable per-job state of one role (see the module docstring)."""

    def load(self, job_id: str) -> dict[str, np.ndarray] | None:
        """The stored state of ``job_id``, ``None`` if there is none; ``ValueError`` if it is unreadable."""

    def save(self, job_id: str, state: Mapping[str, Any]) -> None:
        """Store ``state`` atomically (a reader sees the old or the new state, never a torn one)."""

    def where(self, job_id: str) -> str:
        """Where the state of ``job_id`` lives (for messages)."""
