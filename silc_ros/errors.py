"""The project's exit codes and its one error type for bad input (the bottom layer: imports nothing of silc_ros).

Every front end (``silc-sim``, ``silc-rmc``, ``silc-cell`` and its verbs, the nodes) exits with an
:class:`ExitCode`; whatever a user can get wrong (an option, a parameter, a file, a job directory)
raises :class:`InputError`, which a front end prints as one line and turns into
``ExitCode.BAD_INPUT``. ``InputError`` is a ``ValueError``, so code that catches ``ValueError``
keeps working.
"""
from __future__ import annotations

import enum


class ExitCode(enum.IntEnum):
    """Exit codes of every silc_ros process (``msg-tools`` keeps its own, the same values)."""

    #: The job (or the command) did what was asked.
    OK = 0
    #: It ran and failed: a layer failed, a node was lost for good, a replayed layer differs, a request was refused.
    FAILED = 1
    #: Bad input: arguments, node parameters, a file or a job directory (one line says which); nothing was started.
    BAD_INPUT = 2
    #: A node ended on an unexpected exception, a bug rather than bad input (``EX_SOFTWARE``; restarted by silc-cell).
    INTERNAL = 70
    #: Interrupted by SIGINT / SIGTERM (128 + SIGINT, the shell's convention).
    INTERRUPTED = 130


class InputError(ValueError):
    """Bad input of a user: an option, a node parameter, a file, a job directory (one line, exit code 2)."""


__all__ = ["ExitCode", "InputError"]
