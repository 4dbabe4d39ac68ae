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
    """``root`` and every process below it, alive now.

    Read from each thread's ``/proc/PID/task/TID/children`` down from ``root``: only the subtree, so the
    cost does not grow with the processes of the other tests (reading every ``/proc/PID/stat`` of a loaded
    box, once per line of a cell's output, took about 25 s of the workers' py-spy samples in one run).
    """
    out, todo = set(), [root]
    while todo:
        pid = todo.pop()
        if pid in out:
            continue
        out.add(pid)
        try:
            threads = os.listdir(f"/proc/{pid}/task")
        except OSError:
            continue
        for tid in threads:
            try:
                todo.extend(int(child) for child in Path(f"/proc/{pid}/task/{tid}/children").read_text().split())
            except OSError:
                continue
    return out


def inet_sockets(pid: int) -> dict[str, tuple[str, str, int]]:
    """inode -> (protocol, local address hex, local port) of every IPv4/IPv6 UDP/TCP socket of ``pid``'s
    network namespace."""
    table = {}
    for proto in ("udp", "udp6", "tcp", "tcp6"):
        try:
            lines = Path(f"/proc/{pid}/net/{proto}").read_text().splitlines()[1:]
        except OSError:
            continue
        for line in lines:
            fields = line.split()
            address, port = fields[1].rsplit(":", 1)
            table[fields[9]] = (proto, address, int(port, 16))
    return table


def ipv4_hex(address: str) -> str:
    """``a.b.c.d`` as /proc/net/udp spells a local IPv4 address (little-endian hex)."""
    return "".join(f"{int(part):02X}" for part in reversed(address.split(".")))


#: How often :func:`sample_sockets` reads a namespace's socket tables again while one of its sockets is unsettled.
RESCAN_S = 0.5


def sample_sockets(pids: Callable[[], set[int]], seen: dict[int, set], stop: threading.Event) -> None:
    """Until ``stop``: add the (protocol, local address hex) of every inet socket of every process of ``pids()``
    to ``seen[pid]`` (each process's sockets looked up in its own network namespace).

    A namespace's socket tables are read again at once when a process holds a socket not seen before, at
    most every :data:`RESCAN_S` while some socket is not in them (a unix socket, or an inet socket not bound
    yet, which the tables do not list) or not bound (port 0), and not at all once every socket is listed and
    bound: a bound socket keeps its local address. (Parsing the tables 20 times a second took about 25 s
    of the workers' py-spy samples in one run.)
    """
    known: dict[str, dict[str, tuple[str, str, int]]] = {}      # netns -> inode -> inet socket, as last read
    met: dict[str, set[str]] = {}                                # netns -> every socket inode seen in an fd
    read_at: dict[str, float] = {}                               # netns -> when its tables were last read
    while not stop.is_set():
        for pid in pids():
            try:
                netns = os.readlink(f"/proc/{pid}/ns/net")
                table, inodes = known.setdefault(netns, {}), met.setdefault(netns, set())
                sockets = [target[8:-1] for target in (os.readlink(f"/proc/{pid}/fd/{fd}")
                                                       for fd in os.listdir(f"/proc/{pid}/fd"))
                           if target.startswith("socket:[")]
                unsettled = [i for i in sockets if i not in table or table[i][2] == 0]
                if any(i not in inodes for i in unsettled) or \
                        (unsettled and time.monotonic() - read_at.get(netns, 0.0) >= RESCAN_S):
                    table.update(inet_sockets(pid))
                    read_at[netns] = time.monotonic()
                inodes.update(sockets)
                for inode in sockets:
                    if inode in table:
                        seen.setdefault(pid, set()).add(table[inode][:2])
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
