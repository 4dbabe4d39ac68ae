"""The cell data of one job as recorded (scans, maps, per-layer reports), and its metrics.

Filled by :func:`silc_ros.ros.bag_record.read_cell_bag` from a bag; everything is
recomputed with :func:`silc_ros.model.metrics.compute_layer_metrics`, the one
definition the simulator and the supervisor (live) use too, so all three agree.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..model.metrics import LayerMetrics, compute_layer_metrics
from ..model.references import Reference, flat_film
from .messages import JobCommand


@dataclass
class CellRecord:
    """The cell data of one job in a bag (first occurrence of every layer; duplicates dropped)."""

    namespace: str
    job_id: str = ""
    layers: int = 0
    increment_nm: float = JobCommand.increment_nm
    run_to_run: bool = False
    scans: dict[int, np.ndarray] = field(default_factory=dict)
    maps: dict[int, np.ndarray] = field(default_factory=dict)
    model_uncertainty: dict[int, float] = field(default_factory=dict)
    update_ms: dict[int, float] = field(default_factory=dict)
    duplicates: int = 0
    foreign: int = 0                 # messages on the cell's topics not signed by the cell (read with its key)
    printer_config: dict = field(default_factory=dict)   # PrinterConfig.as_dict() the printer reported
    printer_backend: str = ""        # "sim" or "exchange" (a real printer and AFM), as the printer reported it
    exchange_dir: str = ""           # the exchange directory of an "exchange" printer
    reference: Reference | None = None    # the job's recorded reference (job_reference); None in older bags
    error_weight: np.ndarray | None = None   # the constrained law's recorded error weight W, if it had one
    custom_data: dict = field(default_factory=dict)      # the bag's metadata custom_data (job metadata)

    @property
    def seed(self) -> int:
        """The printer's recorded random seed."""
        return int(self.printer_config["seed"])

    def _no_substrate(self) -> str:
        if not self.job_id:
            return "the bag holds no scan of a job (it ended before the first scan)"
        return f"the bag has no substrate scan (layer 0) of job {self.job_id}"

    def job_reference(self) -> Reference:
        """The job's desired topography: as recorded, else (bags of older versions) the flat film."""
        if self.reference is not None:
            return self.reference
        if 0 not in self.scans:
            raise ValueError(self._no_substrate())
        return flat_film(self.scans[0].shape, self.increment_nm)

    def metrics(self) -> list[LayerMetrics]:
        """Per-layer metrics of layers ``1..max`` recorded (consecutive from the substrate)."""
        if 0 not in self.scans:
            raise ValueError(self._no_substrate())
        reference = self.job_reference()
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
