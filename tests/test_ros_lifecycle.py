"""Managed nodes over real DDS: ``msg-tools lifecycle``, parameters through the parameter services, config/*.yaml."""
from __future__ import annotations

import subprocess
import sys
import time

from cell_probe import probe
from cell_processes import REPO, node_cmd, procs  # noqa: F401
from fault_helpers import CellRun, cell_args


def lifecycle(env: dict, *args: str) -> subprocess.CompletedProcess:
    """``msg-tools lifecycle ARGS``; ``get``/``set``/``list`` wait up to 60 s for the node's services and answer
    (they return as soon as it answers: a node starting on a loaded machine can take longer than the
    tool's default 10 s, and ``configure`` loads the printer's compiled kernels)."""
    waits = ["--timeout", "60"] if args[0] in ("get", "set", "list") else []
    return subprocess.run([sys.executable, "-m", "msg_tools.cli", "lifecycle", *args, *waits], cwd=REPO, env=env,
                          capture_output=True, text=True, timeout=120)


def lifecycle_says(env: dict, expected: str, *args: str) -> None:
    """``msg-tools lifecycle ARGS`` prints ``expected``; else the assertion shows what it did print and why."""
    done = lifecycle(env, *args)
    assert done.stdout.strip() == expected, f"lifecycle {' '.join(args)}: {done}"


def asked_until_answered(p, client, request, what: str):
    """The answer to ``request``, sent again every ``RESEND_S`` until a copy is answered (only for requests
    that may be served twice: a response Fast DDS drops is asked for again, as msg_tools.lifecycle does)."""
    from msg_tools.lifecycle import RESEND_S
    futures = []

    def send() -> None:
        futures.append(client.call_async(request))
    p.retry_until(send, lambda: any(f.done() for f in futures), what, period=RESEND_S, attempts=int(30 / RESEND_S))
    return next(f for f in futures if f.done()).result()


def set_parameter(p, node: str, name: str, value):
    """Set one parameter through ``<node>/set_parameters``; ``(successful, reason)``."""
    from rcl_interfaces.srv import SetParameters
    from rclpy.parameter import Parameter
    client = p.node.create_client(SetParameters, f"/{node}/set_parameters")
    p.spin_until(client.service_is_ready, 30, f"{node}/set_parameters")
    request = SetParameters.Request(parameters=[Parameter(name, value=value).to_parameter_msg()])
    result = asked_until_answered(p, client, request, "set_parameters answer").results[0]
    return result.successful, result.reason


def get_parameters(p, node: str, names: list[str]) -> list:
    from rcl_interfaces.srv import GetParameters
    from rclpy.parameter import parameter_value_to_python
    client = p.node.create_client(GetParameters, f"/{node}/get_parameters")
    p.spin_until(client.service_is_ready, 30, f"{node}/get_parameters")
    answer = asked_until_answered(p, client, GetParameters.Request(names=names), "get_parameters answer")
    return [parameter_value_to_python(v) for v in answer.values]


def test_lifecycle_verbs_and_live_parameters(procs, ros_domain, ros_env):  # noqa: F811
    printer = procs.start(node_cmd("printer_node", "--params-file", str(REPO / "config" / "printer_node.yaml"),
                                   "-p", "autostart:=false"), ros_env)
    lifecycle_says(ros_env, "unconfigured [1]", "get", "/printer_node")
    deadline = time.monotonic() + 90          # a fresh process discovers the graph anew: as long as that takes
    while "/printer_node" not in (listing := lifecycle(ros_env, "nodes", "--wait", "2")).stdout.split():
        assert time.monotonic() < deadline, f"lifecycle nodes never listed /printer_node: {listing}"
    listed = lifecycle(ros_env, "list", "/printer_node").stdout
    assert "- configure [1]\n\tStart: unconfigured\n\tGoal: configuring" in listed
    with probe() as p:
        # unconfigured: a fixed parameter may still change (it is used at the next configure)
        assert get_parameters(p, "printer_node", ["rows", "cols", "seed"]) == [48, 48, 3]   # from config/
        assert set_parameter(p, "printer_node", "seed", 4) == (True, "")
        lifecycle_says(ros_env, "Transitioning successful", "set", "/printer_node", "configure")
        lifecycle_says(ros_env, "inactive [2]", "get", "printer_node")
        ok, reason = set_parameter(p, "printer_node", "seed", 5)
        assert not ok and reason == "parameter seed cannot change while printer_node is inactive (cleanup first)"
        assert set_parameter(p, "printer_node", "log_level", "debug") == (True, "")
        ok, reason = set_parameter(p, "printer_node", "log_level", "loud")
        assert not ok and "must be one of" in reason
        lifecycle_says(ros_env, "Transitioning successful", "set", "printer_node", "activate")
        p.wait_ready("printer")                       # active: it announces itself and takes jobs
        bad = lifecycle(ros_env, "set", "printer_node", "configure")
        assert bad.returncode == 1 and "Unknown transition requested" in bad.stdout and "- deactivate [4]" in bad.stdout
        lifecycle_says(ros_env, "Transitioning successful", "set", "printer_node", "deactivate")
        lifecycle_says(ros_env, "Transitioning successful", "set", "printer_node", "cleanup")
        assert get_parameters(p, "printer_node", ["seed"]) == [4]
    assert printer.poll() is None
    _code, _out, err = procs.stop(printer)
    assert "configured: printer: grid 48x48, seed 4" in err


def test_controller_failing_configure_is_reported_by_name(ros_env, tmp_path):
    """The supervisor drives configure; a node that fails it is named and the job ends as a configuration
    error (exit 2, no --resume suggested: resuming cannot help)."""
    run = CellRun(ros_env, *cell_args(tmp_path / "bag", 3, 0, "--controller-param", "max_scan_abs_nm:=-1.0"))
    assert run.wait(120) == 2
    assert "--resume" not in run.stdout + run.stderr
    assert "controller_node failed the lifecycle transition 'configure'" in run.stderr, run.stderr


def change_state(p, node: str, *, transition_id: int = 0, label: str = "") -> bool:
    """One request on ``<node>/change_state`` as ``ros2 service call`` sends it (no client-side check)."""
    from lifecycle_msgs.srv import ChangeState
    client = p.node.create_client(ChangeState, f"/{node}/change_state")
    p.spin_until(client.service_is_ready, 30, f"{node}/change_state")
    request = ChangeState.Request()
    request.transition.id, request.transition.label = transition_id, label
    future = client.call_async(request)
    p.spin_until(future.done, 30, f"an answer from {node}/change_state")
    return future.result().success


def get_state(p, node: str) -> str:
    from lifecycle_msgs.srv import GetState
    client = p.node.create_client(GetState, f"/{node}/get_state")
    p.spin_until(client.service_is_ready, 30, f"{node}/get_state")
    return asked_until_answered(p, client, GetState.Request(), f"an answer from {node}/get_state").current_state.label


def test_a_transition_invalid_in_the_state_is_answered_false_at_once(procs, ros_domain, ros_env):  # noqa: F811
    """Printer and controller, active: configure (by id 1 and by label) is not a transition of ``active``;
    the service answers ``success: false`` with a WARN (rclpy alone raises in the callback and never
    answers); a valid one (deactivate, by label) still goes through rclpy's own handler."""
    nodes = {name: procs.start(node_cmd(name, "-p", "rows:=16", "-p", "cols:=16") if name == "printer_node"
                               else node_cmd(name, "-p", "preset:=test2"), ros_env)
             for name in ("printer_node", "controller_node")}
    with probe() as p:
        for name in nodes:
            p.spin_until(lambda name=name: get_state(p, name) == "active", 60, f"{name} active")
            assert change_state(p, name, transition_id=1) is False
            assert change_state(p, name, label="configure") is False
            assert change_state(p, name, transition_id=99) is False
            assert change_state(p, name, label="deactivate") is True
            assert get_state(p, name) == "inactive"
            assert change_state(p, name, transition_id=4) is False       # deactivate again: not from inactive
    for name, proc in nodes.items():
        assert proc.poll() is None
        _code, out, err = procs.stop(proc)
        assert "transition id 1 is not valid in state active (valid: deactivate [4], shutdown [7]); refused" \
            in out + err, name
        assert "transition 'configure' is not valid in state active" in out + err
        assert "internal error" not in out + err
