"""``silc-cell ctl VERB``: job control of a running cell from a second terminal, through its supervisor's services."""
from __future__ import annotations

import argparse
import json
import sys
from typing import Sequence

from ...errors import ExitCode
from ...ros import interface as ri
from ..options import add_namespace_option, make_parser

CTL_VERBS = ("status", "pause", "resume", "abort", "pace")


def build_ctl_parser() -> argparse.ArgumentParser:
    p = make_parser(
        "silc-cell ctl",
        description="Control the job of a running cell through its supervisor's services "
                    "(std_srvs/srv/Trigger ~/status, ~/pause, ~/resume, ~/abort; pace sets the live "
                    "parameter pace_s).",
        epilog="examples:\n  silc-cell ctl status\n  silc-cell ctl pause --namespace cell1\n"
               "  silc-cell ctl resume --namespace cell1\n  silc-cell ctl pace 0.5\n  silc-cell ctl abort\n\n"
               "exit code: 0 done, 1 refused by the supervisor, 2 no supervisor answered.")
    p.add_argument("verb", choices=CTL_VERBS, help="what to do")
    p.add_argument("value", nargs="?", type=float, metavar="S", help="for pace: seconds between two layers")
    add_namespace_option(p)
    p.add_argument("--timeout", type=float, default=10.0, metavar="S", help="wait for the supervisor, s (default 10)")
    return p


def ctl_main(argv: Sequence[str]) -> int:
    args = build_ctl_parser().parse_args(argv)
    if (args.verb == "pace") != (args.value is not None):
        print("silc-cell ctl: pace takes one value in seconds (and only pace takes a value)", file=sys.stderr)
        return ExitCode.BAD_INPUT
    from msg_tools.lifecycle import RESEND_S
    from msg_tools.lifecycle import call_service as _call
    from msg_tools.runtime import ros_node
    service = ri.topic_path(args.namespace, f"supervisor_node/{'set_parameters' if args.verb == 'pace' else args.verb}")
    with ros_node("silc_cell_ctl") as (node, flag):
        if args.verb == "pace":
            from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
            from rcl_interfaces.srv import SetParameters
            request = SetParameters.Request(parameters=[Parameter(name="pace_s", value=ParameterValue(
                type=ParameterType.PARAMETER_DOUBLE, double_value=float(args.value)))])
            result = _call(node, flag, SetParameters, service, request, args.timeout, RESEND_S)   # idempotent
            answer = None if result is None else (result.results[0].successful,
                                                  f"pace_s = {args.value:g} s" if result.results[0].successful
                                                  else result.results[0].reason)
        else:
            from std_srvs.srv import Trigger
            # status and pause may be served twice (a second pause answers "already paused"), resume and
            # abort not: their first answer would be lost, the second say "not paused" / "nothing to abort"
            result = _call(node, flag, Trigger, service, Trigger.Request(), args.timeout,
                           RESEND_S if args.verb in ("status", "pause") else None)
            answer = None if result is None else (result.success, result.message)
    if answer is None:
        print(f"silc-cell ctl: no supervisor answered on {service} within {args.timeout:g} s "
              "(is the cell running? same ROS_DOMAIN_ID and --namespace?)", file=sys.stderr)
        return ExitCode.BAD_INPUT
    ok, message = answer
    if args.verb == "status" and ok:
        status = json.loads(message)
        nodes = ", ".join(f"{k} {v}" for k, v in status.pop("nodes", {}).items())
        if status.get("campaign"):       # a build of a campaign, counted from 1 as everywhere a person reads
            status["build"] = f"{status['build'] + 1} of {status.pop('builds')} " \
                              f"({status.pop('completed_builds', 0)} done)"
        for key, value in status.items():
            if value not in ("", None):
                print(f"{key}: {value}")
        if nodes:
            print(f"nodes: {nodes}")
    else:
        print(message, file=sys.stdout if ok else sys.stderr)
    return ExitCode.OK if ok else ExitCode.FAILED


__all__ = ["CTL_VERBS", "build_ctl_parser", "ctl_main"]
