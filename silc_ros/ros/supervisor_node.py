"""``supervisor_node``: sequences one job, gates every layer, computes and publishes the metrics.

1. Waits (``discovery_timeout_s``) until the printer and controller (and
   ``extra_subscribers`` recorders) are matched on every cell topic.
2. Publishes ``start``; the printer answers with the substrate scan (layer 0)
   and the controller with the layer-1 map.
3. For each layer ``n``: grants it (``grant``), waits for its scan, the
   printer's diagnostic (``model_uncertainty``) and the controller's
   (``update_ms``); computes the metrics with :mod:`silc_ros.model.metrics`, prints a
   progress line, publishes them on ``diagnostics``.
   On a timeout it sends ``republish`` (safe: printing is idempotent), at most
   ``max_retries`` times per layer, then aborts with a clear message.
4. Publishes ``stop``, prints the summary (optionally as JSON), exits 0;
   non-zero on failure (1 = job failed, 2 = bad parameters, 130 = interrupted).

With ``state_dir`` the supervisor checkpoints its job (next layer, last scan,
metrics so far, command sequence) atomically after every completed layer. A
supervisor restarted with the same ``job_id`` and ``state_dir`` (after SIGKILL,
or by ``silc-cell --resume``) continues from there: it sends ``start`` with the
grant in force, the printer re-publishes its latest scan (and prints a granted
pending map), the controller answers a duplicate scan with the map and update
report it already computed, so nothing is printed twice and no layer is lost.
A timeout names the nodes that have vanished from the graph (no publisher of
``topography_scan`` / ``pulse_width_map``).
"""
from __future__ import annotations

import json
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
from rclpy.duration import Duration
from rclpy.node import Node

from ..cell.durable_state import load_state, save_state, scalar, state_path
from ..model.metrics import LayerMetrics, compute_layer_metrics
from ..model.references import DEFAULT_INCREMENT_NM, flat_film
from . import interface as ri
from .params import EXIT_FAILED, EXIT_OK, IDLE_READY_S, ParameterError, ParamSpec, declare_parameters, node_main

SPECS = (
    ParamSpec("layers", 25, "int", "layers", "layers of the job"),
    ParamSpec("job_id", "", "str", "", "job id ('' = generated, e.g. job-20261213-075500-3fa2)"),
    ParamSpec("layer_timeout_s", 10.0, "float", "s", "wait for a layer's scan and diagnostics before a retry"),
    ParamSpec("max_retries", 3, "int", "", "re-publication requests per layer before the job is aborted"),
    ParamSpec("discovery_timeout_s", 30.0, "float", "s", "wait for printer and controller to appear"),
    ParamSpec("settle_s", 0.3, "float", "s", "extra wait after discovery so every endpoint is matched"),
    ParamSpec("extra_subscribers", 0, "int", "", "further subscribers (recorders) every cell topic must have"),
    ParamSpec("increment_nm", DEFAULT_INCREMENT_NM, "float", "nm", "desired increment per layer (flat film)"),
    ParamSpec("run_to_run", False, "bool", "", "seed B run-to-run mode (metrics against the substrate)"),
    ParamSpec("summary_json", "", "str", "path", "also write the summary and per-layer metrics here"),
    ParamSpec("state_dir", "", "str", "path",
              "durable job state: a supervisor restarted with the same job_id continues after the last "
              "completed layer ('' = none)"),
    ParamSpec("pace_s", 0.0, "float", "s", "shortest time between two grants (emulated print time; 0 = none)"),
)
#: A node heard of less recently than ``IDLE_READY_S`` plus this (s) counts as vanished in timeout reports.
SILENCE_MARGIN_S = 1.0
DESCRIPTION = """\
Job supervisor: starts the job, gates each layer, waits for each scan with a timeout and
bounded retries, computes per-layer metrics (layer/total error, roughness, model uncertainty,
update time), publishes progress and metrics on diagnostics, prints a line per layer and a
summary. Exit code 0 = job done, 1 = job failed, 2 = bad parameters, 130 = interrupted."""


class SupervisorNode(Node):
    """State machine: discovery -> start -> (grant n, wait scan n) for n = 1..layers -> stop."""

    def __init__(self, context: Any = None, node_name: str = "supervisor_node") -> None:
        super().__init__(node_name, context=context)
        v = declare_parameters(self, SPECS)
        if v["layers"] < 1:
            raise ParameterError("layers must be at least 1")
        if v["layer_timeout_s"] <= 0 or v["discovery_timeout_s"] <= 0 or v["max_retries"] < 0 or v["settle_s"] < 0:
            raise ParameterError("timeouts must be positive and max_retries, settle_s nonnegative")
        if v["increment_nm"] <= 0:
            raise ParameterError("increment_nm must be positive")
        if v["pace_s"] < 0:
            raise ParameterError("pace_s must be nonnegative")
        try:
            self.job_id = ri.check_job_id(v["job_id"] or ri.new_job_id())
        except ValueError as exc:
            raise ParameterError(str(exc)) from None
        self.p = v
        self.layers = v["layers"]
        self.done = False
        self.exit_code = EXIT_OK
        self.phase = "discovery"
        self.layer = 0                       # the layer being waited for
        self.retries = 0
        self.total_retries = 0
        self.seq = 0
        self.deadline = time.monotonic() + v["discovery_timeout_s"]
        self.settle_until: float | None = None
        self.next_discovery_report = time.monotonic() + 2.0
        self.started_at = time.monotonic()
        self.scans: dict[int, np.ndarray] = {}
        self.uncertainty: dict[int, float] = {}
        self.update_ms: dict[int, float] = {}
        self.metrics: list[LayerMetrics] = []
        self.previous_scan: np.ndarray | None = None
        self.reference = None
        self.error_reports: list[str] = []
        self.ready: dict[str, ri.Status] = {}
        self.failure = ""
        self.last_grant = -float("inf")
        self.grant_pending = False
        self.resumed_from: int | None = None
        self.last_heard: dict[str, float] = {}
        self._fingerprint = json.dumps({"layers": self.layers, "increment_nm": v["increment_nm"],
                                        "run_to_run": v["run_to_run"]}, sort_keys=True)
        self.already_done = self._restore()
        qos = ri.data_qos()
        from diagnostic_msgs.msg import DiagnosticArray
        from std_msgs.msg import Float32MultiArray, String
        self.command_pub = self.create_publisher(String, ri.JOB_COMMAND, ri.command_qos())
        self.diag_pub = self.create_publisher(DiagnosticArray, ri.DIAGNOSTICS, qos)
        self.create_subscription(Float32MultiArray, ri.TOPOGRAPHY_SCAN, self.on_scan, qos)
        self.create_subscription(DiagnosticArray, ri.DIAGNOSTICS, self.on_diagnostics, qos)
        self.create_timer(0.05, self.tick)
        resumed = "" if self.resumed_from is None else f" (resumed: layers 1..{self.resumed_from} done)"
        self.say(f"job {self.job_id}: {self.layers} layers{resumed}; waiting for printer and controller "
                 f"in namespace {self.get_namespace()}")
        if self.already_done:
            self.say(f"job {self.job_id} was already done: {len(self.metrics)}/{self.layers} layers")
            self._write_summary("done")
            self.done, self.exit_code = True, EXIT_OK

    # -- durable state -----------------------------------------------------------------------
    def _state_file(self) -> Path | None:
        return state_path(self.p["state_dir"], self.job_id, "supervisor") if self.p["state_dir"] else None

    def _restore(self) -> bool:
        """Continue a job from its checkpoint; returns whether it was already done."""
        path = self._state_file()
        try:
            state = load_state(path) if path is not None else None
        except ValueError as exc:
            raise ParameterError(str(exc)) from None
        if state is None:
            return False
        if str(scalar(state, "config_json")) != self._fingerprint or str(scalar(state, "job_id")) != self.job_id:
            raise ParameterError(f"state file {path} was written for another job or layer count, increment, "
                                 "run_to_run")
        self.metrics = [LayerMetrics(**m) for m in json.loads(str(scalar(state, "metrics_json")))]
        self.error_reports = list(json.loads(str(scalar(state, "error_reports_json"))))
        self.seq = int(scalar(state, "seq"))
        self.total_retries = int(scalar(state, "total_retries"))
        self.layer = int(scalar(state, "layer"))
        previous = state["previous_scan_nm"]
        if previous.size:
            self.previous_scan = np.asarray(previous, dtype=np.float32)
            self.reference = flat_film(self.previous_scan.shape, self.p["increment_nm"])
        self.resumed_from = self.layer - 1
        return bool(scalar(state, "done"))

    def _checkpoint(self, done: bool = False) -> None:
        path = self._state_file()
        if path is None:
            return
        previous = self.previous_scan if self.previous_scan is not None else np.zeros((0, 0), np.float32)
        save_state(path, job_id=self.job_id, layer=self.layer, previous_scan_nm=previous,
                   metrics_json=json.dumps([m.as_dict() for m in self.metrics]),
                   error_reports_json=json.dumps(self.error_reports), seq=self.seq,
                   total_retries=self.total_retries, done=done, config_json=self._fingerprint)

    # -- output ------------------------------------------------------------------------------
    def say(self, text: str) -> None:
        print(f"[supervisor] {text}", flush=True)

    def _diag(self, level: int, name: str, message: str, **values: Any) -> None:
        ri.publish_status(self, self.diag_pub, level, name, message, job=self.job_id, **values)

    def send(self, command: str) -> None:
        self.seq += 1
        grant = max(0, min(self.layer, self.layers))
        self.command_pub.publish(ri.command_to_msg(ri.JobCommand(command, self.job_id, self.layers, grant, self.seq,
                                                                 self.p["increment_nm"], self.p["run_to_run"])))

    # -- inputs ------------------------------------------------------------------------------
    def on_scan(self, msg: Any) -> None:
        try:
            grid = ri.msg_to_grid(msg)
        except ValueError as exc:
            self.get_logger().warning(f"ignored a malformed scan: {exc}")
            return
        self.last_heard["printer"] = time.monotonic()
        if grid.job_id == self.job_id and grid.layer >= self.layer and grid.layer not in self.scans:
            self.scans[grid.layer] = grid.array.copy()
            self.advance()

    def on_diagnostics(self, msg: Any) -> None:
        now = time.monotonic()
        for status in ri.statuses(msg):
            role = status.name.split("/", 1)[0]
            if role in ("printer", "controller"):
                self.last_heard[role] = now
        for status in ri.collect_layer_reports(ri.statuses(msg), self.job_id, self.uncertainty, self.update_ms):
            if status.name in (ri.DIAG_PRINTER_READY, ri.DIAG_CONTROLLER_READY):
                self.ready[status.name] = status
            elif status.level >= ri.ERROR:
                report = f"{status.hardware_id}: {status.message}"
                self.error_reports.append(report)
                print(f"[supervisor] reported by {report}", file=sys.stderr, flush=True)
        self.advance()

    # -- the sequence ------------------------------------------------------------------------
    def _discovered(self) -> bool:
        """Every writer of the cell has matched every reader it needs (printer/controller report theirs)."""
        extra = self.p["extra_subscribers"]
        need = {
            ri.DIAG_PRINTER_READY: {ri.TOPOGRAPHY_SCAN: 2 + extra, ri.TOPOGRAPHY_IMAGE: extra,
                                    ri.DIAGNOSTICS: 1 + extra},
            ri.DIAG_CONTROLLER_READY: {ri.PULSE_WIDTH_MAP: 1 + extra, ri.DIAGNOSTICS: 1 + extra},
        }
        for name, counts in need.items():
            status = self.ready.get(name)
            if status is None or any(status.integer(topic, 0) < n for topic, n in counts.items()):
                return False
        return (self.command_pub.get_subscription_count() >= 2 + extra
                and self.diag_pub.get_subscription_count() >= 1 + extra)

    def _discovery_state(self) -> str:
        seen = ", ".join(f"{name} {dict(status.values)}" for name, status in self.ready.items()) or "none"
        return (f"ready reports: {seen}; job_command readers {self.command_pub.get_subscription_count()} "
                f"(need {2 + self.p['extra_subscribers']})")

    def tick(self) -> None:
        if self.done:
            return
        now = time.monotonic()
        if self.phase == "discovery":
            if self.settle_until is None and self._discovered():
                self.settle_until = now + self.p["settle_s"]
            if self.settle_until is not None and now >= self.settle_until:
                resumed = self.resumed_from is not None
                self.phase, self.retries = "running", 0
                self.layer = self.layer if resumed else 0
                self.deadline = now + self.p["layer_timeout_s"]
                self.started_at = now
                self.say(f"job {self.job_id}: printer and controller found; "
                         + (f"resuming at layer {self.layer}" if resumed else "starting"))
                self.last_grant = now
                self.send("start")
                self._diag(ri.OK, ri.DIAG_SUPERVISOR_PROGRESS, "job resumed" if resumed else "job started",
                           layer=self.layer, layers=self.layers, state="resumed" if resumed else "started")
            elif now >= self.next_discovery_report:
                self.next_discovery_report = now + 1.0
                print(f"[supervisor] still discovering: {self._discovery_state()}", file=sys.stderr, flush=True)
            if self.phase == "discovery" and now >= self.deadline:
                self.fail("printer_node and controller_node (and recorders) were not all found within "
                          f"{self.p['discovery_timeout_s']:g} s in namespace {self.get_namespace()} "
                          f"(ROS_DOMAIN_ID and namespace must match; a node busy with another job "
                          f"does not report ready); {self._discovery_state()}")
            return
        if self.grant_pending and now >= self.last_grant + self.p["pace_s"]:
            self._grant(now)
            return
        if now >= self.deadline and not self.grant_pending:
            missing = self._missing(self.layer)
            gone = self._vanished()
            if self.retries >= self.p["max_retries"]:
                self.fail(f"no {', '.join(missing)} of layer {self.layer} after {self.retries} re-publication "
                          f"requests of {self.p['layer_timeout_s']:g} s each{gone}")
                return
            self.retries += 1
            self.total_retries += 1
            print(f"[supervisor] layer {self.layer}: still missing {', '.join(missing)} after "
                  f"{self.p['layer_timeout_s']:g} s{gone}; asking for re-publication (retry {self.retries}/"
                  f"{self.p['max_retries']})", file=sys.stderr, flush=True)
            self.deadline = now + self.p["layer_timeout_s"]
            self.send("republish")

    def _vanished(self) -> str:
        """``"; printer_node vanished (...)"`` for every cell node that is gone or silent.

        Gone: no writer of its topic left in the graph (a SIGKILLed participant only leaves
        it when its DDS lease expires). Silent: nothing heard from it for longer than a live
        node can be quiet (an idle node announces ``<role>/ready`` after ``IDLE_READY_S``).
        """
        now, gone = time.monotonic(), []
        for role, topic in (("printer", ri.TOPOGRAPHY_SCAN), ("controller", ri.PULSE_WIDTH_MAP)):
            if self.count_publishers(self.resolve_topic_name(topic)) == 0:
                gone.append(f"{role}_node vanished (no {topic} publisher)")
            elif now - self.last_heard.get(role, now) > IDLE_READY_S + SILENCE_MARGIN_S:
                gone.append(f"{role}_node vanished (silent for {now - self.last_heard[role]:.1f} s)")
        return "; " + ", ".join(gone) if gone else ""

    def _grant(self, now: float) -> None:
        self.grant_pending = False
        self.last_grant = now
        self.deadline = now + self.p["layer_timeout_s"]
        self.send("grant")

    def _missing(self, n: int) -> list[str]:
        missing = [] if n in self.scans else ["scan"]
        if n >= 1 and n not in self.uncertainty:
            missing.append("printer diagnostic")
        if n >= 1 and n not in self.update_ms:
            missing.append("controller diagnostic")
        return missing

    def advance(self) -> None:
        """Complete every layer whose scan and diagnostics are in; grant the next one."""
        while self.phase == "running" and not self._missing(self.layer):
            n = self.layer
            scan = self.scans.pop(n)
            if n == 0:
                self.reference = flat_film(scan.shape, self.p["increment_nm"])
                self.previous_scan = scan
            else:
                m = compute_layer_metrics(self.reference, n, self.previous_scan, scan, self.uncertainty[n],
                                          self.update_ms[n], run_to_run=self.p["run_to_run"])
                self.metrics.append(m)
                if not self.p["run_to_run"]:
                    self.previous_scan = scan
                self.say(f"layer {n:3d}/{self.layers}  layer_error {m.layer_error:.5f}  total_error "
                         f"{m.total_error:.5f}  roughness {m.roughness_nm:.3f} nm  uncertainty "
                         f"{m.model_uncertainty:.5f}  update {m.update_ms:.2f} ms")
                self._diag(ri.OK, ri.DIAG_SUPERVISOR_METRICS, f"layer {n} metrics", **m.as_dict())
                self._diag(ri.OK, ri.DIAG_SUPERVISOR_PROGRESS, f"layer {n}/{self.layers} done", layer=n,
                           layers=self.layers, state="running")
            if n >= self.layers:
                self.finish()
                return
            self.layer, self.retries = n + 1, 0
            self._checkpoint()
            now = time.monotonic()
            if now >= self.last_grant + self.p["pace_s"]:
                self._grant(now)
            else:
                self.grant_pending = True

    def summary(self, outcome: str) -> dict:
        return {"job_id": self.job_id, "outcome": outcome, "layers": self.layers,
                "completed_layers": len(self.metrics), "wall_s": time.monotonic() - self.started_at,
                "retries": self.total_retries, "error_reports": self.error_reports,
                "failure": self.failure, "metrics": [m.as_dict() for m in self.metrics]}

    def _write_summary(self, outcome: str) -> None:
        if self.p["summary_json"]:
            path = Path(self.p["summary_json"])
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_text(json.dumps(self.summary(outcome), indent=2))

    def _flush(self) -> None:
        # Inter-process acks only come with the writer's next heartbeat (Fast DDS: up to 3 s), so
        # this is a bounded courtesy wait; on loopback/SHM the samples have arrived long before.
        for pub in (self.diag_pub, self.command_pub):
            pub.wait_for_all_acked(Duration(seconds=0.25))

    def finish(self) -> None:
        self.phase = "done"
        self._checkpoint(done=True)
        self.send("stop")
        last = self.metrics[-1] if self.metrics else None
        wall = time.monotonic() - self.started_at
        text = (f"job {self.job_id} done: {len(self.metrics)}/{self.layers} layers in {wall:.2f} s, "
                f"{self.total_retries} retries, {len(self.error_reports)} error reports")
        if last is not None:
            text += (f"; final layer_error {last.layer_error:.5f}, total_error {last.total_error:.5f}, "
                     f"roughness {last.roughness_nm:.3f} nm")
        self._diag(ri.OK, ri.DIAG_SUPERVISOR_SUMMARY, text, layer=len(self.metrics), layers=self.layers,
                   state="done", wall_s=wall, retries=self.total_retries)
        self.say(text)
        self._write_summary("done")
        self._flush()
        self.done, self.exit_code = True, EXIT_OK

    def fail(self, reason: str) -> None:
        self.phase = "failed"
        self.failure = reason
        text = f"ABORT job {self.job_id} at layer {self.layer}/{self.layers}: {reason}"
        print(f"[supervisor] {text}", file=sys.stderr, flush=True)
        self.send("stop")
        self._diag(ri.ERROR, ri.DIAG_SUPERVISOR_SUMMARY, text, layer=self.layer, layers=self.layers, state="failed")
        self._write_summary("failed")
        self._flush()
        self.done, self.exit_code = True, EXIT_FAILED

    def on_interrupt(self, signal_name: str) -> None:
        """Called by ``main`` on SIGINT/SIGTERM: stop the job, write the summary."""
        self.failure = f"interrupted by {signal_name}"
        print(f"[supervisor] job {self.job_id} interrupted by {signal_name} at layer {self.layer}",
              file=sys.stderr, flush=True)
        self.send("stop")
        self._write_summary("interrupted")
        self._flush()


def main(argv: list[str] | None = None) -> int:
    return node_main("supervisor_node", DESCRIPTION, SPECS, SupervisorNode, argv)


if __name__ == "__main__":
    sys.exit(main())
