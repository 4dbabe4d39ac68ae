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
import signal
import sys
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


def spin_until(node: Any, flag: StopFlag, done: Callable[[], bool] | None = None,
               timeout_s: float | None = None, period_s: float = 0.05) -> bool:
    """Spin ``node`` until ``flag`` is set, ``done()`` is true or ``timeout_s`` passes.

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
        while not flag.stopped:
            if done is not None and done():
                return True
            if deadline is not None and time.monotonic() >= deadline:
                return False
            executor.spin_once(timeout_sec=period_s)
        return bool(done is not None and done())
    finally:
        executor.remove_node(node)
        executor.shutdown(timeout_sec=0)
