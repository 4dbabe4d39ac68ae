"""``silc-cell`` across hosts: which processes of a cell run here, how DDS finds the others, the run key.

One cell is four kinds of process: the printer, the controller, the supervisor and
the recorder (``msg-tools record``). By default ``silc-cell`` runs them all on this
host, on loopback. Split across hosts, every host runs ``silc-cell`` with the same job
options and its own ``--nodes`` (e.g. printer on host A, controller on host B,
supervisor and recorder on host C), one discovery switch (``--discovery-server
HOST:PORT``, the standard ``ROS_DISCOVERY_SERVER``, or ``--peers`` for unicast initial
peers; see :mod:`msg_tools.dds`) and the same run key in ``SILC_CELL_TOKEN`` (or
``--unsigned`` everywhere). The host with the supervisor owns the job: it ends when
the job ends. The other hosts serve their nodes (restarting one that dies, with its
durable state in the local job directory) until Ctrl-C / SIGTERM.
"""
from __future__ import annotations

import argparse
from typing import MutableMapping

from msg_tools.dds import (
    DISCOVERY_SERVER_VARIABLE,
    INTERFACE_VARIABLE,
    PEERS_VARIABLE,
    SHM_VARIABLE,
    apply_dds_profile,
)

from ..cell.auth import TOKEN_ENV, CellKey, new_token

#: The processes of one cell, in the order they start.
CELL_PROCESSES = ("recorder", "printer", "controller", "supervisor")


def parse_nodes(text: str) -> tuple[str, ...]:
    """``--nodes``: a comma-separated subset of :data:`CELL_PROCESSES` (``all`` for every one)."""
    items = [item.strip().removesuffix("_node") for item in text.split(",") if item.strip()]
    if items == ["all"]:
        return CELL_PROCESSES
    unknown = [item for item in items if item not in CELL_PROCESSES]
    if unknown or not items:
        raise argparse.ArgumentTypeError(
            f"--nodes {text!r}: choose from {', '.join(CELL_PROCESSES)} (comma-separated) or all")
    return tuple(name for name in CELL_PROCESSES if name in items)


def add_deployment_options(parser: argparse.ArgumentParser) -> None:
    """The options of a cell across hosts (README "Deployment")."""
    group = parser.add_argument_group(
        "a cell across hosts (README \"Deployment\"; every host: the same job options, its own --nodes, "
        "one discovery switch, the same SILC_CELL_TOKEN)")
    group.add_argument("--nodes", type=parse_nodes, default=CELL_PROCESSES, metavar="LIST",
                       help="the processes of the cell that run on this host, comma-separated from recorder, "
                            "printer, controller, supervisor (default all). A host without the supervisor serves "
                            "its nodes until Ctrl-C / SIGTERM")
    discovery = group.add_mutually_exclusive_group()
    discovery.add_argument("--discovery-server", metavar="HOST:PORT",
                           help="find the other hosts through this Fast DDS discovery server (';'-separated for "
                                "several; sets ROS_DISCOVERY_SERVER; start one with msg-tools discovery-server)")
    discovery.add_argument("--peers", metavar="ADDR,ADDR,...",
                           help="find them by unicast to these initial peers, every host of the cell (sets "
                                "SILC_DDS_PEERS)")
    group.add_argument("--dds-address", metavar="ADDR",
                       help="this host's address on the cell network, where DDS binds (default: the source "
                            "address of the route to the discovery server, or the local one of --peers)")
    group.add_argument("--no-shm", action="store_true",
                       help="no shared-memory transport: processes on one host talk over UDP too")
    group.add_argument("--unsigned", action="store_true",
                       help="sign nothing and check nothing (every host of the cell must then run unsigned); "
                            "default: a fresh run key when the whole cell runs here, else the key in "
                            "SILC_CELL_TOKEN (the same on every host)")


def deployment_environment(args: argparse.Namespace, env: MutableMapping[str, str]) -> str | None:
    """Put the discovery switch of ``args`` into ``env`` and select the DDS profile; the profile path.

    ``ValueError`` (one line naming the option) for an address that does not parse or route.
    """
    if args.discovery_server:
        env[DISCOVERY_SERVER_VARIABLE] = args.discovery_server
    if args.peers:
        env[PEERS_VARIABLE] = args.peers
    if args.dds_address:
        env[INTERFACE_VARIABLE] = args.dds_address
    if args.no_shm:
        env[SHM_VARIABLE] = "0"
    return apply_dds_profile(env)


def run_token(args: argparse.Namespace, env: MutableMapping[str, str]) -> str | None:
    """The run key the cell's processes get in ``env`` (``None``: unsigned); ``ValueError`` when it cannot be had.

    The whole cell on this host draws a fresh key for the run (as a single-host cell always did);
    part of a cell uses the one in ``SILC_CELL_TOKEN`` (every host must hold the same), or runs
    ``--unsigned``.
    """
    if args.unsigned:
        env.pop(TOKEN_ENV, None)
        return None
    given = env.get(TOKEN_ENV, "")
    if tuple(args.nodes) != CELL_PROCESSES:
        if given:
            CellKey.from_hex(given)       # a malformed key is refused here, not by every node
            return given
        raise ValueError(f"--nodes {','.join(args.nodes)}: a cell across hosts needs the same run key on every "
                         f"host: export {TOKEN_ENV}=<64 hex digits> (e.g. from `python -c \"import secrets; "
                         f"print(secrets.token_hex(32))\"`) on each, or run every host with --unsigned")
    token = new_token()
    env[TOKEN_ENV] = token
    return token
