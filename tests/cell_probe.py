"""An in-process rclpy node that talks to a cell: publishes maps, scans and job commands, collects everything."""
from __future__ import annotations

import contextlib
import time
from typing import Any, Callable, Iterator

import numpy as np


class Probe:
    """An in-process rclpy node that talks to a cell: publishes maps/scans/commands, collects everything."""

    def __init__(self, namespace: str = "") -> None:
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray
        from std_msgs.msg import Float32MultiArray, String

        from msg_tools.dds import apply_loopback_profile
        from silc_ros.ros import interface as ri

        apply_loopback_profile()
        self.ri = ri
        self.context = rclpy.Context()
        rclpy.init(context=self.context)
        self.node = rclpy.create_node("probe", namespace=namespace or None, context=self.context)
        qos = ri.data_qos()
        self.map_pub = self.node.create_publisher(Float32MultiArray, ri.PULSE_WIDTH_MAP, qos)
        self.scan_pub = self.node.create_publisher(Float32MultiArray, ri.TOPOGRAPHY_SCAN, qos)
        self.command_pub = self.node.create_publisher(String, ri.JOB_COMMAND, ri.command_qos())
        self.scans: list[Any] = []
        self.maps: list[Any] = []
        self.statuses: list[Any] = []
        self.node.create_subscription(Float32MultiArray, ri.TOPOGRAPHY_SCAN,
                                      lambda m: self._collect(self.scans, m), qos)
        self.node.create_subscription(Float32MultiArray, ri.PULSE_WIDTH_MAP,
                                      lambda m: self._collect(self.maps, m), qos)
        self.node.create_subscription(DiagnosticArray, ri.DIAGNOSTICS,
                                      lambda m: self.statuses.extend(ri.statuses(m)), qos)
        from rclpy.executors import SingleThreadedExecutor
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)

    def _collect(self, store: list, msg: Any) -> None:
        try:
            store.append(self.ri.msg_to_grid(msg))
        except ValueError:
            pass   # the malformed messages a test sends itself

    def spin_until(self, done: Callable[[], bool], timeout: float = 30.0, what: str = "") -> None:
        deadline = time.monotonic() + timeout
        while not done():
            if time.monotonic() > deadline:
                raise AssertionError(f"timed out after {timeout} s waiting for {what or done}")
            self.executor.spin_once(timeout_sec=0.05)

    def retry_until(self, send: Callable[[], None], done: Callable[[], bool], what: str,
                    period: float = 0.5, attempts: int = 100) -> None:
        """``send()`` every ``period`` until ``done()`` (for the first exchange, while endpoints match)."""
        for _ in range(attempts):
            send()
            try:
                self.spin_until(done, period)
                return
            except AssertionError:
                continue
        raise AssertionError(f"no {what} after {attempts} attempts")

    def spin_for(self, seconds: float) -> None:
        deadline = time.monotonic() + seconds
        while time.monotonic() < deadline:
            self.executor.spin_once(timeout_sec=0.05)

    def wait_matched(self, publisher: Any, count: int = 1, timeout: float = 30.0) -> None:
        self.spin_until(lambda: publisher.get_subscription_count() >= count, timeout, "subscriber match")

    def wait_ready(self, role: str, timeout: float = 30.0) -> None:
        """Wait for a ``<role>/ready`` status whose writers all matched this probe."""
        name = f"{role}/ready"
        self.spin_until(lambda: any(s.name == name and all(int(v) >= 1 for k, v in s.values.items()
                                                          if k != "topography_image")
                                    for s in self.statuses), timeout, name)

    def command(self, command: str, job_id: str, layers: int, grant: int = 0, seq: int = 0) -> None:
        self.command_pub.publish(self.ri.command_to_msg(self.ri.JobCommand(command, job_id, layers, grant, seq)))

    def publish_map(self, array: np.ndarray, job_id: str, layer: int) -> None:
        self.map_pub.publish(self.ri.grid_to_msg(array, job_id, layer))

    def errors(self, name: str) -> list[Any]:
        return [s for s in self.statuses if s.name == name and s.level >= self.ri.ERROR]

    def close(self) -> None:
        import rclpy
        self.executor.shutdown(timeout_sec=0)
        self.node.destroy_node()
        rclpy.shutdown(context=self.context)


@contextlib.contextmanager
def probe(namespace: str = "") -> Iterator[Probe]:
    p = Probe(namespace)
    try:
        yield p
    finally:
        p.close()


@contextlib.contextmanager
def plain_node(name: str) -> Iterator[tuple[Any, Any]]:
    """``(node, executor)``: an rclpy node of its own context in this process (the ROS_DOMAIN_ID of the test)."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor

    context = rclpy.Context()
    rclpy.init(context=context)
    try:
        node = rclpy.create_node(name, context=context)
        executor = SingleThreadedExecutor(context=context)
        executor.add_node(node)
        yield node, executor
    finally:
        rclpy.shutdown(context=context)
