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
from pathlib import Path
from typing import Any

from ..cell.events import ScanOut
from ..cell.exchange import DEFAULT_SCAN_TIMEOUT_S, ExchangeLayout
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
    ParameterError,
    ParamSpec,
    node_main,
    printer_config_from_values,
    startup_job,
)

#: The printer's backend: the emulator, or the real printer and AFM through the exchange directory.
BACKENDS = ("sim", "exchange")
EXCHANGE_SPECS = (
    ParamSpec("backend", "sim", "str", "", "sim: the emulated printer and AFM; exchange: a real printer and AFM "
              "through exchange_dir (maps out, AFM files in; docs/hardware.md)", BACKENDS),
    ParamSpec("exchange_dir", "", "str", "path", "backend exchange: the directory shared with the printer PC and "
              "the AFM (outbox/, inbox/; part of the job's durable state)"),
    ParamSpec("scan_timeout_s", DEFAULT_SCAN_TIMEOUT_S, "float", "s", "backend exchange: a layer's scan not "
              "complete after this long is one ERROR diagnostic (the job waits on at that layer)"),
    ParamSpec("scan_pixel_nm", 0.0, "float", "nm", "backend exchange: pixel size of plain height grids "
              "(.npy/.csv/.txt) without one in scan.json (0 = scan.json must give it)"),
    ParamSpec("grid_origin_um", [0.0, 0.0], "floats", "µm", "backend exchange: (x, y) of the centre of grid "
              "pixel (0, 0) in the printer's frame (written to every manifest)"),
    ParamSpec("qa_dir", "", "str", "path", "backend exchange: directory of the per-layer QA pictures of the scan "
              "placement ('' = exchange_dir/qa)"),
)
SPECS = GRID_SPECS + KERNEL_SPECS + CALIBRATION_SPECS + PLANT_SPECS + JOB_SPECS + EXCHANGE_SPECS \
    + (LOG_LEVEL_SPEC, AUTOSTART_SPEC)
DESCRIPTION = """\
Emulated e-jet printer cell: prints one layer per accepted pulse-width map (µs) with the
core EjetPrinter and publishes the AFM scan (nm) as Float32MultiArray and 32FC1 Image.
Topics (relative): sub pulse_width_map, job_command; pub topography_scan, topography_image,
diagnostics. Bad or out-of-sequence maps are refused with an ERROR diagnostic.
A lifecycle node: configure (build the printer) and activate at start-up unless autostart:=false.
Standalone without job_id it follows job_command, or else takes the job of the first (layer-1) map
it gets, so playing a bag's maps to it reprints the recorded job.
backend:=exchange drives a real printer and AFM instead: each map goes to exchange_dir/outbox, each
layer's AFM file comes back through exchange_dir/inbox and is levelled, registered and resampled
to the grid before it is published (docs/hardware.md)."""
EXAMPLES = ("--ros-args -r __ns:=/cell1 -p rows:=48 -p cols:=48 -p seed:=3",
            "--params-file config/printer_node.yaml",
            "--ros-args -p job_id:=job-demo -p layers:=5 -p state_dir:=/tmp/silc-state",
            "--ros-args -p seed:=0   # then: msg-tools play bags/test4_seed0 --topics /pulse_width_map "
            "--wait-for-subscribers 1",
            "--ros-args -p backend:=exchange -p exchange_dir:=/mnt/lab/exchange -p scan_timeout_s:=900.0")


class PrinterNode(CellNode):
    """Lifecycle shell over :class:`~silc_ros.cell.printer_job.PrinterJob` (one job at a time)."""

    role = "printer"
    specs = SPECS

    def __init__(self, context: Any = None, node_name: str = "printer_node") -> None:
        super().__init__(node_name, context=context)
        startup_job(self.param_values)          # job_id / layers checked at start-up

    def build_job(self) -> PrinterJob:
        # standalone without a job (no supervisor manages it): follow the job of the first map played to it
        v = self.param_values
        follow = v["autostart"] and not v["job_id"]
        config = printer_config_from_values(v)
        if v["backend"] == "sim":
            return PrinterJob(config, store=self.store(), pid=self.pid, follow_maps=follow, key=self.key)
        if not v["exchange_dir"]:
            raise ParameterError("backend exchange needs exchange_dir (the directory shared with the printer PC "
                                 "and the AFM)")
        origin = tuple(v["grid_origin_um"])
        if len(origin) != 2:
            raise ParameterError(f"grid_origin_um must be [x, y], got {list(origin)}")
        if v["scan_pixel_nm"] < 0:
            raise ParameterError(f"scan_pixel_nm must be >= 0, got {v['scan_pixel_nm']}")
        # the exchange backend's scan pipeline (AFM readers, registration, QA pictures: scipy, scikit-image,
        # matplotlib) is imported only here: a simulated printer starts without it
        from ..cell.exchange_job import ExchangePrinterJob
        from .afm_scans import scan_pipeline
        layout = ExchangeLayout(Path(v["exchange_dir"]), Path(v["qa_dir"]) if v["qa_dir"] else None)
        return ExchangePrinterJob(config, layout=layout, pipeline=scan_pipeline(v["scan_pixel_nm"] or None),
                                  scan_timeout_s=v["scan_timeout_s"], origin_um=origin, store=self.store(),
                                  pid=self.pid, follow_maps=follow, key=self.key, run_qa=self.run_qa)

    def run_qa(self, work: Any) -> None:
        """Write a QA picture in the node's one worker thread (matplotlib takes seconds; the wait goes on)."""
        if getattr(self, "_qa_pool", None) is None:
            from concurrent.futures import ThreadPoolExecutor
            self._qa_pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="qa")

        def guarded_work() -> None:
            try:
                work()
            except Exception as exc:  # noqa: BLE001 - a picture must never take the node down
                self.get_logger().warning(f"QA picture not written: {exc!r}")
        self._qa_pool.submit(guarded_work)

    def describe(self) -> str:
        c, v = self.job.config, self.param_values
        backend = "" if v["backend"] == "sim" else f", backend exchange in {v['exchange_dir']}"
        return f"printer: grid {c.rows}x{c.cols}, seed {c.seed}, state_dir {v['state_dir'] or '(none)'}{backend}"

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
