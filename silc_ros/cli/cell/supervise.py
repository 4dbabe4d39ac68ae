"""The processes of one cell on this host: start, restart, signals, orderly or forced shutdown, and why it stopped.

Every child runs in its own process group and gets SIGTERM when ``silc-cell`` dies
(``PR_SET_PDEATHSIG``, SIGKILL of ``silc-cell`` included); :meth:`Cell.stop` sends SIGINT
(so the recorder finalises the bag) and SIGKILLs a group that outlives the grace period.
A node that dies mid-job is restarted with the same command line (its durable state is in
the job directory) up to ``max_restarts`` times. What ended the run is a list of
:class:`StopReason`; :func:`exit_code` turns it (and the supervisor's own exit code) into
the exit code of ``silc-cell``, in this one place.
"""
from __future__ import annotations

import ctypes
import enum
import os
import signal
import subprocess
import sys
import threading
import time
from dataclasses import dataclass
from typing import Callable, Mapping, Sequence

from ...errors import ExitCode

#: Seconds a stopped process group may take to exit before it is SIGKILLed.
GRACE_S = 10.0
#: Seconds between two looks at the children.
POLL_S = 0.1
PR_SET_PDEATHSIG = 1
#: Exit codes of the supervisor that are the job's outcome (any other exit is a crash and is restarted).
SUPERVISOR_OUTCOMES = (ExitCode.OK, ExitCode.FAILED, ExitCode.BAD_INPUT, ExitCode.INTERRUPTED)
#: Children whose early exit stops the job without a restart (they keep no durable state of the job).
NOT_RESTARTED = ("recorder", "foxglove")


class Stop(enum.Enum):
    """What stopped a cell before its supervisor said the job's outcome."""

    #: SIGINT / SIGTERM reached ``silc-cell``.
    SIGNAL = "signal"
    #: A node refused its parameters (exit code 2): the job's options are wrong, a restart cannot help.
    CONFIGURATION = "configuration"
    #: A child exited and could not (or may not) be restarted.
    LOST = "lost"


@dataclass(frozen=True)
class StopReason:
    kind: Stop
    #: The signal's name (``SIGINT``) or the process (``printer``, ``recorder``, ...).
    what: str


def exit_code(reasons: Sequence[StopReason], supervisor_code: int | None, serving: bool) -> int:
    """The exit code of ``silc-cell`` (the one place it is decided).

    ``supervisor_code`` is the supervisor's exit code (``None`` when it does not run on this host:
    ``serving``). A host that serves its nodes ends OK on a signal alone; the job's host is
    ``INTERRUPTED`` by a signal, ``BAD_INPUT`` when a node refused its configuration, ``FAILED``
    when a process was lost, else the supervisor's outcome.
    """
    kinds = [reason.kind for reason in reasons]
    if serving and kinds == [Stop.SIGNAL]:
        return ExitCode.OK
    if not serving and kinds[:1] == [Stop.SIGNAL]:
        return ExitCode.INTERRUPTED
    if Stop.CONFIGURATION in kinds or supervisor_code == ExitCode.BAD_INPUT:
        return ExitCode.BAD_INPUT
    if kinds:
        return ExitCode.FAILED
    return ExitCode.FAILED if supervisor_code is None else supervisor_code


def die_with_parent(sig: int = signal.SIGTERM) -> Callable[[], None]:
    """A ``preexec_fn`` making the child get ``sig`` when this process dies (Linux ``PR_SET_PDEATHSIG``).

    Runs in the child between fork and exec, so it also covers SIGKILL of ``silc-cell``; if the
    parent died before the call, the child exits at once. ``prctl`` is looked up here, in the
    parent, so the child only calls it.
    """
    prctl = ctypes.CDLL(None, use_errno=True).prctl
    parent = os.getpid()

    def preexec() -> None:
        prctl(PR_SET_PDEATHSIG, int(sig), 0, 0, 0)
        if os.getppid() != parent:
            os._exit(ExitCode.FAILED)
    return preexec


def forward(stream, prefix: str = "", only: str | None = None,
            seen: tuple[str, threading.Event] | None = None) -> threading.Thread:
    """Copy the lines of a child's ``stream`` (those containing ``only``) to stdout; set ``seen[1]`` on ``seen[0]``."""
    def run() -> None:
        for line in iter(stream.readline, ""):
            if seen is not None and seen[0] in line:
                seen[1].set()
            if only is None or only in line:
                sys.stdout.write(prefix + line)
                sys.stdout.flush()
    thread = threading.Thread(target=run, daemon=True)
    thread.start()
    return thread


class Cell:
    """The child processes of one cell on this host, their restarts, and their orderly (or forced) shutdown."""

    def __init__(self, env: dict[str, str], max_restarts: int = 0) -> None:
        self.env = env
        self.procs: dict[str, subprocess.Popen] = {}
        self.commands: dict[str, list[str]] = {}
        self.max_restarts = max_restarts
        self.restarts: dict[str, int] = {}
        self.reasons: list[StopReason] = []
        self.preexec = die_with_parent(signal.SIGTERM)   # SIGTERM: the recorder finalises the bag

    def start(self, name: str, cmd: list[str], stdout=None) -> subprocess.Popen:
        """Start child ``name`` in a process group of its own (``stdout=subprocess.PIPE`` to read it)."""
        proc = subprocess.Popen(cmd, env=self.env, stdout=stdout, stdin=subprocess.DEVNULL,
                                start_new_session=True, text=stdout is not None, preexec_fn=self.preexec)
        self.procs[name] = proc
        return proc

    def launch(self, name: str, cmd: list[str]) -> subprocess.Popen:
        """Start node ``name`` (restartable with the same command line); says its pid."""
        self.commands[name] = cmd
        proc = self.start(name, cmd)
        print(f"silc-cell: started {name}_node (pid {proc.pid})", flush=True)
        return proc

    def signal(self, name: str, sig: int) -> None:
        proc = self.procs.get(name)
        if proc is not None and proc.poll() is None:
            try:
                os.killpg(proc.pid, sig)
            except ProcessLookupError:
                pass

    def interrupt(self, signum: int) -> None:
        """SIGINT / SIGTERM reached ``silc-cell``: stop the job through its supervisor."""
        self.reasons.append(StopReason(Stop.SIGNAL, signal.Signals(signum).name))
        self.signal("supervisor", signal.SIGINT)

    def respawn(self, name: str, rc: int) -> bool:
        """Restart a node that died (killed, crashed) while the job runs; False once out of restarts."""
        how = f"killed by {signal.Signals(-rc).name}" if rc < 0 else f"exited with code {rc}"
        done = self.restarts.get(name, 0)
        if rc == ExitCode.BAD_INPUT or done >= self.max_restarts or self.reasons:
            return False
        self.restarts[name] = done + 1
        print(f"silc-cell: {name}_node {how}; restarting it with its durable state "
              f"(restart {done + 1}/{self.max_restarts})", file=sys.stderr, flush=True)
        self.launch(name, self.commands[name])
        return True

    def watch(self, serving: bool, on_tick: Callable[[], None] = lambda: None) -> int | None:
        """Poll the children until the job ends: the supervisor's exit code (``None`` on a host that serves).

        A child that ends early is restarted (nodes) or stops the job (the recorder, the bridge, a node
        out of restarts or refusing its configuration): a :class:`StopReason` and SIGINT to the supervisor.
        ``on_tick`` runs on every look (writing the job file once the recorder records).
        """
        while True:
            on_tick()
            if serving and self.reasons:       # stopped by a signal, or a node lost for good
                return None
            rc = self.procs["supervisor"].poll() if not serving else None
            if rc is not None:
                if rc not in SUPERVISOR_OUTCOMES and self.respawn("supervisor", rc):
                    continue
                return rc
            for name in ("recorder", "printer", "controller", "foxglove"):
                rc = self.procs[name].poll() if name in self.procs else None
                if rc is None or self.reasons:
                    continue
                if name not in NOT_RESTARTED and self.respawn(name, rc):
                    continue
                if rc == ExitCode.BAD_INPUT and name != "recorder":
                    self.reasons.append(StopReason(Stop.CONFIGURATION, name))
                else:
                    print(f"silc-cell: {name} exited early with code {rc}; stopping the job", file=sys.stderr)
                    self.reasons.append(StopReason(Stop.LOST, name))
                self.signal("supervisor", signal.SIGINT)
            time.sleep(POLL_S)

    def stop(self, names: Sequence[str], timeout: float = GRACE_S) -> None:
        """SIGINT ``names`` (process groups), wait, SIGKILL whatever is left."""
        for name in names:
            self.signal(name, signal.SIGINT)
        deadline = time.monotonic() + timeout
        for name in names:
            proc = self.procs.get(name)
            if proc is None:
                continue
            try:
                proc.wait(timeout=max(0.1, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                print(f"silc-cell: {name} did not stop within {timeout:g} s; killing it", file=sys.stderr)
                self.signal(name, signal.SIGKILL)
                proc.wait(timeout=5)

    def kill_all(self) -> None:
        for name in self.procs:
            self.signal(name, signal.SIGKILL)
        for proc in self.procs.values():
            try:
                proc.wait(timeout=5)
            except subprocess.TimeoutExpired:
                pass

    def restarted(self) -> Mapping[str, int]:
        """How often each node was restarted (those that were)."""
        return {name: k for name, k in self.restarts.items() if k}


__all__ = ["Cell", "Stop", "StopReason", "die_with_parent", "exit_code", "forward"]
