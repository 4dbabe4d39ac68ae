"""``msg-tools lifecycle``: the ``ros2 lifecycle`` verbs over the standard ``lifecycle_msgs`` services.

``nodes``                 managed nodes in the graph (those offering ``<node>/get_state``)
``get NODE``              the node's state, e.g. ``active [3]``
``list NODE``             the transitions available now, e.g. ``- deactivate [4]`` with start and goal
``set NODE TRANSITION``   trigger a transition by label or id: ``Transitioning successful`` / ``failed``

Node names are resolved as ``ros2 lifecycle`` resolves them: relative names against
``--namespace`` (default ``/``).
"""
from __future__ import annotations

import time
from typing import Any

from .runtime import ros_node, spin_until

GET_STATE_TYPE = "lifecycle_msgs/srv/GetState"


def _absolute(name: str, namespace: str) -> str:
    if name.startswith("/"):
        return name
    ns = "/" + namespace.strip("/") if namespace.strip("/") else ""
    return f"{ns}/{name}"


def lifecycle_nodes(node: Any, wait_s: float, flag: Any) -> list[str]:
    """Full names of the nodes that offer ``~/get_state`` (``lifecycle_msgs/srv/GetState``)."""
    deadline = time.monotonic() + wait_s
    spin_until(node, flag, done=lambda: time.monotonic() > deadline)
    names = []
    for name, types in node.get_service_names_and_types():
        if name.endswith("/get_state") and GET_STATE_TYPE in types:
            names.append(name[: -len("/get_state")])
    return sorted(names)


#: How long a request that may be served twice waits for its answer before it goes out again (s).
RESEND_S = 1.0


def call_service(node: Any, flag: Any, srv_type: type, service: str, request: Any, timeout: float,
                 resend_s: float | None = None) -> Any:
    """Call ``service`` once it is available; the first response, or ``None`` after ``timeout`` s.

    ``resend_s``: send the request again every ``resend_s`` s until one copy is answered. Only for a
    request that may be served twice (a query, or a command whose repetition changes nothing). A
    server on Fast DDS drops its response when its response writer has not matched the client's
    response reader within 100 ms (ros2/rmw_fastrtps#842; the client cannot see that match), which
    a loaded machine does now and then: one request would then wait in vain for the whole timeout.
    """
    client = node.create_client(srv_type, service)
    deadline = time.monotonic() + timeout
    spin_until(node, flag, done=lambda: client.service_is_ready() or time.monotonic() > deadline)
    if not client.service_is_ready():
        return None
    futures: list[Any] = []
    while not flag.stopped and time.monotonic() < deadline:
        futures.append(client.call_async(request))
        wait_s = deadline - time.monotonic() if resend_s is None else min(resend_s, deadline - time.monotonic())
        spin_until(node, flag, done=lambda: any(f.done() for f in futures), timeout_s=max(0.0, wait_s))
        answered = next((f for f in futures if f.done()), None)
        if answered is not None:
            return answered.result()
    return None


def run(args: Any) -> int:
    from lifecycle_msgs.srv import ChangeState, GetAvailableTransitions, GetState

    with ros_node("msg_tools_lifecycle") as (node, flag):
        if args.command == "nodes":
            for name in lifecycle_nodes(node, args.wait, flag):
                print(name)
            return 0
        target = _absolute(args.node, args.namespace)
        missing = f"msg-tools lifecycle: node {target} offers no lifecycle services within {args.timeout:g} s " \
                  "(is it running, in this ROS_DOMAIN_ID, and a lifecycle node?)"
        if args.command == "get":
            result = call_service(node, flag, GetState, f"{target}/get_state", GetState.Request(), args.timeout,
                                  RESEND_S)
            if result is None:
                print(missing)
                return 2
            print(f"{result.current_state.label} [{result.current_state.id}]")
            return 0
        result = call_service(node, flag, GetAvailableTransitions, f"{target}/get_available_transitions",
                              GetAvailableTransitions.Request(), args.timeout, RESEND_S)
        if result is None:
            print(missing)
            return 2
        transitions = result.available_transitions
        if args.command == "list":
            for t in transitions:
                print(f"- {t.transition.label} [{t.transition.id}]\n\tStart: {t.start_state.label}\n"
                      f"\tGoal: {t.goal_state.label}")
            return 0
        wanted = [t for t in transitions if args.transition in (t.transition.label, str(t.transition.id))]
        if not wanted:
            print("Unknown transition requested, available ones are:")
            for t in transitions:
                print(f"- {t.transition.label} [{t.transition.id}]")
            return 1
        request = ChangeState.Request()
        request.transition.id = wanted[0].transition.id
        answer = call_service(node, flag, ChangeState, f"{target}/change_state", request, args.timeout)
        if answer is None:
            print(missing)
            return 2
        print("Transitioning successful" if answer.success else "Transitioning failed")
        return 0 if answer.success else 1


def add_parser(subparsers: Any) -> None:
    """Register ``msg-tools lifecycle``."""
    p = subparsers.add_parser("lifecycle", help="get and set the state of managed nodes (like ros2 lifecycle)",
                              description=__doc__.split("\n\n")[0],
                              epilog="examples:\n  msg-tools lifecycle nodes\n  msg-tools lifecycle get /printer_node\n"
                                     "  msg-tools lifecycle list /printer_node\n"
                                     "  msg-tools lifecycle set /printer_node deactivate\n"
                                     "  msg-tools lifecycle set controller_node activate --namespace cell1",
                              formatter_class=__import__("argparse").RawDescriptionHelpFormatter)
    sub = p.add_subparsers(dest="command", metavar="COMMAND", required=True)
    nodes = sub.add_parser("nodes", help="list the managed nodes in the graph")
    nodes.add_argument("--wait", type=float, default=2.0,
                       help="discovery time, s (default 2; there is no daemon that already knows the graph)")
    for name, text in (("get", "print the node's current state"), ("list", "list the transitions available now"),
                       ("set", "trigger a transition")):
        q = sub.add_parser(name, help=text)
        q.add_argument("node", help="node name, e.g. /printer_node or printer_node with --namespace")
        if name == "set":
            q.add_argument("transition", help="transition label or id, e.g. configure, activate, deactivate")
        q.add_argument("--namespace", default="/", help="namespace of a relative node name (default /)")
        q.add_argument("--timeout", type=float, default=10.0, help="wait for the node's services, s (default 10)")
    p.set_defaults(func=run)
