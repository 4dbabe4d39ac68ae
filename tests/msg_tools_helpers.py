"""Helpers for the msg_tools tests: a real rclpy publisher process and CLI process control.

Run as a script it is the publisher::

    python tests/msg_tools_helpers.py publish --count 20 --rate 50 [--wait-subs 1]

which publishes ``count`` deterministic messages (see :func:`make_message`) on
each of :data:`TOPICS` at ``rate`` Hz, after every topic has ``wait_subs``
subscribers, then waits for all reliable acks and exits 0.
"""
from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[1]
HELPER = Path(__file__).resolve()

TOPICS = {
    "/test/array": "std_msgs/msg/Float32MultiArray",
    "/test/image": "sensor_msgs/msg/Image",
    "/test/diag": "diagnostic_msgs/msg/DiagnosticArray",
    "/test/chatter": "std_msgs/msg/String",
}
ARRAY_SHAPE = (3, 40)   # 120 elements: summarised by echo
IMAGE_SHAPE = (4, 5)


def expected_array(i: int) -> np.ndarray:
    """Float32 payload of message ``i`` on /test/array."""
    return (np.arange(np.prod(ARRAY_SHAPE), dtype=np.float32).reshape(ARRAY_SHAPE) * 0.5 + i)


def expected_image(i: int) -> np.ndarray:
    """32FC1 payload of message ``i`` on /test/image."""
    return np.full(IMAGE_SHAPE, float(i), dtype=np.float32) + np.eye(*IMAGE_SHAPE, dtype=np.float32)


def make_message(topic: str, i: int) -> Any:
    """Deterministic message ``i`` of ``topic``."""
    from msg_tools.arrays import numpy_to_float32_multiarray, numpy_to_image

    if topic == "/test/array":
        return numpy_to_float32_multiarray(expected_array(i), ["rows", "cols"])
    if topic == "/test/image":
        return numpy_to_image(expected_image(i), "32FC1", frame_id=f"cam{i}")
    if topic == "/test/diag":
        from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
        msg = DiagnosticArray()
        msg.header.frame_id = "diag"
        msg.header.stamp.sec = i
        msg.status = [DiagnosticStatus(level=bytes([i % 3]), name=f"unit{i}", message="ok",
                                       hardware_id="hw", values=[KeyValue(key="i", value=str(i))])]
        return msg
    from std_msgs.msg import String
    return String(data=f"hello {i}")


def publish_main(argv: list[str]) -> int:
    """The publisher process (see module docstring)."""
    parser = argparse.ArgumentParser()
    parser.add_argument("--count", type=int, default=20)
    parser.add_argument("--rate", type=float, default=50.0)
    parser.add_argument("--wait-subs", type=int, default=1)
    parser.add_argument("--topics", nargs="+", default=list(TOPICS))
    parser.add_argument("--forever", action="store_true", help="publish until SIGTERM/SIGINT")
    args = parser.parse_args(argv)
    from msg_tools.qos import recording_qos
    from msg_tools.runtime import ros_node
    from msg_tools.typesupport import get_message_class
    with ros_node("test_publisher") as (node, flag):
        pubs = {t: node.create_publisher(get_message_class(TOPICS[t]), t, recording_qos())
                for t in args.topics}
        deadline = time.monotonic() + 20
        while any(p.get_subscription_count() < args.wait_subs for p in pubs.values()):
            if time.monotonic() > deadline or flag.stopped:
                print("publisher: subscribers did not appear", file=sys.stderr)
                return 3
            time.sleep(0.05)
        print("publisher: start", flush=True)
        i = 0
        while not flag.stopped and (args.forever or i < args.count):
            for topic, pub in pubs.items():
                pub.publish(make_message(topic, i))
            i += 1
            time.sleep(1.0 / args.rate)
        from rclpy.duration import Duration
        for pub in pubs.values():
            pub.wait_for_all_acked(Duration(seconds=5))
        print(f"publisher: done {i}", flush=True)
    return 0


def cli_cmd(*args: str) -> list[str]:
    """Command line running ``msg-tools`` with this interpreter."""
    return [sys.executable, "-m", "msg_tools.cli", *args]


def helper_cmd(*args: str) -> list[str]:
    """Command line running this file as the publisher."""
    return [sys.executable, str(HELPER), *args]


def run_cli(env: dict[str, str], *args: str, timeout: float = 60) -> subprocess.CompletedProcess:
    """Run ``msg-tools`` to completion, capturing text output."""
    return subprocess.run(cli_cmd(*args), cwd=REPO, env=env, capture_output=True, text=True,
                          timeout=timeout)


class Processes:
    """Starts subprocesses and guarantees they are gone at teardown.

    A reader thread per stream collects output lines, so waiting for a line
    never blocks past its timeout.
    """

    def __init__(self) -> None:
        self.started: list[subprocess.Popen] = []
        self._output: dict[int, tuple[list[str], list[str], list[threading.Thread]]] = {}

    def start(self, cmd: list[str], env: dict[str, str]) -> subprocess.Popen:
        proc = subprocess.Popen(cmd, cwd=REPO, env=env, stdout=subprocess.PIPE,
                                stderr=subprocess.PIPE, text=True, start_new_session=True)
        self.started.append(proc)
        out: list[str] = []
        err: list[str] = []
        threads = [threading.Thread(target=lambda s=s, b=b: b.extend(iter(s.readline, "")),
                                    daemon=True) for s, b in ((proc.stdout, out), (proc.stderr, err))]
        for t in threads:
            t.start()
        self._output[proc.pid] = (out, err, threads)
        return proc

    def wait_for_line(self, proc: subprocess.Popen, text: str, timeout: float = 20) -> str:
        """Wait until a stdout line contains ``text`` (AssertionError after ``timeout``)."""
        out, err, _ = self._output[proc.pid]
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            for line in list(out):
                if text in line:
                    return line
            if proc.poll() is not None and not any(text in line for line in out):
                time.sleep(0.2)
                if not any(text in line for line in out):
                    break
            time.sleep(0.05)
        raise AssertionError(f"{text!r} not printed within {timeout} s; stdout={''.join(out)!r} "
                             f"stderr={''.join(err)!r}")

    def stop(self, proc: subprocess.Popen, sig: int = signal.SIGINT, timeout: float = 20
             ) -> tuple[int, str, str]:
        """Send ``sig``, wait, and return ``(returncode, stdout, stderr)``."""
        if proc.poll() is None:
            proc.send_signal(sig)
        proc.wait(timeout=timeout)
        out, err, threads = self._output[proc.pid]
        for t in threads:
            t.join(timeout=5)
        return proc.returncode, "".join(out), "".join(err)

    def cleanup(self) -> None:
        for proc in self.started:
            if proc.poll() is None:
                try:
                    os.killpg(proc.pid, signal.SIGKILL)
                except ProcessLookupError:
                    pass
                proc.wait(timeout=10)


@pytest.fixture
def procs():
    """A :class:`Processes`; every process it started is killed at teardown."""
    p = Processes()
    try:
        yield p
    finally:
        p.cleanup()


if __name__ == "__main__":
    if len(sys.argv) < 2 or sys.argv[1] != "publish":
        sys.exit("usage: msg_tools_helpers.py publish [options]")
    sys.exit(publish_main(sys.argv[2:]))
