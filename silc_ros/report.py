"""Per-layer metrics of a cell job from its recorded bag, and the PNG report (seed A Fig. 4 panels).

Everything is recomputed from what the bag holds: the scans (``topography_scan``,
layer 0 = substrate), the printer's per-layer ``model_uncertainty`` and the
controller's ``update_ms`` (``diagnostics``), and the job command (layer count,
increment, run-to-run) with :func:`silc_ros.metrics.compute_layer_metrics`, the one
definition the simulator and the supervisor (live) use too, so all three agree exactly.
"""
from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from . import ros_interface as ri
from .metrics import LayerMetrics, compute_layer_metrics
from .references import Reference, flat_film


@dataclass
class CellRecord:
    """The cell data of one job in a bag (first occurrence of every layer; duplicates dropped)."""

    namespace: str
    job_id: str = ""
    layers: int = 0
    increment_nm: float = ri.JobCommand.increment_nm
    run_to_run: bool = False
    scans: dict[int, np.ndarray] = field(default_factory=dict)
    maps: dict[int, np.ndarray] = field(default_factory=dict)
    model_uncertainty: dict[int, float] = field(default_factory=dict)
    update_ms: dict[int, float] = field(default_factory=dict)
    duplicates: int = 0
    printer_config: dict = field(default_factory=dict)   # PrinterConfig.as_dict() the printer reported

    @property
    def seed(self) -> int:
        """The printer's recorded random seed."""
        return int(self.printer_config["seed"])

    def metrics(self) -> list[LayerMetrics]:
        """Per-layer metrics of layers ``1..max`` recorded (consecutive from the substrate)."""
        if 0 not in self.scans:
            raise ValueError(f"the bag has no substrate scan (layer 0) of job {self.job_id}")
        reference = flat_film(self.scans[0].shape, self.increment_nm)
        out, previous, layer = [], self.scans[0], 1
        while layer in self.scans:
            scan = self.scans[layer]
            out.append(compute_layer_metrics(reference, layer, previous, scan,
                                          self.model_uncertainty.get(layer, float("nan")),
                                          self.update_ms.get(layer, float("nan")), run_to_run=self.run_to_run))
            if not self.run_to_run:
                previous = scan
            layer += 1
        return out


def _namespaces(topics: list[str]) -> list[str]:
    suffix = "/" + ri.TOPOGRAPHY_SCAN
    return sorted(t[: -len(suffix)] for t in topics if t.endswith(suffix))


def read_cell_bag(bag: str | os.PathLike[str], namespace: str | None = None, job_id: str | None = None) -> CellRecord:
    """Decode the cell topics of one namespace (default: the only one) and job (default: the first)."""
    from msg_tools.bag_reader import deserialize, open_bag_summary, read_bag

    names = [t.name for t in open_bag_summary(bag).topics]
    if namespace is None:
        found = _namespaces(names)
        if len(found) != 1:
            raise ValueError(f"bag {bag} has cell scans in namespaces {found}; choose one")
        ns = found[0]
    else:
        ns = ri.topic_path(namespace, "")[:-1]
    record = CellRecord(namespace=ns)
    topic = {name: ri.topic_path(ns, name) for name in ri.CELL_TOPICS}
    for message in read_bag(bag, topics=[topic[ri.JOB_COMMAND], topic[ri.TOPOGRAPHY_SCAN],
                                         topic[ri.PULSE_WIDTH_MAP], topic[ri.DIAGNOSTICS]]):
        msg = deserialize(message)
        if message.topic == topic[ri.JOB_COMMAND]:
            cmd = ri.parse_command(msg.data)
            if not record.job_id and (job_id is None or cmd.job_id == job_id):
                record.job_id = cmd.job_id
            if cmd.job_id == record.job_id:
                record.layers, record.increment_nm, record.run_to_run = cmd.layers, cmd.increment_nm, cmd.run_to_run
        elif message.topic == topic[ri.DIAGNOSTICS]:
            for status in collect_layer_reports(ri.statuses(msg), record.job_id, record.model_uncertainty,
                                                record.update_ms):
                if status.name == ri.DIAG_PRINTER_JOB and "printer_config" in status.values and \
                        not record.printer_config:
                    record.printer_config = json.loads(status.values["printer_config"])
        else:
            grid = ri.msg_to_grid(msg)
            if not record.job_id and job_id is None:
                record.job_id = grid.job_id
            if grid.job_id != (job_id or record.job_id):
                continue
            store = record.scans if message.topic == topic[ri.TOPOGRAPHY_SCAN] else record.maps
            if grid.layer in store:
                record.duplicates += 1
            else:
                store[grid.layer] = grid.array.copy()
    return record


def write_report(metrics: list[LayerMetrics], png: str | os.PathLike[str], title: str = "",
                 label: str = "cell") -> Path:
    """Four panels of seed A Fig. 4 (layer error, total error, roughness, model uncertainty) as PNG."""
    from .plots import plot_fig4   # matplotlib (Agg) only when a report is drawn
    return plot_fig4({label: metrics}, png, title)


def collect_layer_reports(statuses: list[ri.Status], job_id: str, model_uncertainty: dict[int, float],
                          update_ms: dict[int, float]) -> list[ri.Status]:
    """File the per-layer printer/controller reports of ``job_id`` (first one per layer wins).

    Returns the other statuses of the job (errors, progress) for the caller.
    """
    others = []
    for status in statuses:
        if status.values.get("job", "") not in (job_id, ""):
            continue
        layer = status.integer("layer")
        if status.name == ri.DIAG_PRINTER_LAYER:
            model_uncertainty.setdefault(layer, status.number("model_uncertainty"))
        elif status.name == ri.DIAG_CONTROLLER_UPDATE:
            update_ms.setdefault(layer, status.number("update_ms"))
        else:
            others.append(status)
    return others


def report_from_bag(bag: str | os.PathLike[str], png: str | os.PathLike[str], namespace: str | None = None,
                    title: str = "") -> tuple[Path, list[LayerMetrics]]:
    """Write the PNG report of a cell bag; returns its path and the metrics."""
    record = read_cell_bag(bag, namespace)
    metrics = record.metrics()
    if not metrics:
        raise ValueError(f"bag {bag} holds no printed layer of job {record.job_id}")
    return write_report(metrics, png, title or f"job {record.job_id}"), metrics
