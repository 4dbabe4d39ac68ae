"""``printer_node``: the emulated e-jet printer with its AFM, over the core :class:`EjetPrinter`.

Subscribes ``pulse_width_map`` and ``job_command``; publishes ``topography_scan``,
``topography_image`` and ``diagnostics`` (see :mod:`silc_ros.ros.interface`).

Exactly once: a map is printed only if it is the next layer of the active job,
granted by the supervisor, well formed and within the pulse-width limits;
anything else is refused with one log line and an ERROR diagnostic, and nothing
is printed. A duplicate of the last printed layer makes the printer re-publish
that layer's scan (idempotent), so a retrying supervisor or controller recovers.
With ``state_dir`` the printed state is saved atomically after every layer
(before its scan is published); a printer restarted for the same job resumes
from it without reprinting. The state holds the job's print log (layer, pid,
time of every print, across restarts), so "printed exactly once" can be audited.
"""
from __future__ import annotations

import json
import os
import sys
import time
from typing import Any

import numpy as np
from rclpy.node import Node

from ..cell.durable_state import save_state, scalar
from ..model.plant import EjetPrinter, check_pulse_width_map
from . import interface as ri
from .params import (
    CALIBRATION_SPECS,
    GRID_SPECS,
    JOB_SPECS,
    KERNEL_SPECS,
    PLANT_SPECS,
    JobNodeMixin,
    declare_parameters,
    guarded,
    node_main,
    printer_config_from_values,
    startup_job,
)

SPECS = GRID_SPECS + KERNEL_SPECS + CALIBRATION_SPECS + PLANT_SPECS + JOB_SPECS
DESCRIPTION = """\
Emulated e-jet printer cell: prints one layer per accepted pulse-width map (µs) with the
core EjetPrinter and publishes the AFM scan (nm) as Float32MultiArray and 32FC1 Image.
Topics (relative): sub pulse_width_map, job_command; pub topography_scan, topography_image,
diagnostics. Bad or out-of-sequence maps are refused with an ERROR diagnostic."""


def config_fingerprint(config: Any) -> str:
    """Canonical JSON of the printer configuration (a resumed job must use the same one)."""
    return json.dumps(config.as_dict(), sort_keys=True)


class PrinterNode(JobNodeMixin, Node):
    """ROS shell over :class:`~silc_ros.model.plant.EjetPrinter` (one job at a time)."""

    role = "printer"

    def __init__(self, context: Any = None, node_name: str = "printer_node") -> None:
        super().__init__(node_name, context=context)
        values = declare_parameters(self, SPECS)
        self.config = printer_config_from_values(values)
        self.state_dir = values["state_dir"]
        self.job_id: str | None = None
        self.layers = 0
        self.granted = 0
        self.printer: EjetPrinter | None = None
        self.last_scan: np.ndarray | None = None
        self.last_uncertainty = float("nan")
        self.last_increment = float("nan")
        self.pending: tuple[int, np.ndarray] | None = None
        self.print_log: list[tuple[int, int, int]] = []   # (layer, pid, time ns) of every print of the job
        self._fingerprint = config_fingerprint(self.config)
        qos = ri.data_qos()
        self.scan_pub = self.create_publisher(self._msg("scan"), ri.TOPOGRAPHY_SCAN, qos)
        self.image_pub = self.create_publisher(self._msg("image"), ri.TOPOGRAPHY_IMAGE, qos)
        self.diag_pub = self.create_publisher(self._msg("diag"), ri.DIAGNOSTICS, qos)
        self.start_ready_announcements({ri.TOPOGRAPHY_SCAN: self.scan_pub, ri.TOPOGRAPHY_IMAGE: self.image_pub,
                                        ri.DIAGNOSTICS: self.diag_pub})
        self.map_sub = self.create_subscription(self._msg("scan"), ri.PULSE_WIDTH_MAP, self.on_map, qos)
        self._deferred_until: float | None = None
        self.create_timer(0.1, self._deferred_publish)
        self.create_subscription(self._msg("command"), ri.JOB_COMMAND, self.on_command, ri.command_qos())
        self.get_logger().info(f"printer ready: grid {self.config.rows}x{self.config.cols}, seed {self.config.seed}, "
                               f"state_dir {self.state_dir or '(none)'}")
        job = startup_job(values)
        if job is not None:
            self.layers = job[1]
            self.granted = job[1]   # no supervisor: every layer of the job is granted
            if self.activate(job[0]):
                self.publish_latest()

    @staticmethod
    def _msg(kind: str) -> type:
        from diagnostic_msgs.msg import DiagnosticArray
        from sensor_msgs.msg import Image
        from std_msgs.msg import Float32MultiArray, String
        return {"scan": Float32MultiArray, "image": Image, "diag": DiagnosticArray, "command": String}[kind]

    # -- diagnostics -------------------------------------------------------------------------
    def refuse(self, what: str, reason: str, layer: Any = "?") -> None:
        """One ERROR log line and one ERROR diagnostic; nothing is printed."""
        printed = self.printer.layer if self.printer is not None else 0
        self.get_logger().error(f"refused {what}: {reason}; nothing printed "
                                f"(job {self.job_id or '-'}, printed layers {printed})")
        self._diag(ri.ERROR, ri.DIAG_PRINTER_INPUT, f"refused {what}: {reason}", job=self.job_id or "",
                   layer=layer, printed_layers=printed, reason=reason)

    # -- job ---------------------------------------------------------------------------------
    def activate(self, job_id: str) -> bool:
        """Make ``job_id`` the active job: resume it from durable state, or start on a fresh substrate."""
        printer = EjetPrinter(self.config)
        ok, state = self.load_job_state(job_id)
        if not ok:
            return False
        if state is not None:
            printer.restore(int(scalar(state, "layer")), state["topography_nm"])
            scan = np.asarray(state["scan_nm"], dtype=np.float32)
            self.last_uncertainty = float(scalar(state, "model_uncertainty"))
            self.last_increment = float(scalar(state, "mean_increment_nm"))
            log = state.get("print_log")
            self.print_log = [tuple(int(v) for v in row) for row in log.reshape(-1, 3)] if log is not None else []
            self.get_logger().info(f"job {job_id}: resumed from durable state after layer {printer.layer}")
        else:
            scan = printer.scan()
            self.last_uncertainty = self.last_increment = float("nan")
            self.print_log = []
            self.get_logger().info(f"job {job_id}: new job on a fresh substrate")
        self.job_id, self.printer, self.last_scan, self.pending = job_id, printer, scan, None
        self._diag(ri.OK, ri.DIAG_PRINTER_JOB, f"job {job_id} active at layer {printer.layer}", job=job_id,
                   layer=printer.layer, resumed=state is not None, seed=self.config.seed,
                   printer_config=self._fingerprint)
        return True

    def stop_job(self) -> None:
        self.job_id, self.printer, self.pending = None, None, None

    def handle_command(self, cmd: ri.JobCommand) -> None:
        newly = False
        if cmd.job_id != self.job_id:
            if not self.activate(cmd.job_id):
                return
            self.granted, newly = 0, True
        self.layers = cmd.layers
        self.granted = max(self.granted, cmd.grant)
        if newly and self.printer.layer > 0:
            self.defer_publish()      # resumed: answer once the controller can hear the scan and reply
        elif newly or cmd.command in ("start", "republish"):
            self.publish_latest()
        self.try_print()

    # -- maps --------------------------------------------------------------------------------
    @guarded
    def on_map(self, msg: Any) -> None:
        self.touch()
        try:
            grid = ri.msg_to_grid(msg, self.config.shape)
        except ValueError as exc:
            label = msg.layout.dim[0].label if len(msg.layout.dim) else "?"
            self.refuse(f"map [{label}]", f"bad layout: {exc}")
            return
        what, n = f"map of job {grid.job_id} layer {grid.layer}", grid.layer
        if self.job_id is None:
            self.refuse(what, "no active job", n)
            return
        if grid.job_id != self.job_id:
            self.refuse(what, f"wrong job (active job is {self.job_id})", n)
            return
        printed = self.printer.layer
        if n < 1:
            self.refuse(what, "maps start at layer 1 (layer 0 is the substrate)", n)
        elif n == printed:
            self.refuse(what, f"duplicate: layer {n} is already printed; re-published its scan", n)
            self.publish_latest()
        elif n < printed:
            self.refuse(what, f"stale: layer {n} is older than the last printed layer {printed}", n)
        elif n > printed + 1:
            self.refuse(what, f"from the future: the next layer is {printed + 1}", n)
        elif n > self.layers:
            self.refuse(what, f"beyond the job's {self.layers} layers", n)
        else:
            try:
                check_pulse_width_map(grid.array, self.config.shape, self.config.calibration)
            except ValueError as exc:
                self.refuse(what, str(exc), n)
                return
            self.pending = (n, np.asarray(grid.array, dtype=np.float32).copy())
            self.try_print()

    def try_print(self) -> None:
        """Print the pending map if the supervisor granted its layer."""
        if self.pending is None or self.printer is None or self.pending[0] > self.granted:
            return
        layer, pulse = self.pending
        self.pending = None
        if layer != self.printer.layer + 1:
            return
        try:
            printed = self.printer.print_layer(pulse)
        except ValueError as exc:  # defensive: the map was checked on arrival
            self.refuse(f"map of job {self.job_id} layer {layer}", str(exc), layer)
            return
        self.last_scan = self.printer.scan()
        self.last_uncertainty = printed.model_uncertainty
        self.last_increment = printed.mean_increment_nm
        self.print_log.append((layer, os.getpid(), time.time_ns()))
        path = self._state_file(self.job_id)
        if path is not None:
            save_state(path, job_id=self.job_id, layer=self.printer.layer, topography_nm=self.printer.topography_nm,
                       scan_nm=self.last_scan, model_uncertainty=self.last_uncertainty,
                       mean_increment_nm=self.last_increment, config_json=self._fingerprint,
                       print_log=np.asarray(self.print_log, dtype=np.int64).reshape(-1, 3))
        self.get_logger().debug(f"job {self.job_id}: printed layer {layer}")
        self.publish_latest(republished=False)

    def defer_publish(self, limit_s: float = 5.0) -> None:
        """Publish the latest scan as soon as a map writer and a scan reader are matched (or after ``limit_s``)."""
        self._deferred_until = time.monotonic() + limit_s

    def _deferred_publish(self) -> None:
        if self._deferred_until is None:
            return
        matched = self.map_sub.get_publisher_count() >= 1 and self.scan_pub.get_subscription_count() >= 1
        if matched or time.monotonic() >= self._deferred_until:
            self._deferred_until = None
            self.publish_latest()

    def publish_latest(self, republished: bool = True) -> None:
        """Publish the scan (array + image) of the last printed layer and its diagnostic."""
        if self.printer is None or self.last_scan is None:
            return
        layer = self.printer.layer
        self.scan_pub.publish(ri.grid_to_msg(self.last_scan, self.job_id, layer))
        self.image_pub.publish(ri.scan_image(self.last_scan))
        if layer >= 1:
            self._diag(ri.OK, ri.DIAG_PRINTER_LAYER, f"{'re-published' if republished else 'printed'} layer {layer}",
                       job=self.job_id, layer=layer, layers=self.layers, model_uncertainty=self.last_uncertainty,
                       mean_increment_nm=self.last_increment, republished=republished)


def main(argv: list[str] | None = None) -> int:
    return node_main("printer_node", DESCRIPTION, SPECS, PrinterNode, argv)


if __name__ == "__main__":
    sys.exit(main())
