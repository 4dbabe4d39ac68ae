"""rclpy life cycle shared by every ``msg-tools`` command that touches DDS.

:func:`ros_node` applies the loopback DDS profile, calls ``rclpy.init``
without rclpy's own signal handlers, installs SIGINT/SIGTERM handlers that
only set :attr:`StopFlag.stopped`, and on exit destroys the node and shuts
rclpy down. Commands spin with :func:`spin_until` so a signal ends them
cleanly (files finalised, exit code 0).
"""
from __future__ import annotations

import argparse
import contextlib
import os
import signal
import sys
import threading
import time
from dataclasses import dataclass
from typing import Any, Callable, Iterator, Sequence

from .dds import apply_loopback_profile


class RosArgsError(ValueError):
    """``--ros-args`` that rcl rejects (a usage error)."""


class OneLineErrorParser(argparse.ArgumentParser):
    """``argparse.ArgumentParser`` of every msg-tools and silc_ros front end: no abbreviations of long options
    (``--controller`` is never taken for ``--controller-param``), and a usage error is one line and a pointer
    to ``--help`` (exit code 2), as ros2cli says its own errors, instead of the whole usage. Sub-parsers
    made with ``add_subparsers`` are of the same class."""

    def __init__(self, *args: Any, allow_abbrev: bool = False, **kwargs: Any) -> None:
        super().__init__(*args, allow_abbrev=allow_abbrev, **kwargs)

    def error(self, message: str):
        self.exit(2, f"{self.prog}: error: {message} (see: {self.prog} --help)\n")


@dataclass
class StopFlag:
    """Set by SIGINT/SIGTERM (or by a command itself when it is done)."""

    stopped: bool = False
    signal_name: str = ""

    def stop(self, reason: str = "") -> None:
        """Request the spin loop to end."""
        self.stopped = True
        self.signal_name = self.signal_name or reason


def split_ros_args(argv: Sequence[str]) -> tuple[list[str], list[str]]:
    """Split ``argv`` into the tool's own arguments and the ``--ros-args ... [--]`` part.

    >>> split_ros_args(["echo", "scan", "--ros-args", "-r", "__ns:=/cell1", "--", "--once"])
    (['echo', 'scan', '--once'], ['-r', '__ns:=/cell1'])
    """
    own: list[str] = []
    ros: list[str] = []
    inside = False
    for arg in argv:
        if arg == "--ros-args":
            inside = True
        elif inside and arg == "--":
            inside = False
        elif inside:
            ros.append(arg)
        else:
            own.append(arg)
    return own, ros


@contextlib.contextmanager
def ros_node(name: str, ros_args: Sequence[str] = ()) -> Iterator[tuple[Any, StopFlag]]:
    """Yield ``(node, stop_flag)`` inside an initialised rclpy context.

    ``ros_args`` are ROS arguments (what follows ``--ros-args``: ``-r
    __ns:=/cell1``, ``-r /a:=/b``, ``-p ...``) applied to the context, as rcl
    applies them to any node. SIGINT and SIGTERM set the flag instead of
    raising; the previous handlers are restored on exit. A bad DDS switch in the environment
    (``ROS_DISCOVERY_SERVER``, ``SILC_DDS_*``) is one line on stderr and exit 2.
    """
    try:
        apply_loopback_profile()
    except ValueError as exc:
        print(f"msg-tools: {exc}", file=sys.stderr)
        raise SystemExit(2) from None
    import rclpy
    from rclpy.signals import SignalHandlerOptions

    flag = StopFlag()

    def handler(signum: int, _frame: Any) -> None:
        flag.stop(signal.Signals(signum).name)

    previous = {sig: signal.signal(sig, handler) for sig in (signal.SIGINT, signal.SIGTERM)}
    node = None
    try:
        try:
            rclpy.init(args=["msg-tools", "--ros-args", *ros_args] if ros_args else None,
                       signal_handler_options=SignalHandlerOptions.NO)
        except Exception as exc:  # noqa: BLE001 - rcl reports bad ROS arguments as RCLError
            raise RosArgsError(f"bad --ros-args {' '.join(ros_args)}: "
                               f"{str(exc).strip().splitlines()[0]}") from None
        node = rclpy.create_node(name, start_parameter_services=False)
        yield node, flag
    finally:
        if node is not None:
            node.destroy_node()
        with contextlib.suppress(Exception):
            rclpy.shutdown()
        for sig, old in previous.items():
            signal.signal(sig, old)


#: ``period_s`` of the loops of long-lived processes (nodes, recorder, bridge) (s). Each wait builds rclpy's
#: wait set anew: an idle lifecycle node with a 10 Hz timer took 2.0 % of a core with waits of 0.05 s and
#: 1.3 % with waits of 0.5 s (without the timer 1.8 % and 0.7 %). Their loops end on a signal or on a
#: callback, both of which wake the wait at once, so the period bounds no reaction time.
IDLE_PERIOD_S = 0.5


@contextlib.contextmanager
def _woken_by_signals(node: Any) -> Iterator[None]:
    """While the block runs, a signal wakes ``node``'s executor at once, not after its wait's timeout.

    The handlers of :func:`ros_node` run in the main thread only once rclpy's wait returns; Python's own
    C-level handler writes the signal's number to the wake-up fd (:func:`signal.set_wakeup_fd`) at once,
    and a thread reading it triggers a guard condition of ``node``, which ends the wait. Outside the main
    thread (where no wake-up fd can be set) the block runs without it.
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    guard = node.create_guard_condition(lambda: None)
    read_fd, write_fd = os.pipe()
    os.set_blocking(write_fd, False)
    previous = signal.set_wakeup_fd(write_fd, warn_on_full_buffer=False)

    def relay() -> None:
        while os.read(read_fd, 64):           # b"" once the write end is closed
            guard.trigger()

    thread = threading.Thread(target=relay, name="signal-wake", daemon=True)
    thread.start()
    try:
        yield
    finally:
        signal.set_wakeup_fd(previous)
        os.close(write_fd)
        thread.join()
        os.close(read_fd)
        node.destroy_guard_condition(guard)


def spin_until(node: Any, flag: StopFlag, done: Callable[[], bool] | None = None,
               timeout_s: float | None = None, period_s: float = 0.05) -> bool:
    """Spin ``node`` until ``flag`` is set, ``done()`` is true or ``timeout_s`` passes.

    ``done()`` is checked after every callback and at least every ``period_s``; a signal (SIGINT,
    SIGTERM: ``flag``) ends the current wait at once. A predicate that no callback changes (a
    subscription matched, the clock) needs a short ``period_s``; :data:`IDLE_PERIOD_S` suits a loop that
    ends only on a signal or a callback.

    Returns
    -------
    bool
        True when ``done()`` became true, False on signal or timeout.
    """
    from rclpy.executors import SingleThreadedExecutor

    executor = SingleThreadedExecutor(context=node.context)
    executor.add_node(node)
    deadline = None if timeout_s is None else time.monotonic() + timeout_s
    try:
        with _woken_by_signals(node):
            while not flag.stopped:
                if done is not None and done():
                    return True
                if deadline is not None and time.monotonic() >= deadline:
                    return False
                # the same timeout every time: rclpy keeps its ready callbacks between calls with the same one
                executor.spin_once(timeout_sec=period_s)
            return bool(done is not None and done())
    finally:
        executor.remove_node(node)
        executor.shutdown(timeout_sec=0)
