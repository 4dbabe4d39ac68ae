"""rclpy life cycle shared by every ``msg-tools`` command that touches DDS.

:func:`ros_node` applies the loopback DDS profile, calls ``rclpy.init``
without rclpy's own signal handlers, installs SIGINT/SIGTERM handlers that
only set :attr:`StopFlag.stopped`, and on exit destroys the node and shuts
rclpy down. Commands spin with :func:`spin_until` so a signal ends them
cleanly (files finalised, exit code 0).
"""
from __future__ import annotations

import contextlib
import signal
import time
from dataclasses import dataclass
from typing import Any, Callable, Iterator

from .dds import apply_loopback_profile


@dataclass
class StopFlag:
    """Set by SIGINT/SIGTERM (or by a command itself when it is done)."""

    stopped: bool = False
    signal_name: str = ""

    def stop(self, reason: str = "") -> None:
        """Request the spin loop to end."""
        self.stopped = True
        self.signal_name = self.signal_name or reason


@contextlib.contextmanager
def ros_node(name: str) -> Iterator[tuple[Any, StopFlag]]:
    """Yield ``(node, stop_flag)`` inside an initialised rclpy context.

    SIGINT and SIGTERM set the flag instead of raising; the previous handlers
    are restored on exit.
    """
    apply_loopback_profile()
    import rclpy
    from rclpy.signals import SignalHandlerOptions

    flag = StopFlag()

    def handler(signum: int, _frame: Any) -> None:
        flag.stop(signal.Signals(signum).name)

    previous = {sig: signal.signal(sig, handler) for sig in (signal.SIGINT, signal.SIGTERM)}
    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    node = None
    try:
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
