"""Processes of the ROS cell tests: node and ``silc-cell`` command lines, process trees, their sockets.

Every DDS graph runs in its own ROS_DOMAIN_ID (``ros_env`` / ``ros_domain`` fixtures of conftest.py);
every process a test starts through ``procs`` (re-exported here) is killed at teardown.
"""
from __future__ import annotations

import os
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Callable

from msg_tools_helpers import Processes, procs  # noqa: F401  (fixture re-exported)

REPO = Path(__file__).resolve().parents[1]
SMALL = ("-p", "rows:=24", "-p", "cols:=24")


def descendants(root: int) -> set[int]:
    """``root`` and every process below it (from ``/proc``)."""
    children: dict[int, list[int]] = {}
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                stat = Path(f"/proc/{entry}/stat").read_text()
            except OSError:
                continue
            children.setdefault(int(stat.rsplit(")", 1)[1].split()[1]), []).append(int(entry))
    out, todo = set(), [root]
    while todo:
        pid = todo.pop()
        out.add(pid)
        todo.extend(children.get(pid, []))
    return out


def inet_sockets(pid: int) -> dict[str, tuple[str, str]]:
    """inode -> (protocol, local address hex) of every IPv4/IPv6 UDP/TCP socket of ``pid``'s network namespace."""
    table = {}
    for proto in ("udp", "udp6", "tcp", "tcp6"):
        try:
            lines = Path(f"/proc/{pid}/net/{proto}").read_text().splitlines()[1:]
        except OSError:
            continue
        for line in lines:
            fields = line.split()
            table[fields[9]] = (proto, fields[1].rsplit(":", 1)[0])
    return table


def ipv4_hex(address: str) -> str:
    """``a.b.c.d`` as /proc/net/udp spells a local IPv4 address (little-endian hex)."""
    return "".join(f"{int(part):02X}" for part in reversed(address.split(".")))


def sample_sockets(pids: Callable[[], set[int]], seen: dict[int, set], stop: threading.Event) -> None:
    """Until ``stop``: add the (protocol, local address hex) of every inet socket of every process of ``pids()``
    to ``seen[pid]`` (each process's sockets looked up in its own network namespace)."""
    while not stop.is_set():
        tables: dict[str, dict[str, tuple[str, str]]] = {}
        for pid in pids():
            try:
                netns = os.readlink(f"/proc/{pid}/ns/net")
                table = tables.get(netns)
                if table is None:
                    table = tables[netns] = inet_sockets(pid)
                for fd in os.listdir(f"/proc/{pid}/fd"):
                    target = os.readlink(f"/proc/{pid}/fd/{fd}")
                    if target.startswith("socket:[") and target[8:-1] in table:
                        seen.setdefault(pid, set()).add(table[target[8:-1]])
            except OSError:
                continue
        time.sleep(0.05)


def node_cmd(module: str, *ros_args: str, namespace: str = "") -> list[str]:
    """Command line of ``python -m silc_ros.<module> --ros-args ...``."""
    args = ["--ros-args", "--log-level", "info"]
    if namespace:
        args += ["-r", f"__ns:=/{namespace}"]
    return [sys.executable, "-m", f"silc_ros.ros.{module}", *args, *ros_args]


def cell_cmd(*args: str) -> list[str]:
    return [sys.executable, "-m", "silc_ros.cli.cell", *args]


def ctl_while_running(env: dict, running: Callable[[], bool], *args: str,
                      timeout_s: float = 10.0) -> subprocess.CompletedProcess:
    """``silc-cell ctl ARGS --timeout timeout_s``, tried again while ``running()`` says the cell is alive.

    A fresh ``ctl`` process must start and discover the supervisor's services, which on a loaded machine
    takes an unbounded number of seconds; as long as the cell runs its supervisor is there, so an
    unanswered try ("no supervisor answered") is repeated, as an operator would. Any other answer, or one
    given when the cell has ended, is returned.
    """
    while True:
        done = subprocess.run(cell_cmd("ctl", *args, "--timeout", f"{timeout_s:g}"), cwd=REPO, env=env,
                              capture_output=True, text=True, timeout=timeout_s + 600)
        if done.returncode != 2 or "no supervisor answered" not in done.stderr or not running():
            return done
