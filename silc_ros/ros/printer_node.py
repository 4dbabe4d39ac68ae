"""``printer_node``: the emulated e-jet printer with its AFM, a managed node over the printer protocol.

Subscribes ``pulse_width_map`` and ``job_command``; publishes ``topography_scan``,
``topography_image`` and ``diagnostics`` (see :mod:`silc_ros.ros.interface`). Every
rule (exactly once, duplicate / stale / future / wrong-job maps refused, restore
and re-offer after a restart) is in :class:`PrinterJob`; this node decodes the
messages, calls it and publishes what it returns. Lifecycle: see
:mod:`silc_ros.ros.cell_node` (configure builds the printer from the parameters).
"""
from __future__ import annotations

import sys
import time
from typing import Any

from ..cell.events import ScanOut
from ..cell.printer_job import PrinterJob
from . import interface as ri
from .cell_node import CellNode, guarded
from .params import (
    AUTOSTART_SPEC,
    CALIBRATION_SPECS,
    GRID_SPECS,
    JOB_SPECS,
    KERNEL_SPECS,
    LOG_LEVEL_SPEC,
    PLANT_SPECS,
    node_main,
    printer_config_from_values,
    startup_job,
)

SPECS = GRID_SPECS + KERNEL_SPECS + CALIBRATION_SPECS + PLANT_SPECS + JOB_SPECS + (LOG_LEVEL_SPEC, AUTOSTART_SPEC)
DESCRIPTION = """\
Emulated e-jet printer cell: prints one layer per accepted pulse-width map (µs) with the
core EjetPrinter and publishes the AFM scan (nm) as Float32MultiArray and 32FC1 Image.
Topics (relative): sub pulse_width_map, job_command; pub topography_scan, topography_image,
diagnostics. Bad or out-of-sequence maps are refused with an ERROR diagnostic.
A lifecycle node: configure (build the printer) and activate at start-up unless autostart:=false.
Standalone without job_id it follows job_command, or else takes the job of the first (layer-1) map
it gets, so playing a bag's maps to it reprints the recorded job."""
EXAMPLES = ("--ros-args -r __ns:=/cell1 -p rows:=48 -p cols:=48 -p seed:=3",
            "--params-file config/printer_node.yaml",
            "--ros-args -p job_id:=job-demo -p layers:=5 -p state_dir:=/tmp/silc-state",
            "--ros-args -p seed:=0   # then: msg-tools play bags/test4_seed0 --topics /pulse_width_map "
            "--wait-for-subscribers 1")


class PrinterNode(CellNode):
    """Lifecycle shell over :class:`~silc_ros.cell.printer_job.PrinterJob` (one job at a time)."""

    role = "printer"
    specs = SPECS

    def __init__(self, context: Any = None, node_name: str = "printer_node") -> None:
        super().__init__(node_name, context=context)
        startup_job(self.param_values)          # job_id / layers checked at start-up

    def build_job(self) -> PrinterJob:
        # standalone without a job (no supervisor manages it): follow the job of the first map played to it
        follow = self.param_values["autostart"] and not self.param_values["job_id"]
        return PrinterJob(printer_config_from_values(self.param_values), store=self.store(), pid=self.pid,
                          follow_maps=follow, key=self.key)

    def describe(self) -> str:
        c = self.job.config
        return f"printer: grid {c.rows}x{c.cols}, seed {c.seed}, state_dir {self.param_values['state_dir'] or '(none)'}"

    def create_io(self) -> None:
        t, qos = self._types(), ri.data_qos()
        self.scan_pub = self.create_lifecycle_publisher(t["grid"], ri.TOPOGRAPHY_SCAN, qos)
        self.image_pub = self.create_lifecycle_publisher(t["image"], ri.TOPOGRAPHY_IMAGE, qos)

    def destroy_io(self) -> None:
        for pub in (getattr(self, "scan_pub", None), getattr(self, "image_pub", None)):
            if pub is not None:
                self.destroy_lifecycle_publisher(pub)
        self.scan_pub = self.image_pub = None

    def subscribe(self) -> list[Any]:
        t, qos = self._types(), ri.data_qos()
        self.map_sub = self.create_subscription(t["grid"], ri.PULSE_WIDTH_MAP, self.on_map, qos)
        return [self.map_sub, self.create_subscription(t["command"], ri.JOB_COMMAND, self.on_command,
                                                       ri.command_qos())]

    def start_timers(self) -> list[Any]:
        return [self.create_timer(0.1, self.on_tick),
                self.ready_timer({ri.TOPOGRAPHY_SCAN: self.scan_pub, ri.TOPOGRAPHY_IMAGE: self.image_pub,
                                  ri.DIAGNOSTICS: self.diag_pub})]

    def publish_scan(self, out: ScanOut) -> None:
        self.scan_pub.publish(ri.grid_to_msg(out.array, out.job_id, out.layer, self.key))
        self.image_pub.publish(ri.scan_image(out.array, self.get_clock().now().to_msg()))

    # -- callbacks: decode, call the protocol, publish -----------------------------------------
    @guarded
    def on_map(self, msg: Any) -> None:
        try:
            grid = ri.msg_to_grid(msg, self.job.config.shape)
        except ValueError as exc:
            self.emit(self.job.on_bad_map(ri.label_of(msg), str(exc), self.now()))
            return
        self.emit(self.job.on_map(grid, self.now(), time.time_ns()))

    @guarded
    def on_command(self, msg: Any) -> None:
        try:
            cmd = ri.parse_command(msg.data)
        except ValueError as exc:
            self.emit(self.job.on_bad_command(str(exc)))
            return
        self.emit(self.job.on_command(cmd, self.now()))

    @guarded
    def on_tick(self) -> None:
        matched = self.map_sub.get_publisher_count() >= 1 and self.scan_pub.get_subscription_count() >= 1
        self.emit(self.job.tick(self.now(), matched=matched))


def main(argv: list[str] | None = None) -> int:
    return node_main("printer_node", DESCRIPTION, SPECS, PrinterNode, argv, EXAMPLES)


if __name__ == "__main__":
    sys.exit(main())
