"""``msg-tools discovery-server`` and ``msg-tools dds-profile``: the DDS side of a cell across hosts.

``discovery-server`` runs the Fast DDS Discovery Server shipped with the installed wheels
(``fast-discovery-server`` beside the interpreter, like ``fastdds discovery``), with the
library path its binary needs. ``dds-profile`` prints the Fast DDS profile a process started
with this environment (and these options) would use, and where it is (see :mod:`msg_tools.dds`).
"""
from __future__ import annotations

import argparse
import os
import sys
import sysconfig
from pathlib import Path
from typing import Any

from .dds import (
    DEFAULT_SERVER_PORT,
    DISCOVERY_SERVER_VARIABLE,
    INTERFACE_VARIABLE,
    PEERS_VARIABLE,
    SHM_VARIABLE,
    DdsSetup,
    DiscoveryServer,
    apply_dds_profile,
    check_local_address,
    dds_setup,
    generated_profile_path,
)

SERVER_BINARY = "fast-discovery-server"


def server_command(address: str, port: int, server_id: int) -> tuple[list[str], dict[str, str]]:
    """The command line and environment of the shipped discovery server (``FileNotFoundError`` if absent).

    The server reads a generated profile (``-x``; :func:`msg_tools.dds.profile_xml` mode ``serve``): besides
    listening on ``address:port`` it then also sends from ``address`` only (its command-line options would
    leave its sending sockets on 0.0.0.0). ``ValueError`` for an address that is not IPv4.
    """
    binary = Path(sys.executable).with_name(SERVER_BINARY)
    if not binary.exists():
        raise FileNotFoundError(f"{binary} not found (it ships with the fastrtps wheel of requirements.txt)")
    server = DiscoveryServer(server_id, address, port)
    profile = generated_profile_path(DdsSetup("serve", address, servers=(server,), shm=False))
    libs = [Path(sys.prefix) / "lib", Path(sysconfig.get_paths()["purelib"]) / "ros_fastrtps.libs"]
    env = dict(os.environ)
    env["LD_LIBRARY_PATH"] = os.pathsep.join([str(p) for p in libs if p.is_dir()]
                                             + [p for p in [env.get("LD_LIBRARY_PATH", "")] if p])
    return [str(binary), "-x", profile], env


def add_parser(subparsers: Any) -> None:
    """Register ``discovery-server`` and ``dds-profile``."""
    p = subparsers.add_parser(
        "discovery-server", help="run the Fast DDS Discovery Server (for a cell across hosts)",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        description="Run the Fast DDS Discovery Server of the installed wheels in the foreground (Ctrl-C stops\n"
                    "it). Every process of the cell then finds the others through it:\n"
                    "ROS_DISCOVERY_SERVER=ADDRESS:PORT (or silc-cell --discovery-server ADDRESS:PORT) on each host.",
        epilog="examples:\n  msg-tools discovery-server --address 10.0.0.3\n"
               "  msg-tools discovery-server --address 10.0.0.3 --port 11888 --id 1   # second server: "
               "ROS_DISCOVERY_SERVER=';10.0.0.3:11888'")
    p.add_argument("--address", default="0.0.0.0", help="IPv4 address to listen on (default 0.0.0.0: every one)")
    p.add_argument("--port", type=int, default=DEFAULT_SERVER_PORT, help=f"UDP port (default {DEFAULT_SERVER_PORT})")
    p.add_argument("--id", type=int, default=0, dest="server_id",
                   help="server id: its position in ROS_DISCOVERY_SERVER (default 0)")

    def run_server(a: argparse.Namespace) -> int:
        if not 0 <= a.server_id <= 255 or not 0 < a.port < 65536:
            print("discovery-server: --id must be in 0..255 and --port in 1..65535", file=sys.stderr)
            return 2
        try:
            check_local_address(a.address, "--address")
        except ValueError as exc:
            print(f"discovery-server: {exc}", file=sys.stderr)
            return 2
        try:
            cmd, env = server_command(a.address, a.port, a.server_id)
        except FileNotFoundError as exc:
            print(f"discovery-server: {exc}", file=sys.stderr)
            return 1
        except ValueError as exc:
            print(f"discovery-server: --address {a.address}: {exc}", file=sys.stderr)
            return 2
        print(f"discovery-server: {' '.join(cmd)}", flush=True)
        os.execve(cmd[0], cmd, env)
        return 1  # pragma: no cover - execve does not return
    p.set_defaults(func=run_server)

    q = subparsers.add_parser(
        "dds-profile", help="print the Fast DDS profile this environment selects",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        description="Print the Fast DDS XML profile a process started with this environment uses (loopback by\n"
                    "default; ROS_DISCOVERY_SERVER or SILC_DDS_PEERS select a profile for a cell across hosts),\n"
                    "its path on stderr. The options set the same variables for this one command.",
        epilog="examples:\n  msg-tools dds-profile\n  msg-tools dds-profile --discovery-server 10.0.0.3:11811\n"
               "  msg-tools dds-profile --peers 10.0.0.1,10.0.0.2,10.0.0.3 --interface 10.0.0.2 --no-shm")
    group = q.add_mutually_exclusive_group()
    group.add_argument("--discovery-server", metavar="HOST:PORT", help=f"as {DISCOVERY_SERVER_VARIABLE}")
    group.add_argument("--peers", metavar="ADDR,ADDR,...", help=f"as {PEERS_VARIABLE}")
    q.add_argument("--interface", metavar="ADDR", help=f"as {INTERFACE_VARIABLE}: this host's address")
    q.add_argument("--no-shm", action="store_true", help=f"as {SHM_VARIABLE}=0")

    def run_profile(a: argparse.Namespace) -> int:
        env = {k: v for k, v in os.environ.items() if k not in ("FASTDDS_DEFAULT_PROFILES_FILE",
                                                                 "FASTRTPS_DEFAULT_PROFILES_FILE")}
        for name, value in ((DISCOVERY_SERVER_VARIABLE, a.discovery_server), (PEERS_VARIABLE, a.peers),
                            (INTERFACE_VARIABLE, a.interface), (SHM_VARIABLE, "0" if a.no_shm else None)):
            if value:
                env[name] = value
        try:
            setup = dds_setup(env)
            path = apply_dds_profile(env, check_address=False)
        except ValueError as exc:
            print(f"dds-profile: {exc}", file=sys.stderr)
            return 2
        if path is None:
            print("dds-profile: SILC_DDS_LOOPBACK=0: no profile is selected (Fast DDS defaults or your own)",
                  file=sys.stderr)
            return 0
        print(f"dds-profile: {setup.mode}, this host {setup.address}: {path}", file=sys.stderr)
        sys.stdout.write(Path(path).read_text())
        return 0
    q.set_defaults(func=run_profile)
