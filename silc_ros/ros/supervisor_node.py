"""``supervisor_node``: sequences one job, manages the nodes' lifecycle, serves job control.

Every rule (discovery gate, start, grants and pace, retries, timeouts, abort,
pause/resume, metrics, durable state) is in
:class:`~silc_ros.cell.supervisor_job.SupervisorJob`; this node decodes scans and
diagnostics, reads the graph, calls it and publishes / prints / writes what it
returns. It also acts as the cell's lifecycle manager: it polls
``<node>/get_state`` of every ``managed_nodes`` entry and drives ``configure`` and
``activate`` through ``<node>/change_state`` (``lifecycle_msgs``), at start-up and
whenever a restarted node comes back unconfigured.

Job control (``std_srvs/srv/Trigger``, also ``silc-cell ctl``):
``~/status`` (JSON of the job's state), ``~/pause`` (no grant after the layer in
progress), ``~/resume``, ``~/abort`` (stop; the job directory stays resumable).

Exit code 0 = job done, 1 = job failed or aborted, 2 = bad parameters, 130 = interrupted.
"""
from __future__ import annotations

import json
import sys
import time
from pathlib import Path
from typing import Any

from rclpy.duration import Duration
from rclpy.node import Node

from ..cell.auth import CellKey
from ..cell.campaign import CampaignSupervisor, build_job_id, check_campaign
from ..cell.durable_state import FileStore
from ..cell.events import CommandOut, Diag, Finished, Say, SummaryOut, Throttle, Transition
from ..cell.jobdir import better_summary
from ..cell.supervisor_job import GraphView, SupervisorJob, SupervisorOptions
from ..errors import ExitCode
from ..model.references import DEFAULT_INCREMENT_NM
from . import interface as ri
from .cell_node import guarded
from .params import (
    LOG_LEVEL_SPEC,
    REFERENCE_SPECS,
    ParameterError,
    ParamSpec,
    declare_parameters,
    live_parameter_callback,
    node_main,
    reference_from_values,
    set_log_level,
)

SPECS = (
    ParamSpec("layers", 25, "int", "layers", "layers of the job"),
    ParamSpec("job_id", "", "str", "", "job id ('' = generated, e.g. job-20261213-075500-3fa2); of a campaign "
              "(builds >= 1) the campaign's id"),
    ParamSpec("builds", 0, "int", "",
              "0 = one job; K >= 1 = a print campaign: K builds of the same part in order, build b (0..K-1) the job "
              "<job_id>-b<b> on a fresh substrate (the controller needs b2b_model)"),
    ParamSpec("layer_timeout_s", 10.0, "float", "s", "wait for a layer's scan and diagnostics before a retry"),
    ParamSpec("max_retries", 3, "int", "", "re-publication requests per layer before the job is aborted"),
    ParamSpec("discovery_timeout_s", 30.0, "float", "s", "wait for printer and controller to appear"),
    ParamSpec("settle_s", 0.3, "float", "s", "extra wait after discovery so every endpoint is matched"),
    ParamSpec("extra_subscribers", 0, "int", "", "further subscribers (recorders) every cell topic must have"),
    ParamSpec("increment_nm", DEFAULT_INCREMENT_NM, "float", "nm",
              "desired increment per layer (of the pattern at full scale)"),
    ParamSpec("run_to_run", False, "bool", "",
              "the run-to-run experiment of Altın et al. (metrics against the substrate)"),
    ParamSpec("summary_json", "", "str", "path", "also write the summary and per-layer metrics here"),
    ParamSpec("state_dir", "", "str", "path",
              "durable job state: a supervisor restarted with the same job_id continues after the last "
              "completed layer ('' = none)"),
    ParamSpec("pace_s", 0.0, "float", "s", "shortest time between two grants (emulated print time; 0 = none)",
              live=True),
    ParamSpec("managed_nodes", (), "strings", "",
              "lifecycle nodes this supervisor configures and activates, e.g. [printer_node, controller_node] "
              "(names relative to its namespace; empty = none)"),
    ParamSpec("rows", 100, "int", "px", "grid rows M of the job's scans (others are refused)"),
    ParamSpec("cols", 100, "int", "px", "grid columns N of the job's scans"),
    *REFERENCE_SPECS,
    ParamSpec("recorder_status", "", "str", "topic",
              "status topic of the job's recorder (msg-tools record --status-topic): a layer completes only once "
              "the bag holds its scan, image, map and diagnostics ('' = no recorder to wait for)"),
    LOG_LEVEL_SPEC,
)
DESCRIPTION = """\
Job supervisor: starts the job, gates each layer, waits for each scan with a timeout and
bounded retries, computes per-layer metrics (layer/total error, roughness, model uncertainty,
update time), publishes progress and metrics on diagnostics, prints a line per layer and a
summary. Manages the lifecycle of managed_nodes; services ~/status, ~/pause, ~/resume, ~/abort
(std_srvs/srv/Trigger). Exit code 0 = job done, 1 = job failed, 2 = bad parameters, 130 = interrupted."""
EXAMPLES = ("--ros-args -r __ns:=/cell1 -p layers:=5 -p job_id:=job-demo",
            "--params-file config/supervisor_node.yaml",
            "--ros-args -p layers:=25 -p pace_s:=0.5 -p managed_nodes:=[printer_node,controller_node]")
CONTROL_SERVICES = ("status", "pause", "resume", "abort")
#: A lifecycle service call not answered within this long is abandoned (its node died) (s).
LIFECYCLE_CALL_TIMEOUT_S = 3.0


class SupervisorNode(Node):
    """ROS shell over :class:`~silc_ros.cell.supervisor_job.SupervisorJob`."""

    role = "supervisor"

    def __init__(self, context: Any = None, node_name: str = "supervisor_node") -> None:
        super().__init__(node_name, context=context)
        v = declare_parameters(self, SPECS)
        self.param_values = v
        set_log_level(self, v["log_level"])
        try:
            job_id = ri.check_job_id(v["job_id"] or ri.new_job_id())
            campaign = check_campaign(job_id, v["builds"]) if v["builds"] else ""
            options = SupervisorOptions(
                job_id=build_job_id(campaign, 0) if campaign else job_id, layers=v["layers"],
                layer_timeout_s=v["layer_timeout_s"], max_retries=v["max_retries"],
                discovery_timeout_s=v["discovery_timeout_s"], settle_s=v["settle_s"],
                extra_subscribers=v["extra_subscribers"], increment_nm=v["increment_nm"],
                run_to_run=v["run_to_run"], pace_s=v["pace_s"], managed=tuple(v["managed_nodes"]),
                shape=(v["rows"], v["cols"]), require_recorded=bool(v["recorder_status"]),
                reference=None if v["pattern"] == "flat" and not v["keep_out"]
                else reference_from_values(v, (v["rows"], v["cols"])), campaign=campaign, builds=v["builds"])
            self.key = CellKey.from_env()
            job = CampaignSupervisor if campaign else SupervisorJob
            self.job = job(options, time.monotonic(),
                           store=FileStore(v["state_dir"], "supervisor") if v["state_dir"] else None,
                           namespace=self.get_namespace(), key=self.key)
        except ValueError as exc:
            raise ParameterError(str(exc)) from None
        self.job_id = job_id
        self.throttle = Throttle()
        self.done = False
        self.exit_code = ExitCode.OK
        self.add_on_set_parameters_callback(live_parameter_callback(self, SPECS, self._apply_live,
                                                                    lambda: "while a job runs"))
        from diagnostic_msgs.msg import DiagnosticArray
        from sensor_msgs.msg import Image
        from std_msgs.msg import Float32MultiArray, String
        from std_srvs.srv import Trigger
        qos = ri.data_qos()
        self.command_pub = self.create_publisher(String, ri.JOB_COMMAND, ri.command_qos())
        self.diag_pub = self.create_publisher(DiagnosticArray, ri.DIAGNOSTICS, qos)
        self.create_subscription(Float32MultiArray, ri.TOPOGRAPHY_SCAN, self.on_scan, qos)
        self.create_subscription(Float32MultiArray, ri.PULSE_WIDTH_MAP, self.on_map, qos)
        self.create_subscription(Image, ri.TOPOGRAPHY_IMAGE, self.on_image, qos)
        # a deep history: a flood of foreign statuses on /diagnostics must not push out the cell's own
        self.create_subscription(DiagnosticArray, ri.DIAGNOSTICS, self.on_diagnostics, ri.data_qos(depth=200))
        if v["recorder_status"]:
            self.recorded_roles = {self.resolve_topic_name(ri.TOPOGRAPHY_SCAN): "scan",
                                   self.resolve_topic_name(ri.TOPOGRAPHY_IMAGE): "image",
                                   self.resolve_topic_name(ri.PULSE_WIDTH_MAP): "map",
                                   ri.DIAGNOSTICS: "diagnostics"}
            self.create_subscription(String, v["recorder_status"], self.on_recorder_status, qos)
        for name in CONTROL_SERVICES:
            self.create_service(Trigger, f"~/{name}", lambda req, resp, n=name: self.on_control(n, resp))
        self._lifecycle = {node: self._lifecycle_clients(node) for node in options.managed}
        self._in_flight: dict[str, float] = {}    # node -> when its pending lifecycle call was made
        self.create_timer(0.05, self.on_tick)
        if options.managed:
            self.create_timer(0.5, self.poll_lifecycle)
        self.emit(self.job.begin(time.monotonic()))

    def _apply_live(self, name: str, value: Any) -> str:
        if name == "log_level":
            return set_log_level(self, value)
        if name == "pace_s":
            if value < 0:
                return "pace_s must be nonnegative"
            self.job.pace_s = float(value)
        return ""

    # -- output ------------------------------------------------------------------------------
    def emit(self, outputs: list) -> None:
        for out in self.throttle.filter(outputs, time.monotonic()):
            if isinstance(out, CommandOut):
                self.command_pub.publish(ri.command_to_msg(out.command, self.key))
            elif isinstance(out, Diag):
                self.diagnose(out)
            elif isinstance(out, Say):
                print(f"[supervisor] {out.text}", file=sys.stderr if out.stderr else sys.stdout, flush=True)
            elif isinstance(out, SummaryOut):
                self._write_summary(out)
            elif isinstance(out, Transition):
                self.request_transition(out.node, out.transition)
            elif isinstance(out, Finished):
                self._flush()
                self.done, self.exit_code = True, out.exit_code

    def _write_summary(self, out: SummaryOut) -> None:
        path = self.param_values["summary_json"]
        if path:
            target = Path(path)
            try:
                old = json.loads(target.read_text()) if target.exists() else None
            except (OSError, ValueError):
                old = None
            if not better_summary(old, out.summary):
                print(f"[supervisor] kept {target}: it records a better outcome of job {self.job_id} "
                      f"({old.get('outcome')}, {old.get('completed_layers')} layers) than this run's "
                      f"{out.outcome}", file=sys.stderr, flush=True)
                return
            target.parent.mkdir(parents=True, exist_ok=True)
            tmp = target.with_name(f".{target.name}.tmp")
            tmp.write_text(json.dumps(dict(out.summary), indent=2))
            tmp.replace(target)

    def _flush(self) -> None:
        # Inter-process acks only come with the writer's next heartbeat (Fast DDS: up to 3 s), so
        # this is a bounded courtesy wait; on loopback/SHM the samples have arrived long before.
        for pub in (self.diag_pub, self.command_pub):
            pub.wait_for_all_acked(Duration(seconds=0.25))

    def diagnose(self, diag: Diag) -> None:
        ri.publish_status(self, self.diag_pub, diag.level, diag.name, diag.message, cell_key=self.key, **diag.values)

    # -- inputs (every callback guarded: a bad message is one ERROR line and diagnostic) -----------
    @guarded
    def on_scan(self, msg: Any, info: Any) -> None:
        try:
            grid = ri.msg_to_grid(msg)
        except ValueError as exc:
            self.emit(self.job.on_bad_scan(str(exc), time.monotonic()))
            return
        self.emit(self.job.on_scan(grid, time.monotonic(), ri.sample_key(info)))

    @guarded
    def on_map(self, msg: Any, info: Any) -> None:
        try:
            grid = ri.msg_to_grid(msg)
        except ValueError as exc:
            self.emit(self.job.on_bad_input("a malformed map", str(exc), time.monotonic()))
            return
        self.emit(self.job.on_map(grid, time.monotonic(), ri.sample_key(info)))

    @guarded
    def on_image(self, msg: Any, info: Any) -> None:
        self.emit(self.job.on_image(ri.image_digest(msg), time.monotonic(), ri.sample_key(info)))

    @guarded
    def on_diagnostics(self, msg: Any, info: Any) -> None:
        self.emit(self.job.on_statuses(ri.statuses(msg), time.monotonic(), ri.sample_key(info)))

    @guarded
    def on_recorder_status(self, msg: Any) -> None:
        now = time.monotonic()
        try:
            recorded = ri.parse_recorder_status(msg.data, self.recorded_roles, self.key)
        except ValueError as exc:
            self.emit(self.job.on_bad_input("a recorder status", str(exc), now))
            return
        self.emit(self.job.on_recorded(recorded, now))

    def graph(self) -> GraphView:
        return GraphView(command_readers=self.command_pub.get_subscription_count(),
                         diagnostics_readers=self.diag_pub.get_subscription_count(),
                         scan_writers=self.count_publishers(self.resolve_topic_name(ri.TOPOGRAPHY_SCAN)),
                         map_writers=self.count_publishers(self.resolve_topic_name(ri.PULSE_WIDTH_MAP)))

    @guarded
    def on_tick(self) -> None:
        if not self.done:
            self.emit(self.job.tick(time.monotonic(), self.graph()))

    def on_control(self, name: str, response: Any) -> Any:
        now = time.monotonic()
        if name == "status":
            response.success, response.message = True, json.dumps(self.job.status(now), sort_keys=True)
            return response
        ok, text, outputs = getattr(self.job, name)(now)
        self.emit(outputs)
        response.success, response.message = ok, text
        return response

    # -- lifecycle manager ---------------------------------------------------------------------
    def _lifecycle_clients(self, node: str) -> tuple[Any, Any]:
        from lifecycle_msgs.srv import ChangeState, GetState
        return (self.create_client(GetState, f"{node}/get_state"),
                self.create_client(ChangeState, f"{node}/change_state"))

    def poll_lifecycle(self) -> None:
        if self.done:
            return
        from lifecycle_msgs.srv import GetState
        now = time.monotonic()
        for node, (get_state, _change) in self._lifecycle.items():
            # a call to a node that died never completes: give up on it after LIFECYCLE_CALL_TIMEOUT_S
            if now - self._in_flight.get(node, -float("inf")) < LIFECYCLE_CALL_TIMEOUT_S:
                continue
            if not get_state.service_is_ready():
                continue
            self._in_flight[node] = now
            future = get_state.call_async(GetState.Request())
            future.add_done_callback(lambda f, n=node: self._on_state(n, f))

    def _on_state(self, node: str, future: Any) -> None:
        self._in_flight.pop(node, None)
        result = future.result()
        if result is not None and not self.done:
            self.emit(self.job.on_node_state(node, result.current_state.label, time.monotonic()))

    def request_transition(self, node: str, transition: str) -> None:
        from lifecycle_msgs.msg import Transition as TransitionMsg
        from lifecycle_msgs.srv import ChangeState
        ids = {"configure": TransitionMsg.TRANSITION_CONFIGURE, "activate": TransitionMsg.TRANSITION_ACTIVATE,
               "deactivate": TransitionMsg.TRANSITION_DEACTIVATE, "cleanup": TransitionMsg.TRANSITION_CLEANUP}
        request = ChangeState.Request()
        request.transition.id = ids[transition]
        self._in_flight[node] = time.monotonic()
        future = self._lifecycle[node][1].call_async(request)

        def done(f: Any) -> None:
            self._in_flight.pop(node, None)
            result = f.result()
            if not self.done:
                self.emit(self.job.on_transition_result(node, transition, bool(result and result.success),
                                                        time.monotonic()))
        future.add_done_callback(done)

    def on_interrupt(self, signal_name: str) -> None:
        """Called by ``main`` on SIGINT/SIGTERM: stop the job, write the summary."""
        self.emit(self.job.interrupt(signal_name, time.monotonic()))
        self._flush()


def main(argv: list[str] | None = None) -> int:
    return node_main("supervisor_node", DESCRIPTION, SPECS, SupervisorNode, argv, EXAMPLES)


if __name__ == "__main__":
    sys.exit(main())
